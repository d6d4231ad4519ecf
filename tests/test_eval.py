"""Tests of torchrl_lp.evaluation: the Wilson interval against an independent root-finding reference, and
evaluate_success on a native batched TorchRL env whose episodes (outcome, length, risk) are logged, so the expected
counts are exact."""

from __future__ import annotations

import math
from statistics import NormalDist

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.data import Binary, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase
from torchrl.envs.utils import check_env_specs

from torchrl_lp.evaluation import evaluate_success, wilson_interval

torch.set_num_threads(1)


def wilson_by_bisection(successes: int, trials: int, z: float) -> tuple[float, float]:
    """The Wilson interval as the set of p with |p_hat - p| <= z * sqrt(p (1 - p) / n), found by bisection."""
    p_hat = successes / trials

    def inside(p: float) -> bool:
        return abs(p_hat - p) <= z * math.sqrt(p * (1 - p) / trials)

    def boundary(outside: float, inner: float) -> float:
        for _ in range(200):
            mid = (outside + inner) / 2
            outside, inner = (outside, mid) if inside(mid) else (mid, inner)
        return (outside + inner) / 2

    low = 0.0 if inside(0.0) or successes == 0 else boundary(0.0, p_hat)
    high = 1.0 if inside(1.0) or successes == trials else boundary(1.0, p_hat)
    return low, high


@pytest.mark.parametrize("successes,trials", [(0, 10), (10, 10), (8, 10), (81, 263), (1, 1000), (500, 1000)])
@pytest.mark.parametrize("confidence,z", [(0.95, 1.959963984540054), (0.99, 2.5758293035489004)])
def test_wilson_interval_matches_bisection(successes, trials, confidence, z):
    low, high = wilson_interval(successes, trials, confidence=confidence)
    ref_low, ref_high = wilson_by_bisection(successes, trials, z)
    assert low == pytest.approx(ref_low, abs=1e-9)
    assert high == pytest.approx(ref_high, abs=1e-9)
    assert 0.0 <= low <= successes / trials <= high <= 1.0


@pytest.mark.parametrize("args", [(-1, 10), (11, 10), (0, 0), (1.5, 10), (True, 2)])
def test_wilson_interval_rejects_bad_counts(args):
    with pytest.raises(ValueError, match="successes <= trials"):
        wilson_interval(*args)


def test_wilson_interval_rejects_bad_confidence():
    with pytest.raises(ValueError, match="confidence must lie in"):
        wilson_interval(3, 10, confidence=1.0)


