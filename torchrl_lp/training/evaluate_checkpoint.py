"""Look at a trained agent: evaluate a run's checkpoint again, with a Wilson interval, and record a few episodes.

What ``torchrl-lp-evaluate run_dir=<dir> episodes=100 video=true`` (``recipes/evaluate.py``) calls. The run's own
``config.yaml`` rebuilds its task and learner, ``checkpoint.pt`` (loaded with ``weights_only=True``) restores the
weights, and the result lands in ``<run_dir>/evaluate.json``. The video is ``<run_dir>/evaluate.mp4`` (a GIF without
imageio-ffmpeg, none without imageio: :func:`~torchrl_lp.training.loggers.write_video`), and a TensorBoard logger's
event file in ``<run_dir>/evaluate/`` holds it too.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf
from torchrl.envs.utils import set_exploration_type

from torchrl_lp.evaluation import evaluate_success
from torchrl_lp.training.algorithms import make_learner
from torchrl_lp.training.checkpoint import load_checkpoint, seed_everything
from torchrl_lp.training.loggers import flat_hparams, log_video, make_logger, write_video
from torchrl_lp.training.loop import EVAL_EXPLORATION, algo_config, build_task
from torchrl_lp.training.run_dir import CHECKPOINT_FILE, CONFIG_FILE, EVALUATION_FILE

__all__ = ["EVALUATION_FILE", "VIDEO_STEM", "VIDEO_TAG", "as_uint8_frames", "evaluate_run", "record_frames"]

VIDEO_STEM = "evaluate"  # <run_dir>/evaluate.mp4, beside evaluate.json
VIDEO_TAG = "episodes"  # the video's tag in a TensorBoard event file
NOT_A_RUN_ERR = (
    "No config.yaml in {run_dir}: run_dir must be a run directory of torchrl-lp-train (it holds config.yaml and "
    "checkpoint.pt)."
)
EXPLORATION_ERR = "exploration must be one of {choices} (or null: the run's eval.exploration), got {value!r}."
NO_PIXELS_ERR = (
    "video=true needs a 'pixels' observation, and env {name!r} emits none here (its keys: {keys}); for the "
    "grasp env train with env.kwargs.env_kwargs.obs_mode=pixels."
)


def evaluate_run(
    run_dir: str | Path,
    *,
    episodes: int,
    num_envs: int,
    seed: int,
    exploration: str | None = None,
    video_episodes: int = 0,
    logger: str = "csv",
) -> dict[str, Any]:
    """Evaluates the checkpoint of the run in ``run_dir`` and writes ``evaluate.json`` there.

    Args:
        run_dir: a finished (or checkpointed) run directory of ``torchrl-lp-train``.

    Keyword Args:
        episodes (int): evaluation episodes, counted as in training's final evaluation (a fixed quota per sub-env).
        num_envs (int): sub-envs of the evaluation env.
        seed (int): the evaluation's seed (env and policy randomness).
        exploration (str): ``deterministic`` or ``random``; None: the run's ``eval.exploration``.
        video_episodes (int): episodes to record as one video (0: no video).
        logger (str): the TorchRL logger (``csv``, ``tensorboard``, ``wandb``) of the evaluation's settings; a
            TensorBoard one receives the video too.

    Returns:
        The content of ``evaluate.json``: the success rate with its Wilson interval, the checkpoint's counters and,
        with a video, its file (``video``, None where no encoder is installed), ``video_frames`` and ``video_note``
        (why the video is a GIF or missing; empty for an MP4).
    """
    run_dir = Path(run_dir)
    if not (run_dir / CONFIG_FILE).is_file():
        raise FileNotFoundError(NOT_A_RUN_ERR.format(run_dir=run_dir))
    cfg = OmegaConf.load(run_dir / CONFIG_FILE)
    checkpoint = load_checkpoint(run_dir / CHECKPOINT_FILE)
    exploration = exploration or cfg.eval.exploration
    if exploration not in EVAL_EXPLORATION:
        raise ValueError(EXPLORATION_ERR.format(choices=list(EVAL_EXPLORATION), value=exploration))
    torch.set_num_threads(cfg.torch_threads)
    seed_everything(seed)
    task = build_task(cfg)
    env = task.eval_env(num_envs, seed)
    try:
        learner = make_learner(task, env, algo_config(cfg))
        learner.load_state_dict(checkpoint["learner"])
        result = evaluate_success(
            env,
            learner.greedy,
            episodes=episodes,
            max_steps=task.max_steps,
            exploration_type=EVAL_EXPLORATION[exploration],
        )
    finally:
        env.close()
    evaluation = {
        "run_dir": str(run_dir),
        "env": cfg.env.name,
        "algo": cfg.algo.name,
        "gamma": float(cfg.gamma),
        "seed": int(cfg.seed),
        "checkpoint_iteration": int(checkpoint["iteration"]),
        "checkpoint_episodes": int(checkpoint["episodes"]),
        "episodes": result.episodes,
        "successes": result.successes,
        "success_rate": result.success_rate,
        "ci_low": result.ci_low,
        "ci_high": result.ci_high,
        "confidence": result.confidence,
        "mean_episode_length": result.mean_length,
        "risky_success_fraction": result.risky_success_fraction,
        "exploration": exploration,
        "eval_seed": seed,
        "video": None,
    }
    if video_episodes > 0:
        experiment = make_logger(logger, run_dir, "evaluate")
        experiment.log_hparams(flat_hparams({"evaluate": {k: v for k, v in evaluation.items() if k != "video"}}))
        frames = record_frames(task, learner, episodes=video_episodes, seed=seed, exploration=exploration)
        path, note = write_video(frames, run_dir / VIDEO_STEM)
        log_video(experiment, VIDEO_TAG, frames)
        evaluation.update(video=None if path is None else str(path), video_frames=len(frames), video_note=note)
    (run_dir / EVALUATION_FILE).write_text(json.dumps(evaluation, indent=2))
    return evaluation


def as_uint8_frames(pixels: torch.Tensor) -> torch.Tensor:
    """Float frames in [0, 1] (``ToTensorImage``'s) as uint8 frames (scaled and rounded: a cast would floor to 0).

    Examples:
        >>> as_uint8_frames(torch.tensor([0.0, 0.5, 1.0]))
        tensor([  0, 128, 255], dtype=torch.uint8)
    """
    return (pixels * 255).round().clamp(0, 255).to(torch.uint8)


def record_frames(task, learner, *, episodes: int, seed: int, exploration: str) -> torch.Tensor:
    """The uint8 frames ``[T, H, W, 3]`` of ``episodes`` episodes of the greedy policy on the task's video env, one
    after the other, each from its first observation to its last: the ``pixels`` of the cliff's render, of the doom
    and grasp observations (ToTensorImage's float ``[3, H, W]``, scaled back)."""
    env = task.video_env(seed)
    try:
        keys = env.observation_spec.keys(True)
        if "pixels" not in keys:
            raise KeyError(NO_PIXELS_ERR.format(name=task.name, keys=sorted(map(str, keys))))
        episodes_frames = []
        with torch.no_grad(), set_exploration_type(EVAL_EXPLORATION[exploration]):
            for _ in range(episodes):
                rollout = env.rollout(task.max_steps, learner.greedy, break_when_any_done=True).reshape(-1)
                episodes_frames += [rollout["pixels"], rollout["next", "pixels"][-1:]]
    finally:
        env.close()
    frames = torch.cat(episodes_frames)
    if frames.dtype.is_floating_point:
        frames = as_uint8_frames(frames).permute(0, 2, 3, 1)
    return frames.contiguous()
