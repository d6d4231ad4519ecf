"""The training loop on the real cliff env: every algorithm, determinism, config errors (hydra multiruns and
compare.py: test_recipes.py; SIGKILL + resume on every env: test_episode_collection.py)."""

import importlib.util
import json
from pathlib import Path

import pytest
import torch
from conftest import compose_config, run_script_in_process, without_wall_time
from tensordict import TensorDict

from torchrl_lp.training import EpisodeEpsilonGreedy, first_episodes, train

ROOT = Path(__file__).resolve().parents[1]
SMALL = [
    "train.episodes=40",
    "train.num_envs=4",
    "eval.every=2",
    "eval.final_episodes=50",
    "eval.final_num_envs=10",
    "progress=false",
]


def config(*overrides):
    return compose_config(*SMALL, *overrides)


@pytest.mark.parametrize("algo", ["ql", "ql_lp", "mc", "mc_lp", "ppo", "ppo_lp"])
def test_every_algorithm_trains_and_writes_its_run_directory(algo, tmp_path):
    results = train(config(f"algo={algo}"), tmp_path)
    saved = json.loads((tmp_path / "results.json").read_text())
    for key in (
        "env",
        "algo",
        "gamma",
        "seed",
        "success_rate",
        "ci_low",
        "ci_high",
        "eval_episodes",
        "train_episodes",
        "train_frames",
        "wall_time_s",
        "optimal_success_rate",
    ):
        assert key in saved, key
    assert saved["algo"] == algo and saved["eval_episodes"] == 50 and saved["train_episodes"] == 40
    assert saved["ci_low"] <= saved["success_rate"] <= saved["ci_high"] and saved[
        "optimal_success_rate"
    ] == pytest.approx(1.0)
    assert results["train_frames"] == results["history"][-1]["frames"] > 40
    assert all(0.0 <= row["loop_rate"] <= 1.0 for row in saved["history"])
    assert (tmp_path / "config.yaml").is_file() and (tmp_path / "checkpoint.pt").is_file()
    assert (tmp_path / "learning_curve.png").stat().st_size > 0
    assert list(tmp_path.glob("*/scalars/eval_success.csv")), "TorchRL's CSV logger wrote no scalars"
    if algo.startswith(("ql", "mc")):
        assert (tmp_path / "q_values.png").is_file() and "value_plateau_max_spread" in saved


def test_ppo_can_be_evaluated_with_sampled_actions(tmp_path):
    sampled = train(config("algo=ppo", "eval.exploration=random", "train.episodes=8"), tmp_path / "sampled")
    mode = train(config("algo=ppo", "train.episodes=8"), tmp_path / "mode")
    assert sampled["eval_exploration"] == "random" and mode["eval_exploration"] == "deterministic"
    # The same training (collection does not depend on the evaluation), evaluated two ways: an untrained policy's mode
    # repeats one action per state, its samples do not, so the episodes differ.
    assert sampled["history"][0]["loss"] == mode["history"][0]["loss"]
    assert sampled["mean_episode_length"] != mode["mean_episode_length"]


def test_same_seed_same_run(tmp_path):
    first = train(config("algo=mc_lp", "seed=3"), tmp_path / "a")
    second = train(config("algo=mc_lp", "seed=3"), tmp_path / "b")
    other = train(config("algo=mc_lp", "seed=4"), tmp_path / "c")
    assert without_wall_time(first["history"]) == without_wall_time(second["history"])
    assert first["q_table"] == second["q_table"] and first["success_rate"] == second["success_rate"]
    assert without_wall_time(first["history"]) != without_wall_time(other["history"])


def test_checkpoint_loads_with_weights_only(tmp_path):
    train(config("algo=ppo_lp"), tmp_path)
    checkpoint = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert checkpoint["iteration"] == 10 and {"learner", "optimizer", "rng", "history"} <= set(checkpoint)


