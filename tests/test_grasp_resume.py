"""SIGKILL and ``resume=true`` at the grasp study's own configuration (issue 22, item 6): the study's rows as
``recipes/reproduce.py`` runs them (:func:`~torchrl_lp.study.rows.row_overrides`: pixels, 4 PyBullet clients in one
BatchedGraspEnv, the sync collector), only the budget shrunk. The resumed run must equal the uninterrupted one bit for
bit: its results.json (but the wall time and how each start was made) and its last two checkpoints (the learner's
and optimiser's tensors, the RNG states, the history)."""

import json

import pytest
import torch
from conftest import compose_config, kill_after_first_checkpoint

from torchrl_lp.study.rows import row_overrides
from torchrl_lp.training import train
from torchrl_lp.training.checkpoint import load_checkpoint, previous_checkpoint
from torchrl_lp.training.run_dir import CHECKPOINT_FILE, RESULTS_FILE

# The study's PPO row at gamma 0.7 and its PPO-LP row with the critic's target masked: the rows whose published seeds
# 1-2 and 3-4 were resumed runs.
ROWS = ["ppo_gamma0.7", "ppo_lp_maskedcritic_gamma1.0"]
# The study's budget shrunk: 3 PPO batches of the study's 4 episodes, a checkpoint after each (the study: every 50
# batches) so that the kill lands mid-run, and evaluations of 1-2 episodes on one client (the study: 10 episodes on 5,
# and 1000 on 8 at the end). Plots (PNG files only) are left out.
BUDGET = [
    "train.episodes=12",
    "checkpoint.every=1",
    "eval.every=2",
    "eval.episodes=1",
    "eval.num_envs=1",
    "eval.final_episodes=2",
    "eval.final_num_envs=1",
    "plots=false",
]
# Provenance keys that say how a start was made (the killed run: by recipes/train.py with hydra overrides, then resumed
# in this process), not what code ran: the commit, the dirty flag and the versions must still agree.
HOW_STARTED = ("command", "overrides", "started_at", "resumed")


def without_timing(results: dict) -> dict:
    """``results`` without its wall-clock seconds (top level and history rows) and :data:`HOW_STARTED`."""
    kept = {key: value for key, value in results.items() if key != "wall_time_s"}
    kept["history"] = [{k: v for k, v in row.items() if k != "wall_time_s"} for row in results["history"]]
    kept["provenance"] = {k: v for k, v in results["provenance"].items() if k not in HOW_STARTED}
    return kept


def differences(saved, reference, where: str = "") -> list[str]:
    """Where two checkpoints' contents differ: tensors compared bit for bit (dtype and shape included)."""
    if isinstance(saved, dict) and isinstance(reference, dict):
        if set(saved) != set(reference):
            return [f"{where}: keys {sorted(map(str, set(saved) ^ set(reference)))}"]
        return [d for key in saved for d in differences(saved[key], reference[key], f"{where}.{key}")]
    if isinstance(saved, (list, tuple)) and isinstance(reference, (list, tuple)) and len(saved) == len(reference):
        return [d for i, (a, b) in enumerate(zip(saved, reference)) for d in differences(a, b, f"{where}[{i}]")]
    if isinstance(saved, torch.Tensor) and isinstance(reference, torch.Tensor):
        same = saved.dtype == reference.dtype and saved.shape == reference.shape and torch.equal(saved, reference)
        return [] if same else [where]
    return [] if saved == reference else [where]


def checkpoint_contents(path):
    """A checkpoint as :func:`without_timing` compares a results.json (the history is the state's own)."""
    return without_timing(load_checkpoint(path))


@pytest.mark.slow  # ~45 CPU-seconds per row (three runs, 17 PyBullet clients built); 2 min at a load of 11 on 2 cores
@pytest.mark.parametrize("row", ROWS)
def test_a_killed_study_grasp_run_resumes_to_the_uninterrupted_one(row, tmp_path):
    overrides = [*row_overrides("grasp", row), "seed=1", *BUDGET]
    cfg = compose_config(*overrides)
    assert (cfg.train.num_envs, cfg.env.kwargs.env_kwargs.obs_mode, cfg.collector.name) == (4, "pixels", "sync")
    assert cfg.algo.mask_value_target == (row != "ppo_gamma0.7")

    reference_dir, killed_dir = tmp_path / "reference", tmp_path / "killed"
    train(cfg, reference_dir)
    kill_after_first_checkpoint(overrides, killed_dir)
    assert load_checkpoint(killed_dir / CHECKPOINT_FILE)["iteration"] < 3, "nothing was left to resume"
    train(compose_config(*overrides, "resume=true"), killed_dir)  # what `recipes/train.py ... resume=true` runs

    resumed, reference = (json.loads((d / RESULTS_FILE).read_text()) for d in (killed_dir, reference_dir))
    assert without_timing(resumed) == without_timing(reference)
    assert resumed["provenance"]["resumed"], "the killed run's first start is kept, the resumed one listed"
    for name in (CHECKPOINT_FILE, previous_checkpoint(CHECKPOINT_FILE).name):
        saved = checkpoint_contents(killed_dir / name)
        assert differences(saved, checkpoint_contents(reference_dir / name)) == [], name
