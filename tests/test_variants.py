"""The study's baselines and LP variants: the revisit-aware and greedy-loop metrics and the revisit penalty against
brute-force transcriptions of their definitions; the time-aware transforms on the real cliff env; each variant through
the training loop."""

from pathlib import Path

import pytest
import torch
from conftest import compose_config, run_script_in_process
from tensordict import TensorDict
from test_training import SMALL
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_lp.analysis import evaluate_policy, greedy_table_policy
from torchrl_lp.envs import SlipCliffEnv
from torchrl_lp.training import QLConfig, train
from torchrl_lp.training.loop import algo_config, build_task
from torchrl_lp.training.variants import episode_shaping
from torchrl_lp.transforms import (
    ExactMatch,
    GreedyLoops,
    GridCellRevisits,
    LivingPenalty,
    RemainingStepsFeature,
    RevisitPenalty,
    TimeIndexedState,
)
from torchrl_lp.transforms.functional import loop_mask
from torchrl_lp.transforms.shaping import revisit_penalty


def random_episodes(generator, n_states=4, lengths=(6, 9, 5)):
    keys = torch.cat([torch.randint(0, n_states, (n,), generator=generator) for n in lengths])
    done = torch.zeros(sum(lengths), dtype=torch.bool)
    done[torch.tensor(lengths).cumsum(0) - 1] = True
    return keys, done


def episodes_of(values, done):
    out, start = [], 0
    for end in (done.nonzero().squeeze(-1) + 1).tolist():
        out.append(values[start:end].tolist())
        start = end
    return out


def brute_mask(episode, same):
    """phi_t = 0 iff some i < t < j of the episode has same(i, j)."""
    n = len(episode)
    return [not any(same(i, j) for i in range(t) for j in range(t + 1, n)) for t in range(n)]


@pytest.mark.parametrize("seed", range(5))
def test_revisit_metric_masks_exactly_the_returns_after_leaving(seed):
    keys, done = random_episodes(torch.Generator().manual_seed(seed), n_states=3)
    keys = keys.repeat_interleave(2)  # stays of two or more steps in one cell, as turning in place makes
    done = torch.stack([torch.zeros_like(done), done], 1).reshape(-1)
    td = TensorDict(
        {"position": keys.double().unsqueeze(-1) + 0.5, ("next", "done"): done.unsqueeze(-1)}, [keys.numel()]
    )
    got = loop_mask(GridCellRevisits("position", cell_size=1.0).keys(td), done)
    expected = []
    for ep in episodes_of(keys, done):
        left = lambda i, j, ep=ep: ep[i] == ep[j] and any(ep[k] != ep[i] for k in range(i + 1, j))  # noqa: E731
        expected += brute_mask(ep, left)
    assert got.tolist() == expected
    assert (
        not loop_mask(GridCellRevisits("position", cell_size=1.0).keys(td[:2]), torch.tensor([False, True]))
        .logical_not()
        .any()
    ), "two steps in one cell (a turn in place) are no loop"


@pytest.mark.parametrize("seed", range(5))
def test_greedy_loops_masks_only_loops_without_exploratory_actions(seed):
    generator = torch.Generator().manual_seed(seed)
    keys, done = random_episodes(generator)
    explored = torch.rand(keys.numel(), generator=generator) < 0.3
    td = TensorDict({"observation": keys, "explored": explored}, [keys.numel()])
    got = loop_mask(GreedyLoops(ExactMatch("observation")).keys(td), done)
    expected = []
    for ep, ex in zip(episodes_of(keys, done), episodes_of(explored, done)):
        expected += brute_mask(ep, lambda i, j, ep=ep, ex=ex: ep[i] == ep[j] and not any(ex[i:j]))
    assert got.tolist() == expected
    with pytest.raises(TypeError, match="GreedyLoops wraps a KeyedMetric"):
        GreedyLoops(object())


@pytest.mark.parametrize("seed", range(3))
def test_revisit_penalty_charges_each_transition_into_a_visited_state(seed):
    keys, done = random_episodes(torch.Generator().manual_seed(seed))
    expected = []
    for ep in episodes_of(keys, done):
        expected += [0.25 * (t + 1 < len(ep) and ep[t + 1] in ep[: t + 1]) for t in range(len(ep))]
    torch.testing.assert_close(revisit_penalty(keys, done, 0.25), torch.tensor(expected))
    td = TensorDict(
        {"observation": keys, ("next", "reward"): torch.ones(keys.numel(), 1), ("next", "done"): done.unsqueeze(-1)},
        [keys.numel()],
    )
    shaped = RevisitPenalty(ExactMatch("observation"), cost=0.25)(td.clone())["next", "reward"].squeeze(-1)
    torch.testing.assert_close(shaped, 1 - torch.tensor(expected))
    with pytest.raises(ValueError, match=r"RevisitPenalty: cost must be a finite number >= 0, got -1"):
        RevisitPenalty(ExactMatch("observation"), cost=-1)


def test_living_penalty_online_and_offline():
    env = TransformedEnv(SlipCliffEnv(batch_size=[8], seed=0), LivingPenalty(cost=0.05))
    check_env_specs(env)
    rollout = env.rollout(40, break_when_any_done=False)
    torch.testing.assert_close(rollout["next", "reward"], rollout["next", "success"].float() - 0.05)
    with pytest.raises(ValueError, match="LivingPenalty: cost must be a finite number >= 0, got nan"):
        LivingPenalty(cost=float("nan"))


