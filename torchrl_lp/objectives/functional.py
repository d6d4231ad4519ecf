"""The pure core of the LP value learners: Algorithm 1's targets and the tabular update rules, written once.

Both tabular paths call these: the recipe path (:class:`~torchrl_lp.objectives.DQNLPLoss` /
:class:`~torchrl_lp.objectives.MCLPLoss` on a Q-table, through ``torchrl_lp.training``'s ``ValueLearner``) and the
seed-batched engine (:mod:`torchrl_lp.tabular.engine`).

Targets (``phi`` the loop mask, 1 without the Loop Penalty):

- QL: ``y_t = r_t`` on a terminal transition, else ``(r_t + gamma * V(s_{t+1})) * phi_t``: TorchRL's TD(0) target
  (:func:`~torchrl.objectives.value.functional.td0_return_estimate`), then :func:`loop_penalised_td0_target`.
- MC: ``y_t = G_t * phi_t`` (:func:`loop_penalised_return` of :func:`~torchrl_lp.objectives.value.monte_carlo_returns`).

Tabular update rules (:data:`TABULAR_UPDATE_RULES`): a rule splits each episode into update steps
(:func:`update_steps`), and a step moves each (state, action) pair it holds once, by its mean error over the step:
``Q(s, a) += lr * mean(y - Q(s, a))``, every target of the step read from the table as the previous steps left it.

- ``sequential``: Algorithm 1 taken literally: one step per transition, in time order, so a pair repeated in a loop
  moves once per visit and a QL target reads the table as the episode's earlier transitions left it.
- ``episode_mean``: one step per episode: every pair of the episode moves once by its mean error over the episode, all
  targets read from the table as it was before the episode.

The engine takes the step by :func:`mean_error_step` (float64 tables, explicitly); the recipe path by one SGD step on
``0.5 * (y - Q)^2`` with each transition weighted by one over its pair's count in the step, whose gradient is that mean
error (tests/test_tabular.py checks that the two paths agree to 1e-12).

Examples:
    >>> import torch
    >>> [(s.start, s.stop) for s in update_steps("sequential", 3)], update_steps("episode_mean", 3)
    ([(0, 1), (1, 2), (2, 3)], [slice(0, 3, None)])
"""

from __future__ import annotations

import torch

#: The tabular update rules, in the order the docs list them.
TABULAR_UPDATE_RULES = ("sequential", "episode_mean")
#: Which loops LP masks: ``all``, the paper's mask (every loop); ``greedy``, only loops made entirely of greedy (not
#: explored) actions, so that an exploratory detour does not zero the targets of the steps it encloses.
LOOP_MASK_ACTIONS = ("all", "greedy")
UNKNOWN_RULE_ERR = "Unknown tabular update rule {rule!r}; choose one of {choices}."


def loop_penalised_td0_target(td0_target: torch.Tensor, phi: torch.Tensor, *, terminated: torch.Tensor) -> torch.Tensor:
    """Algorithm 1's QL target from the TD(0) target: kept on terminal transitions, multiplied by phi elsewhere.

    Args:
        td0_target: ``r_t + gamma * V(s_{t+1})`` where the transition bootstraps, ``r_t`` where it does not.
        phi: the loop mask (float, same shape).

    Keyword Args:
        terminated: bool, same shape: the transition entered a terminal state (a truncated one is multiplied by phi).

    Examples:
        >>> loop_penalised_td0_target(torch.tensor([1.0, 0.5, 0.5]), torch.tensor([0.0, 0.0, 1.0]),
        ...                           terminated=torch.tensor([True, False, False]))
        tensor([1.0000, 0.0000, 0.5000])
    """
    return torch.where(terminated, td0_target, td0_target * phi)


def loop_penalised_return(returns: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
    """MC-LP's target (Eq. 9): the return-to-go ``G_t`` times the loop mask ``phi_t``, terminal steps included.

    Examples:
        >>> loop_penalised_return(torch.tensor([1.0, 1.0]), torch.tensor([0.0, 1.0]))
        tensor([0., 1.])
    """
    return returns * phi


def update_steps(rule: str, length: int) -> list[slice]:
    """The update steps of an episode of ``length`` transitions under ``rule``, as slices of its time axis, in order.

    ``sequential``: one step per transition; ``episode_mean``: the whole episode in one step.

    Examples:
        >>> len(update_steps("sequential", 4)), update_steps("episode_mean", 4)
        (4, [slice(0, 4, None)])
    """
    if rule == "sequential":
        return [slice(t, t + 1) for t in range(length)]
    if rule == "episode_mean":
        return [slice(0, length)]
    raise ValueError(UNKNOWN_RULE_ERR.format(rule=rule, choices=list(TABULAR_UPDATE_RULES)))


def mean_error_step(flat_q: torch.Tensor, pairs: torch.Tensor, target: torch.Tensor, valid: torch.Tensor, lr) -> None:
    """One update step, in place: each (state, action) pair of the step moves once by ``lr`` times its mean error.

    Args:
        flat_q: ``[N, P]`` tables, one row per slot, flattened over their (time,) state, action pairs.
        pairs: int64 ``[N, L]`` the step's pair indices into ``flat_q``'s rows.
        target: ``[N, L]`` the targets ``y``.
        valid: bool ``[N, L]``: the transitions learnt from (padding is not).
        lr: the step size, one value or ``[N, 1]``.

    A pair's errors ``y - Q`` are summed in time order and divided by their count (a step of one transition moves its
    pair by ``lr * (y - Q)``); pairs with no valid transition stay as they are.

    Examples:
        >>> q = torch.zeros(1, 3, dtype=torch.float64)
        >>> mean_error_step(q, torch.tensor([[0, 2, 0]]), torch.tensor([[1.0, 1.0, 0.0]], dtype=torch.float64),
        ...                 torch.tensor([[True, True, True]]), 0.5)
        >>> q.tolist()  # pair 0: errors 1 and 0, mean 0.5; pair 2: error 1
        [[0.25, 0.0, 0.5]]
    """
    current = flat_q.gather(1, pairs)
    error = torch.where(valid, target - current, 0.0)
    # Pairs are grouped by their first position in the step: sums and counts over the step's own L slots, not the table.
    first = (pairs.unsqueeze(-1) == pairs.unsqueeze(-2)).to(torch.uint8).argmax(-1)
    sums = torch.zeros_like(error).scatter_add_(1, first, error)
    counts = torch.zeros_like(error).scatter_add_(1, first, valid.to(error.dtype))
    mean_error = torch.where(counts > 0, sums / counts.clamp(min=1.0), 0.0).gather(1, first)
    flat_q.scatter_(1, pairs, current + lr * mean_error)