@pytest.mark.parametrize(
    "override, message",
    [
        ("gamma=0.0", r"gamma must be in \(0, 1\], got 0.0"),
        ("gamma=1.5", r"gamma must be in \(0, 1\], got 1.5"),
        ("algo.lr=-0.1", r"algo.lr must be > 0, got -0.1"),
        ("train.episodes=0", r"train.episodes must be a positive integer, got 0"),
        ("eval.episodes=-3", r"eval.episodes must be a positive integer, got -3"),
        ("eval.exploration=greedy", r"eval.exploration must be one of \['deterministic', 'random'\], got 'greedy'"),
        ("algo.update=nope", r"algo.update must be one of \['sequential', 'episode_mean', 'minibatch'\], got 'nope'"),
        ("algo.family=sac", r"algo.family must be one of \['ql', 'mc', 'ppo'\], got 'sac'"),
        (
            "+algo.clip_epsilon=0.2",
            r"algo.clip_epsilon is not a setting of the ql family \(QLConfig\); its settings: \['loop_penalty'",
        ),
    ],
)
def test_bad_config_fails_before_training(override, message, tmp_path):
    with pytest.raises(ValueError, match=message):
        train(config(override), tmp_path)
    assert not (tmp_path / "checkpoint.pt").exists()


def test_loggers_by_name(tmp_path):
    with pytest.raises(ValueError, match=r"Unknown logger 'nope'; choose one of \['csv', 'tensorboard', 'wandb'\]"):
        train(config("logger=nope"), tmp_path / "a")
    if importlib.util.find_spec("tensorboard") is None:
        with pytest.raises(ImportError, match=r"logger=tensorboard needs the 'tensorboard' package"):
            train(config("logger=tensorboard"), tmp_path / "b")
    else:
        train(config("logger=tensorboard"), tmp_path / "b")
        assert list((tmp_path / "b").rglob("events.out.tfevents*"))
    assert not (tmp_path / "a" / "checkpoint.pt").exists()


def test_resume_without_checkpoint_fails_before_training(tmp_path):
    with pytest.raises(FileNotFoundError, match="No checkpoint at .*resume=true"):
        train(config("resume=true"), tmp_path)
    assert not (tmp_path / "config.yaml").exists()


@pytest.mark.parametrize("override, choice", [("env=nope", "cliff"), ("algo=nope", "ql_lp")])
def test_unknown_env_or_algo_lists_the_choices(override, choice, tmp_path):
    result = run_script_in_process(ROOT / "recipes" / "train.py", override, f"hydra.run.dir={tmp_path}")
    assert result.returncode != 0
    assert "Available options" in result.stderr and choice in result.stderr
    assert not any(tmp_path.iterdir()), "a refused config touched the run directory"


def test_first_episodes_keeps_one_whole_episode_per_row():
    done = torch.tensor([[False, True, False, True], [False, False, False, True]]).unsqueeze(-1)
    batch = TensorDict({"observation": torch.arange(8).reshape(2, 4), ("next", "done"): done}, [2, 4])
    assert first_episodes(batch)["observation"].tolist() == [0, 1, 4, 5, 6, 7]
    with pytest.raises(ValueError, match=r"rows \[1\] hold no finished episode"):
        first_episodes(batch[:, :3])


def test_episode_epsilon_is_drawn_per_episode_and_ties_break_at_random():
    torch.manual_seed(0)
    explore = EpisodeEpsilonGreedy(4, low=0.0, high=0.5)
    values = torch.zeros(2000, 4)
    td = TensorDict(
        {"action": torch.zeros(2000, dtype=torch.long), "action_value": values, "step_count": torch.zeros(2000, 1)},
        [2000],
    )
    counts = torch.bincount(explore(td)["action"], minlength=4)
    assert (counts > 400).all(), "a flat Q-table must act uniformly (random tie-breaking)"
    first_epsilon = explore.epsilon.clone()
    assert 0.0 <= first_epsilon.min() and first_epsilon.max() <= 0.5 and first_epsilon.std() > 0.1
    td["step_count"] = torch.ones(2000, 1)
    explore(td)
    assert torch.equal(explore.epsilon, first_epsilon), "epsilon changed within an episode"
    with pytest.raises(ValueError, match="0 <= low <= high <= 1"):
        EpisodeEpsilonGreedy(4, low=0.6, high=0.5)
