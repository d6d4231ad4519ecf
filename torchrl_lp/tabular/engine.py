"""Seed-batched, exact tabular value learning on any finite MDP: QL and MC, with or without the Loop Penalty.

One tensor program trains many seeds at once: float64 tables ``[seeds, T_q, S, A]`` (``T_q = max_steps`` for a
time-aware table indexed by the step, 1 otherwise), each seed acting in its own episodes sampled from the model's
``next_states`` / ``probs``. Every random number is a hash of ``(seed, phase, episode, step, stream)``
(:func:`~torchrl_lp.tabular.streams.uniforms`), so a seed gives bit for bit the same run alone or in any batch. Slots
whose episode has ended stop: their steps are neither counted nor learnt from.

The rules (``update``, :data:`~torchrl_lp.objectives.functional.TABULAR_UPDATE_RULES`) and the targets are those of
:mod:`torchrl_lp.objectives.functional`, the pure core the recipe path's ``ValueLearner`` calls too:

- ``sequential``: Algorithm 1 taken literally: at the end of each episode, one step per transition, in time order,
  ``Q(s_t, a_t) += lr * (y_t - Q(s_t, a_t))``, where a QL target reads the table as the episode's earlier steps left it.
- ``episode_mean``: the targets of an episode are computed from the table before it, and each (state, action) pair
  (with the step, for a time-aware table) moves once by its mean error over the episode.

Targets: QL ``y_t = r_t`` on a terminal transition, else ``(r_t + gamma * max_a Q(s_{t+1}, a)) * phi_t`` (a truncated
transition bootstraps, as in TorchRL; a time-aware table has no value after the last step); MC
``y_t = G_t * phi_t``, truncated episodes counting as failures. ``phi`` is the loop mask of
:func:`torchrl_lp.transforms.functional.loop_mask` on the state index (1 without the Loop Penalty).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import torch
from torchrl.objectives.value.functional import td0_return_estimate

from torchrl_lp.analysis.oracle import TIE_TOLERANCE, TieRobustSuccess, evaluate_policies, tie_robust_success
from torchrl_lp.objectives.functional import (
    LOOP_MASK_ACTIONS,
    TABULAR_UPDATE_RULES,
    loop_penalised_return,
    loop_penalised_td0_target,
    mean_error_step,
    update_steps,
)
from torchrl_lp.objectives.value import monte_carlo_returns
from torchrl_lp.tabular.streams import uniforms
from torchrl_lp.transforms.functional import loop_mask
from torchrl_lp.transforms.shaping import revisited_steps

__all__ = [
    "EpisodeBatch",
    "FAMILIES",
    "LOOP_MASK_ACTIONS",
    "SampledEvaluation",
    "TabularConfig",
    "TrainResult",
    "UPDATE_RULES",
    "evaluate_sampled",
    "exact_greedy_success",
    "greedy_tables",
    "loop_masks",
    "sample_episodes",
    "shaped_rewards",
    "tie_robust_greedy_success",
    "tables_by_step",
    "time_indexed_tables",
    "train_seeds",
    "train_slots",
    "update_tables",
]

FAMILIES = ("ql", "mc")
UPDATE_RULES = TABULAR_UPDATE_RULES

# Random streams: one uniform per (seed, phase, episode, step, stream).
TRAIN, EVALUATION = 0, 1
START, TIE, EXPLORE, RANDOM_ACTION, TRANSITION = range(5)
N_STREAMS = 5

SEEDS_ERR = "seeds must be a non-empty 1-d tensor of distinct non-negative integers, got {seeds!r}."
#: What one batch of slots must share (the shape of the program); the rest may differ slot by slot.
STRUCTURAL_FIELDS = ("family", "update", "time_aware", "episodes", "envs_per_update")
TABLE_SHAPE_ERR = "q must have shape [seeds, T_q, S, A] = [{n}, {t} or 1, {s}, {a}], got {shape}."


@dataclass(frozen=True)
class TabularConfig:
    """One row of the study: the learner, its target and its exploration.

    Attributes:
        family: ``ql`` (TD(0) targets, Eq. 10) or ``mc`` (returns-to-go, Eq. 9).
        loop_penalty: multiply targets by the loop mask phi.
        loop_mask_actions: ``all`` (the paper's mask) or ``greedy`` (only loops made of greedy actions).
        update: ``sequential`` (Algorithm 1) or ``episode_mean`` (each pair once per episode by its mean error).
        gamma: discount in (0, 1].
        lr: the table's step size.
        epsilon: exploration probability.
        epsilon_decay_episodes: if > 0, epsilon falls linearly to 0 over this many training episodes.
        time_aware: index the table by the step (a finite-horizon value; Pardo et al. 2018).
        living_penalty: a cost subtracted from the reward of every step.
        revisit_penalty: a cost subtracted from the reward of a transition into a state already visited in its
            episode (the episodic count penalty, on the loop mask's state key; the last transition is never charged).
        episodes: training episodes per seed.
        envs_per_update: episodes collected per seed with one table before they are learnt from, in turn (1: Algorithm
            1's online loop; 8: the recipe path's default ``train.num_envs``).

    Examples:
        >>> TabularConfig(family="ql", loop_penalty=True).update
        'sequential'
    """

    family: str
    loop_penalty: bool = False
    loop_mask_actions: str = "all"
    update: str = "sequential"
    gamma: float = 1.0
    lr: float = 0.1
    epsilon: float = 0.3
    epsilon_decay_episodes: int = 0
    time_aware: bool = False
    living_penalty: float = 0.0
    revisit_penalty: float = 0.0
    episodes: int = 1000
    envs_per_update: int = 1

    CHOICE_ERR = "TabularConfig.{name} must be one of {choices}, got {value!r}."
    RANGE_ERR = "TabularConfig.{name} must be {rule}, got {value!r}."

    def __post_init__(self) -> None:
        for name, choices in (("family", FAMILIES), ("update", UPDATE_RULES), ("loop_mask_actions", LOOP_MASK_ACTIONS)):
            if getattr(self, name) not in choices:
                raise ValueError(self.CHOICE_ERR.format(name=name, choices=list(choices), value=getattr(self, name)))
        checks = [
            ("gamma", self.gamma, lambda v: 0.0 < v <= 1.0, "in (0, 1]"),
            ("lr", self.lr, lambda v: v > 0.0, "> 0"),
            ("epsilon", self.epsilon, lambda v: 0.0 <= v <= 1.0, "in [0, 1]"),
            ("living_penalty", self.living_penalty, lambda v: v >= 0.0, ">= 0"),
            ("revisit_penalty", self.revisit_penalty, lambda v: v >= 0.0, ">= 0"),
            (
                "epsilon_decay_episodes",
                self.epsilon_decay_episodes,
                lambda v: isinstance(v, int) and v >= 0,
                "an integer >= 0",
            ),
            ("episodes", self.episodes, lambda v: isinstance(v, int) and v >= 1, "an integer >= 1"),
            ("envs_per_update", self.envs_per_update, lambda v: isinstance(v, int) and v >= 1, "an integer >= 1"),
        ]
        for name, value, ok, rule in checks:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not ok(value):
                raise ValueError(self.RANGE_ERR.format(name=name, rule=rule, value=value))

    def epsilon_at(self, episode: int) -> float:
        """Epsilon of training episode ``episode`` (0-based): constant, or falling linearly to 0 (the recipe path's
        schedule: the scale after the episodes learnt from so far)."""
        if self.epsilon_decay_episodes == 0:
            return float(self.epsilon)
        return float(self.epsilon) * max(0.0, 1.0 - episode / self.epsilon_decay_episodes)


@dataclass
class EpisodeBatch:
    """``E`` episodes of each of ``N`` seeds, padded to the longest: tensors ``[N, E, T]`` (``T`` steps run).

    Attributes:
        states, actions, next_states: int64 ``s_t``, ``a_t``, ``s_{t+1}``.
        success: bool, the step entered a goal state (reward 1).
        terminated: bool, the step entered a goal or failure state.
        valid: bool, the step was taken (False on padding after the episode's end).
        greedy: bool, ``a_t`` was the greedy choice (not an exploratory draw).
        max_steps: the model's horizon (a step ``t = max_steps - 1`` that does not terminate is truncated).
    """

    states: torch.Tensor
    actions: torch.Tensor
    next_states: torch.Tensor
    success: torch.Tensor
    terminated: torch.Tensor
    valid: torch.Tensor
    greedy: torch.Tensor
    max_steps: int

    @property
    def ends(self) -> torch.Tensor:
        """True on each episode's last step and on every padding step (each padding step is an episode of its own)."""
        next_valid = torch.zeros_like(self.valid)
        next_valid[..., :-1] = self.valid[..., 1:]
        return ~(self.valid & next_valid)


@dataclass
class TrainResult:
    """What :func:`train_seeds` returns.

    Attributes:
        seeds: int64 ``[N]``.
        q: float64 ``[N, T_q, S, A]``, the learned tables.
        policy: int64 ``[N, T_q, S]``, their greedy actions (lowest index among ties).
        frames: int64 ``[N]``, training steps taken (= transitions learnt from).
        train_successes: int64 ``[N]``, successful training episodes.
        loop_rate: float64 ``[N]``, the fraction of training steps strictly inside a loop (full mask, whatever the
            variant learns with).
        curve: ``(episodes, float64 [N] exact greedy success)`` every ``curve_every`` episodes.
    """

    seeds: torch.Tensor
    q: torch.Tensor
    policy: torch.Tensor
    frames: torch.Tensor
    train_successes: torch.Tensor
    loop_rate: torch.Tensor
    curve: list[tuple[int, torch.Tensor]] = field(default_factory=list)


@dataclass
class SampledEvaluation:
    """Greedy episodes sampled per seed: ``successes`` and ``total_length`` int64 ``[N]`` over ``episodes`` each."""

    episodes: int
    successes: torch.Tensor
    total_length: torch.Tensor


def _check_seeds(seeds, *, distinct: bool = True) -> torch.Tensor:
    seeds = torch.as_tensor(seeds)
    if (
        seeds.ndim != 1
        or seeds.numel() == 0
        or seeds.dtype.is_floating_point
        or (seeds < 0).any()
        or (distinct and seeds.unique().numel() != seeds.numel())
    ):
        raise ValueError(SEEDS_ERR.format(seeds=seeds))
    return seeds.to(torch.int64)


@dataclass
class _Slots:
    """The per-slot settings of a batch as ``[N]`` tensors (float64 unless noted), from one config per slot."""

    configs: list[TabularConfig]
    gamma: torch.Tensor
    lr: torch.Tensor
    loop_penalty: torch.Tensor  # bool
    greedy_loops: torch.Tensor  # bool
    living_penalty: torch.Tensor
    revisit_penalty: torch.Tensor

    SLOTS_ERR = "train_slots needs one config per seed: {configs} configs for {seeds} seeds."
    MIXED_ERR = "configs trained in one batch must share {fields}; {name} differs: {values}."

    @classmethod
    def of(cls, configs: TabularConfig | Sequence[TabularConfig], n: int) -> _Slots:
        configs = [configs] * n if isinstance(configs, TabularConfig) else list(configs)
        if len(configs) != n:
            raise ValueError(cls.SLOTS_ERR.format(configs=len(configs), seeds=n))
        fields = STRUCTURAL_FIELDS + (("gamma",) if configs[0].family == "mc" else ())  # MC returns take one gamma
        for name in fields:
            values = sorted({getattr(c, name) for c in configs}, key=str)
            if len(values) > 1:
                raise ValueError(cls.MIXED_ERR.format(fields=list(fields), name=name, values=values))

        def column(name: str, dtype=torch.float64) -> torch.Tensor:
            return torch.tensor([getattr(c, name) for c in configs], dtype=dtype)

        return cls(
            configs=configs,
            gamma=column("gamma"),
            lr=column("lr"),
            loop_penalty=column("loop_penalty", torch.bool),
            greedy_loops=torch.tensor([c.loop_mask_actions == "greedy" for c in configs]),
            living_penalty=column("living_penalty"),
            revisit_penalty=column("revisit_penalty"),
        )

    @property
    def first(self) -> TabularConfig:
        return self.configs[0]

    def epsilon_at(self, episode: int) -> torch.Tensor:
        return torch.tensor([c.epsilon_at(episode) for c in self.configs], dtype=torch.float64)


def _pick(allowed: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """For each row of the bool ``allowed [..., A]``, the True entry of rank ``floor(u * count)``: uniform among
    them."""
    rank = (u * allowed.sum(-1)).floor().to(torch.int64)
    order = allowed.to(torch.int64).cumsum(-1) - 1
    return (allowed & (order == rank.unsqueeze(-1))).to(torch.uint8).argmax(-1)


def _categorical(probs: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Inverse-CDF samples of the distributions ``probs [..., K]``, never landing on a zero-probability entry."""
    last = (probs > 0).to(torch.uint8).cumsum(-1).argmax(-1)  # the last entry with positive probability
    index = (probs.cumsum(-1) <= u.unsqueeze(-1)).sum(-1)
    return torch.minimum(index, last)


def _start_states(mdp, u: torch.Tensor) -> torch.Tensor:
    return _categorical(mdp.start.expand(*u.shape, -1), u)


def _transition(mdp, states: torch.Tensor, actions: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    slot = _categorical(mdp.probs[states, actions], u)
    return mdp.next_states[states, actions].gather(-1, slot.unsqueeze(-1)).squeeze(-1)


def _masked_values(mdp, q_rows: torch.Tensor, states: torch.Tensor) -> torch.Tensor:
    return q_rows.masked_fill(~mdp.action_mask[states], -math.inf)


def greedy_tables(mdp, q: torch.Tensor) -> torch.Tensor:
    """The greedy policy ``[N, T_q, S]`` of tables ``[N, T_q, S, A]``: the lowest allowed action among the maxima.

    Examples:
        >>> import torch
        >>> from torchrl_lp.mdp.finite_mdp import FiniteMDP
        >>> mdp = FiniteMDP.from_cliff("S.G", p_slip=0.0, max_steps=4)
        >>> q = torch.zeros(1, 1, 3, 4, dtype=torch.float64)
        >>> q[0, 0, 1, 1] = q[0, 0, 1, 3] = 0.5
        >>> greedy_tables(mdp, q).tolist()  # state 1: right and left tie, the lower index wins
        [[[0, 1, 0]]]
    """
    return q.masked_fill(~mdp.action_mask, -math.inf).argmax(-1)  # argmax returns the first maximum


def _q_rows(q: torch.Tensor, time_index: int, states: torch.Tensor) -> torch.Tensor:
    seeds = torch.arange(q.shape[0]).view(-1, *([1] * (states.ndim - 1)))
    return q[seeds, time_index, states]


def sample_episodes(
    mdp, q: torch.Tensor, seeds: torch.Tensor, *, first_episode: int, num_episodes: int, epsilon: float | torch.Tensor
) -> EpisodeBatch:
    """``num_episodes`` epsilon-greedy episodes per seed, numbered from ``first_episode``, acting on tables ``q``
    (``epsilon``: one value, or one per slot ``[N]``).

    Ties between greedy actions are broken uniformly at random; an explored action is uniform over the allowed ones.
    A time-aware table (``q.shape[1] == max_steps``) acts with row ``t`` at step ``t``.
    """
    n, horizon = seeds.numel(), mdp.max_steps
    time_aware = q.shape[1] > 1
    counters = (
        seeds.view(-1, 1, 1, 1),
        TRAIN,
        (first_episode + torch.arange(num_episodes)).view(1, -1, 1, 1),
        torch.arange(horizon + 1).view(1, 1, -1, 1),
        torch.arange(N_STREAMS).view(1, 1, 1, -1),
    )
    u = uniforms(*counters)  # [N, E, max_steps + 1, streams]
    shape = (n, num_episodes, horizon)
    record = {name: torch.zeros(shape, dtype=torch.int64) for name in ("states", "actions", "next_states")}
    flags = {name: torch.zeros(shape, dtype=torch.bool) for name in ("success", "terminated", "valid", "greedy")}
    epsilon = torch.as_tensor(epsilon, dtype=torch.float64).reshape(-1, 1)
    state = _start_states(mdp, u[:, :, 0, START])
    active = torch.ones(n, num_episodes, dtype=torch.bool)
    steps = 0
    for t in range(horizon):
        if not active.any():
            break
        values = _masked_values(mdp, _q_rows(q, t if time_aware else 0, state), state)
        ties = values == values.max(-1, keepdim=True).values
        greedy_action = _pick(ties, u[:, :, t, TIE])
        random_action = _pick(mdp.action_mask[state], u[:, :, t, RANDOM_ACTION])
        explore = u[:, :, t, EXPLORE] < epsilon
        action = torch.where(explore, random_action, greedy_action)
        next_state = _transition(mdp, state, action, u[:, :, t, TRANSITION])
        success = mdp.goal[next_state]
        terminated = success | mdp.failure[next_state]
        record["states"][:, :, t], record["actions"][:, :, t], record["next_states"][:, :, t] = (
            state,
            action,
            next_state,
        )
        flags["success"][:, :, t] = success & active
        flags["terminated"][:, :, t] = terminated & active
        flags["valid"][:, :, t] = active
        flags["greedy"][:, :, t] = ~explore & active
        state = torch.where(active, next_state, state)
        active = active & ~terminated
        steps = t + 1
    fields = {name: tensor[:, :, :steps] for name, tensor in {**record, **flags}.items()}
    return EpisodeBatch(**fields, max_steps=horizon)


def loop_masks(batch: EpisodeBatch, *, actions: str = "all") -> torch.Tensor:
    """The loop mask phi ``[N, E, T]`` of every step, on the state index, from the project's functional core.

    ``actions="greedy"`` cuts each episode after every exploratory action before masking, so only a loop whose every
    action was greedy zeroes the targets inside it.
    """
    if actions not in LOOP_MASK_ACTIONS:
        raise ValueError(
            TabularConfig.CHOICE_ERR.format(name="loop_mask_actions", choices=list(LOOP_MASK_ACTIONS), value=actions)
        )
    ends = batch.ends if actions == "all" else batch.ends | ~batch.greedy
    return loop_mask(batch.states, ends)


def shaped_rewards(
    batch: EpisodeBatch, *, living_penalty: float | torch.Tensor = 0.0, revisit_penalty: float | torch.Tensor = 0.0
) -> torch.Tensor:
    """Rewards ``[N, E, T]`` (float64): 1 on entering a goal, minus the living penalty on every step, minus the revisit
    penalty on every transition whose next step's state already occurred in the episode (the recipe path's
    :class:`~torchrl_lp.transforms.RevisitPenalty`); 0 on padding. Each penalty is one value or one per slot ``[N]``."""
    living_penalty = torch.as_tensor(living_penalty, dtype=torch.float64).reshape(-1, 1, 1)
    revisit_penalty = torch.as_tensor(revisit_penalty, dtype=torch.float64).reshape(-1, 1, 1)
    reward = batch.success.to(torch.float64) - living_penalty * batch.valid
    if bool((revisit_penalty > 0).any()):
        revisits = revisited_steps(batch.states, batch.ends)
        charged = torch.zeros_like(revisits)
        charged[..., :-1] = revisits[..., 1:] & batch.valid[..., 1:]  # an episode's first step is never a revisit
        reward = reward - revisit_penalty * charged
    return torch.where(batch.valid, reward, 0.0)


def _ql_targets(mdp, q, gamma: torch.Tensor, batch: EpisodeBatch, reward, phi, steps: slice) -> torch.Tensor:
    """QL targets ``[N, L]`` of episode 0's time ``steps`` of ``batch``, bootstrapping from the tables ``q``."""
    next_state = batch.next_states[:, 0, steps]
    time_aware = q.shape[1] > 1
    step_index = torch.arange(batch.states.shape[-1])[steps]
    terminated = batch.terminated[:, 0, steps]
    bootstraps = batch.valid[:, 0, steps] & ~terminated
    if time_aware:  # no value is left after the last step
        bootstraps = bootstraps & (step_index + 1 < mdp.max_steps)
        next_time = (step_index + 1).clamp(max=mdp.max_steps - 1)
    else:
        next_time = torch.zeros_like(step_index)
    seeds = torch.arange(q.shape[0]).view(-1, 1)
    next_values = _masked_values(mdp, q[seeds, next_time, next_state], next_state).max(-1).values
    # A state without allowed actions has value -inf, and TorchRL's TD(0) multiplies by "not terminated" (nan for 0).
    next_values = torch.where(bootstraps, next_values, 0.0)
    td0 = td0_return_estimate(gamma.view(-1, 1), next_values, reward[:, 0, steps], terminated=~bootstraps)
    return loop_penalised_td0_target(td0, phi[:, 0, steps], terminated=terminated)


def _mc_targets(gamma: float, batch: EpisodeBatch, reward, phi) -> torch.Tensor:
    rows = reward.reshape(-1, reward.shape[-1], 1)
    returns = monte_carlo_returns(rows, batch.ends.reshape(rows.shape), gamma=gamma).reshape(reward.shape)
    return loop_penalised_return(returns, phi)


def update_tables(
    mdp,
    q: torch.Tensor,
    configs: TabularConfig | Sequence[TabularConfig],
    batch: EpisodeBatch,
    reward: torch.Tensor,
    phi: torch.Tensor,
) -> None:
    """Learns in place from ``batch``'s episodes, episode ``e = 0, 1, ...`` in turn, by the update rule of ``configs``
    (one config, or one per slot sharing :data:`STRUCTURAL_FIELDS`); ``phi`` is used by the slots with the Loop Penalty.

    The rule's steps (:func:`~torchrl_lp.objectives.functional.update_steps`) and each step's arithmetic
    (:func:`~torchrl_lp.objectives.functional.mean_error_step`) are the pure core's, as are the targets."""
    n, num_episodes, horizon = batch.states.shape
    slots = _Slots.of(configs, n)
    config = slots.first
    phi = torch.where(slots.loop_penalty.view(-1, 1, 1), phi, 1.0)
    lr = slots.lr.view(-1, 1)
    time_aware = q.shape[1] > 1
    flat = q.view(n, -1)
    width = q.shape[-1]
    states_per_time = q.shape[2]
    time_index = torch.arange(horizon) if time_aware else torch.zeros(horizon, dtype=torch.int64)
    pair = (time_index * states_per_time + batch.states) * width + batch.actions  # [N, E, T] index into flat rows
    mc_targets = _mc_targets(config.gamma, batch, reward, phi) if config.family == "mc" else None
    lengths = batch.valid.sum(-1).amax(0).tolist()  # [E] the longest of each episode over the slots (valid: a prefix)
    for e in range(num_episodes):
        episode = _slice(batch, slice(e, e + 1))
        episode_reward, episode_phi = reward[:, e : e + 1], phi[:, e : e + 1]
        for steps in update_steps(config.update, lengths[e]):
            if mc_targets is None:
                target = _ql_targets(mdp, q, slots.gamma, episode, episode_reward, episode_phi, steps)
            else:
                target = mc_targets[:, e, steps]
            mean_error_step(flat, pair[:, e, steps], target, batch.valid[:, e, steps], lr)


def _slice(batch: EpisodeBatch, episodes: slice) -> EpisodeBatch:
    fields = {
        name: getattr(batch, name)[:, episodes]
        for name in ("states", "actions", "next_states", "success", "terminated", "valid", "greedy")
    }
    return EpisodeBatch(**fields, max_steps=batch.max_steps)


def train_seeds(
    mdp, config: TabularConfig, seeds, *, exact_success=None, curve_every: int = 0, progress=None
) -> TrainResult:
    """Trains one table per seed on ``mdp`` (a :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`) by ``config``.

    Args:
        mdp: the finite MDP (``next_states``, ``probs``, ``goal``, ``failure``, ``start``, ``max_steps``,
            ``action_mask``).
        config: the row.
        seeds: distinct non-negative integer seeds ``[N]``; seed ``k`` runs the same alone or in any batch.

    Keyword Args:
        exact_success: ``policy [N, T_q, S] -> float64 [N]``, the exact greedy success, for the learning curve.
        curve_every: record the exact greedy success every this many episodes (0: never).
        progress: an optional tqdm-like bar, advanced by the episodes trained.

    Examples:
        >>> from torchrl_lp.mdp.finite_mdp import FiniteMDP
        >>> from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT
        >>> mdp = FiniteMDP.from_cliff(DEFAULT_LAYOUT, p_slip=0.1, max_steps=30)
        >>> result = train_seeds(mdp, TabularConfig(family="mc", loop_penalty=True, lr=0.1, episodes=300), [0, 1, 2])
        >>> [round(v, 4) for v in exact_greedy_success(mdp, result.policy).tolist()]
        [1.0, 0.9801, 0.972]
    """
    seeds = _check_seeds(seeds)
    return train_slots(
        mdp, [config] * seeds.numel(), seeds, exact_success=exact_success, curve_every=curve_every, progress=progress
    )


def train_slots(
    mdp, configs: Sequence[TabularConfig], seeds, *, exact_success=None, curve_every: int = 0, progress=None
) -> TrainResult:
    """Like :func:`train_seeds` with one (config, seed) per slot: several rows in one batch. The configs must share
    :data:`STRUCTURAL_FIELDS` (and gamma for MC); a (config, seed) pair gives the same result in any batch."""
    seeds = _check_seeds(seeds, distinct=False)
    slots = _Slots.of(configs, seeds.numel())
    config = slots.first
    n, num_states, num_actions = seeds.numel(), mdp.action_mask.shape[0], mdp.action_mask.shape[1]
    q = torch.zeros(n, mdp.max_steps if config.time_aware else 1, num_states, num_actions, dtype=torch.float64)
    frames = torch.zeros(n, dtype=torch.int64)
    successes = torch.zeros(n, dtype=torch.int64)
    masked = torch.zeros(n, dtype=torch.int64)
    curve = []
    done_episodes = 0
    greedy_loops = slots.greedy_loops.view(-1, 1, 1)
    while done_episodes < config.episodes:
        count = min(config.envs_per_update, config.episodes - done_episodes)
        batch = sample_episodes(
            mdp, q, seeds, first_episode=done_episodes, num_episodes=count, epsilon=slots.epsilon_at(done_episodes)
        )
        full_mask = loop_masks(batch)
        phi = (
            torch.where(greedy_loops, loop_masks(batch, actions="greedy"), full_mask)
            if greedy_loops.any()
            else full_mask
        )
        reward = shaped_rewards(batch, living_penalty=slots.living_penalty, revisit_penalty=slots.revisit_penalty)
        update_tables(mdp, q, slots.configs, batch, reward, phi.to(torch.float64))
        frames += batch.valid.sum((1, 2))
        successes += batch.success.sum((1, 2))
        masked += (batch.valid & ~full_mask).sum((1, 2))
        previous, done_episodes = done_episodes, done_episodes + count
        if (
            curve_every
            and exact_success is not None
            and (done_episodes // curve_every > previous // curve_every or done_episodes == config.episodes)
        ):
            curve.append((done_episodes, exact_success(greedy_tables(mdp, q))))
        if progress is not None:
            progress.update(count)
    return TrainResult(
        seeds=seeds,
        q=q,
        policy=greedy_tables(mdp, q),
        frames=frames,
        train_successes=successes,
        loop_rate=masked.to(torch.float64) / frames.clamp(min=1),
        curve=curve,
    )


def evaluate_sampled(mdp, policy: torch.Tensor, seeds, *, episodes: int = 1000) -> SampledEvaluation:
    """``episodes`` greedy episodes per seed of the deterministic policies ``[N, T_q, S]``, all slots at once.

    Examples:
        >>> import torch
        >>> from torchrl_lp.mdp.finite_mdp import FiniteMDP
        >>> mdp = FiniteMDP.from_cliff("S~G", p_slip=0.5, max_steps=4)  # right, right: each slip costs a step
        >>> always_right = torch.ones(2, 1, 3, dtype=torch.int64)
        >>> result = evaluate_sampled(mdp, always_right, [0, 1], episodes=1000)
        >>> result.successes.tolist()  # the exact success is 1 - 0.5**3 = 0.875
        [871, 898]
    """
    seeds = _check_seeds(seeds, distinct=False)
    n, horizon = seeds.numel(), mdp.max_steps
    slots = torch.arange(episodes).view(1, -1)
    seed_counter = seeds.view(-1, 1)
    state = _start_states(mdp, uniforms(seed_counter, EVALUATION, slots, 0, START))
    active = torch.ones(n, episodes, dtype=torch.bool)
    successes = torch.zeros(n, episodes, dtype=torch.bool)
    length = torch.zeros(n, episodes, dtype=torch.int64)
    time_aware = policy.shape[1] > 1
    rows = torch.arange(n).view(-1, 1)
    for t in range(horizon):
        if not active.any():
            break
        action = policy[rows, t if time_aware else 0, state]
        next_state = _transition(mdp, state, action, uniforms(seed_counter, EVALUATION, slots, t, TRANSITION))
        successes |= active & mdp.goal[next_state]
        length += active
        state = torch.where(active, next_state, state)
        active = active & ~(mdp.goal[next_state] | mdp.failure[next_state])
    return SampledEvaluation(episodes=episodes, successes=successes.sum(-1), total_length=length.sum(-1))


def exact_greedy_success(mdp, policy: torch.Tensor) -> torch.Tensor:
    """The exact success probability (float64 ``[N]``) of each deterministic policy ``[N, T_q, S]`` within the step
    limit, all seeds at once: the oracle's :func:`~torchrl_lp.analysis.oracle.evaluate_policies` of the tables'
    greedy policies (bit for bit the :func:`~torchrl_lp.analysis.oracle.greedy_success` of each table).

    Examples:
        >>> import torch
        >>> from torchrl_lp.mdp.finite_mdp import FiniteMDP
        >>> mdp = FiniteMDP.from_cliff("S~G", p_slip=0.5, max_steps=4)
        >>> exact_greedy_success(mdp, torch.ones(1, 1, 3, dtype=torch.int64)).tolist()
        [0.875]
    """
    return evaluate_policies(mdp, policy)


def time_indexed_tables(mdp, q: torch.Tensor) -> torch.Tensor:
    """Time-aware tables ``[N, max_steps, S, A]`` (row ``t`` after ``t`` actions) in the recipe path's time-indexed
    layout ``[N, S * (max_steps + 1), A]``, row ``state * (max_steps + 1) + steps left``
    (:func:`~torchrl_lp.analysis.oracle.greedy_table_policy`); the rows with no step left, never acted on, hold 0 (the
    value after the last step).

    Examples:
        >>> import torch
        >>> from torchrl_lp.mdp.finite_mdp import FiniteMDP
        >>> mdp = FiniteMDP.from_cliff("S.G", p_slip=0.0, max_steps=2)
        >>> q = torch.zeros(1, 2, 3, 4, dtype=torch.float64)
        >>> q[0, 0, 0, 1] = 1.0  # state 0, after 0 actions (2 left): right
        >>> time_indexed_tables(mdp, q)[0, 0 * 3 + 2].tolist()
        [0.0, 1.0, 0.0, 0.0]
    """
    _check_tables(mdp, q, time_aware=True)
    n, horizon, n_states, n_actions = q.shape
    by_steps_left = q.new_zeros(n, n_states, horizon + 1, n_actions)
    by_steps_left[:, :, 1:] = q.flip(1).transpose(1, 2)  # steps left k = max_steps - t
    return by_steps_left.reshape(n, n_states * (horizon + 1), n_actions)


def tables_by_step(mdp, tables: torch.Tensor) -> torch.Tensor:
    """The inverse of :func:`time_indexed_tables`: time-indexed tables ``[N, S * (max_steps + 1), A]`` (a published
    time-aware run's ``q_table``) as the engine's ``[N, max_steps, S, A]``, row ``t`` after ``t`` actions.

    Examples:
        >>> import torch
        >>> from torchrl_lp.mdp.finite_mdp import FiniteMDP
        >>> mdp = FiniteMDP.from_cliff("S.G", p_slip=0.0, max_steps=2)
        >>> q = torch.rand(1, 2, 3, 4, dtype=torch.float64)
        >>> torch.equal(tables_by_step(mdp, time_indexed_tables(mdp, q)), q)
        True
    """
    n = tables.shape[0]
    by_steps_left = tables.reshape(n, mdp.n_states, mdp.max_steps + 1, -1)
    return by_steps_left[:, :, 1:].flip(2).transpose(1, 2)  # steps left k = max_steps - t, for k >= 1


def tie_robust_greedy_success(mdp, q: torch.Tensor, *, tolerance: float = TIE_TOLERANCE) -> TieRobustSuccess:
    """The exact greedy success of tables ``[N, T_q, S, A]`` under every way of breaking ties within ``tolerance``,
    all seeds at once: the oracle's :func:`~torchrl_lp.analysis.oracle.tie_robust_success` of each seed's table (a
    time-aware one in :func:`time_indexed_tables`' layout). Its ``worst <=`` :func:`exact_greedy_success` of
    :func:`greedy_tables` (the lowest index) ``<= best``.

    Examples:
        >>> import torch
        >>> from torchrl_lp.mdp.finite_mdp import FiniteMDP
        >>> mdp = FiniteMDP.from_cliff("S.G", p_slip=0.0, max_steps=4)
        >>> q = torch.zeros(2, 1, 3, 4, dtype=torch.float64)
        >>> q[:, 0, :2, 1] = 1.0  # both seeds go right
        >>> q[1, 0, 0, 3] = 1.0  # seed 1: left (into the wall) ties with right at S
        >>> judged = tie_robust_greedy_success(mdp, q)
        >>> judged.worst.tolist(), judged.best.tolist(), exact_greedy_success(mdp, greedy_tables(mdp, q)).tolist()
        ([1.0, 0.0], [1.0, 1.0], [1.0, 1.0])
    """
    _check_tables(mdp, q)
    tables = time_indexed_tables(mdp, q) if q.shape[1] > 1 else q[:, 0]
    return tie_robust_success(mdp, tables, tolerance=tolerance)


def _check_tables(mdp, q: torch.Tensor, *, time_aware: bool = False) -> None:
    """Raises :data:`TABLE_SHAPE_ERR` unless ``q`` is ``[N, T_q, S, A]`` with ``T_q`` 1 or ``max_steps`` (only
    ``max_steps`` when ``time_aware``)."""
    n_states, n_actions = mdp.action_mask.shape
    if (
        not isinstance(q, torch.Tensor)
        or q.ndim != 4
        or q.shape[1] not in ((mdp.max_steps,) if time_aware else (1, mdp.max_steps))
        or tuple(q.shape[2:]) != (n_states, n_actions)
    ):
        shape = tuple(q.shape) if isinstance(q, torch.Tensor) else type(q).__name__
        n = q.shape[0] if isinstance(q, torch.Tensor) and q.ndim else "N"
        raise ValueError(TABLE_SHAPE_ERR.format(n=n, t=mdp.max_steps, s=n_states, a=n_actions, shape=shape))
