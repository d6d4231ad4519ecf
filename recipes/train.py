"""Train one run: ``python recipes/train.py env=cliff algo=ql_lp gamma=1.0 seed=0`` (``torchrl-lp-train`` once
installed). The recipe and its configs are :mod:`torchrl_lp.recipes.train`; ``--help`` lists every choice."""

from torchrl_lp.recipes.train import main

if __name__ == "__main__":
    main()
