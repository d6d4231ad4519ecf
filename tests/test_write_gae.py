"""``write_gae``: TorchRL's GAE with the critic run over every state and next state is the reference; the critic runs
on an episode's last next state only when one of them bootstraps."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.modules import ValueOperator
from torchrl.objectives.value import GAE

from torchrl_lp.training.algorithms import write_gae


def _linear_critic() -> ValueOperator:
    """V(x) = 2 x - 1: integer weights, so that float arithmetic is exact whatever the batch."""
    linear = nn.Linear(1, 1)
    with torch.no_grad():
        linear.weight.fill_(2.0)
        linear.bias.fill_(-1.0)
    return ValueOperator(linear, in_keys=["x"])


class CountingCritic:
    """Calls a critic and records the states of every call."""

    def __init__(self, critic):
        self.critic, self.calls = critic, []

    def __call__(self, tensordict):
        self.calls.append(tensordict.get("x").reshape(-1).tolist())
        return self.critic(tensordict)


def _batch(terminated_ends: list[bool], *, cut: bool) -> TensorDict:
    """Episodes of 3 steps with states 10 * episode + t; each ends terminated or truncated; ``cut`` adds a 2-step
    episode without its end."""
    x, next_x, reward, done, terminated = [], [], [], [], []
    for episode, ends_terminated in enumerate(terminated_ends):
        for t in range(3):
            last = t == 2
            x.append(10.0 * episode + t)
            next_x.append(10.0 * episode + t + 1)
            reward.append(float(last and ends_terminated))
            done.append(last)
            terminated.append(last and ends_terminated)
    if cut:
        x += [100.0, 101.0]
        next_x += [101.0, 102.0]
        reward += [0.0, 0.0]
        done += [False, False]
        terminated += [False, False]
    column = lambda values, dtype=torch.float32: torch.tensor(values, dtype=dtype).unsqueeze(-1)  # noqa: E731
    return TensorDict(
        {
            "x": column(x),
            ("next", "x"): column(next_x),
            ("next", "reward"): column(reward),
            ("next", "done"): column(done, torch.bool),
            ("next", "terminated"): column(terminated, torch.bool),
        },
        [len(x)],
    )


@pytest.mark.parametrize(
    "terminated_ends,cut,bootstrapped",
    [
        ([True, True, True], False, False),  # every episode terminated: no next state needs the critic
        ([True, False, True], False, True),  # one truncation bootstraps
        ([True, True], True, True),  # the batch's cut episode bootstraps
    ],
)
def test_write_gae_equals_torchrl_gae_and_skips_unused_next_values(terminated_ends, cut, bootstrapped):
    batch = _batch(terminated_ends, cut=cut)
    reference = batch.clone()
    estimator = GAE(gamma=1.0, lmbda=0.95, value_network=None)
    critic = CountingCritic(_linear_critic())
    write_gae(batch, critic, estimator, in_key="x")
    GAE(gamma=1.0, lmbda=0.95, value_network=_linear_critic())(reference)
    for key in ("advantage", "value_target"):
        assert torch.equal(batch[key], reference[key]), key
    ends = [
        next_x
        for next_x, done in zip(batch["next", "x"].reshape(-1).tolist(), batch["next", "done"].reshape(-1).tolist())
        if done
    ]
    if cut:
        ends.append(batch["next", "x"][-1].item())
    states = batch["x"].reshape(-1).tolist()
    assert critic.calls == ([states, ends] if bootstrapped else [states])
