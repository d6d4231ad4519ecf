"""Exact success rates on the slip cliff-walk: the optimum, any tabular policy, and the discounted-optimal policy.

Everything here is dynamic programming on the exact transition model of :mod:`torchrl_lp.envs.cliff_layout` (the one
the envs step with), in float64. Time is counted like the env's ``step_count``: ``t`` actions taken so far, the episode
is truncated (a failure) after ``max_steps`` actions.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from torchrl_lp.envs.cliff_layout import (
    N_ACTIONS,
    CliffLayout,
    parse_layout,
    transition_probabilities,
    validate_max_steps,
    validate_p_slip,
)

__all__ = [
    "DiscountedSolution",
    "OptimalSuccess",
    "PolicyEvaluation",
    "discounted_optimal_policy",
    "epsilon_greedy_policy",
    "evaluate_policy",
    "greedy_policy",
    "optimal_success_rate",
    "policy_distribution",
]

LayoutLike = str | Sequence[str] | CliffLayout

_ERR_Q_SHAPE = "q_values must have shape [n_cells, 4], got {}."
_ERR_EPSILON = "epsilon must be in [0, 1], got {!r}."
_ERR_GAMMA = "gamma must be in (0, 1], got {!r}."
_ERR_POLICY_SHAPE = (
    "policy must be int [n_cells] or [max_steps, n_cells] (actions), or float [n_cells, 4] or [max_steps, n_cells, 4] "
    "(action probabilities), with n_cells={} and max_steps={}; got dtype {} and shape {}."
)
_ERR_POLICY_ACTIONS = "policy actions must be in {{0, 1, 2, 3}}, got {}."
_ERR_POLICY_PROBS = "policy probabilities must be >= 0 and sum to 1 over the last dim (atol 1e-6); worst row sums to {}."
_ERR_Q_TABLE = "q_values must have shape [n_cells, 4] = [{}, 4], got {}."
_ERR_NOT_CONVERGED = "value iteration did not converge within {} iterations (last change {:.3e} > tol {:.1e})."


@dataclass(frozen=True)
class OptimalSuccess:
    """The highest success probability within the horizon, from finite-horizon dynamic programming.

    Attributes:
        success_rate: the optimal success probability from ``S`` at time 0.
        values: float64 ``[max_steps + 1, n_cells]``; ``values[t, s]`` is the optimal probability of entering ``G`` from
            ``s`` after ``t`` actions (terminal cells: 1 for ``G``, 0 for ``C``; ``values[max_steps]`` is 0 elsewhere).
        q_values: float64 ``[max_steps, n_cells, 4]``, the same for taking each action at time ``t``.
        policy: int64 ``[max_steps, n_cells]``, an optimal time-dependent policy (lowest action index among ties).
    """

    success_rate: float
    values: torch.Tensor
    q_values: torch.Tensor
    policy: torch.Tensor


@dataclass(frozen=True)
class PolicyEvaluation:
    """The exact success probability of a tabular policy within the horizon.

    Attributes:
        success_rate: the success probability from ``S`` at time 0.
        values: float64 ``[max_steps + 1, n_cells]``, the success probability from each cell after ``t`` actions.
    """

    success_rate: float
    values: torch.Tensor


@dataclass(frozen=True)
class DiscountedSolution:
    """The optimum of the discounted binary return (reward 1 on entering ``G``), by value iteration.

    Attributes:
        gamma: the discount.
        values: float64 ``[n_cells]``, the optimal discounted value (0 on terminal and wall cells).
        q_values: float64 ``[n_cells, 4]`` (0 on terminal and wall cells).
        policy: int64 ``[n_cells]``, the greedy policy of ``q_values`` (ties within 1e-9 go to the lowest index).
    """

    gamma: float
    values: torch.Tensor
    q_values: torch.Tensor
    policy: torch.Tensor


def greedy_policy(q_values: torch.Tensor, *, atol: float = 0.0) -> torch.Tensor:
    """The greedy deterministic policy of a Q-table: the lowest action index whose value is within ``atol`` of the max.

    Args:
        q_values: ``[n_cells, 4]`` action values.

    Keyword Args:
        atol: values this close to a row's maximum count as ties (useful for numerically computed tables).

    Returns:
        int64 ``[n_cells]`` actions.

    Examples:
        >>> import torch
        >>> greedy_policy(torch.tensor([[0.0, 1.0, 1.0, 0.5], [0.3, 0.2, 0.1, 0.0]])).tolist()
        [1, 0]
    """
    if q_values.ndim != 2 or q_values.shape[-1] != N_ACTIONS:
        raise ValueError(_ERR_Q_SHAPE.format(tuple(q_values.shape)))
    near_max = q_values >= q_values.max(dim=-1, keepdim=True).values - atol
    # argmax of a bool row returns its first True.
    return near_max.to(torch.uint8).argmax(dim=-1)


def epsilon_greedy_policy(q_values: torch.Tensor, *, epsilon: float) -> torch.Tensor:
    """The epsilon-greedy stochastic policy of a Q-table: the greedy action plus ``epsilon`` spread uniformly.

    Args:
        q_values: ``[n_cells, 4]`` action values.

    Keyword Args:
        epsilon: exploration probability in [0, 1].

    Returns:
        float64 ``[n_cells, 4]`` action probabilities.

    Examples:
        >>> import torch
        >>> epsilon_greedy_policy(torch.tensor([[0.0, 1.0, 0.0, 0.0]]), epsilon=0.4).tolist()
        [[0.1, 0.7, 0.1, 0.1]]
    """
    if isinstance(epsilon, bool) or not isinstance(epsilon, (int, float)) or not 0.0 <= epsilon <= 1.0:
        raise ValueError(_ERR_EPSILON.format(epsilon))
    greedy = torch.nn.functional.one_hot(greedy_policy(q_values), N_ACTIONS).to(torch.float64)
    return (1.0 - epsilon) * greedy + epsilon / N_ACTIONS


def policy_distribution(policy: torch.Tensor, *, n_cells: int, max_steps: int | None = None) -> torch.Tensor:
    """Normalises any tabular policy to action probabilities.

    Args:
        policy: int ``[n_cells]`` (deterministic), float ``[n_cells, 4]`` (stochastic), or, when ``max_steps`` is given,
            their time-dependent forms int ``[max_steps, n_cells]`` / float ``[max_steps, n_cells, 4]`` (row ``t`` is
            used after ``t`` actions).

    Keyword Args:
        n_cells: number of cells of the layout.
        max_steps: the horizon; ``None`` accepts stationary policies only.

    Returns:
        float64 ``[n_cells, 4]`` for a stationary policy, ``[max_steps, n_cells, 4]`` for a time-dependent one.

    Raises:
        ValueError: a shape or dtype that is none of the forms, an action outside 0..3, or rows that are not
            probability distributions.
    """
    if not isinstance(policy, torch.Tensor):
        policy = torch.as_tensor(policy)
    stationary_ndim = 1 if not policy.is_floating_point() else 2
    time_dependent = policy.ndim == stationary_ndim + 1 and max_steps is not None
    expected = ((max_steps,) if time_dependent else ()) + (n_cells,) + (() if stationary_ndim == 1 else (N_ACTIONS,))
    if policy.dtype == torch.bool or policy.is_complex() or tuple(policy.shape) != expected:
        raise ValueError(_ERR_POLICY_SHAPE.format(n_cells, max_steps, policy.dtype, tuple(policy.shape)))
    if not policy.is_floating_point():
        invalid = (policy < 0) | (policy >= N_ACTIONS)
        if invalid.any():
            raise ValueError(_ERR_POLICY_ACTIONS.format(policy[invalid].unique().tolist()))
        return torch.nn.functional.one_hot(policy.long(), N_ACTIONS).to(torch.float64)
    probs = policy.to(torch.float64)
    row_sums = probs.sum(dim=-1)
    worst = (row_sums - 1.0).abs().max()
    if (probs < 0).any() or worst > 1e-6:
        raise ValueError(_ERR_POLICY_PROBS.format(row_sums.flatten()[(row_sums - 1.0).abs().argmax()].item()))
    return probs


def _check_q_table(q_values: torch.Tensor, n_cells: int) -> None:
    """Raises unless ``q_values`` is a ``[n_cells, 4]`` tensor (the Q-table every analysis of a learned model takes)."""
    if not isinstance(q_values, torch.Tensor) or tuple(q_values.shape) != (n_cells, N_ACTIONS):
        shape = tuple(q_values.shape) if isinstance(q_values, torch.Tensor) else type(q_values).__name__
        raise ValueError(_ERR_Q_TABLE.format(n_cells, shape))


def _horizon_values(grid: CliffLayout, max_steps: int) -> torch.Tensor:
    """``[max_steps + 1, n_cells]`` initialised with the terminal values (1 in ``G``, 0 elsewhere) at every time."""
    return grid.goal_mask.to(torch.float64).expand(max_steps + 1, -1).clone()


def optimal_success_rate(layout: LayoutLike, *, p_slip: float, max_steps: int) -> OptimalSuccess:
    """The highest success probability from ``S`` within ``max_steps`` actions, by dynamic programming over
    (cell, steps left), with an optimal time-dependent policy.

    Args:
        layout: the ASCII map or a parsed :class:`~torchrl_lp.envs.cliff_layout.CliffLayout`.

    Keyword Args:
        p_slip: the slip probability in [0, 1].
        max_steps: the horizon (actions per episode), >= 1.

    Examples:
        >>> from torchrl_lp.analysis import optimal_success_rate
        >>> from torchrl_lp.envs.cliff_layout import DEFAULT_LAYOUT
        >>> optimal_success_rate(DEFAULT_LAYOUT, p_slip=0.1, max_steps=30).success_rate
        1.0
        >>> round(optimal_success_rate(DEFAULT_LAYOUT, p_slip=0.1, max_steps=5).success_rate, 4)  # only the short path
        0.6561
    """
    grid = parse_layout(layout)
    probs = transition_probabilities(grid, p_slip=p_slip)
    max_steps = validate_max_steps(max_steps)
    values = _horizon_values(grid, max_steps)
    q_values = torch.zeros(max_steps, grid.n_cells, N_ACTIONS, dtype=torch.float64)
    live = ~grid.terminal_mask
    for t in range(max_steps - 1, -1, -1):
        q_values[t] = probs @ values[t + 1]
        values[t] = torch.where(live, q_values[t].max(dim=-1).values, values[t])
    policy = torch.stack([greedy_policy(q_values[t], atol=1e-12) for t in range(max_steps)])
    return OptimalSuccess(
        success_rate=values[0, grid.start_cell].item(), values=values, q_values=q_values, policy=policy
    )


def evaluate_policy(layout: LayoutLike, policy: torch.Tensor, *, p_slip: float, max_steps: int) -> PolicyEvaluation:
    """The exact success probability of a tabular policy within ``max_steps`` actions.

    Args:
        layout: the ASCII map or a parsed :class:`~torchrl_lp.envs.cliff_layout.CliffLayout`.
        policy: any form accepted by :func:`policy_distribution`: the greedy actions of a Q-table (int ``[n_cells]``),
            an epsilon-greedy table (float ``[n_cells, 4]``), or a time-dependent one (``[max_steps, n_cells(, 4)]``).

    Keyword Args:
        p_slip: the slip probability in [0, 1].
        max_steps: the horizon (actions per episode), >= 1.

    Examples:
        >>> import torch
        >>> from torchrl_lp.analysis import evaluate_policy
        >>> from torchrl_lp.envs.cliff_layout import DEFAULT_LAYOUT, RIGHT
        >>> always_right = torch.full((30,), RIGHT)
        >>> round(evaluate_policy(DEFAULT_LAYOUT, always_right, p_slip=0.1, max_steps=30).success_rate, 4)
        0.6561
    """
    grid = parse_layout(layout)
    probs = transition_probabilities(grid, p_slip=p_slip)
    max_steps = validate_max_steps(max_steps)
    action_probs = policy_distribution(policy, n_cells=grid.n_cells, max_steps=max_steps)
    if action_probs.ndim == 2:
        action_probs = action_probs.expand(max_steps, -1, -1)
    values = _horizon_values(grid, max_steps)
    live = ~grid.terminal_mask
    for t in range(max_steps - 1, -1, -1):
        expected = ((probs @ values[t + 1]) * action_probs[t]).sum(dim=-1)
        values[t] = torch.where(live, expected, values[t])
    return PolicyEvaluation(success_rate=values[0, grid.start_cell].item(), values=values)


def discounted_optimal_policy(
    layout: LayoutLike, *, p_slip: float, gamma: float, tol: float = 1e-13, max_iter: int = 100_000
) -> DiscountedSolution:
    """The optimal policy for the discounted binary return, by value iteration (what a converged Q-learner at this
    ``gamma`` would act by), to be scored with :func:`evaluate_policy`.

    Args:
        layout: the ASCII map or a parsed :class:`~torchrl_lp.envs.cliff_layout.CliffLayout`.

    Keyword Args:
        p_slip: the slip probability in [0, 1].
        gamma: the discount in (0, 1]. At ``gamma = 1`` the values of the free cells tie (the plateau of the paper's
            Section 3.2) and the greedy policy, lowest index among ties, may loop forever.
        tol: stop when the largest value change is below this.
        max_iter: raise if not converged after this many sweeps.

    Examples:
        >>> from torchrl_lp.analysis import discounted_optimal_policy, evaluate_policy
        >>> from torchrl_lp.envs.cliff_layout import DEFAULT_LAYOUT
        >>> solution = discounted_optimal_policy(DEFAULT_LAYOUT, p_slip=0.1, gamma=0.9)
        >>> round(evaluate_policy(DEFAULT_LAYOUT, solution.policy, p_slip=0.1, max_steps=30).success_rate, 4)
        0.9373
    """
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0.0 < gamma <= 1.0:
        raise ValueError(_ERR_GAMMA.format(gamma))
    grid = parse_layout(layout)
    probs = transition_probabilities(grid, p_slip=validate_p_slip(p_slip))
    reward = grid.goal_mask.to(torch.float64)
    continues = (~grid.terminal_mask).to(torch.float64)
    # Terminal and wall cells have no future: their rows are zeroed.
    live = (~(grid.terminal_mask | grid.wall_mask)).to(torch.float64)
    values = torch.zeros(grid.n_cells, dtype=torch.float64)
    for _ in range(max_iter):
        q_values = (probs @ (reward + gamma * continues * values)) * live.unsqueeze(-1)
        new_values = q_values.max(dim=-1).values
        change = (new_values - values).abs().max().item()
        values = new_values
        if change < tol:
            break
    else:
        raise RuntimeError(_ERR_NOT_CONVERGED.format(max_iter, change, tol))
    return DiscountedSolution(
        gamma=float(gamma), values=values, q_values=q_values, policy=greedy_policy(q_values, atol=1e-9)
    )