class LoggedEpisodesEnv(EnvBase):
    """Each sub-env's episode succeeds with probability ``success_prob``; it lasts ``success_length`` steps if it
    succeeds, ``failure_length`` if not; a successful episode visits the risk area (at its first step) with probability
    ``risky_prob``. Every started episode is appended to ``log`` as ``(env, outcome, length, risky)``."""

    def __init__(self, *, num_envs, success_prob, success_length, failure_length, risky_prob=0.0, emit_risk=True):
        super().__init__(batch_size=torch.Size([num_envs]))
        self.success_prob, self.risky_prob = success_prob, risky_prob
        self.success_length, self.failure_length = success_length, failure_length
        self.emit_risk = emit_risk
        self.generator = torch.Generator().manual_seed(0)
        self.log: list[tuple[int, bool, int, bool]] = []
        shape = (num_envs, 1)
        observation = {"observation": Unbounded(shape=shape), "success": Binary(n=1, shape=shape, dtype=torch.bool)}
        if emit_risk:
            observation["risk_area"] = Binary(n=1, shape=shape, dtype=torch.bool)
        self.observation_spec = Composite(observation, shape=(num_envs,))
        self.action_spec = Categorical(2, shape=(num_envs,))
        self.reward_spec = Unbounded(shape=shape)
        self.done_spec = Composite(
            {k: Binary(n=1, shape=shape, dtype=torch.bool) for k in ("done", "terminated", "truncated")},
            shape=(num_envs,),
        )
        self.t = torch.zeros(num_envs, dtype=torch.long)
        self.outcome = torch.zeros(num_envs, dtype=torch.bool)
        self.risky = torch.zeros(num_envs, dtype=torch.bool)
        self.length = torch.zeros(num_envs, dtype=torch.long)

    def _set_seed(self, seed):
        self.generator.manual_seed(seed)

    def _observation(self, risk):
        out = {
            "observation": self.t.float().unsqueeze(-1),
            "success": torch.zeros(*self.batch_size, 1, dtype=torch.bool),
        }
        if self.emit_risk:
            out["risk_area"] = risk.unsqueeze(-1)
        return out

    def _reset(self, tensordict):
        reset = tensordict.get("_reset", None) if tensordict is not None else None
        reset = torch.ones(self.batch_size, dtype=torch.bool) if reset is None else reset.reshape(self.batch_size)
        for i in reset.nonzero().flatten().tolist():
            outcome = bool(torch.rand((), generator=self.generator) < self.success_prob)
            risky = outcome and bool(torch.rand((), generator=self.generator) < self.risky_prob)
            length = self.success_length if outcome else self.failure_length
            self.t[i], self.outcome[i], self.risky[i], self.length[i] = 0, outcome, risky, length
            self.log.append((i, outcome, length, risky))
        out = self._observation(torch.zeros(self.batch_size, dtype=torch.bool))
        out.update({k: torch.zeros(*self.batch_size, 1, dtype=torch.bool) for k in ("done", "terminated", "truncated")})
        return TensorDict(out, self.batch_size)

    def _step(self, tensordict):
        self.t += 1
        done = self.t >= self.length
        out = self._observation(self.risky & (self.t == 1))
        out["success"] = (done & self.outcome).unsqueeze(-1)
        out["reward"] = out["success"].float()
        out["done"] = out["terminated"] = done.unsqueeze(-1)
        out["truncated"] = torch.zeros_like(out["done"])
        return TensorDict(out, self.batch_size)


def constant_policy():
    return TensorDictModule(
        lambda obs: torch.zeros(obs.shape[:-1], dtype=torch.long), in_keys=["observation"], out_keys=["action"]
    )


def expected_from_log(log, num_envs, episodes, max_steps):
    """Brute force: each sub-env's first quota episodes, quota = episodes split evenly (first envs get one more)."""
    counted = []
    for env in range(num_envs):
        quota = episodes // num_envs + (env < episodes % num_envs)
        counted += [e for e in log if e[0] == env][:quota]
    assert len(counted) == episodes
    success = [outcome and length <= max_steps for _, outcome, length, _ in counted]
    lengths = [min(length, max_steps) for _, _, length, _ in counted]
    risky = [r for (_, _, _, r), s in zip(counted, success) if s]
    return sum(success), sum(lengths) / episodes, (sum(risky) / len(risky)) if risky else None


def test_env_passes_torchrl_spec_check():
    check_env_specs(LoggedEpisodesEnv(num_envs=3, success_prob=0.5, success_length=2, failure_length=3))


@pytest.mark.parametrize("num_envs,episodes", [(1, 7), (4, 10), (8, 3)])
def test_counts_each_envs_first_episodes_exactly(num_envs, episodes):
    env = LoggedEpisodesEnv(num_envs=num_envs, success_prob=0.6, success_length=2, failure_length=5, risky_prob=0.5)
    result = evaluate_success(env, constant_policy(), episodes=episodes, max_steps=50)
    successes, mean_length, risky_fraction = expected_from_log(env.log, num_envs, episodes, 50)
    assert result.episodes == episodes
    assert result.successes == successes
    assert result.success_rate == successes / episodes
    assert result.mean_length == pytest.approx(mean_length)
    assert result.risky_success_fraction == (None if risky_fraction is None else pytest.approx(risky_fraction))
    assert (result.ci_low, result.ci_high) == wilson_interval(successes, episodes)


