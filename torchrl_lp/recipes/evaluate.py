"""Look at a trained agent: ``torchrl-lp-evaluate run_dir=<dir> episodes=100 video=true`` (in a clone:
``python recipes/evaluate.py``).

Loads ``<dir>/checkpoint.pt`` (``torch.load(weights_only=True)``) into the learner that ``<dir>/config.yaml`` describes,
evaluates it on ``episodes`` episodes with a Wilson interval, writes ``<dir>/evaluate.json``, and with ``video=true``
records ``video_episodes`` episodes as ``<dir>/evaluate.mp4`` (a GIF without imageio-ffmpeg, said in the output; none
without imageio, and the output says why); ``logger=tensorboard`` holds the video too. Settings:
``torchrl_lp/recipes/conf/evaluate.yaml``.
"""

import hydra
from omegaconf import DictConfig

from torchrl_lp.recipes import CONFIG_DIR
from torchrl_lp.training.evaluate_checkpoint import evaluate_run
from torchrl_lp.training.run_dir import EVALUATION_FILE


def video_line(result: dict) -> str | None:
    """What the output says about the video: its file (and why it is a GIF), or why none was written.

    Examples:
        >>> video_line({"video": "run/evaluate.mp4", "video_frames": 12, "video_note": ""})
        'video: run/evaluate.mp4 (12 frames)'
        >>> video_line({"video": None, "video_frames": 12, "video_note": "no video written: no encoder"})
        'no video written: no encoder'
        >>> video_line({"video": None}) is None  # video=false
        True
    """
    if "video_frames" not in result:
        return None
    if result["video"] is None:
        return result["video_note"]
    note = f"; {result['video_note']}" if result["video_note"] else ""
    return f"video: {result['video']} ({result['video_frames']} frames{note})"


@hydra.main(config_path=str(CONFIG_DIR), config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> float:
    result = evaluate_run(
        cfg.run_dir,
        episodes=cfg.episodes,
        num_envs=cfg.num_envs,
        seed=cfg.seed,
        exploration=cfg.exploration,
        video_episodes=cfg.video_episodes if cfg.video else 0,
        logger=cfg.logger,
    )
    print(
        f"{result['env']}/{result['algo']} gamma={result['gamma']} seed={result['seed']} (checkpoint after "
        f"{result['checkpoint_episodes']} episodes): success {result['success_rate']:.3f} [{result['ci_low']:.3f}, "
        f"{result['ci_high']:.3f}] over {result['episodes']} episodes -> {cfg.run_dir}/{EVALUATION_FILE}"
    )
    line = video_line(result)
    if line is not None:
        print(line)
    return result["success_rate"]


if __name__ == "__main__":
    main()
