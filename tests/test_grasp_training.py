"""Training on the real PyBullet grasp env (``recipes/train.py env=grasp``): run directory, loop mask from ``GridCell`` on
``ee_pose`` (checked against a brute-force mask), a policy that never reads ``ee_pose``, and the env=grasp configs."""

import json
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from torchrl.collectors import Collector

from torchrl_lp.envs.grasp import GraspLayout
from torchrl_lp.training import first_episodes, make_learner, train
from torchrl_lp.training.loop import algo_config, build_task
from torchrl_lp.transforms import GridCell, LoopMaskTransform

ROOT = Path(__file__).resolve().parents[1]
CONFIG_DIR = str(ROOT / "recipes" / "conf")
TINY = ["env=grasp", "train.episodes=4", "eval.every=1", "eval.episodes=2", "eval.num_envs=1", "eval.final_episodes=4",
        "eval.final_num_envs=1", "progress=false", "plots=false"]
ALGOS = ["ql", "ql_lp", "mc", "mc_lp", "ppo", "ppo_lp"]


def config(*overrides):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


def brute_force_loop_mask(cells: list[tuple[int, ...]]) -> list[bool]:
    """phi_t = False iff some i < t < j has cells[i] == cells[j] (one episode)."""
    n = len(cells)
    return [not any(cells[i] == cells[j] for i in range(t) for j in range(t + 1, n)) for t in range(n)]


# ppo_lp on a 2-client BatchedGraspEnv (the PPO default has 4), ppo on one client.
@pytest.mark.parametrize("algo, num_envs", [("ppo_lp", 2), ("ppo", 1)])
def test_grasp_ppo_trains_and_writes_its_run_directory(algo, num_envs, tmp_path):
    results = train(config(*TINY, f"algo={algo}", f"train.num_envs={num_envs}"), tmp_path)
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved == json.loads(json.dumps(results))
    assert saved["env"] == "grasp" and saved["algo"] == algo and saved["gamma"] == 1.0
    assert saved["train_episodes"] == 4 and saved["eval_episodes"] == 4
    assert 4 <= saved["train_frames"] <= 4 * 30 and saved["train_frames"] == saved["history"][-1]["frames"]
    assert saved["ci_low"] <= saved["success_rate"] <= saved["ci_high"] and 1.0 <= saved["mean_episode_length"] <= 30.0
    assert len(saved["history"]) == 4 // num_envs and all("eval_success" in row for row in saved["history"])
    assert all(0.0 <= row["loop_rate"] <= 1.0 for row in saved["history"])
    assert (tmp_path / "checkpoint.pt").is_file() and (tmp_path / "config.yaml").is_file()


def test_grasp_loop_mask_is_gridcell_on_ee_pose_and_matches_brute_force():
    cfg = config("env=grasp", "algo=ppo_lp")
    task = build_task(cfg)
    assert isinstance(task.metric, GridCell) and task.metric.in_keys == ["ee_pose"]
    torch.manual_seed(0)
    env = task.make_env(1, 0)
    learner = make_learner(task, env, algo_config(cfg))
    collector = Collector(env, learner.policy, frames_per_batch=task.max_steps, total_frames=-1, reset_at_each_iter=True,
                          auto_register_policy_transforms=False)
    loop_mask = LoopMaskTransform(task.metric)
    layout = GraspLayout()
    start, step = torch.tensor(layout.start, dtype=torch.float64), layout.step
    masked = kept = 0
    for _, batch in zip(range(6), collector):
        episode = loop_mask(first_episodes(batch))
        assert episode["loop_mask"].dtype == torch.bool and episode["loop_mask"].shape == episode["next", "done"].shape
        # The reference cell: the nearest point of the env's 10 cm action lattice (the config's cell size and origin
        # put each lattice point at a cell centre, so they agree while the IK tracks the target to within 5 cm).
        lattice = torch.round((episode["ee_pose"].to(torch.float64) - start) / step)
        assert (episode["ee_pose"].to(torch.float64) - (start + lattice * step)).abs().max() < 0.02, "hand off the lattice"
        expected = brute_force_loop_mask([tuple(row) for row in lattice.to(torch.int64).tolist()])
        assert episode["loop_mask"].squeeze(-1).tolist() == expected
        masked, kept = masked + expected.count(False), kept + expected.count(True)
    collector.shutdown()
    assert masked > 0 and kept > 0, "the episodes exercised only one side of the mask"


def test_grasp_policies_never_read_ee_pose():
    cfg = config("env=grasp")
    task = build_task(cfg)
    env = task.make_env(1, 0)
    for algo in ALGOS:
        learner = make_learner(task, env, algo_config(config("env=grasp", f"algo={algo}")))
        for policy in (learner.policy, learner.greedy):
            assert "ee_pose" not in policy.in_keys, algo
            assert set(policy.in_keys) <= {"pixels", "step_count"}, (algo, policy.in_keys)  # step_count: epsilon per episode
        assert "pixels" in learner.greedy.in_keys
    env.close()


def test_grasp_run_settings_come_from_env_algo():
    """recipes/conf/env_algo/grasp_*.yaml set the run budget; they must win over config.yaml's generic defaults."""
    for algo in ALGOS:
        cfg = config("env=grasp", f"algo={algo}")
        assert cfg.eval.final_episodes == 1000 and cfg.eval.final_num_envs == 8 and cfg.eval.num_envs == 5, algo
        assert cfg.train.num_envs == (4 if algo.startswith("ppo") else 1), algo
        assert cfg.algo.lr == 1.0e-4 and cfg.algo.minibatch_size == 32, algo
    assert config("env=grasp", "algo=ppo_lp", "train.episodes=7").train.episodes == 7  # the command line still wins


def test_grasp_trains_from_random_starts_and_evaluates_from_the_fixed_start():
    with initialize_config_dir(config_dir=str(Path(__file__).resolve().parents[1] / "recipes" / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["env=grasp", "algo=ppo_lp"])
    task = build_task(cfg)
    train_env, eval_env = task.make_env(1, 0), task.eval_env(1, 0)
    try:
        assert train_env.base_env.engines[0].start == "random"
        assert eval_env.base_env.engines[0].start == "fixed"
    finally:
        train_env.close()
        eval_env.close()
