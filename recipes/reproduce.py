"""The study over seeds: ``python recipes/reproduce.py --envs cliff`` (``torchrl-lp-reproduce`` once installed);
``--launcher ray`` runs every run as a task on a Ray cluster. The recipe is :mod:`torchrl_lp.recipes.reproduce`;
``--help`` shows its examples, launchers and options."""

from torchrl_lp.recipes.reproduce import main

if __name__ == "__main__":
    main()
