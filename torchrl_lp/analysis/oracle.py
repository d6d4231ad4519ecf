"""Exact success rates of a finite MDP: the optimum, any tabular policy, and the discounted-optimal policy.

Everything here is dynamic programming in float64 on a :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`, vectorised
over states and actions (the only Python loop is over time steps). Every function takes the model, or a slip-cliff
layout with its ``p_slip`` (and ``max_steps``), which stands for :meth:`FiniteMDP.from_cliff` of it, the model the cliff
envs step with. Time is counted like the env's ``step_count``: ``t`` actions taken so far, the episode is truncated (a
failure) after ``max_steps`` actions.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch

from torchrl_lp.mdp.cliff_layout import N_ACTIONS, CliffLayout
from torchrl_lp.mdp.finite_mdp import GAMMA_ERR, FiniteMDP, ModelLike, as_finite_mdp

__all__ = [
    "DiscountedSolution",
    "OptimalSuccess",
    "PolicyEvaluation",
    "TIE_TOLERANCE",
    "TieRobustSuccess",
    "discounted_greedy_success",
    "discounted_optimal_policy",
    "epsilon_greedy_policy",
    "evaluate_policies",
    "evaluate_policy",
    "greedy_policy",
    "greedy_success",
    "greedy_table_policy",
    "optimal_success_rate",
    "policy_distribution",
    "tie_robust_success",
]

LayoutLike = str | Sequence[str] | CliffLayout
PolicyLike = torch.Tensor | Callable[[torch.Tensor, int], torch.Tensor]

Q_SHAPE_ERR = "q_values must have shape [n_states, n_actions], got {shape}."
MASK_SHAPE_ERR = "action_mask must be a bool tensor of shape {expected}, got {shape}."
EPSILON_ERR = "epsilon must be in [0, 1], got {epsilon!r}."
POLICY_SHAPE_ERR = (
    "policy must be int [n_cells] or [max_steps, n_cells] (actions), or float [n_cells, {n_actions}] or "
    "[max_steps, n_cells, {n_actions}] (action probabilities), with n_cells={n_cells} and max_steps={max_steps}; got "
    "dtype {dtype} and shape {shape}."
)
POLICY_ACTIONS_ERR = "policy actions must be in {allowed}, got {actions}."
POLICY_PROBS_ERR = (
    "policy probabilities must be >= 0 and sum to 1 over the last dim (atol 1e-6); worst row sums to {row_sum}."
)
POLICY_MASKED_ERR = "policy takes disallowed actions (action_mask False) in states {states}."
POLICIES_SHAPE_ERR = (
    "policies must be int [n_policies, 1, n_states] (stationary) or [n_policies, max_steps, n_states], with "
    "n_states={n_states} and max_steps={max_steps}; got dtype {dtype} and shape {shape}."
)
CALLABLE_ERR = (
    "a callable policy maps (states int64 [n_states], t) to int [n_states] or float [n_states, n_actions]: {error}"
)
Q_TABLE_ERR = "q_values must have shape [n_cells, {n_actions}] = [{n_cells}, {n_actions}], got {shape}."
Q_TABLE_TIMED_ERR = (
    "q_values must have shape [n_cells, {n_actions}] = [{n_cells}, {n_actions}] or, time-indexed, "
    "[n_cells * (max_steps + 1), {n_actions}] = [{timed_rows}, {n_actions}]; got {shape}."
)
TOLERANCE_ERR = "tolerance must be a finite real number >= 0, got {tolerance!r}."
Q_NAN_ERR = "q_values holds {count} NaN entries (the first at index {index}); a table with NaN cannot be judged."
#: Values this close to a state's best allowed one count as tied (:func:`tie_robust_success`).
TIE_TOLERANCE = 1e-9
NOT_CONVERGED_ERR = (
    "value iteration did not converge within {max_iter} iterations (last change {change:.3e} > tol {tol:.1e})."
)


@dataclass(frozen=True)
class OptimalSuccess:
    """The highest success probability within the step limit, from finite-horizon dynamic programming.

    Attributes:
        success_rate: the optimal success probability from the start distribution at time 0.
        values: float64 ``[max_steps + 1, n_states]``; ``values[t, s]`` is the optimal probability of entering a goal
            from ``s`` after ``t`` actions (terminal states: 1 for a goal, 0 for a failure; ``values[max_steps]`` is 0
            elsewhere).
        q_values: float64 ``[max_steps, n_states, n_actions]``, the same for taking each action at time ``t``
            (``-inf`` for disallowed actions).
        policy: int64 ``[max_steps, n_states]``, an optimal time-dependent policy (lowest action index among ties).
    """

    success_rate: float
    values: torch.Tensor
    q_values: torch.Tensor
    policy: torch.Tensor


@dataclass(frozen=True)
class PolicyEvaluation:
    """The exact success probability of a policy within the step limit.

    Attributes:
        success_rate: the success probability from the start distribution at time 0.
        values: float64 ``[max_steps + 1, n_states]``, the success probability from each state after ``t`` actions.
    """

    success_rate: float
    values: torch.Tensor


@dataclass(frozen=True)
class DiscountedSolution:
    """The optimum of the discounted binary return (reward 1 on entering a goal), by value iteration.

    Attributes:
        gamma: the discount.
        values: float64 ``[n_states]``, the optimal discounted value (0 on terminal states).
        q_values: float64 ``[n_states, n_actions]`` (0 on terminal states, ``-inf`` for disallowed actions).
        policy: int64 ``[n_states]``, the greedy policy of ``q_values`` (ties within 1e-9 go to the lowest index).
    """

    gamma: float
    values: torch.Tensor
    q_values: torch.Tensor
    policy: torch.Tensor


@dataclass(frozen=True)
class TieRobustSuccess:
    """The exact success of a Q-table's greedy behaviour under every way of breaking its ties
    (:func:`tie_robust_success`).

    Attributes:
        worst: float64 ``[...]`` (one per table), the lowest success of any policy that only takes tied actions: a
            lower bound on every fixed tie-break rule (lowest index, highest index, ...).
        best: the highest such success, an upper bound on every rule.
        uniform: the success when each step breaks its ties uniformly at random.
        tolerance: the absolute tolerance that made actions tied.
    """

    worst: torch.Tensor
    best: torch.Tensor
    uniform: torch.Tensor
    tolerance: float

    @property
    def fragile(self) -> torch.Tensor:
        """Bool ``[...]``: the success depends on how ties are broken (``worst != best``)."""
        return self.worst != self.best


def greedy_policy(
    q_values: torch.Tensor, *, atol: float = 0.0, action_mask: torch.Tensor | None = None
) -> torch.Tensor:
    """The greedy deterministic policy of a Q-table: the lowest allowed action index whose value is within ``atol`` of
    the best allowed one.

    Args:
        q_values: ``[..., n_states, n_actions]`` action values.

    Keyword Args:
        atol: values this close to a row's maximum count as ties (useful for numerically computed tables).
        action_mask: bool ``[n_states, n_actions]`` allowed actions (default all).

    Returns:
        int64 ``[..., n_states]`` actions.

    Examples:
        >>> import torch
        >>> greedy_policy(torch.tensor([[0.0, 1.0, 1.0, 0.5], [0.3, 0.2, 0.1, 0.0]])).tolist()
        [1, 0]
        >>> greedy_policy(
        ...     torch.tensor([[0.0, 1.0, 1.0, 0.5]]), action_mask=torch.tensor([[True, False, True, True]])
        ... ).tolist()
        [2]
    """
    if not isinstance(q_values, torch.Tensor) or q_values.ndim < 2:
        raise ValueError(Q_SHAPE_ERR.format(shape=tuple(getattr(q_values, "shape", ()))))
    if action_mask is not None:
        if action_mask.dtype != torch.bool or tuple(action_mask.shape) != tuple(q_values.shape[-2:]):
            raise ValueError(MASK_SHAPE_ERR.format(expected=tuple(q_values.shape[-2:]), shape=tuple(action_mask.shape)))
        q_values = q_values.masked_fill(~action_mask, -torch.inf)
    near_max = q_values >= q_values.max(dim=-1, keepdim=True).values - atol
    # argmax of a bool row returns its first True.
    return near_max.to(torch.uint8).argmax(dim=-1)


def epsilon_greedy_policy(q_values: torch.Tensor, *, epsilon: float) -> torch.Tensor:
    """The epsilon-greedy stochastic policy of a Q-table: the greedy action plus ``epsilon`` spread uniformly.

    Args:
        q_values: ``[n_states, n_actions]`` action values.

    Keyword Args:
        epsilon: exploration probability in [0, 1].

    Returns:
        float64 ``[n_states, n_actions]`` action probabilities.

    Examples:
        >>> import torch
        >>> epsilon_greedy_policy(torch.tensor([[0.0, 1.0, 0.0, 0.0]]), epsilon=0.4).tolist()
        [[0.1, 0.7, 0.1, 0.1]]
    """
    if isinstance(epsilon, bool) or not isinstance(epsilon, (int, float)) or not 0.0 <= epsilon <= 1.0:
        raise ValueError(EPSILON_ERR.format(epsilon=epsilon))
    n_actions = q_values.shape[-1]
    greedy = torch.nn.functional.one_hot(greedy_policy(q_values), n_actions).to(torch.float64)
    return (1.0 - epsilon) * greedy + epsilon / n_actions


def policy_distribution(
    policy: torch.Tensor, *, n_cells: int, max_steps: int | None = None, n_actions: int = N_ACTIONS
) -> torch.Tensor:
    """Normalises any tabular policy to action probabilities.

    Args:
        policy: int ``[n_cells]`` (deterministic), float ``[n_cells, n_actions]`` (stochastic), or, when ``max_steps``
            is given, their time-dependent forms int ``[max_steps, n_cells]`` / float ``[max_steps, n_cells,
            n_actions]`` (row ``t`` is used after ``t`` actions).

    Keyword Args:
        n_cells: number of states (the cliff's cells).
        max_steps: the step limit; ``None`` accepts stationary policies only.
        n_actions: number of actions (the cliff's 4 by default).

    Returns:
        float64 ``[n_cells, n_actions]`` for a stationary policy, ``[max_steps, n_cells, n_actions]`` for a
        time-dependent one.

    Raises:
        ValueError: a shape or dtype that is none of the forms, an action out of range, or rows that are not
            probability distributions.

    Examples:
        >>> import torch
        >>> policy_distribution(torch.tensor([2, 0]), n_cells=2, n_actions=3).tolist()
        [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]
    """
    if not isinstance(policy, torch.Tensor):
        policy = torch.as_tensor(policy)
    stationary_ndim = 1 if not policy.is_floating_point() else 2
    time_dependent = policy.ndim == stationary_ndim + 1 and max_steps is not None
    expected = ((max_steps,) if time_dependent else ()) + (n_cells,) + (() if stationary_ndim == 1 else (n_actions,))
    if policy.dtype == torch.bool or policy.is_complex() or tuple(policy.shape) != expected:
        raise ValueError(
            POLICY_SHAPE_ERR.format(
                n_cells=n_cells, max_steps=max_steps, n_actions=n_actions, dtype=policy.dtype, shape=tuple(policy.shape)
            )
        )
    if not policy.is_floating_point():
        _check_actions(policy, n_actions)
        return torch.nn.functional.one_hot(policy.long(), n_actions).to(torch.float64)
    probs = policy.to(torch.float64)
    row_sums = probs.sum(dim=-1)
    worst = (row_sums - 1.0).abs().max()
    if (probs < 0).any() or worst > 1e-6:
        raise ValueError(POLICY_PROBS_ERR.format(row_sum=row_sums.flatten()[(row_sums - 1.0).abs().argmax()].item()))
    return probs


def _check_actions(policy: torch.Tensor, n_actions: int) -> None:
    """Raises unless every action of the int ``policy`` is in ``[0, n_actions)``."""
    invalid = (policy < 0) | (policy >= n_actions)
    if invalid.any():
        actions = "{" + ", ".join(str(a) for a in range(n_actions)) + "}"
        raise ValueError(POLICY_ACTIONS_ERR.format(allowed=actions, actions=policy[invalid].unique().tolist()))


def _check_allowed(takes_disallowed: torch.Tensor) -> None:
    """Raises naming the states where the bool ``[..., n_states]`` ``takes_disallowed`` holds."""
    if takes_disallowed.any():
        raise ValueError(POLICY_MASKED_ERR.format(states=takes_disallowed.nonzero()[:, -1].unique().tolist()))


def _check_q_table(q_values: torch.Tensor, n_cells: int, n_actions: int = N_ACTIONS) -> None:
    """Raises unless ``q_values`` is a ``[n_cells, n_actions]`` tensor (what every analysis of a learned model
    takes)."""
    if not isinstance(q_values, torch.Tensor) or tuple(q_values.shape) != (n_cells, n_actions):
        shape = tuple(q_values.shape) if isinstance(q_values, torch.Tensor) else type(q_values).__name__
        raise ValueError(Q_TABLE_ERR.format(n_cells=n_cells, n_actions=n_actions, shape=shape))


def _terminal_values(mdp: FiniteMDP, batch: tuple[int, ...] = ()) -> torch.Tensor:
    """``[max_steps + 1, *batch, n_states]`` initialised with the terminal values (1 on goals, 0 elsewhere) at every
    time."""
    return mdp.goal.to(torch.float64).expand(mdp.max_steps + 1, *batch, -1).clone()


def optimal_success_rate(
    model: ModelLike, *, p_slip: float | None = None, max_steps: int | None = None
) -> OptimalSuccess:
    """The highest success probability from the start within ``max_steps`` actions, by dynamic programming over
    (state, steps left), with an optimal time-dependent policy.

    Args:
        model: a :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`, or a cliff layout (ASCII map or parsed
            :class:`~torchrl_lp.mdp.cliff_layout.CliffLayout`).

    Keyword Args:
        p_slip: the cliff's slip probability in [0, 1] (layouts only).
        max_steps: the cliff's step limit, >= 1 (layouts only).

    Examples:
        >>> from torchrl_lp.analysis import optimal_success_rate
        >>> from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT
        >>> optimal_success_rate(DEFAULT_LAYOUT, p_slip=0.1, max_steps=30).success_rate
        1.0
        >>> round(optimal_success_rate(DEFAULT_LAYOUT, p_slip=0.1, max_steps=5).success_rate, 4)  # only the short path
        0.6561
    """
    mdp = as_finite_mdp(model, p_slip=p_slip, max_steps=max_steps)
    q_values = torch.empty(mdp.max_steps, mdp.n_states, mdp.n_actions, dtype=torch.float64)

    def value_at(t: int, next_values: torch.Tensor) -> torch.Tensor:
        q_values[t] = mdp.backup(next_values).masked_fill_(~mdp.action_mask, -torch.inf)
        return _live_or_terminal(mdp, q_values[t].max(dim=-1).values)

    values = _backward_induction(mdp, value_at)
    policy = greedy_policy(q_values, atol=1e-12)
    return OptimalSuccess(success_rate=_from_start(mdp, values), values=values, q_values=q_values, policy=policy)


def _live_or_terminal(mdp: FiniteMDP, values: torch.Tensor) -> torch.Tensor:
    """``values [..., S]`` on the non-terminal states, the terminal values (1 on goals, 0 on failures) on the rest."""
    return torch.where(mdp.terminal, mdp.goal.to(torch.float64), values)


def _from_start(mdp: FiniteMDP, values: torch.Tensor) -> float:
    return (mdp.start * values[0]).sum().item()


def _chain(mdp: FiniteMDP, policy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The next states and probabilities ``[..., S, K']`` of following ``policy``: int ``[..., S]`` actions (``K' =
    K``) or float ``[..., S, A]`` probabilities (``K' = A * K``, each outcome weighted by its action's probability).
    Terminal states are made absorbing (so a backup keeps their values without a mask)."""
    states = torch.arange(mdp.n_states)
    if not policy.is_floating_point():
        next_states, probs = mdp.next_states[states, policy], mdp.probs[states, policy]
    else:
        weights = policy.unsqueeze(-1) * mdp.probs
        next_states, probs = mdp.next_states.flatten(-2).expand(*weights.shape[:-3], -1, -1), weights.flatten(-2)
    terminal = mdp.terminal.unsqueeze(-1)
    stay = torch.zeros(probs.shape[-1], dtype=probs.dtype)
    stay[0] = 1.0
    return torch.where(terminal, states.unsqueeze(-1), next_states), torch.where(terminal, stay, probs)


def _backward_induction(
    mdp: FiniteMDP, value_at: Callable[[int, torch.Tensor], torch.Tensor], batch: tuple[int, ...] = ()
) -> torch.Tensor:
    """The values ``[max_steps + 1, *batch, n_states]`` with ``values[t] = value_at(t, values[t + 1])`` for ``t <
    max_steps`` and the terminal values at ``max_steps``: the one finite-horizon recursion of this module."""
    values = _terminal_values(mdp, batch)
    for t in range(mdp.max_steps - 1, -1, -1):
        values[t] = value_at(t, values[t + 1])
    return values


def _policy_values(
    mdp: FiniteMDP, chain_at: Callable[[int], tuple[torch.Tensor, torch.Tensor]], batch: tuple[int, ...] = ()
) -> torch.Tensor:
    """The success probability ``[max_steps + 1, *batch, n_states]`` of following, after ``t`` actions, the chain
    ``chain_at(t)`` (:func:`_chain` of the policy of time ``t``, ``[*batch, S, K']``): the one policy evaluation behind
    :func:`evaluate_policy` and :func:`evaluate_policies`."""

    def value_at(t: int, next_values: torch.Tensor) -> torch.Tensor:
        next_states, probs = chain_at(t)
        reached = next_values.gather(-1, next_states.flatten(-2)).view(next_states.shape)
        return torch.sum(probs * reached, dim=-1)

    return _backward_induction(mdp, value_at, batch)


def _validated_policy(mdp: FiniteMDP, policy: torch.Tensor, *, max_steps: int | None) -> torch.Tensor:
    """``policy`` as int actions or float64 probabilities (stationary or ``[max_steps, ...]``), checked against the
    shapes, the action range and the action mask."""
    policy = torch.as_tensor(policy)
    probs = policy_distribution(policy, n_cells=mdp.n_states, max_steps=max_steps, n_actions=mdp.n_actions)
    _check_allowed(((probs > 0) & ~mdp.action_mask).any(-1) & ~mdp.terminal)
    return policy.long() if not policy.is_floating_point() else probs


def evaluate_policy(
    model: ModelLike, policy: PolicyLike, *, p_slip: float | None = None, max_steps: int | None = None
) -> PolicyEvaluation:
    """The exact success probability of a policy within the step limit.

    Args:
        model: a :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`, or a cliff layout.
        policy: any form accepted by :func:`policy_distribution` (int actions ``[n_states]``, action probabilities
            ``[n_states, n_actions]``, or time-dependent ``[max_steps, n_states(, n_actions)]``), or a callable
            ``(states, t) -> actions or probabilities`` called once per time step with every state (int64
            ``[n_states]``), returning int ``[n_states]`` or float ``[n_states, n_actions]``. For a Q-table's greedy
            policy use :func:`greedy_success`.

    Keyword Args:
        p_slip: the cliff's slip probability in [0, 1] (layouts only).
        max_steps: the cliff's step limit, >= 1 (layouts only).

    Raises:
        ValueError: a policy of a bad form, or one that takes a disallowed action in a non-terminal state.

    Examples:
        >>> import torch
        >>> from torchrl_lp.analysis import evaluate_policy
        >>> from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT, RIGHT
        >>> always_right = torch.full((30,), RIGHT)
        >>> round(evaluate_policy(DEFAULT_LAYOUT, always_right, p_slip=0.1, max_steps=30).success_rate, 4)
        0.6561
        >>> round(evaluate_policy(DEFAULT_LAYOUT, lambda states, t: torch.full_like(states, RIGHT), p_slip=0.1,
        ...                       max_steps=30).success_rate, 4)
        0.6561
    """
    mdp = as_finite_mdp(model, p_slip=p_slip, max_steps=max_steps)
    if callable(policy):
        states = torch.arange(mdp.n_states)

        def chain_at(t: int) -> tuple[torch.Tensor, torch.Tensor]:
            return _chain(mdp, _called_policy(mdp, policy, states, t))
    else:
        tabular = _validated_policy(mdp, policy, max_steps=mdp.max_steps)
        time_dependent = tabular.ndim == (2 if not tabular.is_floating_point() else 3)
        next_states, probs = _chain(mdp, tabular)

        def chain_at(t: int) -> tuple[torch.Tensor, torch.Tensor]:
            return (next_states[t], probs[t]) if time_dependent else (next_states, probs)

    values = _policy_values(mdp, chain_at)
    return PolicyEvaluation(success_rate=_from_start(mdp, values), values=values)


def evaluate_policies(
    model: ModelLike, policies: torch.Tensor, *, p_slip: float | None = None, max_steps: int | None = None
) -> torch.Tensor:
    """The exact success probabilities, float64 ``[n_policies]``, of many deterministic policies at once (e.g. the
    greedy policies of one table per seed): each is :func:`evaluate_policy`'s ``success_rate`` of its policy, to the
    bit.

    Args:
        model: a :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`, or a cliff layout.
        policies: int ``[n_policies, 1, n_states]`` (stationary) or ``[n_policies, max_steps, n_states]`` (row ``t``
            after ``t`` actions) actions.

    Keyword Args:
        p_slip: the cliff's slip probability in [0, 1] (layouts only).
        max_steps: the cliff's step limit, >= 1 (layouts only).

    Raises:
        ValueError: policies of another dtype or shape, an action out of range, or one that is disallowed in a
            non-terminal state.

    Examples:
        >>> import torch
        >>> from torchrl_lp.analysis import evaluate_policies
        >>> from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT, RIGHT, UP
        >>> policies = torch.tensor([RIGHT, UP]).view(2, 1, 1).expand(2, 1, 30)  # always right; always up
        >>> [round(p, 4) for p in evaluate_policies(DEFAULT_LAYOUT, policies, p_slip=0.1, max_steps=30).tolist()]
        [0.6561, 0.0]
    """
    mdp = as_finite_mdp(model, p_slip=p_slip, max_steps=max_steps)
    policies = torch.as_tensor(policies)
    if (
        policies.is_floating_point()
        or policies.is_complex()
        or policies.dtype == torch.bool
        or policies.ndim != 3
        or policies.shape[1] not in (1, mdp.max_steps)
        or policies.shape[2] != mdp.n_states
    ):
        raise ValueError(
            POLICIES_SHAPE_ERR.format(
                n_states=mdp.n_states, max_steps=mdp.max_steps, dtype=policies.dtype, shape=tuple(policies.shape)
            )
        )
    _check_actions(policies, mdp.n_actions)
    policies = policies.long()
    _check_allowed(~mdp.action_mask[torch.arange(mdp.n_states), policies] & ~mdp.terminal)
    next_states, probs = _chain(mdp, policies)  # [n_policies, 1 or max_steps, S, K]
    time_dependent = policies.shape[1] > 1

    def chain_at(t: int) -> tuple[torch.Tensor, torch.Tensor]:
        row = t if time_dependent else 0
        return next_states[:, row], probs[:, row]

    values = _policy_values(mdp, chain_at, batch=(policies.shape[0],))
    return (mdp.start * values[0]).sum(-1)


def _called_policy(mdp: FiniteMDP, policy: Callable, states: torch.Tensor, t: int) -> torch.Tensor:
    try:
        return _validated_policy(mdp, torch.as_tensor(policy(states, t)), max_steps=None)
    except ValueError as error:
        raise ValueError(CALLABLE_ERR.format(error=error)) from error


def greedy_table_policy(
    model: ModelLike, q_values: torch.Tensor, *, p_slip: float | None = None, max_steps: int | None = None
) -> torch.Tensor:
    """The greedy policy of a learned Q-table (lowest allowed action index among ties): time-blind ``[n_states,
    n_actions]`` gives int64 ``[n_states]``; time-indexed ``[n_states * (max_steps + 1), n_actions]``, row ``state *
    (max_steps + 1) + steps left`` (:class:`~torchrl_lp.transforms.TimeIndexedState`), gives ``[max_steps, n_states]``.

    Args:
        model: a :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`, or a cliff layout.
        q_values: the table.

    Keyword Args:
        p_slip: the cliff's slip probability in [0, 1] (layouts only).
        max_steps: the cliff's step limit, >= 1 (layouts only).

    Examples:
        >>> import torch
        >>> from torchrl_lp.analysis import greedy_table_policy
        >>> q = torch.zeros(3 * 3, 4)  # 3 cells, 2 steps: rows cell * 3 + steps left
        >>> q[0 * 3 + 2, 1] = q[0 * 3 + 1, 3] = 1.0  # cell 0: right with 2 steps left, left with 1 left
        >>> greedy_table_policy("S.G", q, p_slip=0.0, max_steps=2)[:, 0].tolist()
        [1, 3]
    """
    mdp = as_finite_mdp(model, p_slip=p_slip, max_steps=max_steps)
    by_step = _tables_by_step(mdp, q_values, batched=False)
    policy = greedy_policy(by_step, action_mask=mdp.action_mask)
    return policy[0] if by_step.shape[0] == 1 else policy


def _tables_by_step(mdp: FiniteMDP, q_values: torch.Tensor, *, batched: bool) -> torch.Tensor:
    """The table(s) ``q_values`` (see :func:`greedy_table_policy`; ``[..., rows, n_actions]`` when ``batched``) as the
    values acted on after ``t`` actions, ``[..., T, n_states, n_actions]``: ``T = 1`` for a time-blind table,
    ``max_steps`` for a time-indexed one."""
    timed_rows = mdp.n_states * (mdp.max_steps + 1)
    shape = tuple(q_values.shape) if isinstance(q_values, torch.Tensor) else type(q_values).__name__
    if (
        not isinstance(q_values, torch.Tensor)
        or (q_values.ndim < 2 if batched else q_values.ndim != 2)
        or shape[-2:] not in ((mdp.n_states, mdp.n_actions), (timed_rows, mdp.n_actions))
    ):
        raise ValueError(
            Q_TABLE_TIMED_ERR.format(n_cells=mdp.n_states, n_actions=mdp.n_actions, timed_rows=timed_rows, shape=shape)
        )
    if shape[-2] == mdp.n_states:
        return q_values.unsqueeze(-3)
    by_steps_left = q_values.reshape(*shape[:-2], mdp.n_states, mdp.max_steps + 1, mdp.n_actions)
    steps_left = torch.arange(mdp.max_steps, 0, -1)  # after t actions, max_steps - t are left
    return by_steps_left[..., steps_left, :].transpose(-3, -2)


def greedy_success(
    model: ModelLike, q_values: torch.Tensor, *, p_slip: float | None = None, max_steps: int | None = None
) -> float:
    """The exact success probability of a learned Q-table's greedy policy (see :func:`greedy_table_policy`).

    Args:
        model: a :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`, or a cliff layout.
        q_values: a time-blind ``[n_states, n_actions]`` or time-indexed ``[n_states * (max_steps + 1), n_actions]``
            table.

    Keyword Args:
        p_slip: the cliff's slip probability in [0, 1] (layouts only).
        max_steps: the cliff's step limit, >= 1 (layouts only).

    Examples:
        >>> import torch
        >>> from torchrl_lp.analysis import greedy_success
        >>> from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT, RIGHT
        >>> q = torch.zeros(30, 4)
        >>> q[:, RIGHT] = 1.0
        >>> round(greedy_success(DEFAULT_LAYOUT, q, p_slip=0.1, max_steps=30), 4)
        0.6561
    """
    mdp = as_finite_mdp(model, p_slip=p_slip, max_steps=max_steps)
    return evaluate_policy(mdp, greedy_table_policy(mdp, q_values)).success_rate


def tie_robust_success(
    model: ModelLike,
    q_values: torch.Tensor,
    *,
    tolerance: float = TIE_TOLERANCE,
    p_slip: float | None = None,
    max_steps: int | None = None,
) -> TieRobustSuccess:
    """The exact success of a learned Q-table's greedy behaviour however its ties are broken, for one table or a batch.

    After ``t`` actions in state ``s`` the tied actions are the allowed ``a`` with ``Q[s, a] >= max_allowed Q[s] -
    tolerance`` (of a time-indexed table, its row for the steps left). Over every policy that only ever takes tied
    actions (and may choose differently at each step), backward induction gives the lowest success (``worst``, a
    Markov choice attains it, so no rule does worse: a lower bound on every fixed tie-break rule, lowest index, highest
    index, ...) and the highest (``best``, an upper bound); ``uniform`` breaks the ties uniformly at random at each
    step, evaluated exactly. The lowest-index rule (:func:`greedy_success`, what the sampled evaluations act by) lies
    in ``[worst, best]``, as does ``uniform``. The values are compared in float64 whatever the table's dtype.

    Args:
        model: a :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`, or a cliff layout.
        q_values: time-blind ``[..., n_states, n_actions]`` or time-indexed ``[..., n_states * (max_steps + 1),
            n_actions]`` tables (the layout of :func:`greedy_table_policy`); leading dims are a batch (e.g. one table
            per seed).

    Keyword Args:
        tolerance: the absolute tolerance, a finite number >= 0 (default :data:`TIE_TOLERANCE`, 1e-9); 0 ties only
            equal values.
        p_slip: the cliff's slip probability in [0, 1] (layouts only).
        max_steps: the cliff's step limit, >= 1 (layouts only).

    Returns:
        a :class:`TieRobustSuccess` of float64 tensors shaped like the batch (0-d for one table).

    Raises:
        ValueError: a tolerance that is negative, not finite or not a real number (:data:`TOLERANCE_ERR`), a table of
            another shape (:data:`Q_TABLE_TIMED_ERR`) or one holding NaN (:data:`Q_NAN_ERR`).

    Examples:
        >>> import torch
        >>> from torchrl_lp.analysis import greedy_success, tie_robust_success
        >>> from torchrl_lp.mdp.cliff_layout import LEFT, RIGHT
        >>> q = torch.zeros(3, 4)
        >>> q[0, [RIGHT, LEFT]] = q[1, RIGHT] = 1.0  # at S, right and left (into the wall: a self-loop) tie
        >>> judged = tie_robust_success("S.G", q, p_slip=0.0, max_steps=4)
        >>> judged.worst.item(), judged.best.item(), judged.uniform.item(), judged.fragile.item()
        (0.0, 1.0, 0.875, True)
        >>> greedy_success("S.G", q, p_slip=0.0, max_steps=4)  # the lowest index, right, wins the tie
        1.0
    """
    if (
        isinstance(tolerance, bool)
        or not isinstance(tolerance, numbers.Real)
        or not math.isfinite(tolerance)
        or tolerance < 0
    ):
        raise ValueError(TOLERANCE_ERR.format(tolerance=tolerance))
    mdp = as_finite_mdp(model, p_slip=p_slip, max_steps=max_steps)
    by_step = _tables_by_step(mdp, q_values, batched=True).to(torch.float64)
    nan = q_values.isnan()
    if nan.any():
        raise ValueError(Q_NAN_ERR.format(count=int(nan.sum()), index=tuple(nan.nonzero()[0].tolist())))
    allowed_values = by_step.masked_fill(~mdp.action_mask, -torch.inf)
    tied = mdp.action_mask & (allowed_values >= allowed_values.max(dim=-1, keepdim=True).values - tolerance)
    time_dependent = by_step.shape[-3] > 1
    batch = tuple(by_step.shape[:-3])

    def judged(reduce: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]) -> torch.Tensor:
        def value_at(t: int, next_values: torch.Tensor) -> torch.Tensor:
            return _live_or_terminal(mdp, reduce(mdp.backup(next_values), tied[..., t if time_dependent else 0, :, :]))

        return (mdp.start * _backward_induction(mdp, value_at, batch)[0]).sum(-1)

    return TieRobustSuccess(
        worst=judged(lambda q, ties: q.masked_fill(~ties, torch.inf).min(dim=-1).values),
        best=judged(lambda q, ties: q.masked_fill(~ties, -torch.inf).max(dim=-1).values),
        uniform=judged(lambda q, ties: torch.where(ties, q, 0.0).sum(dim=-1) / ties.sum(dim=-1)),
        tolerance=float(tolerance),
    )


def discounted_optimal_policy(
    model: ModelLike, *, gamma: float, p_slip: float | None = None, tol: float = 1e-13, max_iter: int = 100_000
) -> DiscountedSolution:
    """The optimal policy for the discounted binary return, by value iteration (what a converged Q-learner at this
    ``gamma`` would act by), to be scored with :func:`evaluate_policy` (or see :func:`discounted_greedy_success`).

    Args:
        model: a :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`, or a cliff layout.

    Keyword Args:
        gamma: the discount in (0, 1]. At ``gamma = 1`` the values of the free cells of the cliff tie (the plateau of
            the paper's Section 3.2) and the greedy policy, lowest index among ties, may loop forever.
        p_slip: the cliff's slip probability in [0, 1] (layouts only).
        tol: stop when the largest value change is below this.
        max_iter: raise if not converged after this many sweeps.

    Examples:
        >>> from torchrl_lp.analysis import discounted_optimal_policy, evaluate_policy
        >>> from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT
        >>> solution = discounted_optimal_policy(DEFAULT_LAYOUT, p_slip=0.1, gamma=0.9)
        >>> round(evaluate_policy(DEFAULT_LAYOUT, solution.policy, p_slip=0.1, max_steps=30).success_rate, 4)
        0.9373
    """
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0.0 < gamma <= 1.0:
        raise ValueError(GAMMA_ERR.format(gamma=gamma))
    mdp = as_finite_mdp(model, p_slip=p_slip, horizon_free=True)
    reward = mdp.goal.to(torch.float64)
    continues = (~mdp.terminal).to(torch.float64)
    # Terminal states have no future: their rows are zeroed.
    live = ~mdp.terminal.unsqueeze(-1)
    disallowed = ~mdp.action_mask & live
    values = torch.zeros(mdp.n_states, dtype=torch.float64)
    for _ in range(max_iter):
        q_values = torch.where(live, mdp.backup(reward + gamma * continues * values), 0.0).masked_fill_(
            disallowed, -torch.inf
        )
        new_values = q_values.max(dim=-1).values
        change = (new_values - values).abs().max().item()
        values = new_values
        if change < tol:
            break
    else:
        raise RuntimeError(NOT_CONVERGED_ERR.format(max_iter=max_iter, change=change, tol=tol))
    policy = greedy_policy(q_values, atol=1e-9, action_mask=mdp.action_mask)
    return DiscountedSolution(gamma=float(gamma), values=values, q_values=q_values, policy=policy)


def discounted_greedy_success(
    model: ModelLike, *, gamma: float, p_slip: float | None = None, max_steps: int | None = None
) -> float:
    """The exact success probability, within the step limit, of the greedy policy that is optimal for the
    ``gamma``-discounted binary return: what a converged Q-learner at this ``gamma`` achieves.

    Args:
        model: a :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`, or a cliff layout.

    Keyword Args:
        gamma: the discount in (0, 1].
        p_slip: the cliff's slip probability in [0, 1] (layouts only).
        max_steps: the cliff's step limit, >= 1 (layouts only).

    Examples:
        >>> from torchrl_lp.analysis import discounted_greedy_success
        >>> from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT
        >>> [
        ...     round(discounted_greedy_success(DEFAULT_LAYOUT, gamma=g, p_slip=0.1, max_steps=30), 4)
        ...     for g in (0.6, 0.99)
        ... ]
        [0.6561, 1.0]
    """
    mdp = as_finite_mdp(model, p_slip=p_slip, max_steps=max_steps)
    return evaluate_policy(mdp, discounted_optimal_policy(mdp, gamma=gamma).policy).success_rate
