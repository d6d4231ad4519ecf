"""FiniteMDPEnv (any finite model as a batched TorchRL env) and the FrozenLake testbed through the training recipe."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import gymnasium as gym
import pytest
import torch
from conftest import compose_config, run_script_in_process
from torchrl.envs.utils import check_env_specs, step_mdp

from torchrl_lp.analysis import FiniteMDP, greedy_success, optimal_success_rate
from torchrl_lp.envs.finite import FiniteMDPEnv
from torchrl_lp.training import train
from torchrl_lp.training.tasks import make_task
from torchrl_lp.transforms import ExactMatch

ROOT = Path(__file__).resolve().parents[1]
SMALL = [
    "train.episodes=24",
    "train.num_envs=4",
    "eval.every=3",
    "eval.episodes=4",
    "eval.num_envs=4",
    "eval.final_episodes=40",
    "eval.final_num_envs=20",
    "progress=false",
]


def config(*overrides):
    return compose_config("env=frozenlake", *SMALL, *overrides)


def rollout_success(env: FiniteMDPEnv, act) -> float:
    """Fraction of the batch's first episodes that succeed, acting by ``act(observation, t) -> actions``."""
    td = env.reset()
    finished = torch.zeros(env.batch_size, dtype=torch.bool)
    succeeded = finished.clone()
    for t in range(env.max_steps):
        td = env.step(td.set("action", act(td["observation"], t)))
        succeeded |= td["next", "success"].squeeze(-1) & ~finished
        finished |= td["next", "done"].squeeze(-1)
        td = step_mdp(td)
    assert finished.all()  # truncation at the model's step limit
    return succeeded.double().mean().item()


def test_finite_mdp_env_steps_the_model():
    """The optimal time-dependent policy succeeds in the env as the oracle predicts (5-sigma binomial bound), on
    FrozenLake with a 12-step limit and on a model with a start distribution and a stay-or-advance table."""
    frozen = FiniteMDP.from_gymnasium(gym.make("FrozenLake-v1", max_episode_steps=12))
    table = {
        0: {0: [(0.3, 1), (0.7, 0)], 1: [(1.0, 3)]},
        1: {0: [(0.5, 2), (0.5, 1)], 1: [(1.0, 3)]},
        2: {0: [(1.0, 2)], 1: [(1.0, 2)]},
        3: {0: [(1.0, 3)], 1: [(1.0, 3)]},
    }
    chain = FiniteMDP.from_table(
        table, goal=[2], failure=[3], start=torch.tensor([0.6, 0.4, 0.0, 0.0], dtype=torch.float64), max_steps=4
    )
    for mdp in (frozen, chain):
        solution = optimal_success_rate(mdp)
        assert 0.05 < solution.success_rate < 0.95
        env = FiniteMDPEnv(mdp, batch_size=[6000], seed=0)
        measured = rollout_success(env, lambda s, t, policy=solution.policy: policy[t, s])
        p = solution.success_rate
        assert abs(measured - p) <= 5 * math.sqrt(p * (1 - p) / 6000) + 1 / 6000


def test_finite_mdp_env_specs_resets_and_errors():
    mdp = FiniteMDP.from_gymnasium(gym.make("FrozenLake-v1"))
    env = FiniteMDPEnv(mdp, batch_size=[3], seed=1)
    check_env_specs(env)
    td = env.reset()
    assert td["observation"].tolist() == [0, 0, 0] and td["observation_onehot"][:, 0].tolist() == [1.0, 1.0, 1.0]
    td = env.step(td.set("action", torch.tensor([1, 1, 1])))["next"]
    assert td["step_count"].flatten().tolist() == [1, 1, 1]
    again = env.reset(td.set("_reset", torch.tensor([[True], [False], [False]])))
    assert again["step_count"].flatten().tolist() == [0, 1, 1] and again["observation"][0] == 0
    with pytest.raises(ValueError, match=r"integer categorical 'action' of shape \(3,\) in \[0, 4\)"):
        env.step(again.set("action", torch.tensor([0, 4, 0])))
    masked = FiniteMDP(
        **{
            **{f: getattr(mdp, f) for f in ("next_states", "probs", "goal", "failure", "start", "max_steps")},
            "action_mask": torch.ones(16, 4, dtype=torch.bool).index_fill_(1, torch.tensor([3]), False),
        }
    )
    env = FiniteMDPEnv(masked, batch_size=[2], seed=0)
    with pytest.raises(ValueError, match=r"actions \[3, 3\] are not allowed in states \[0, 0\]"):
        env.step(env.reset().set("action", torch.tensor([3, 3])))


