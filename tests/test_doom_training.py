"""The training recipe on the real ViZDoom env (``recipes/train.py env=doom``): configs, a short training smoke for two
algorithm families, the loop mask from ``GridCell`` on the privileged position, and pixel-only policies."""

import json
import math
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from torchrl.collectors import Collector

from torchrl_lp.training import first_episodes, make_learner, train
from torchrl_lp.training.loop import algo_config, build_task
from torchrl_lp.transforms import GridCell, LoopMaskTransform

ROOT = Path(__file__).resolve().parents[1]
CONFIG_DIR = str(ROOT / "recipes" / "conf")
ALGOS = ["mc", "mc_lp", "ql", "ql_lp", "ppo", "ppo_lp"]
TINY = ["env=doom", "env.kwargs.max_steps=40", "train.episodes=2", "train.num_envs=1", "eval.every=1", "eval.episodes=1",
        "eval.num_envs=1", "eval.final_episodes=2", "eval.final_num_envs=1", "checkpoint.every=1", "progress=false"]


def config(*overrides):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


@pytest.fixture(scope="module")
def doom_task():
    return build_task(config(*TINY))


@pytest.fixture(scope="module")
def doom_env(doom_task):
    env = doom_task.make_env(1, 0)
    yield env
    env.close()


@pytest.mark.parametrize("algo", ALGOS)
def test_doom_defaults_use_the_pixel_networks_settings_and_one_engine_per_env(algo):
    cfg = config("env=doom", f"algo={algo}")
    assert cfg.env.name == "doom" and cfg.env.kwargs.observation_key == "pixels"
    assert cfg.env.metric._target_ == "torchrl_lp.transforms.GridCell" and cfg.env.metric.key == "position"
    assert cfg.algo.lr == pytest.approx(1e-4), "the tabular learning rates of Table 2 make Adam diverge on the conv nets"
    assert cfg.algo.minibatch_size == 64 and cfg.algo.loop_penalty == algo.endswith("_lp")
    # Batched evaluation over 10 engines (the generic final default, 100, would start 100 ViZDoom engines).
    assert cfg.eval.num_envs == 10 and cfg.eval.final_num_envs == 10 and cfg.eval.final_episodes == 1000
    assert cfg.train.episodes == 400 and cfg.train.num_envs == 1
    assert config("env=doom", f"algo={algo}", "train.episodes=7").train.episodes == 7, "the command line still wins"


@pytest.mark.parametrize("algo", ["mc_lp", "ppo_lp"])
def test_train_on_doom_writes_the_run_directory(algo, tmp_path):
    results = train(config(*TINY, f"algo={algo}"), tmp_path)
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved == json.loads(json.dumps(results))
    assert (saved["env"], saved["algo"], saved["gamma"], saved["seed"]) == ("doom", algo, 1.0, 0)
    assert saved["eval_episodes"] == 2 and saved["train_episodes"] == 2 and len(saved["history"]) == 2
    assert saved["ci_low"] <= saved["success_rate"] <= saved["ci_high"] and saved["success_rate"] in (0.0, 0.5, 1.0)
    assert 1 <= saved["mean_episode_length"] <= 40 and "risky_success_fraction" in saved
    # One whole episode per iteration, each at most max_steps long: the collector really ran the env's own limit.
    assert 2 <= saved["train_frames"] == saved["history"][-1]["frames"] <= 2 * 40
    assert all(0.0 <= row["loop_rate"] <= 1.0 and "eval_success" in row for row in saved["history"])
    assert math.isfinite(saved["history"][-1]["loss"])
    assert (tmp_path / "checkpoint.pt").is_file() and (tmp_path / "learning_curve.png").stat().st_size > 0


def test_loop_mask_is_gridcell_on_position_against_brute_force(doom_task, brute_force):
    task, env = doom_task, doom_task.make_env(1, 3)
    assert isinstance(task.metric, GridCell) and task.metric.in_keys == ["position"]
    cell = float(task.metric.cell_size)
    learner = make_learner(task, env, algo_config(config(*TINY, "algo=mc_lp")))
    torch.manual_seed(0)
    collector = Collector(env, learner.policy, frames_per_batch=task.max_steps, total_frames=-1, reset_at_each_iter=True,
                          auto_register_policy_transforms=False)
    episode = first_episodes(next(iter(collector)))
    collector.shutdown()  # closes env
    loop_mask = LoopMaskTransform(task.metric)
    phi = loop_mask(episode.clone())["loop_mask"]
    assert phi.shape == episode["next", "done"].shape and phi.dtype == torch.bool
    cells = [tuple(math.floor(float(v) / cell) for v in xy) for xy in episode["position"]]
    expected = brute_force(cells, episode["next", "done"].reshape(-1).tolist())
    assert phi.reshape(-1).tolist() == expected
    assert loop_mask.last_loop_rate == pytest.approx(1 - sum(expected) / len(expected))
    assert 0 < sum(expected) < len(expected), "no loop, or only loops: the check is vacuous"


@pytest.mark.parametrize("algo", ["mc_lp", "ql_lp", "ppo_lp"])
def test_policies_read_pixels_and_never_the_privileged_position(doom_task, doom_env, algo):
    env = doom_env
    learner = make_learner(doom_task, env, algo_config(config(*TINY, f"algo={algo}")))
    for policy in (learner.policy, learner.greedy):
        assert "pixels" in policy.in_keys and "position" not in policy.in_keys
    td = env.reset()
    moved = td.clone().set("position", td["position"] + 1000.0)
    output = "logits" if algo.startswith("ppo") else "action_value"
    with torch.no_grad():
        assert torch.equal(learner.greedy(td.clone())[output], learner.greedy(moved)[output])
