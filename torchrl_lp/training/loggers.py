"""TorchRL loggers by name (``csv``, the default with no extra package; ``tensorboard``; ``wandb``), from TorchRL's
:func:`~torchrl.record.loggers.get_logger`, with the run's resolved config logged as hyper-parameters.

The CSV logger writes ``<run_dir>/<experiment>/scalars/<name>.csv``, ``texts/hparams0.txt`` and
``videos/<tag>_<step>.pt`` (a uint8 ``[1, T, 3, H, W]`` tensor saved with ``torch.save``: TorchRL's ``CSVLogger``
default). ``get_logger("csv", ...)`` itself asks for MP4, which needs torchcodec and FFmpeg: ``video_format="mp4"``
here chooses that once they are installed.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf
from torchrl.record.loggers import Logger, get_logger

__all__ = ["LOGGERS", "flat_hparams", "make_logger"]

LOGGERS = ("csv", "tensorboard", "wandb")
UNKNOWN_ERR = "Unknown logger {name!r}; choose one of {choices}."
MISSING_ERR = (
    "logger={name} needs the {package!r} package, which is not installed: pip install {package} (or use logger=csv)."
)
VIDEO_FORMATS = ("pt", "mp4")
VIDEO_FORMAT_ERR = "video_format must be one of {choices}, got {value!r}."
PACKAGES = {"tensorboard": "tensorboard", "wandb": "wandb"}


def flat_hparams(cfg: DictConfig | Mapping[str, Any]) -> dict[str, bool | int | float | str]:
    """The resolved config as ``{"dotted.key": scalar}``: every logger's ``log_hparams`` accepts it (TensorBoard's
    needs flat scalars); lists and ``None`` become strings.

    Examples:
        >>> flat_hparams({"algo": {"lr": 0.1, "name": "ql"}, "seed": 0, "env": {"layout": None, "size": [64, 64]}})
        {'algo.lr': 0.1, 'algo.name': 'ql', 'seed': 0, 'env.layout': 'None', 'env.size': '[64, 64]'}
    """
    container = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else cfg
    flat: dict[str, bool | int | float | str] = {}
    for key, value in container.items():
        if isinstance(value, Mapping):
            flat.update({f"{key}.{inner}": v for inner, v in flat_hparams(value).items()})
        else:
            flat[str(key)] = value if isinstance(value, (bool, int, float, str)) else str(value)
    return flat


def make_logger(name: str, run_dir: str | Path, experiment: str, *, video_format: str = "pt") -> Logger:
    """A TorchRL logger writing under ``run_dir``; log the run's config with
    ``logger.log_hparams(flat_hparams(cfg))``.

    Args:
        name: ``csv``, ``tensorboard`` or ``wandb`` (offline, into ``run_dir``).
        run_dir: the folder the logger writes into.
        experiment: the experiment's name (the CSV and TensorBoard sub-folder).

    Keyword Args:
        video_format: the CSV logger's video files, ``pt`` (default, no extra package) or ``mp4`` (torchcodec).
    """
    if name not in LOGGERS:
        raise ValueError(UNKNOWN_ERR.format(name=name, choices=list(LOGGERS)))
    if video_format not in VIDEO_FORMATS:
        raise ValueError(VIDEO_FORMAT_ERR.format(choices=list(VIDEO_FORMATS), value=video_format))
    if name in PACKAGES and importlib.util.find_spec(PACKAGES[name]) is None:
        raise ImportError(MISSING_ERR.format(name=name, package=PACKAGES[name]))
    logger = get_logger(name, str(run_dir), experiment, wandb_kwargs={"offline": True})
    if name == "csv":
        # get_logger fixes the CSV videos to MP4; the experiment's writer reads this attribute per video.
        logger.video_format = logger.experiment.video_format = video_format
    return logger
