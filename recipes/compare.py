"""Compare finished runs: ``python recipes/compare.py outputs/cliff --out cmp.png`` (``torchrl-lp-compare`` once
installed). The recipe is :mod:`torchrl_lp.recipes.compare`; ``--help`` says what it prints and plots."""

from torchrl_lp.recipes.compare import main

if __name__ == "__main__":
    main()