def test_time_transforms_on_the_cliff_env():
    env = TransformedEnv(SlipCliffEnv(batch_size=[4], seed=1), TimeIndexedState(max_steps=30)).append_transform(
        RemainingStepsFeature(max_steps=30, in_keys=["observation_onehot"])
    )
    check_env_specs(env)
    rollout = env.rollout(40, break_when_any_done=False)
    for td in (rollout, rollout["next"]):
        remaining = 30 - td["step_count"].squeeze(-1)
        assert torch.equal(td["observation_time"], td["observation"] * 31 + remaining)
        torch.testing.assert_close(td["observation_onehot"][..., -1], remaining.float() / 30)
        assert torch.equal(td["observation_onehot"][..., :-1].argmax(-1), td["observation"])
    with pytest.raises(ValueError, match="TimeIndexedState: max_steps must be a positive integer, got 0"):
        TimeIndexedState(max_steps=0)


def test_time_indexed_greedy_policy_is_scored_per_step_left():
    cfg = config("algo=ql", "algo.time_aware=true")
    task = build_task(cfg)
    table = torch.zeros(30 * 31, 4)
    policy = torch.randint(0, 4, (30, 30), generator=torch.Generator().manual_seed(0))  # [time, cell]
    for t in range(30):
        table[torch.arange(30) * 31 + (30 - t), policy[t]] = 1.0
    assert torch.equal(greedy_table_policy(task.layout, table, p_slip=0.1, max_steps=30), policy)
    assert evaluate_policy(task.layout, policy, p_slip=0.1, max_steps=30).success_rate >= 0


def config(*overrides):
    return compose_config(*SMALL, "plots=false", *overrides)


@pytest.mark.parametrize("algo", ["ql", "ppo"])
def test_time_aware_runs_read_the_steps_left(algo, tmp_path):
    results = train(config(f"algo={algo}", "algo.time_aware=true"), tmp_path)
    assert 0.0 <= results["success_rate"] <= 1.0
    if algo == "ql":
        assert torch.tensor(results["q_table"]).shape == (30 * 31, 4)
        assert 0.0 <= results["exact_greedy_success"] <= 1.0


def test_shaping_and_greedy_loops_and_epsilon_decay_train(tmp_path):
    cfg = config(
        "algo=ql_lp",
        "algo.living_penalty=0.01",
        "algo.revisit_penalty=0.05",
        "algo.loop_mask_actions=greedy",
        "algo.epsilon_decay_episodes=20",
    )
    task = build_task(cfg)
    assert isinstance(task.metric, GreedyLoops)
    shaping = episode_shaping(task, algo_config(cfg))
    episode = TensorDict(
        {
            "observation": torch.tensor([0, 1, 0]),
            "explored": torch.tensor([False, False, False]),
            ("next", "reward"): torch.tensor([[0.0], [0.0], [1.0]]),
            ("next", "done"): torch.tensor([[False], [False], [True]]),
        },
        [3],
    )
    torch.testing.assert_close(shaping(episode)["next", "reward"].squeeze(-1), torch.tensor([-0.01, -0.06, 0.99]))
    results = train(cfg, tmp_path)
    assert results["train_episodes"] == 40
    with pytest.raises(ValueError, match=r"algo.loop_mask_actions must be one of \['all', 'greedy'\], got 'some'"):
        build_task(config("algo=ql_lp", "algo.loop_mask_actions=some"))
    with pytest.raises(ValueError, match=r"algo.loop_mask_actions is not a setting of the ppo family \(PPOConfig\)"):
        build_task(config("algo=ppo_lp", "+algo.loop_mask_actions=greedy"))  # epsilon-greedy's: PPO samples its actions


def test_epsilon_decays_linearly_to_zero_over_the_episodes_learnt_from():
    from test_update_rules import EPISODE, episodes

    from torchrl_lp.training.algorithms import ValueLearner

    task = build_task(config("algo=ql"))
    value_learner = ValueLearner(task, task.make_env(1, 0), QLConfig(update="episode_mean", epsilon_decay_episodes=4))
    scales = []
    for _ in range(5):
        value_learner.update(episodes(**EPISODE))
        scales.append(value_learner.explore.scale)
    assert scales == [0.75, 0.5, 0.25, 0.0, 0.0] and int(value_learner.episodes_seen) == 5
    td = TensorDict({"action": torch.zeros(500, dtype=torch.long), "step_count": torch.zeros(500, 1)}, [500])
    assert not value_learner.explore(td)["explored"].any(), "epsilon 0: every action greedy"
    value_learner.explore.scale = 1.0
    assert value_learner.explore(td)["explored"].float().mean() == pytest.approx(0.3, abs=0.07)


def test_doom_loop_metric_script_runs_the_scripted_routes(tmp_path):
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "doom_loop_metric.py"
    result = run_script_in_process(script, "--episodes", "1", "--controllers", "short_route", "detour", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    lines = {
        line.split()[0]: line.split()
        for line in result.stdout.splitlines()
        if line.startswith(("short_route", "detour"))
    }
    # The scripted routes never come back to a cell: the new metric masks nothing of them, the old one their turns.
    for route in ("short_route", "detour"):
        old, new = (float(v.rstrip("%")) for v in lines[route][2:4])
        assert new == 0.0 and old > 0.0