def test_success_rate_unbiased_when_failures_take_longer():
    # Successes end after 1 step, failures after 10: "first N episodes to finish" would count mostly successes.
    env = LoggedEpisodesEnv(num_envs=16, success_prob=0.3, success_length=1, failure_length=10)
    result = evaluate_success(env, constant_policy(), episodes=1600, max_steps=50)
    assert result.ci_low <= 0.3 <= result.ci_high
    assert abs(result.success_rate - 0.3) < 4 * math.sqrt(0.3 * 0.7 / 1600)
    assert result.mean_length == pytest.approx(0.3 * 1 + 0.7 * 10, abs=0.5)


def test_episodes_past_max_steps_end_as_failures():
    env = LoggedEpisodesEnv(num_envs=3, success_prob=0.5, success_length=2, failure_length=1000)
    result = evaluate_success(env, constant_policy(), episodes=12, max_steps=7)
    successes, mean_length, _ = expected_from_log(env.log, 3, 12, 7)
    assert result.successes == successes
    assert result.mean_length == pytest.approx(mean_length)
    assert 0 < successes < 12


def test_successes_too_long_for_max_steps_are_failures():
    env = LoggedEpisodesEnv(num_envs=2, success_prob=1.0, success_length=9, failure_length=1)
    result = evaluate_success(env, constant_policy(), episodes=4, max_steps=5)
    assert result.successes == 0 and result.mean_length == 5.0


def test_no_risk_key_gives_none():
    env = LoggedEpisodesEnv(num_envs=2, success_prob=1.0, success_length=1, failure_length=1, emit_risk=False)
    result = evaluate_success(env, constant_policy(), episodes=4, max_steps=5)
    assert result.success_rate == 1.0 and result.risky_success_fraction is None


@pytest.mark.parametrize(
    "kwargs,match",
    [({"episodes": 0}, "episodes"), ({"max_steps": -1}, "max_steps"), ({"confidence": 0.0}, "confidence")],
)
def test_bad_arguments(kwargs, match):
    env = LoggedEpisodesEnv(num_envs=1, success_prob=1.0, success_length=1, failure_length=1)
    with pytest.raises(ValueError, match=match):
        evaluate_success(env, constant_policy(), **{"episodes": 2, "max_steps": 3, **kwargs})


def greedy_table_actor(best_action: dict[int, int], *, num_cells: int = 30, default: int = 1):
    from torchrl_lp.models import QTable, make_q_value_actor

    table = QTable(num_states=num_cells, num_actions=4)
    with torch.no_grad():
        table.table[:, default] = 1.0
        for cell, action in best_action.items():
            table.table[cell, action] = 2.0
    return make_q_value_actor(table, num_actions=4)


def test_slip_cliff_routes_have_their_exact_success_rates():
    """On the project's batched cliff (p_slip 0.1): the short route along the slip row succeeds with 0.9^4, the safe
    route over the top rows always, in 9 steps, and never touches the risk area."""
    from torchrl_lp.envs.cliff import SlipCliffEnv

    risky = evaluate_success(SlipCliffEnv(batch_size=[32], seed=0), greedy_table_actor({}), episodes=2000, max_steps=30)
    assert risky.ci_low <= 0.9**4 <= risky.ci_high
    assert risky.risky_success_fraction == 1.0
    up, down = 0, 2
    safe_route = {18: up, 12: up, 11: down, 17: down}  # cells are row * 6 + col; right (the default) along row 1
    safe = evaluate_success(
        SlipCliffEnv(batch_size=[8], seed=0), greedy_table_actor(safe_route), episodes=50, max_steps=30
    )
    assert (safe.success_rate, safe.mean_length, safe.risky_success_fraction) == (1.0, 9.0, 0.0)


@pytest.mark.parametrize("successes, trials", [(0, 50), (17, 50), (50, 50), (341, 1000)])
def test_wilson_interval_solves_its_defining_equation(successes, trials):
    """The Wilson bounds are the roots p of (p_hat - p)^2 = z^2 p (1 - p) / n."""
    z = NormalDist().inv_cdf(0.975)
    p_hat = successes / trials
    for bound in wilson_interval(successes, trials, confidence=0.95):
        assert (p_hat - bound) ** 2 == pytest.approx(z * z * bound * (1 - bound) / trials, abs=1e-12)
    low, high = wilson_interval(successes, trials, confidence=0.95)
    assert low <= p_hat <= high
