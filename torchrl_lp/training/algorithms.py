"""The three learners (QL, MC, PPO), each an exploring policy, a greedy policy and an ``update(episodes)`` step.

All three learn from a flat batch of whole episodes that carries the loop mask (``"loop_mask"``); with
``loop_penalty=False`` they are the plain algorithms and ignore it.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.envs import EnvBase
from torchrl.objectives import HardUpdate
from torchrl.objectives.value import GAE

from torchrl_lp.models import QTable, make_ppo_actor_critic, make_q_value_actor, split_ppo_actor_critic
from torchrl_lp.objectives import ClipPPOLPLoss, DQNLPLoss, MCLPLoss
from torchrl_lp.objectives.functional import TABULAR_UPDATE_RULES, update_steps
from torchrl_lp.training.configs import AlgoConfig, PPOConfig, QLConfig, ValueConfig
from torchrl_lp.training.exploration import EpisodeEpsilonGreedy
from torchrl_lp.training.tasks import Task, num_actions
from torchrl_lp.transforms.functional import episode_ids

__all__ = ["Learner", "ValueLearner", "PPOLearner", "make_learner", "write_gae"]


class Learner(nn.Module):
    """An exploring ``policy`` for collection, a ``greedy`` one for evaluation, and ``update``."""

    policy: nn.Module
    greedy: nn.Module
    optimizer: torch.optim.Optimizer

    def update(self, episodes: TensorDictBase) -> dict[str, float]:
        raise NotImplementedError

    def minibatches(self, episodes: TensorDictBase, size: int, *, update: str = "minibatch"):
        """The batches of one pass of ``update`` (:data:`~torchrl_lp.training.configs.UPDATE_RULES`): every
        transition alone in time order (``sequential``), every episode in turn (``episode_mean``), or the transitions
        in a random order, ``size`` at a time (``minibatch``; all at once for ``size == 0``)."""
        if update in TABULAR_UPDATE_RULES:  # the pure core's steps of each episode, as the tabular engine takes them
            lengths = torch.unique_consecutive(
                episode_ids(episodes.get(("next", "done")).reshape(-1)), return_counts=True
            )[1]
            for episode in episodes.split(lengths.tolist(), 0):
                for steps in update_steps(update, episode.batch_size[0]):
                    yield episode[steps]
            return
        n = episodes.batch_size.numel()
        if size <= 0 or size >= n:
            yield episodes
            return
        order = torch.randperm(n)
        for start in range(0, n, size):
            yield episodes[order[start : start + size]]


class ValueLearner(Learner):
    """QL (Eq. 10) or MC (Eq. 9): regress ``Q(s_t, a_t)`` on the (loop-penalised) target, on whole episodes.

    ``config.update`` (:data:`~torchrl_lp.training.configs.UPDATE_RULES`) sets how a batch of episodes becomes SGD
    steps. A Q-table learns by SGD on ``0.5 * (y - Q)^2`` summed over each step's transitions, each (state, action)
    pair's terms averaged over its occurrences in the step: ``Q(s, a) += lr * mean(y - Q(s, a))``.

    - ``sequential``: Algorithm 1 literally: after each episode, one step per transition in time order, so a pair
      repeated in a loop moves once per visit and a QL target ``max_a Q(s_{t+1}, a)`` reads the table as the
      episode's earlier transitions left it.
    - ``episode_mean`` (the cliff configs' default): one step per episode, in turn: every pair of the episode moves once
      by its mean error over the episode, all targets read the table as it was before the episode.
    - ``minibatch``: random minibatches over the whole batch, ``epochs`` passes (the neural networks' rule).

    A neural Q-network learns by Adam on the mean squared error, with a target network for QL when
    ``target_update_interval > 0``.
    """

    def __init__(self, task: Task, env: EnvBase, config: ValueConfig):
        super().__init__()
        q_net, in_key = task.q_network(env)
        self.tabular = task.tabular
        self.num_actions = num_actions(env)
        self.greedy = make_q_value_actor(q_net, num_actions=self.num_actions, in_key=in_key)
        self.explore = EpisodeEpsilonGreedy(self.num_actions, low=config.epsilon_low, high=config.epsilon_high)
        self.policy = TensorDictSequential(self.greedy, self.explore)
        # Training episodes learnt from so far: a buffer, so that a resumed run continues the epsilon schedule.
        self.register_buffer("episodes_seen", torch.zeros((), dtype=torch.int64))
        loss_kwargs = dict(
            loop_penalty=config.loop_penalty,
            gamma=config.gamma,
            loss_function="half_l2" if self.tabular else "l2",
            reduction="none" if self.tabular else "mean",
        )
        if config.family == "mc":
            self.loss = MCLPLoss(self.greedy, **loss_kwargs)
        else:
            self.loss = DQNLPLoss(self.greedy, delay_value=config.target_update_interval > 0, **loss_kwargs)
        target_network = isinstance(config, QLConfig) and config.target_update_interval > 0  # MC has no target network
        self.target_updater = (
            HardUpdate(self.loss, value_network_update_interval=config.target_update_interval)
            if target_network
            else None
        )
        self.is_mc = config.family == "mc"
        self.config = config
        optimizer = torch.optim.SGD if self.tabular else torch.optim.Adam
        self.optimizer = optimizer(self.loss.parameters(), lr=config.lr)

    def q_table(self) -> torch.Tensor | None:
        """The learned ``[n_states, n_actions]`` table (tabular models only)."""
        if not self.tabular:
            return None
        return next(m for m in self.greedy.modules() if isinstance(m, QTable)).table.detach().clone()

    def _pair_weights(self, batch: TensorDictBase) -> torch.Tensor:
        in_key = self.greedy.in_keys[0]
        pairs = batch.get(in_key).reshape(-1) * self.num_actions + batch.get("action").reshape(-1)
        _, inverse, counts = torch.unique(pairs, return_inverse=True, return_counts=True)
        return 1.0 / counts[inverse].to(torch.float32)

    def update(self, episodes: TensorDictBase) -> dict[str, float]:
        if self.is_mc:
            self.loss.write_returns_to_go(episodes)  # returns need whole episodes; minibatches then carry them
        losses = []
        for _ in range(self.config.epochs):
            for batch in self.minibatches(episodes, self.config.minibatch_size, update=self.config.update):
                loss = self.loss(batch)["loss"]
                if self.tabular:
                    loss = (loss.reshape(-1) * self._pair_weights(batch)).sum()
                self.optimizer.zero_grad()
                loss.backward()
                if not self.tabular:
                    nn.utils.clip_grad_norm_(self.loss.parameters(), self.config.max_grad_norm)
                self.optimizer.step()
                if self.target_updater is not None:
                    self.target_updater.step()
                losses.append(loss.detach())
        self.episodes_seen += int(episodes.get(("next", "done")).sum())
        if self.config.epsilon_decay_episodes > 0:
            self.explore.scale = max(0.0, 1.0 - float(self.episodes_seen) / self.config.epsilon_decay_episodes)
        return {"loss": float(torch.stack(losses).mean())}


class PPOLearner(Learner):
    """PPO / PPO-LP (Eq. 11): GAE over whole episodes, then clipped-surrogate epochs over minibatches.

    TorchRL's ``ClipPPOLoss`` and ``GAE``, fed so that nothing is computed twice: the exploring policy also writes the
    critic's ``state_value`` (one head on the torso it ran anyway), which the first epoch's GAE takes as it is (the
    weights have not changed since collection); a next state's value is the following step's value within an episode
    (GAE's own pass over ``("next", ...)`` would recompute them), only an episode's last next state needs the critic;
    and the loss works on the heads, from a torso output computed once per minibatch for both.
    """

    def __init__(self, task: Task, env: EnvBase, config: PPOConfig):
        super().__init__()
        net, in_key = task.ppo_network(env)
        actor, self.critic = make_ppo_actor_critic(net, num_actions=num_actions(env), in_key=in_key)
        self.torso, actor_head, critic_head = split_ppo_actor_critic(actor, self.critic)
        self.policy = TensorDictSequential(actor, critic_head)  # also writes the value the first GAE pass reuses
        self.greedy = actor  # evaluation runs it under ExplorationType.DETERMINISTIC: the mode of the policy
        self.in_key = in_key
        self.loss = ClipPPOLPLoss(
            actor_head,
            critic_head,
            loop_penalty=config.loop_penalty,
            mask_value_target=config.mask_value_target,
            clip_epsilon=config.clip_epsilon,
            entropy_coeff=config.entropy_coeff,
            normalize_advantage=config.normalize_advantage,
        )
        self.advantage = GAE(gamma=config.gamma, lmbda=config.gae_lambda, value_network=None)  # reads the values we set
        self.config = config
        self.trained = list(net.parameters())  # the torso's and both heads' (the loss holds the heads' own tensors)
        self.optimizer = torch.optim.Adam(self.trained, lr=config.lr)

    def write_advantages(self, episodes: TensorDictBase, *, values_from_rollout: bool) -> None:
        """GAE's ``advantage`` and ``value_target`` over a flat batch of whole episodes, with the current critic (or,
        with ``values_from_rollout``, the ``state_value`` the exploring policy wrote)."""
        value = episodes.get("state_value", None) if values_from_rollout else None
        write_gae(episodes, self.critic, self.advantage, in_key=self.in_key, value=value)

    def update(self, episodes: TensorDictBase) -> dict[str, float]:
        totals = []
        for epoch in range(self.config.epochs):
            self.write_advantages(episodes, values_from_rollout=epoch == 0)
            # Minibatches without the next states' images: the loss reads none, and they were half of every copy.
            for batch in self.minibatches(episodes.exclude(("next", self.in_key)), self.config.minibatch_size):
                parts = self.loss(self.torso(batch))
                total = parts["loss_objective"] + parts["loss_critic"] + parts["loss_entropy"]
                self.optimizer.zero_grad()
                total.backward()
                nn.utils.clip_grad_norm_(self.trained, self.config.max_grad_norm)
                self.optimizer.step()
                totals.append(total.detach())
        return {"loss": float(torch.stack(totals).mean())}


@torch.no_grad()
def write_gae(
    batch: TensorDictBase, critic, estimator: GAE, *, in_key, value: torch.Tensor | None = None
) -> TensorDictBase:
    """Writes GAE's ``advantage`` and ``value_target`` into a flat batch of consecutive transitions: whole episodes one
    after the other, the last of which may be cut at the batch's end (one env's rollout).

    ``critic`` runs on the states (unless their ``value`` is given, e.g. from the rollout) and on the next state of
    each episode's last transition only: inside an episode, a next state's value is the following transition's value.
    Those last next states go through the critic together, and only when one of them bootstraps (a truncation, or the
    batch's cut): GAE multiplies a terminated step's next value by 0. TorchRL's ``GAE`` with a value network would run
    the critic over every state and every next state.

    Args:
        batch: ``[N]`` transitions with ``in_key``, ``("next", in_key)``,
            ``("next", "reward" / "done" / "terminated")``.
        critic: writes ``"state_value"`` from ``in_key``.
        estimator: a ``GAE(..., value_network=None)``: it reads the values written here.

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.modules import ValueOperator
        >>> critic = ValueOperator(nn.Linear(1, 1), in_keys=["x"])
        >>> nn.init.ones_(critic.module.weight), nn.init.zeros_(critic.module.bias)  # doctest: +ELLIPSIS
        (...)
        >>> flags = torch.tensor([[False], [True], [False]])  # an episode of 2 steps, then one cut after 1 step
        >>> batch = TensorDict({"x": torch.tensor([[0.0], [1.0], [0.0]]),
        ...                     ("next", "x"): torch.tensor([[1.0], [2.0], [5.0]]),
        ...                     ("next", "reward"): torch.tensor([[0.0], [1.0], [0.0]]), ("next", "done"): flags,
        ...                     ("next", "terminated"): flags}, [3])
        >>> write_gae(batch, critic, GAE(gamma=1.0, lmbda=1.0, value_network=None), in_key="x")["advantage"].squeeze(-1)
        tensor([1., 0., 5.])
    """
    if value is None:
        value = critic(batch.select(in_key)).get("state_value")
    ends = batch.get(("next", "done")).reshape(-1).clone()
    ends[-1] = True
    ends = ends.nonzero().squeeze(-1)
    next_value = torch.empty_like(value)
    next_value[:-1] = value[1:]
    if bool((~batch.get(("next", "terminated")).reshape(-1)[ends]).any()):
        next_value[ends] = critic(batch.get("next")[ends].select(in_key)).get("state_value")
    else:
        next_value[ends] = 0.0
    batch.set("state_value", value)
    batch.set(("next", "state_value"), next_value)
    return estimator(batch)


def make_learner(task: Task, env: EnvBase, config: AlgoConfig) -> Learner:
    """The learner of ``config``'s family: :class:`PPOLearner` for a :class:`~torchrl_lp.training.configs.PPOConfig`,
    :class:`ValueLearner` for QL and MC."""
    return PPOLearner(task, env, config) if isinstance(config, PPOConfig) else ValueLearner(task, env, config)
