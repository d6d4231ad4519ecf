"""Uniformity of gamma = 1 values (the paper's Section 3.2, Theorem 2) as measurable quantities.

Theorem 2: inside an ergodic set ``S_e`` of a policy (a closed communicating class of ``P^pi`` that never reaches the
goal, so no reward), the Bellman equation ``V_e = gamma * P_ee V_e`` has, for ``gamma = 1``, the whole line of constant
vectors as solutions (the null space of ``I - P_ee`` has dimension 1, spanned by the constant vector), so any constant
is a fixed point and a learner's values there form a plateau; for ``gamma < 1`` only ``V_e = 0`` solves it.

The tools: :func:`policy_transition_matrix`, :func:`communicating_classes`, :func:`closed_classes`,
:func:`looping_classes`, :func:`bellman_nullspace`; and for a learned Q-table :func:`greedy_loop_cells` (where the
greedy policy loops forever) and :func:`value_plateaus` (the spread of state values inside strongly connected regions of
the free states: near 0 is a plateau). Each takes a :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP` or a cliff layout with
its ``p_slip``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from torchrl_lp.analysis.oracle import _check_q_table, greedy_policy, policy_distribution
from torchrl_lp.mdp.cliff_layout import parse_layout
from torchrl_lp.mdp.finite_mdp import FiniteMDP, ModelLike, as_finite_mdp

__all__ = [
    "ValuePlateaus",
    "bellman_nullspace",
    "closed_classes",
    "communicating_classes",
    "greedy_loop_cells",
    "looping_classes",
    "policy_transition_matrix",
    "value_plateaus",
]

MATRIX_ERR = "transition_matrix must be a square [n, n] tensor, got shape {shape}."
CELLS_ERR = "cells must be a non-empty 1-D tensor of distinct indices in [0, {n}), got {cells}."


def policy_transition_matrix(model: ModelLike, policy: torch.Tensor, *, p_slip: float | None = None) -> torch.Tensor:
    """The Markov chain ``P^pi[s, s'] = sum_a pi(a | s) P(s' | s, a)`` of a stationary tabular policy.

    Args:
        model: a :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`, or a cliff layout (ASCII map or parsed
            :class:`~torchrl_lp.mdp.cliff_layout.CliffLayout`).
        policy: int ``[n_states]`` actions or float ``[n_states, n_actions]`` action probabilities.

    Keyword Args:
        p_slip: the cliff's slip probability in [0, 1] (layouts only).

    Returns:
        float64 ``[n_states, n_states]``, rows summing to 1 (terminal states absorbing, as the cliff's walls).

    Examples:
        >>> import torch
        >>> from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT, RIGHT
        >>> P = policy_transition_matrix(DEFAULT_LAYOUT, torch.full((30,), RIGHT), p_slip=0.1)
        >>> P[19, 20].item(), P[19, 25].item()
        (0.9, 0.1)
    """
    mdp = as_finite_mdp(model, p_slip=p_slip, horizon_free=True)
    action_probs = policy_distribution(policy, n_cells=mdp.n_states, n_actions=mdp.n_actions)
    weights = (action_probs.unsqueeze(-1) * mdp.probs).flatten(1)
    chain = torch.zeros(mdp.n_states, mdp.n_states, dtype=torch.float64)
    return chain.scatter_add_(1, mdp.next_states.flatten(1), weights)


def _check_square(transition_matrix: torch.Tensor) -> None:
    if transition_matrix.ndim != 2 or transition_matrix.shape[0] != transition_matrix.shape[1]:
        raise ValueError(MATRIX_ERR.format(shape=tuple(transition_matrix.shape)))


def _reachability(transition_matrix: torch.Tensor) -> torch.Tensor:
    """Bool ``[n, n]``: ``reach[i, j]`` iff ``j`` can be reached from ``i`` in zero or more steps."""
    n = transition_matrix.shape[0]
    reach = (transition_matrix > 0) | torch.eye(n, dtype=torch.bool)
    # Squaring doubles the path length covered: log2(n) rounds reach the fixed point.
    while True:
        longer = (reach.to(torch.float64) @ reach.to(torch.float64)) > 0
        if torch.equal(longer, reach):
            return reach
        reach = longer


def communicating_classes(transition_matrix: torch.Tensor) -> list[torch.Tensor]:
    """The communicating classes (strongly connected components) of a chain's transition graph (edges where ``P > 0``).

    Args:
        transition_matrix: ``[n, n]`` (any non-negative weights: only the support matters).

    Returns:
        A list of sorted int64 index tensors, ordered by their smallest member; every state is in exactly one.

    Examples:
        >>> import torch
        >>> P = torch.tensor([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.0, 0.5]])
        >>> [c.tolist() for c in communicating_classes(P)]
        [[0, 1], [2]]
    """
    _check_square(transition_matrix)
    reach = _reachability(transition_matrix)
    mutual = reach & reach.T
    assigned = torch.zeros(transition_matrix.shape[0], dtype=torch.bool)
    classes = []
    for state in range(transition_matrix.shape[0]):
        if not assigned[state]:
            members = mutual[state].nonzero().flatten()
            assigned[members] = True
            classes.append(members)
    return classes


def closed_classes(transition_matrix: torch.Tensor) -> list[torch.Tensor]:
    """The closed communicating classes (irreducible recurrent sets): classes that no transition leaves.

    Args:
        transition_matrix: ``[n, n]`` transition matrix.

    Returns:
        Sorted int64 index tensors, ordered by smallest member.

    Examples:
        >>> import torch
        >>> P = torch.tensor([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.0, 0.5]])
        >>> [c.tolist() for c in closed_classes(P)]
        [[0, 1]]
    """
    _check_square(transition_matrix)
    support = transition_matrix > 0
    closed = []
    for members in communicating_classes(transition_matrix):
        inside = torch.zeros(transition_matrix.shape[0], dtype=torch.bool)
        inside[members] = True
        if not (support[members] & ~inside).any():
            closed.append(members)
    return closed


def looping_classes(model: ModelLike, policy: torch.Tensor, *, p_slip: float | None = None) -> list[torch.Tensor]:
    """The ergodic sets ``S_e`` of a stationary policy: closed classes of ``P^pi`` without terminal states, where the
    agent, once in, loops forever and never succeeds. On a cliff layout: classes without terminal or wall cells; on a
    model: classes of states that can be reached from the start.

    Args:
        model: a :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`, or a cliff layout.
        policy: int ``[n_states]`` actions or float ``[n_states, n_actions]`` action probabilities.

    Keyword Args:
        p_slip: the cliff's slip probability in [0, 1] (layouts only).

    Examples:
        >>> import torch
        >>> from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT, LEFT
        >>> [c.tolist() for c in looping_classes(DEFAULT_LAYOUT, torch.full((30,), LEFT), p_slip=0.1)]
        [[0], [6], [12], [18]]
    """
    mdp = as_finite_mdp(model, p_slip=p_slip, horizon_free=True)
    # A layout names its never-entered cells (walls); a model's are the unreachable states.
    excluded = mdp.terminal | (~mdp.reachable() if isinstance(model, FiniteMDP) else parse_layout(model).wall_mask)
    chain = policy_transition_matrix(mdp, policy)
    return [members for members in closed_classes(chain) if not excluded[members].any()]


def bellman_nullspace(
    transition_matrix: torch.Tensor, cells: torch.Tensor, *, gamma: float, atol: float = 1e-9
) -> torch.Tensor:
    """An orthonormal basis of the solutions ``V_e`` of ``V_e = gamma * P_ee V_e`` (zero reward) on the states
    ``cells``.

    For a closed communicating class and ``gamma = 1`` the basis has one column, the normalised constant vector (every
    constant value is a fixed point: uniformity); for ``gamma < 1`` it has none (only ``V_e = 0``).

    Args:
        transition_matrix: ``[n, n]`` transition matrix (e.g. from :func:`policy_transition_matrix`).
        cells: int 1-D tensor, the states of ``S_e``.

    Keyword Args:
        gamma: the discount.
        atol: singular values of ``I - gamma * P_ee`` at most this count as zero.

    Returns:
        float64 ``[len(cells), k]`` with ``k`` the null-space dimension; each column's sign makes its sum >= 0.

    Examples:
        >>> import torch
        >>> P = torch.tensor([[0.0, 1.0], [1.0, 0.0]])
        >>> bellman_nullspace(P, torch.tensor([0, 1]), gamma=1.0).flatten().tolist()  # doctest: +ELLIPSIS
        [0.7071..., 0.7071...]
        >>> bellman_nullspace(P, torch.tensor([0, 1]), gamma=0.9).shape
        torch.Size([2, 0])
    """
    _check_square(transition_matrix)
    n = transition_matrix.shape[0]
    cells = torch.as_tensor(cells)
    if (
        cells.ndim != 1
        or cells.numel() == 0
        or cells.is_floating_point()
        or (cells < 0).any()
        or (cells >= n).any()
        or cells.unique().numel() != cells.numel()
    ):
        raise ValueError(CELLS_ERR.format(n=n, cells=cells.tolist()))
    block = transition_matrix.to(torch.float64)[cells][:, cells]
    system = torch.eye(cells.numel(), dtype=torch.float64) - gamma * block
    _, singular_values, vh = torch.linalg.svd(system)
    basis = vh[singular_values <= atol].T
    signs = torch.where(basis.sum(dim=0) < 0, -1.0, 1.0).to(torch.float64)
    return basis * signs


def greedy_loop_cells(model: ModelLike, q_values: torch.Tensor, *, p_slip: float | None = None) -> torch.Tensor:
    """The states where the greedy policy of a Q-table loops forever: the union of its :func:`looping_classes`.

    Args:
        model: a :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`, or a cliff layout.
        q_values: ``[n_states, n_actions]`` action values (greedy ties go to the lowest allowed action index).

    Keyword Args:
        p_slip: the cliff's slip probability in [0, 1] (layouts only).

    Returns:
        Sorted int64 state indices (empty when the greedy policy terminates from everywhere).

    Examples:
        >>> import torch
        >>> from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT
        >>> q = torch.zeros(30, 4)  # a flat (uniform) table: greedy = always "up"
        >>> greedy_loop_cells(DEFAULT_LAYOUT, q, p_slip=0.1).tolist()
        [0, 1, 2, 3, 4, 5]
    """
    mdp = as_finite_mdp(model, p_slip=p_slip, horizon_free=True)
    _check_q_table(q_values, mdp.n_states, mdp.n_actions)
    classes = looping_classes(model, greedy_policy(q_values, action_mask=mdp.action_mask), p_slip=p_slip)
    if not classes:
        return torch.zeros(0, dtype=torch.long)
    return torch.cat(classes).sort().values


@dataclass(frozen=True)
class ValuePlateaus:
    """State-value spread inside the strongly connected regions of the deterministic states (the cliff's free cells).

    Attributes:
        regions: the regions (sorted int64 state indices, at least two cells each), ordered by smallest member.
        spreads: float64 ``[len(regions)]``, ``max V - min V`` over each region with ``V(s) = max_a Q(s, a)``.
    """

    regions: tuple[torch.Tensor, ...]
    spreads: torch.Tensor

    @property
    def max_spread(self) -> float:
        """The largest spread over the regions (0.0 when there are none): near 0 means the values form a plateau."""
        return self.spreads.max().item() if self.spreads.numel() else 0.0


def value_plateaus(
    model: ModelLike, q_values: torch.Tensor, *, p_slip: float | None = None, states: torch.Tensor | None = None
) -> ValuePlateaus:
    """The plateau measure of a learned Q-table: the spread of ``V = max_a Q`` within each strongly connected region of
    the deterministic states, connected by the moves between them.

    At ``gamma = 1`` Q-learning's values on such a region tend to one constant (spread near 0, Theorem 2); a
    discount or the loop penalty makes them fall off with distance to the goal.

    Args:
        model: a :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`, or a cliff layout.
        q_values: ``[n_states, n_actions]`` action values.

    Keyword Args:
        p_slip: the cliff's slip probability (layouts only; the free cells move alike for any, so it may be omitted).
        states: bool ``[n_states]``, the states the regions are made of. Default: on a cliff layout its free
            (``.``/``S``) cells; on a model the reachable non-terminal states whose allowed actions all have one
            outcome.

    Examples:
        >>> import torch
        >>> from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT
        >>> plateaus = value_plateaus(DEFAULT_LAYOUT, torch.ones(30, 4))
        >>> [r.numel() for r in plateaus.regions], plateaus.max_spread
        ([15], 0.0)
    """
    if isinstance(model, FiniteMDP):
        mdp = as_finite_mdp(model, p_slip=p_slip)
        deterministic = ((mdp.probs.max(dim=-1).values == 1.0) | ~mdp.action_mask).all(dim=-1)
        default_states = deterministic & ~mdp.terminal & mdp.reachable()
    else:
        grid = parse_layout(model)
        mdp = as_finite_mdp(grid, p_slip=0.0 if p_slip is None else p_slip, horizon_free=True)
        default_states = grid.free_mask
    _check_q_table(q_values, mdp.n_states, mdp.n_actions)
    members = default_states if states is None else states
    possible = (mdp.probs > 0) & mdp.action_mask.unsqueeze(-1)
    sources = torch.arange(mdp.n_states).view(-1, 1, 1).expand_as(mdp.next_states)[possible]
    targets = mdp.next_states[possible]
    both_in = members[sources] & members[targets]
    adjacency = torch.zeros(mdp.n_states, mdp.n_states)
    adjacency[sources[both_in], targets[both_in]] = 1.0
    regions = tuple(
        region for region in communicating_classes(adjacency) if region.numel() >= 2 and members[region].all()
    )
    state_values = q_values.detach().to(torch.float64).max(dim=-1).values
    spreads = torch.tensor(
        [(state_values[r].max() - state_values[r].min()).item() for r in regions], dtype=torch.float64
    )
    return ValuePlateaus(regions=regions, spreads=spreads)
