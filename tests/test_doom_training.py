"""The training recipe on the real ViZDoom env (``recipes/train.py env=doom``): the env_algo settings as the built
learners and runs use them, a short training smoke for two algorithm families, the loop mask from ``GridCell`` on the
privileged position, and pixel-only policies."""

import json
import math

import pytest
import torch
from conftest import check_pixel_learner, random_episodes
from conftest import compose_config as config

from torchrl_lp.training import make_learner, train
from torchrl_lp.training.loop import algo_config, build_task
from torchrl_lp.transforms import GridCell, LoopMaskTransform

ALGOS = ["mc", "mc_lp", "ql", "ql_lp", "ppo", "ppo_lp"]
TINY = [
    "env=doom",
    "env.kwargs.max_steps=40",
    "train.episodes=2",
    "train.num_envs=1",
    "eval.every=1",
    "eval.episodes=1",
    "eval.num_envs=1",
    "eval.final_episodes=2",
    "eval.final_num_envs=1",
    "checkpoint.every=1",
    "progress=false",
]
# What recipes/conf/env_algo/doom_<algo>.yaml make of each algorithm over the generic defaults of config.yaml and
# algo/<algo>.yaml (SGD at 0.01 / 0.1 in one step per episode, or PPO's minibatches of 256): Adam at 1e-4 over
# minibatches of 64, for this many epochs.
MINIBATCH, EPOCHS = 64, {"mc": 1, "mc_lp": 1, "ql": 2, "ql_lp": 2, "ppo": 4, "ppo_lp": 4}


@pytest.fixture(scope="module")
def doom_task():
    return build_task(config(*TINY))


@pytest.fixture(scope="module")
def doom_env(doom_task):
    env = doom_task.make_env(1, 0)
    yield env
    env.close()


@pytest.fixture(scope="module")
def doom_episode(doom_task, doom_env):
    (episode,) = random_episodes(doom_task, doom_env, count=1, seed=3)
    return episode


@pytest.mark.parametrize("algo", ALGOS)
def test_doom_learners_read_pixels_and_train_with_the_env_algo_settings(algo, doom_task, doom_env, doom_episode):
    learner = make_learner(doom_task, doom_env, algo_config(config(*TINY, f"algo={algo}")))
    assert learner.optimizer.param_groups[0]["lr"] == pytest.approx(1e-4), (
        "the tabular rates make Adam diverge on conv nets"
    )
    check_pixel_learner(
        learner,
        doom_env,
        doom_episode,
        privileged_key="position",
        minibatch_size=MINIBATCH,
        epochs=EPOCHS[algo],
        loop_penalty=algo.endswith("_lp"),
    )
    overridden = make_learner(doom_task, doom_env, algo_config(config(*TINY, f"algo={algo}", "algo.lr=3e-4")))
    assert overridden.optimizer.param_groups[0]["lr"] == pytest.approx(3e-4), "the command line wins over env_algo"


# mc_lp: the run settings of env_algo/doom_shared.yaml, only the budgets shortened on the command line: one engine per
# update (the generic train.num_envs is 8), no evaluation before the 25th update (generic: every update) and a final
# evaluation on 10 engines (the generic 100 would start 100 ViZDoom engines). ppo_lp: the command line wins over them.
@pytest.mark.parametrize(
    "algo, overrides, built, evaluations",
    [
        (
            "mc_lp",
            [
                "env=doom",
                "env.kwargs.max_steps=40",
                "train.episodes=2",
                "eval.num_envs=1",
                "eval.final_episodes=2",
                "checkpoint.every=1",
                "progress=false",
            ],
            [("train", 1), ("eval", 1), ("eval", 10)],
            0,
        ),
        ("ppo_lp", TINY, [("train", 1), ("eval", 1), ("eval", 1)], 2),
    ],
)
def test_train_on_doom_writes_the_run_directory(algo, overrides, built, evaluations, built_env_sizes, tmp_path):
    results = train(config(*overrides, f"algo={algo}"), tmp_path)
    assert built_env_sizes == built
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved == json.loads(json.dumps(results))
    assert (saved["env"], saved["algo"], saved["gamma"], saved["seed"]) == ("doom", algo, 1.0, 0)
    assert saved["eval_episodes"] == 2 and saved["train_episodes"] == 2
    assert [row["episodes"] for row in saved["history"]] == [1, 2], "one episode per update"
    assert sum("eval_success" in row for row in saved["history"]) == evaluations
    assert saved["ci_low"] <= saved["success_rate"] <= saved["ci_high"] and saved["success_rate"] in (0.0, 0.5, 1.0)
    assert 1 <= saved["mean_episode_length"] <= 40 and "risky_success_fraction" in saved
    # One whole episode per iteration, each at most max_steps long: the collector really ran the env's own limit.
    assert 2 <= saved["train_frames"] == saved["history"][-1]["frames"] <= 2 * 40
    assert all(0.0 <= row["loop_rate"] <= 1.0 for row in saved["history"])
    assert math.isfinite(saved["history"][-1]["loss"])
    assert (tmp_path / "checkpoint.pt").is_file() and (tmp_path / "learning_curve.png").stat().st_size > 0


def test_loop_mask_is_gridcell_on_position_against_brute_force(doom_task, doom_episode, brute_force):
    task, episode = doom_task, doom_episode
    assert isinstance(task.metric, GridCell) and task.metric.in_keys == ["position"]
    cell = float(task.metric.cell_size)
    loop_mask = LoopMaskTransform(task.metric)
    phi = loop_mask(episode.exclude("loop_mask"))["loop_mask"]
    assert phi.shape == episode["next", "done"].shape and phi.dtype == torch.bool
    cells = [tuple(math.floor(float(v) / cell) for v in xy) for xy in episode["position"]]
    expected = brute_force(cells, episode["next", "done"].reshape(-1).tolist())
    assert phi.reshape(-1).tolist() == expected
    assert loop_mask.last_loop_rate == pytest.approx(1 - sum(expected) / len(expected))
    assert 0 < sum(expected) < len(expected), "no loop, or only loops: the check is vacuous"
