"""TorchRL loggers by name (``csv``, the default with no extra package; ``tensorboard``; ``wandb``), from TorchRL's
:func:`~torchrl.record.loggers.get_logger`, with the run's resolved config logged as hyper-parameters; and the videos
a person can play.

The CSV logger writes ``<run_dir>/<experiment>/scalars/<name>.csv`` and ``texts/hparams0.txt``. Videos are encoded
here, not by TorchRL's loggers: the CSV logger's default is a ``torch.save``'d tensor no player opens, its MP4 needs
torchcodec with the system's FFmpeg libraries, and ``TensorboardLogger.log_video`` needs ``moviepy.editor``, which
moviepy 2 removed. :func:`write_video` writes an MP4 through imageio with imageio-ffmpeg (whose wheel carries its own
ffmpeg: the ``video`` extra), a GIF through imageio alone (its Pillow plugin) where imageio-ffmpeg is missing, and
nothing, saying why, without imageio; :func:`log_video` puts the GIF into a TensorBoard event file, as TensorBoard's
own ``add_video`` does.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.record.loggers import Logger, TensorboardLogger, get_logger

__all__ = ["LOGGERS", "VIDEO_FPS", "flat_hparams", "log_video", "make_logger", "video_encoder", "write_video"]

LOGGERS = ("csv", "tensorboard", "wandb")
UNKNOWN_ERR = "Unknown logger {name!r}; choose one of {choices}."
MISSING_ERR = (
    "logger={name} needs the {package!r} package, which is not installed: pip install {package} (or use logger=csv)."
)
PACKAGES = {"tensorboard": "tensorboard", "wandb": "wandb"}
VIDEO_FPS = 10  # a step is one move, followed by eye at 10 a second; a GIF times frames in 1/100 s: 10 is exact
FRAMES_ERR = "video frames must be uint8 [T, H, W, 3] with T >= 1, got {dtype} {shape}."
NO_ENCODER_NOTE = (
    "no video written: no video encoder is installed (imageio is missing); pip install 'torchrl-lp[video]' "
    "(imageio and imageio-ffmpeg) for an MP4"
)
GIF_NOTE = "a GIF, not an MP4: imageio-ffmpeg is not installed (pip install 'torchrl-lp[video]' for an MP4)"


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


def make_logger(name: str, run_dir: str | Path, experiment: str) -> Logger:
    """A TorchRL logger writing under ``run_dir``; log the run's config with
    ``logger.log_hparams(flat_hparams(cfg))``.

    Args:
        name: ``csv``, ``tensorboard`` or ``wandb`` (offline, into ``run_dir``).
        run_dir: the folder the logger writes into.
        experiment: the experiment's name (the CSV and TensorBoard sub-folder).
    """
    if name not in LOGGERS:
        raise ValueError(UNKNOWN_ERR.format(name=name, choices=list(LOGGERS)))
    if name in PACKAGES and importlib.util.find_spec(PACKAGES[name]) is None:
        raise ImportError(MISSING_ERR.format(name=name, package=PACKAGES[name]))
    return get_logger(name, str(run_dir), experiment, wandb_kwargs={"offline": True})


def video_encoder() -> str | None:
    """The video format this environment can write: ``mp4`` (imageio and imageio-ffmpeg), ``gif`` (imageio alone) or
    None (no imageio).

    Examples:
        >>> video_encoder() in ("mp4", "gif", None)
        True
    """
    if importlib.util.find_spec("imageio") is None:
        return None
    return "mp4" if importlib.util.find_spec("imageio_ffmpeg") is not None else "gif"


def _check_frames(frames: torch.Tensor) -> None:
    if frames.dtype != torch.uint8 or frames.ndim != 4 or frames.shape[-1] != 3 or frames.shape[0] < 1:
        raise ValueError(FRAMES_ERR.format(dtype=frames.dtype, shape=tuple(frames.shape)))


def _gif(frames: torch.Tensor, target: str | Path, fps: int) -> bytes | None:
    import imageio.v3 as iio

    # loop=0: a GIF player repeats the episodes; duration is per frame, in milliseconds
    return iio.imwrite(target, frames.numpy(), extension=".gif", plugin="pillow", duration=1000 / fps, loop=0)


def write_video(frames: torch.Tensor, stem: str | Path, *, fps: int = VIDEO_FPS) -> tuple[Path | None, str]:
    """Writes ``frames`` as ``<stem>.mp4`` (or ``<stem>.gif`` without imageio-ffmpeg, see :func:`video_encoder`).

    Args:
        frames: uint8 ``[T, H, W, 3]``.
        stem: the file's path without its suffix.

    Keyword Args:
        fps: frames per second.

    Returns:
        The file written (None without imageio), and a note for the output: empty for an MP4, else why not one.

    Examples:
        >>> import tempfile
        >>> frames = torch.zeros(4, 16, 16, 3, dtype=torch.uint8)
        >>> frames[:, :, :8] = 255  # white left half
        >>> path, note = write_video(frames, Path(tempfile.mkdtemp()) / "episodes")
        >>> path.suffix in (".mp4", ".gif") and path.stat().st_size > 0
        True
    """
    _check_frames(frames)
    encoder = video_encoder()
    if encoder is None:
        return None, NO_ENCODER_NOTE
    path = Path(stem).with_suffix(f".{encoder}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if encoder == "gif":
        _gif(frames, path, fps)
        return path, GIF_NOTE
    import imageio.v3 as iio

    # H.264 in yuv420p, which every player opens. It needs even sides: macro_block_size=2 keeps any even frame size
    # (imageio's default, 16, would resize e.g. a 100x100 frame).
    iio.imwrite(path, frames.numpy(), plugin="FFMPEG", fps=fps, codec="libx264", macro_block_size=2)
    return path, ""


def log_video(logger: Logger, tag: str, frames: torch.Tensor, *, step: int = 0, fps: int = VIDEO_FPS) -> bool:
    """Puts ``frames`` into a TensorBoard logger's event file as an animated GIF (what TensorBoard's ``add_video``
    writes, and its Images tab plays). Other loggers keep the video file alone: returns False for them, and without
    imageio."""
    _check_frames(frames)
    if not isinstance(logger, TensorboardLogger) or video_encoder() is None:
        return False
    from tensorboard.compat.proto.summary_pb2 import Summary

    image = Summary.Image(
        height=frames.shape[1], width=frames.shape[2], colorspace=3, encoded_image_string=_gif(frames, "<bytes>", fps)
    )
    logger.experiment.file_writer.add_summary(Summary(value=[Summary.Value(tag=tag, image=image)]), step)
    logger.experiment.flush()
    return True
