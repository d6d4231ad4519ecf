"""Look at a trained agent: ``python recipes/evaluate.py run_dir=<dir> episodes=100 video=true``
(``torchrl-lp-evaluate`` once installed). The recipe and its settings are :mod:`torchrl_lp.recipes.evaluate`."""

from torchrl_lp.recipes.evaluate import main

if __name__ == "__main__":
    main()
