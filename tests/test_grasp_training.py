"""Training on the real PyBullet grasp env (``recipes/train.py env=grasp``): the env_algo settings as the built learners
and runs use them, the run directory, the loop mask from ``GridCell`` on ``ee_pose`` (checked against a brute-force
mask), policies that never read ``ee_pose``, and training from random starts with evaluation from the fixed one."""

import json

import pytest
import torch
from conftest import brute_force_loop_mask, check_pixel_learner, random_episodes
from conftest import compose_config as config

from torchrl_lp.envs.grasp import GraspLayout
from torchrl_lp.training import make_learner, train
from torchrl_lp.training.loop import algo_config, build_task
from torchrl_lp.transforms import GridCell

TINY = [
    "env=grasp",
    "train.episodes=4",
    "eval.every=1",
    "eval.episodes=2",
    "eval.num_envs=1",
    "eval.final_episodes=4",
    "eval.final_num_envs=1",
    "progress=false",
    "plots=false",
]
ALGOS = ["ql", "ql_lp", "mc", "mc_lp", "ppo", "ppo_lp"]
# What recipes/conf/env_algo/grasp_<algo>.yaml make of each algorithm over the generic defaults of config.yaml and
# algo/<algo>.yaml (SGD at 0.01 / 0.1 in one step per episode, or PPO's minibatches of 256): Adam at 1e-4 over
# minibatches of 32, for this many epochs.
MINIBATCH, EPOCHS = 32, {"mc": 1, "mc_lp": 1, "ql": 2, "ql_lp": 2, "ppo": 4, "ppo_lp": 4}


@pytest.fixture(scope="module")
def grasp_task():
    return build_task(config(*TINY))


@pytest.fixture(scope="module")
def grasp_env(grasp_task):
    env = grasp_task.make_env(1, 0)
    yield env
    env.close()


@pytest.fixture(scope="module")
def grasp_episodes(grasp_task, grasp_env):
    return random_episodes(grasp_task, grasp_env, count=6, seed=0)  # from the training env's random starts


@pytest.mark.parametrize("algo", ALGOS)
def test_grasp_learners_read_pixels_and_train_with_the_env_algo_settings(algo, grasp_task, grasp_env, grasp_episodes):
    learner = make_learner(grasp_task, grasp_env, algo_config(config(*TINY, f"algo={algo}")))
    assert learner.optimizer.param_groups[0]["lr"] == pytest.approx(1e-4), (
        "the tabular rates make Adam diverge on conv nets"
    )
    check_pixel_learner(
        learner,
        grasp_env,
        torch.cat(grasp_episodes),
        privileged_key="ee_pose",
        minibatch_size=MINIBATCH,
        epochs=EPOCHS[algo],
        loop_penalty=algo.endswith("_lp"),
    )
    overridden = make_learner(grasp_task, grasp_env, algo_config(config(*TINY, f"algo={algo}", "algo.lr=3e-4")))
    assert overridden.optimizer.param_groups[0]["lr"] == pytest.approx(3e-4), "the command line wins over env_algo"


# ppo_lp: env_algo/grasp_ppo.yaml's 4 PyBullet clients per update (the generic train.num_envs is 8), one update for the
# 4 episodes; ppo: the command line wins, one client, four updates.
@pytest.mark.parametrize("algo, num_envs", [("ppo_lp", None), ("ppo", 1)])
def test_grasp_ppo_trains_and_writes_its_run_directory(algo, num_envs, built_env_sizes, tmp_path):
    results = train(config(*TINY, f"algo={algo}", *([f"train.num_envs={num_envs}"] if num_envs else [])), tmp_path)
    updates = 1 if num_envs is None else 4
    assert built_env_sizes == [("train", 4 // updates), ("eval", 1), ("eval", 1)]
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved == json.loads(json.dumps(results))
    assert saved["env"] == "grasp" and saved["algo"] == algo and saved["gamma"] == 1.0
    assert saved["train_episodes"] == 4 and saved["eval_episodes"] == 4
    assert [row["episodes"] for row in saved["history"]] == [4 // updates * (k + 1) for k in range(updates)]
    assert 4 <= saved["train_frames"] <= 4 * 30 and saved["train_frames"] == saved["history"][-1]["frames"]
    assert saved["ci_low"] <= saved["success_rate"] <= saved["ci_high"] and 1.0 <= saved["mean_episode_length"] <= 30.0
    assert all("eval_success" in row and 0.0 <= row["loop_rate"] <= 1.0 for row in saved["history"])
    assert (tmp_path / "checkpoint.pt").is_file() and (tmp_path / "config.yaml").is_file()


def test_grasp_loop_mask_is_gridcell_on_ee_pose_and_matches_brute_force(grasp_task, grasp_episodes):
    assert isinstance(grasp_task.metric, GridCell) and grasp_task.metric.in_keys == ["ee_pose"]
    layout = GraspLayout()
    start, step = torch.tensor(layout.start, dtype=torch.float64), layout.step
    masked = kept = 0
    for episode in grasp_episodes:
        assert episode["loop_mask"].dtype == torch.bool and episode["loop_mask"].shape == episode["next", "done"].shape
        # The reference cell: the nearest point of the env's 10 cm action lattice (the config's cell size and origin
        # put each lattice point at a cell centre, so they agree while the IK tracks the target to within 5 cm).
        lattice = torch.round((episode["ee_pose"].to(torch.float64) - start) / step)
        assert (episode["ee_pose"].to(torch.float64) - (start + lattice * step)).abs().max() < 0.02, (
            "hand off the lattice"
        )
        expected = brute_force_loop_mask(
            [tuple(row) for row in lattice.to(torch.int64).tolist()], episode["next", "done"].reshape(-1).tolist()
        )
        assert episode["loop_mask"].squeeze(-1).tolist() == expected
        masked, kept = masked + expected.count(False), kept + expected.count(True)
    assert masked > 0 and kept > 0, "the episodes exercised only one side of the mask"


def test_grasp_trains_from_random_starts_and_evaluates_from_the_fixed_start(grasp_task, grasp_env):
    eval_env = grasp_task.eval_env(1, 0)
    train_starts, eval_starts = set(), set()
    try:
        for seed in range(3):
            grasp_env.set_seed(seed)
            eval_env.set_seed(seed)
            train_starts.add(tuple(grasp_env.reset()["ee_pose"].reshape(-1).tolist()))
            eval_starts.add(tuple(eval_env.reset()["ee_pose"].reshape(-1).tolist()))
    finally:
        eval_env.close()
    assert len(train_starts) == 3, "the training env always starts from the same place"
    (start,) = eval_starts
    assert start == pytest.approx(GraspLayout().start, abs=0.01), "evaluation starts elsewhere than the task's start"
