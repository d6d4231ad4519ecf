"""TorchRL loggers by name: ``csv`` (default, no extra package), ``tensorboard``, ``wandb``."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from torchrl.record.loggers import Logger
from torchrl.record.loggers.csv import CSVLogger

__all__ = ["LOGGERS", "make_logger"]

LOGGERS = ("csv", "tensorboard", "wandb")
UNKNOWN_ERR = "Unknown logger {name!r}; choose one of {choices}."
MISSING_ERR = "logger={name} needs the {package!r} package, which is not installed: pip install {package} (or use logger=csv)."


def _require(name: str, package: str) -> None:
    if importlib.util.find_spec(package) is None:
        raise ImportError(MISSING_ERR.format(name=name, package=package))


def make_logger(name: str, run_dir: str | Path, experiment: str) -> Logger:
    """A TorchRL logger writing under ``run_dir`` (CSV: ``run_dir/<experiment>/scalars/<scalar>.csv``)."""
    if name == "csv":
        return CSVLogger(exp_name=experiment, log_dir=str(run_dir), video_format="pt")
    if name == "tensorboard":
        _require(name, "tensorboard")
        from torchrl.record.loggers.tensorboard import TensorboardLogger

        return TensorboardLogger(exp_name=experiment, log_dir=str(run_dir))
    if name == "wandb":
        _require(name, "wandb")
        from torchrl.record.loggers.wandb import WandbLogger

        return WandbLogger(exp_name=experiment, save_dir=str(run_dir), offline=True)
    raise ValueError(UNKNOWN_ERR.format(name=name, choices=list(LOGGERS)))
