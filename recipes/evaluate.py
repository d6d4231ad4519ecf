"""Look at a trained agent: ``python recipes/evaluate.py run_dir=<dir> episodes=100 video=true``.

Loads ``<dir>/checkpoint.pt`` (``torch.load(weights_only=True)``) into the learner that ``<dir>/config.yaml`` describes,
evaluates it on ``episodes`` episodes with a Wilson interval, writes ``<dir>/evaluate.json``, and with ``video=true``
records ``video_episodes`` episodes through TorchRL's ``VideoRecorder`` (CSV logger:
``<dir>/evaluate/videos/episodes_0.pt``). Settings: ``recipes/conf/evaluate.yaml``.
"""

import hydra
from omegaconf import DictConfig

from torchrl_lp.training.evaluate_checkpoint import evaluate_run
from torchrl_lp.training.run_dir import EVALUATION_FILE


@hydra.main(config_path="conf", config_name="evaluate", version_base="1.3")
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
    if result["video"]:
        print(f"video: {result['video']}")
    return result["success_rate"]


if __name__ == "__main__":
    main()
