"""Look at a trained agent: evaluate a run's checkpoint again, with a Wilson interval, and record a few episodes.

What ``recipes/evaluate.py run_dir=<dir> episodes=100 video=true`` calls. The run's own ``config.yaml`` rebuilds its
task and learner, ``checkpoint.pt`` (loaded with ``weights_only=True``) restores the weights, and the result lands in
``<run_dir>/evaluate.json``; the video goes through TorchRL's ``VideoRecorder`` into the logger's folder
``<run_dir>/evaluate/`` (CSV: ``evaluate/videos/episodes_0.pt``, uint8 ``[1, T, 3, H, W]``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf
from torchrl.envs import UnaryTransform
from torchrl.envs.utils import set_exploration_type
from torchrl.record import VideoRecorder

from torchrl_lp.evaluation import evaluate_success
from torchrl_lp.training.algorithms import make_learner
from torchrl_lp.training.checkpoint import load_checkpoint, seed_everything
from torchrl_lp.training.loggers import flat_hparams, make_logger
from torchrl_lp.training.loop import EVAL_EXPLORATION, algo_config, build_task
from torchrl_lp.training.run_dir import CHECKPOINT_FILE, CONFIG_FILE, EVALUATION_FILE

__all__ = ["EVALUATION_FILE", "VIDEO_TAG", "as_uint8_frames", "evaluate_run", "record_video"]

VIDEO_TAG = "episodes"
NOT_A_RUN_ERR = (
    "No config.yaml in {run_dir}: run_dir must be a run directory of recipes/train.py (it holds config.yaml and "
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
        run_dir: a finished (or checkpointed) run directory of ``recipes/train.py``.

    Keyword Args:
        episodes (int): evaluation episodes, counted as in training's final evaluation (a fixed quota per sub-env).
        num_envs (int): sub-envs of the evaluation env.
        seed (int): the evaluation's seed (env and policy randomness).
        exploration (str): ``deterministic`` or ``random``; None: the run's ``eval.exploration``.
        video_episodes (int): episodes to record as one video (0: no video).
        logger (str): the TorchRL logger (``csv``, ``tensorboard``, ``wandb``) that receives the video and scalars.

    Returns:
        The content of ``evaluate.json``: the success rate with its Wilson interval and the checkpoint's counters.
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
        evaluation["video"] = record_video(
            task, learner, experiment, episodes=video_episodes, seed=seed, exploration=exploration
        )
    (run_dir / EVALUATION_FILE).write_text(json.dumps(evaluation, indent=2))
    return evaluation


def as_uint8_frames(pixels: torch.Tensor) -> torch.Tensor:
    """Float frames in [0, 1] (``ToTensorImage``'s) as the uint8 frames ``VideoRecorder`` stores (it casts, not scales).

    Examples:
        >>> as_uint8_frames(torch.tensor([0.0, 0.5, 1.0]))
        tensor([  0, 128, 255], dtype=torch.uint8)
    """
    return (pixels * 255).round().clamp(0, 255).to(torch.uint8)


def record_video(task, learner, logger, *, episodes: int, seed: int, exploration: str) -> str | None:
    """Records ``episodes`` episodes of the greedy policy on the task's video env into one video of ``logger``;
    returns the video file (CSV logger) or None (the logger keeps it in its own files)."""
    env = task.video_env(seed)
    try:
        keys = env.observation_spec.keys(True)
        if "pixels" not in keys:
            raise KeyError(NO_PIXELS_ERR.format(name=task.name, keys=sorted(map(str, keys))))
        if env.observation_spec[
            "pixels"
        ].dtype.is_floating_point:  # ToTensorImage's [0, 1] floats: VideoRecorder wants uint8
            env = env.append_transform(
                UnaryTransform(in_keys=["pixels"], out_keys=["video_frames"], fn=as_uint8_frames)
            )
            in_key = "video_frames"
        else:
            in_key = "pixels"
        recorder = VideoRecorder(logger, tag=VIDEO_TAG, in_keys=[in_key], skip=1, make_grid=False)
        env = env.append_transform(recorder)
        with torch.no_grad(), set_exploration_type(EVAL_EXPLORATION[exploration]):
            for _ in range(episodes):
                env.rollout(task.max_steps, learner.greedy, break_when_any_done=True)
        recorder.dump()
    finally:
        env.close()
    videos = (
        sorted(Path(logger.log_dir, logger.exp_name, "videos").glob(f"{VIDEO_TAG}_*"))
        if hasattr(logger, "exp_name")
        else []
    )
    return str(videos[-1]) if videos else None