def test_same_seed_same_episodes():
    mdp = FiniteMDP.from_gymnasium(gym.make("FrozenLake8x8-v1"))
    always_right = lambda td: td.set("action", torch.full((5,), 2))  # noqa: E731  (the env's own draws only)
    runs = [
        FiniteMDPEnv(mdp, batch_size=[5], seed=seed).rollout(40, always_right, break_when_any_done=False)[
            "next", "observation"
        ]
        for seed in (3, 3, 4)
    ]
    assert torch.equal(runs[0], runs[1]) and not torch.equal(runs[0], runs[2])


@pytest.mark.parametrize("algo", ["ql", "ql_lp", "mc", "mc_lp"])
def test_frozenlake_trains_with_exact_success_in_results(algo, tmp_path):
    results = train(config(f"algo={algo}"), tmp_path)
    saved = json.loads((tmp_path / "results.json").read_text())
    mdp = FiniteMDP.from_gymnasium(gym.make("FrozenLake-v1"))
    assert saved["env"] == "frozenlake" and saved["map_name"] == "4x4" and saved["is_slippery"] is True
    assert saved["optimal_success_rate"] == pytest.approx(optimal_success_rate(mdp).success_rate, abs=1e-12)
    assert 0.0 <= saved["discounted_optimal_success"] <= saved["optimal_success_rate"]
    q_table = torch.tensor(saved["q_table"])
    assert q_table.shape == (16, 4)
    assert saved["exact_greedy_success"] == pytest.approx(greedy_success(mdp, q_table), abs=1e-12)
    exact_rows = [row for row in saved["history"] if "exact_success" in row]
    assert len(exact_rows) == len(saved["history"]) == 6
    assert results["history"][-1]["exact_success"] == pytest.approx(saved["exact_greedy_success"], abs=1e-6)
    assert {"value_plateau_max_spread", "greedy_loop_cells"} <= set(saved)
    assert (tmp_path / "q_values.png").stat().st_size > 0 and (tmp_path / "learning_curve.png").stat().st_size > 0


def test_frozenlake_8x8_and_its_step_limit(tmp_path):
    saved = train(config("algo=ql_lp", "env.kwargs.map_name=8x8", "train.episodes=8", "plots=false"), tmp_path)
    assert saved["map_name"] == "8x8" and saved["history"][-1]["frames"] <= 8 * 200
    expected = optimal_success_rate(FiniteMDP.from_gymnasium(gym.make("FrozenLake8x8-v1"))).success_rate
    assert saved["optimal_success_rate"] == pytest.approx(expected, abs=1e-12)
    task = make_task("frozenlake", metric=ExactMatch("observation"), map_name="8x8", is_slippery=False, max_steps=14)
    assert task.max_steps == 14 and task.optimal_success_rate == 1.0  # 14 moves: the shortest route
    assert (
        make_task("frozenlake", metric=ExactMatch("observation"), is_slippery=False, max_steps=5).optimal_success_rate
        == 0.0
    )
    with pytest.raises(ValueError, match=r"env.kwargs.map_name must be one of \['4x4', '8x8'\], got '5x5'"):
        make_task("frozenlake", metric=ExactMatch("observation"), map_name="5x5")


def test_docs_page_holds_the_generated_figures():
    """docs/frozenlake.md's table is what recipes/frozenlake_figures.py computes (and the script rewrites only it)."""
    spec = importlib.util.spec_from_file_location("frozenlake_figures", ROOT / "recipes" / "frozenlake_figures.py")
    figures = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(figures)
    page = (ROOT / "docs" / "frozenlake.md").read_text()
    table = figures.figures_table()
    assert f"{figures.BEGIN}\n{table}\n{figures.END}" in page
    assert figures.replace_block(page, table, Path("page.md")) == page
    with pytest.raises(ValueError, match=r"page.md has no <!-- frozenlake_figures: begin --> \.\.\. "):
        figures.replace_block("no markers", table, Path("page.md"))


def test_oracle_benchmark_runs_on_a_small_setting():
    """benchmarks/bench_oracle.py checks the oracle against its plain-Python baseline and prints the ratios."""
    result = run_script_in_process(
        ROOT / "benchmarks" / "bench_oracle.py",
        "--states",
        "300",
        "--steps",
        "20",
        "--python-steps",
        "3",
        "--repeats",
        "1",
        cwd=ROOT,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    out = result.stdout
    assert out.count("speed-up") == 3 and "S=300 A=4 K=4 T=20" in out and "load average" in out
