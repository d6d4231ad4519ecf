"""A finite episodic MDP with a success objective: the model every exact analysis of :mod:`torchrl_lp.analysis` runs on.

:class:`FiniteMDP` holds a sparse transition table (``K`` possible outcomes per state-action pair), goal and failure
states, a start distribution and a step limit. Reward is 1 on entering a goal state and 0 otherwise, so the expected
return within the step limit is the success probability. Build one from the slip cliff (:meth:`FiniteMDP.from_cliff`),
from a gymnasium toy-text env's ``P`` table (:meth:`FiniteMDP.from_gymnasium`) or from your own table
(:meth:`FiniteMDP.from_table`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import torch

from torchrl_lp.mdp.cliff_layout import CliffLayout, parse_layout, validate_max_steps, validate_p_slip

__all__ = ["TERMINATION_IS_SUCCESS", "FiniteMDP", "ModelLike", "as_finite_mdp"]

_PROB_ATOL = 1e-9
# Gymnasium envs (unwrapped class names) that terminate only on success, whatever the reward.
TERMINATION_IS_SUCCESS = frozenset({"CliffWalkingEnv"})

# The discount's rule, for every module that takes a gamma (the oracles, the losses, the configs).
GAMMA_ERR = "gamma must lie in (0, 1], got {gamma}."
FIELD_TYPE_ERR = "FiniteMDP.{field} must be a {dtype} tensor, got {got}."
FIELD_SHAPE_ERR = "FiniteMDP.{field} must have shape {shape}, got {got}."
TRANSITIONS_ERR = (
    "transitions must be a float [n_states, n_actions, n_states] tensor, a pair (next_states int64, probs float) of "
    "[n_states, n_actions, n_outcomes] tensors, or a mapping state -> action -> [(prob, next_state, ...), ...] "
    "(gymnasium's P), got {got}."
)
TABLE_ROW_ERR = (
    "transitions[{state}][{action}] must be a non-empty list of (prob, next_state, ...) tuples, got {entries!r}."
)
TABLE_KEYS_ERR = (
    "transitions must list the states 0..{last_state} and, for each, the same actions 0..{last_action}; state {state} "
    "has actions {actions}."
)
STATES_ERR = (
    "{name} must be a bool [{n_states}] mask or a sequence of state indices in [0, {n_states}), got {states!r}."
)
START_ARG_ERR = "start must be a state index in [0, {n_states}) or a float [{n_states}] distribution, got {start!r}."
MIXED_ENTRY_ERR = (
    "state {state} is entered both by transitions that end the episode and by ones that do not (e.g. from state "
    "{source}, action {action}): success must be a property of the state entered; pass goal_states= to choose the "
    "goal states."
)
MODEL_ARGS_ERR = (
    "p_slip and max_steps describe a cliff layout; a FiniteMDP carries its own dynamics and step limit, so pass "
    "neither (got p_slip={p_slip!r}, max_steps={max_steps!r})."
)
MIXED_OUTCOME_ERR = (
    "state {state} is entered by successful and unsuccessful terminating transitions (rewards {rewards}); pass "
    "goal_states= to choose the goal states."
)


def _check_tensor(name: str, value: Any, dtype: torch.dtype, shape: tuple[int, ...] | None) -> None:
    if not isinstance(value, torch.Tensor) or value.dtype != dtype:
        got = value.dtype if isinstance(value, torch.Tensor) else type(value).__name__
        raise TypeError(FIELD_TYPE_ERR.format(field=name, dtype=dtype, got=got))
    if shape is not None and tuple(value.shape) != shape:
        raise ValueError(FIELD_SHAPE_ERR.format(field=name, shape=list(shape), got=list(value.shape)))


def _first(mask: torch.Tensor) -> tuple[int, ...]:
    return tuple(mask.nonzero()[0].tolist())


@dataclass(frozen=True, eq=False)
class FiniteMDP:
    """A finite episodic MDP whose return is success: reward 1 on entering a goal state, 0 otherwise.

    Goal and failure states are terminal (their rows of the table are never used); an episode that has taken
    ``max_steps`` actions without entering a terminal state is truncated, a failure.

    Attributes:
        next_states: int64 ``[S, A, K]``, the ``K`` possible next states of each state-action pair.
        probs: float64 ``[S, A, K]``, their probabilities (each ``[s, a]`` row sums to 1). Padding entries have
            probability 0 and point to the state itself.
        goal: bool ``[S]``, the success states.
        failure: bool ``[S]``, the terminal states that are not success (holes, cliffs).
        start: float64 ``[S]``, the start distribution (sums to 1, no mass on terminal states).
        max_steps: the step limit (>= 1).
        action_mask: bool ``[S, A]``, the allowed actions (every non-terminal state allows at least one).

    Raises:
        TypeError: a field of the wrong type or dtype.
        ValueError: a bad shape, a next state out of range, a negative probability, a row that does not sum to 1, a
            padding entry not pointing to its state, a state both goal and failure, a bad start distribution, a
            non-terminal state without an allowed action, or ``max_steps < 1``.

    Examples:
        >>> import torch
        >>> from torchrl_lp.mdp import FiniteMDP
        >>> mdp = FiniteMDP.from_cliff("S~G", p_slip=0.25, max_steps=5)  # no cliff below: a slip stays in place
        >>> mdp.n_states, mdp.n_actions, mdp.next_states.shape[-1]
        (3, 4, 2)
        >>> mdp.probs[1, 1].tolist(), mdp.next_states[1, 1].tolist()  # right from the slip cell
        ([0.75, 0.25], [2, 1])
    """

    TABLE_SHAPE_ERR = (
        "FiniteMDP.next_states must have shape [n_states, n_actions, n_outcomes] with all sizes >= 1, got {shape}."
    )
    NEXT_RANGE_ERR = (
        "FiniteMDP.next_states must be state indices in [0, {n_states}), got {next_state} at (state, action, outcome) "
        "{where}."
    )
    NEGATIVE_ERR = "FiniteMDP.probs must be >= 0, got {prob} at (state, action, outcome) {where}."
    ROW_SUM_ERR = (
        "FiniteMDP.probs must sum to 1 over the outcomes (atol {atol:g}): (state {state}, action {action}) sums to "
        "{total!r}."
    )
    PADDING_ERR = (
        "FiniteMDP: an outcome with probability 0 must point to its own state (padding), but (state, action, outcome) "
        "{where} points to state {next_state}."
    )
    GOAL_FAILURE_ERR = "FiniteMDP: states {states} are both goal and failure."
    START_ERR = "FiniteMDP.start must be >= 0 and sum to 1 (atol {atol:g}), got sum {total!r} and minimum {minimum!r}."
    START_TERMINAL_ERR = "FiniteMDP.start puts probability on terminal (goal or failure) states {states}."
    NO_ACTION_ERR = "FiniteMDP.action_mask allows no action in non-terminal states {states}."
    UNREACHABLE_ERR = "no goal state can be reached from the start distribution (goal states: {goal_states})."
    NO_GOAL_ERR = "the model has no goal state."
    NO_P_ERR = (
        "{env} has no transition table: FiniteMDP.from_gymnasium needs env.unwrapped.P (gymnasium's toy-text envs: "
        "FrozenLake, CliffWalking, Taxi)."
    )
    DISCRETE_ERR = (
        "FiniteMDP.from_gymnasium needs Discrete observation and action spaces, got {observation_space} and "
        "{action_space}."
    )
    NO_LIMIT_ERR = (
        "{env} has no step limit (env.spec.max_episode_steps is None): pass max_steps= (an episode is a failure after "
        "max_steps actions)."
    )
    NO_START_ERR = "{env} has no initial_state_distrib: pass start= (a state index or a distribution)."
    GYM_NO_SUCCESS_ERR = (
        "{env}: no goal can be reached: no transition reachable from the start ends the episode in success (terminated "
        "with a positive reward{or_termination}); pass goal_states= to choose the goal states."
    )

    next_states: torch.Tensor
    probs: torch.Tensor
    goal: torch.Tensor
    failure: torch.Tensor
    start: torch.Tensor
    max_steps: int
    action_mask: torch.Tensor

    def __post_init__(self) -> None:
        _check_tensor("next_states", self.next_states, torch.int64, None)
        if self.next_states.ndim != 3 or 0 in self.next_states.shape:
            raise ValueError(self.TABLE_SHAPE_ERR.format(shape=list(self.next_states.shape)))
        n_states, n_actions, _ = self.next_states.shape
        _check_tensor("probs", self.probs, torch.float64, tuple(self.next_states.shape))
        for name in ("goal", "failure"):
            _check_tensor(name, getattr(self, name), torch.bool, (n_states,))
        _check_tensor("start", self.start, torch.float64, (n_states,))
        _check_tensor("action_mask", self.action_mask, torch.bool, (n_states, n_actions))
        validate_max_steps(self.max_steps)

        out_of_range = (self.next_states < 0) | (self.next_states >= n_states)
        if out_of_range.any():
            where = _first(out_of_range)
            raise ValueError(
                self.NEXT_RANGE_ERR.format(n_states=n_states, next_state=self.next_states[where].item(), where=where)
            )
        if (self.probs < 0).any():
            where = _first(self.probs < 0)
            raise ValueError(self.NEGATIVE_ERR.format(prob=self.probs[where].item(), where=where))
        row_error = (self.probs.sum(-1) - 1.0).abs()
        if (row_error > _PROB_ATOL).any():
            state, action = _first(row_error > _PROB_ATOL)
            raise ValueError(
                self.ROW_SUM_ERR.format(
                    atol=_PROB_ATOL, state=state, action=action, total=self.probs[state, action].sum().item()
                )
            )
        own_state = torch.arange(n_states).view(-1, 1, 1)
        bad_padding = (self.probs == 0) & (self.next_states != own_state)
        if bad_padding.any():
            where = _first(bad_padding)
            raise ValueError(self.PADDING_ERR.format(where=where, next_state=self.next_states[where].item()))
        both = self.goal & self.failure
        if both.any():
            raise ValueError(self.GOAL_FAILURE_ERR.format(states=both.nonzero().flatten().tolist()))
        if (self.start < 0).any() or abs(self.start.sum().item() - 1.0) > _PROB_ATOL:
            raise ValueError(
                self.START_ERR.format(atol=_PROB_ATOL, total=self.start.sum().item(), minimum=self.start.min().item())
            )
        if (self.start[self.terminal] > 0).any():
            raise ValueError(
                self.START_TERMINAL_ERR.format(states=(self.terminal & (self.start > 0)).nonzero().flatten().tolist())
            )
        stuck = ~self.terminal & ~self.action_mask.any(-1)
        if stuck.any():
            raise ValueError(self.NO_ACTION_ERR.format(states=stuck.nonzero().flatten().tolist()))

    @property
    def n_states(self) -> int:
        return self.next_states.shape[0]

    @property
    def n_actions(self) -> int:
        return self.next_states.shape[1]

    @property
    def terminal(self) -> torch.Tensor:
        """Bool ``[S]``: goal or failure."""
        return self.goal | self.failure

    def backup(self, values: torch.Tensor) -> torch.Tensor:
        """The expected next value of every state-action pair,
        ``sum_k probs[s, a, k] * values[..., next_states[s, a, k]]``.

        Args:
            values: float ``[..., S]`` (leading dims are batch dims, e.g. one row per seed).

        Returns:
            ``[..., S, A]`` (disallowed actions included: mask them where it matters).
        """
        return (self.probs * values[..., self.next_states]).sum(-1)

    def reachable(self) -> torch.Tensor:
        """Bool ``[S]``: the states some sequence of allowed actions reaches from the start distribution (terminal
        states are entered but not left)."""
        possible = (self.probs > 0) & self.action_mask.unsqueeze(-1)
        reached = self.start > 0
        while True:
            expanding = reached & ~self.terminal
            targets = self.next_states[expanding.unsqueeze(-1).unsqueeze(-1) & possible]
            grown = reached.clone()
            grown[targets] = True
            if torch.equal(grown, reached):
                return reached
            reached = grown

    def check_goal_reachable(self) -> FiniteMDP:
        """Returns ``self``, raising ``ValueError`` unless some goal state can be reached from the start."""
        if not self.goal.any():
            raise ValueError(self.NO_GOAL_ERR)
        if not (self.reachable() & self.goal).any():
            raise ValueError(self.UNREACHABLE_ERR.format(goal_states=self.goal.nonzero().flatten().tolist()))
        return self

    # --- constructors ---------------------------------------------------------------------------------------------

    @classmethod
    def from_cliff(cls, layout: str | Sequence[str] | CliffLayout, *, p_slip: float, max_steps: int) -> FiniteMDP:
        """The slip cliff-walk of :mod:`torchrl_lp.mdp.cliff_layout` (the model its envs step with).

        States are the row-major cells (walls included, absorbing and unreachable); ``K = 2``: the chosen move and the
        slip "down" (merged into one outcome where they lead to the same cell). A goal that cannot be reached is
        allowed here (the cliff env accepts such layouts; every success rate is then 0).

        Args:
            layout: the ASCII map or a parsed :class:`~torchrl_lp.mdp.cliff_layout.CliffLayout`.

        Keyword Args:
            p_slip: the slip probability in [0, 1].
            max_steps: the step limit, >= 1.

        Examples:
            >>> from torchrl_lp.mdp import FiniteMDP
            >>> from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT
            >>> mdp = FiniteMDP.from_cliff(DEFAULT_LAYOUT, p_slip=0.1, max_steps=30)
            >>> mdp.n_states, int(mdp.goal.sum()), int(mdp.failure.sum()), mdp.start.argmax().item()
            (30, 1, 6, 18)
        """
        grid = parse_layout(layout)
        p_slip = validate_p_slip(p_slip)
        max_steps = validate_max_steps(max_steps)
        cells = torch.arange(grid.n_cells).unsqueeze(-1).expand(-1, grid.next_cell.shape[-1])
        slip_cell = grid.slip_cell.unsqueeze(-1).expand_as(grid.next_cell)
        slip_prob = (grid.slip_mask.to(torch.float64) * p_slip).unsqueeze(-1).expand(grid.next_cell.shape)
        # One outcome where the slip leads where the move does (keeps each value a single product, as in the dense
        # model).
        separate = (slip_cell != grid.next_cell) & (slip_prob > 0)
        move_prob = torch.where(separate, 1.0 - slip_prob, torch.ones_like(slip_prob))
        second_prob = torch.where(separate, slip_prob, torch.zeros_like(slip_prob))
        move_cell = torch.where(move_prob > 0, grid.next_cell, cells)
        second_cell = torch.where(second_prob > 0, slip_cell, cells)
        start = torch.zeros(grid.n_cells, dtype=torch.float64)
        start[grid.start_cell] = 1.0
        return cls(
            next_states=torch.stack([move_cell, second_cell], dim=-1),
            probs=torch.stack([move_prob, second_prob], dim=-1),
            goal=grid.goal_mask.clone(),
            failure=grid.cliff_mask.clone(),
            start=start,
            max_steps=max_steps,
            action_mask=torch.ones(grid.n_cells, grid.next_cell.shape[-1], dtype=torch.bool),
        )

    @classmethod
    def from_table(
        cls,
        transitions: torch.Tensor
        | tuple[torch.Tensor, torch.Tensor]
        | Mapping[int, Mapping[int, Sequence[Sequence[Any]]]],
        *,
        goal: torch.Tensor | Sequence[int],
        start: int | torch.Tensor,
        max_steps: int,
        failure: torch.Tensor | Sequence[int] | None = None,
        action_mask: torch.Tensor | None = None,
    ) -> FiniteMDP:
        """A model from your own transition table; raises unless a goal can be reached from the start.

        Args:
            transitions: a dense float ``[S, A, S]`` tensor ``P[s, a, s']``; a sparse pair ``(next_states, probs)`` of
                ``[S, A, K]`` tensors (zero-probability entries are repointed to their state); or gymnasium's form, a
                mapping (or list) ``state -> action -> [(prob, next_state, ...), ...]`` (extra tuple fields are
                ignored).

        Keyword Args:
            goal: the success states (a bool ``[S]`` mask or a sequence of indices).
            start: the start state, or a float ``[S]`` start distribution.
            max_steps: the step limit, >= 1.
            failure: the terminal non-success states (default none).
            action_mask: bool ``[S, A]`` allowed actions (default all).

        Examples:
            >>> import torch
            >>> from torchrl_lp.mdp import FiniteMDP
            >>> table = {0: {0: [(1.0, 1)], 1: [(0.5, 2), (0.5, 0)]}, 1: {0: [(1.0, 1)], 1: [(1.0, 1)]},
            ...          2: {0: [(1.0, 2)], 1: [(1.0, 2)]}}
            >>> mdp = FiniteMDP.from_table(table, goal=[2], failure=[1], start=0, max_steps=3)
            >>> mdp.next_states[0].tolist(), mdp.probs[0].tolist()  # padded to K = 2 with the state itself
            ([[1, 0], [2, 0]], [[1.0, 0.0], [0.5, 0.5]])
        """
        next_states, probs = _sparse_table(transitions)
        n_states, n_actions, _ = next_states.shape
        return cls(
            next_states=next_states,
            probs=probs,
            goal=_state_mask("goal", goal, n_states),
            failure=_state_mask("failure", [] if failure is None else failure, n_states),
            start=_start_distribution(start, n_states),
            max_steps=max_steps,
            action_mask=torch.ones(n_states, n_actions, dtype=torch.bool) if action_mask is None else action_mask,
        ).check_goal_reachable()

    @classmethod
    def from_gymnasium(
        cls,
        env: Any,
        *,
        max_steps: int | None = None,
        goal_states: Sequence[int] | None = None,
        start: int | torch.Tensor | None = None,
    ) -> FiniteMDP:
        """The model of a gymnasium env that exposes its transition table ``env.unwrapped.P`` (toy-text envs).

        Success is a terminating transition with a positive reward (FrozenLake's goal, reward 1, not its holes, 0;
        Taxi's delivery, +20), or any termination for the envs of ``TERMINATION_IS_SUCCESS`` (CliffWalking, which
        ends only at its goal, with the step reward -1; its cliff sends back to the start). The states such
        transitions enter become goal states, the other terminating transitions' states failure states. Only the
        states reachable from the start are read from ``P``; the others (and every terminal state) are kept, so indices
        stay the env's observations, as absorbing states. The model is the table only: dynamics that ``step`` adds
        beyond ``P`` (Taxi's ``fickle_passenger``) are not in it.

        Args:
            env: a gymnasium env (wrapped or not) with Discrete spaces and ``unwrapped.P``.

        Keyword Args:
            max_steps: the step limit; default the env's ``spec.max_episode_steps`` (its ``TimeLimit``).
            goal_states: the success states, overriding the rule above (entering one ends the episode).
            start: the start state or distribution; default ``unwrapped.initial_state_distrib``.

        Raises:
            ValueError: no ``P``, non-Discrete spaces, no step limit, no start distribution, a state entered both by
                terminating and non-terminating transitions (or by successful and unsuccessful ones), a goal that
                cannot be reached, or any bad table entry.

        Examples:
            >>> import gymnasium as gym
            >>> from torchrl_lp.mdp import FiniteMDP
            >>> mdp = FiniteMDP.from_gymnasium(gym.make("FrozenLake-v1", is_slippery=False))
            >>> (mdp.n_states, mdp.max_steps, mdp.goal.nonzero().flatten().tolist(),
            ...  mdp.failure.nonzero().flatten().tolist())
            (16, 100, [15], [5, 7, 11, 12])
        """
        unwrapped = env.unwrapped
        name = type(unwrapped).__name__
        table = getattr(unwrapped, "P", None)
        if table is None:
            raise ValueError(cls.NO_P_ERR.format(env=name))
        observation_space, action_space = unwrapped.observation_space, unwrapped.action_space
        if not (hasattr(observation_space, "n") and hasattr(action_space, "n")):
            raise ValueError(cls.DISCRETE_ERR.format(observation_space=observation_space, action_space=action_space))
        n_states, n_actions = int(observation_space.n), int(action_space.n)
        if max_steps is None:
            max_steps = getattr(getattr(env, "spec", None), "max_episode_steps", None)
            if max_steps is None:
                raise ValueError(cls.NO_LIMIT_ERR.format(env=name))
        if start is None:
            if not hasattr(unwrapped, "initial_state_distrib"):
                raise ValueError(cls.NO_START_ERR.format(env=name))
            start = torch.as_tensor(unwrapped.initial_state_distrib, dtype=torch.float64)
        start = _start_distribution(start, n_states)
        goal_override = None if goal_states is None else _state_mask("goal_states", goal_states, n_states)
        goal, failure, live = _classify_gymnasium(
            table, start, n_actions, goal_override, termination_is_success=name in TERMINATION_IS_SUCCESS
        )
        if not goal.any():
            raise ValueError(
                cls.GYM_NO_SUCCESS_ERR.format(
                    env=name, or_termination=", or any termination" if name in TERMINATION_IS_SUCCESS else ""
                )
            )
        rows = {s: (table[s] if live[s] else {a: [(1.0, s)] for a in range(n_actions)}) for s in range(n_states)}
        return cls.from_table(rows, goal=goal, failure=failure, start=start, max_steps=max_steps)


def _classify_gymnasium(
    table: Mapping,
    start: torch.Tensor,
    n_actions: int,
    goal_override: torch.Tensor | None,
    termination_is_success: bool,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Goal, failure and live (non-terminal, reachable) masks of a gymnasium ``P``, by a search from the start that
    stops at terminating transitions."""
    n_states = start.numel()
    ends: dict[int, tuple[int, int, float]] = {}  # state entered by a terminating transition -> (from, action, reward)
    continues: dict[int, tuple[int, int]] = {}  # state entered by a non-terminating one -> (from, action)
    rewards: dict[int, set[float]] = {}
    frontier = [s for s in start.nonzero().flatten().tolist()]
    live = torch.zeros(n_states, dtype=torch.bool)
    live[frontier] = True
    while frontier:
        state = frontier.pop()
        for action in range(n_actions):
            for prob, next_state, reward, terminated, *_ in table[state][action]:
                next_state = int(next_state)
                if prob <= 0:
                    continue
                if terminated or (goal_override is not None and goal_override[next_state]):
                    ends.setdefault(next_state, (state, action, float(reward)))
                    rewards.setdefault(next_state, set()).add(float(reward))
                    continue
                continues.setdefault(next_state, (state, action))
                if not live[next_state]:
                    live[next_state] = True
                    frontier.append(next_state)
    for state in ends:
        if state in continues or live[state]:
            source = continues.get(state, ends[state][:2])
            raise ValueError(MIXED_ENTRY_ERR.format(state=state, source=source[0], action=source[1]))
    terminal = torch.zeros(n_states, dtype=torch.bool)
    terminal[list(ends)] = True
    if goal_override is not None:
        return goal_override.clone(), terminal & ~goal_override, live
    goal = torch.zeros(n_states, dtype=torch.bool)
    for state, entered_with in rewards.items():
        successes = {termination_is_success or reward > 0 for reward in entered_with}
        if len(successes) > 1:
            raise ValueError(MIXED_OUTCOME_ERR.format(state=state, rewards=sorted(entered_with)))
        goal[state] = successes.pop()
    return goal, terminal & ~goal, live


def _sparse_table(transitions: Any) -> tuple[torch.Tensor, torch.Tensor]:
    """``(next_states, probs)`` ``[S, A, K]`` from a dense ``[S, A, S]`` tensor, a sparse pair or a gymnasium-style
    mapping."""
    if (
        isinstance(transitions, tuple)
        and len(transitions) == 2
        and all(isinstance(t, torch.Tensor) for t in transitions)
    ):
        next_states, probs = transitions
        if (
            next_states.dtype != torch.int64
            or not probs.is_floating_point()
            or next_states.shape != probs.shape
            or next_states.ndim != 3
        ):
            raise ValueError(
                TRANSITIONS_ERR.format(
                    got=f"a pair of {next_states.dtype} {list(next_states.shape)} and {probs.dtype} "
                    f"{list(probs.shape)} tensors"
                )
            )
        probs = probs.to(torch.float64)
    elif isinstance(transitions, torch.Tensor):
        if not transitions.is_floating_point() or transitions.ndim != 3 or transitions.shape[0] != transitions.shape[2]:
            raise ValueError(
                TRANSITIONS_ERR.format(got=f"a {transitions.dtype} tensor of shape {list(transitions.shape)}")
            )
        dense = transitions.to(torch.float64)
        n_outcomes = max(int((dense > 0).sum(-1).max()), 1)
        probs, next_states = dense.topk(n_outcomes, dim=-1)
    elif isinstance(transitions, (Mapping, Sequence)) and not isinstance(transitions, str):
        n_states = len(transitions)
        rows = [transitions[s] for s in range(n_states)] if n_states else []
        if not rows:
            raise ValueError(TRANSITIONS_ERR.format(got="an empty table"))
        n_actions = len(rows[0])
        for state, row in enumerate(rows):
            if not isinstance(row, (Mapping, Sequence)) or sorted(
                row.keys() if isinstance(row, Mapping) else range(len(row))
            ) != list(range(n_actions)):
                raise ValueError(
                    TABLE_KEYS_ERR.format(
                        last_state=n_states - 1, last_action=n_actions - 1, state=state, actions=list(row)
                    )
                )
        outcomes = [[list(rows[s][a]) for a in range(n_actions)] for s in range(n_states)]
        for state, row in enumerate(outcomes):
            for action, entries in enumerate(row):
                if not entries or not all(isinstance(e, Sequence) and len(e) >= 2 for e in entries):
                    raise ValueError(TABLE_ROW_ERR.format(state=state, action=action, entries=entries))
        n_outcomes = max(len(entries) for row in outcomes for entries in row)
        probs = torch.zeros(n_states, n_actions, n_outcomes, dtype=torch.float64)
        next_states = torch.arange(n_states).view(-1, 1, 1).repeat(1, n_actions, n_outcomes)
        for state, row in enumerate(outcomes):
            for action, entries in enumerate(row):
                for k, entry in enumerate(entries):
                    probs[state, action, k] = float(entry[0])
                    next_states[state, action, k] = int(entry[1])
    else:
        raise ValueError(TRANSITIONS_ERR.format(got=type(transitions).__name__))
    own_state = torch.arange(next_states.shape[0]).view(-1, 1, 1).expand_as(next_states)
    return torch.where(probs == 0, own_state, next_states), probs


def _state_mask(name: str, states: Any, n_states: int) -> torch.Tensor:
    if isinstance(states, torch.Tensor) and states.dtype == torch.bool:
        if tuple(states.shape) != (n_states,):
            raise ValueError(STATES_ERR.format(name=name, n_states=n_states, states=states))
        return states.clone()
    indices = torch.as_tensor(list(states), dtype=torch.long) if not isinstance(states, torch.Tensor) else states
    if indices.is_floating_point() or indices.ndim != 1 or (indices < 0).any() or (indices >= n_states).any():
        raise ValueError(STATES_ERR.format(name=name, n_states=n_states, states=states))
    mask = torch.zeros(n_states, dtype=torch.bool)
    mask[indices.long()] = True
    return mask


def _start_distribution(start: Any, n_states: int) -> torch.Tensor:
    if isinstance(start, int) and not isinstance(start, bool):
        if not 0 <= start < n_states:
            raise ValueError(START_ARG_ERR.format(n_states=n_states, start=start))
        distribution = torch.zeros(n_states, dtype=torch.float64)
        distribution[start] = 1.0
        return distribution
    if isinstance(start, torch.Tensor) and start.is_floating_point() and tuple(start.shape) == (n_states,):
        return start.to(torch.float64)
    raise ValueError(START_ARG_ERR.format(n_states=n_states, start=start))


ModelLike = FiniteMDP | str | Sequence[str] | CliffLayout

# The step limit of a cliff model built for an analysis that does not depend on it (discounted values, chains).
_ANY_STEP_LIMIT = 1


def as_finite_mdp(
    model: ModelLike, *, p_slip: float | None = None, max_steps: int | None = None, horizon_free: bool = False
) -> FiniteMDP:
    """The model an analysis runs on: a :class:`FiniteMDP` as is, or the slip cliff of a layout.

    Args:
        model: a :class:`FiniteMDP`, or a cliff layout (ASCII map or :class:`~torchrl_lp.mdp.cliff_layout.CliffLayout`).

    Keyword Args:
        p_slip: the cliff's slip probability (layouts only).
        max_steps: the cliff's step limit (layouts only; ignored where ``horizon_free``).
        horizon_free: the caller's analysis does not depend on the step limit.

    Raises:
        ValueError: ``p_slip``/``max_steps`` given with a :class:`FiniteMDP`, or a bad layout, ``p_slip`` or
            ``max_steps``.

    Examples:
        >>> from torchrl_lp.mdp import as_finite_mdp
        >>> as_finite_mdp("S~G", p_slip=0.1, max_steps=4).max_steps
        4
    """
    if isinstance(model, FiniteMDP):
        if p_slip is not None or max_steps is not None:
            raise ValueError(MODEL_ARGS_ERR.format(p_slip=p_slip, max_steps=max_steps))
        return model
    return FiniteMDP.from_cliff(model, p_slip=p_slip, max_steps=_ANY_STEP_LIMIT if horizon_free else max_steps)
