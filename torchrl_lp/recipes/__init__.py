"""The hydra recipes, installed with the package: ``train``, ``evaluate``, ``reproduce`` and ``compare``.

Each is a console script (``torchrl-lp-train``, ``torchrl-lp-evaluate``, ``torchrl-lp-reproduce``,
``torchrl-lp-compare``) and a module (``python -m torchrl_lp.recipes.train``); a clone's ``recipes/*.py`` call the
same mains. The hydra configs are package data under :data:`CONFIG_DIR` (``torchrl_lp/recipes/conf``); a folder of
your own joins hydra's search path with ``--config-dir my_conf`` (``my_conf/env/my_env.yaml`` -> ``env=my_env``).

Examples:
    >>> sorted(path.name for path in CONFIG_DIR.iterdir())
    ['algo', 'collector', 'config.yaml', 'env', 'env_algo', 'evaluate.yaml']
"""

from pathlib import Path

__all__ = ["CONFIG_DIR"]

#: The recipes' hydra configs (``config.yaml``, ``evaluate.yaml`` and the ``env``, ``algo``, ``collector`` groups).
CONFIG_DIR = Path(__file__).resolve().parent / "conf"
