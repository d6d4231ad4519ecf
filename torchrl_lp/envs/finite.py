"""Any :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP` as a native batched TorchRL env (e.g. gymnasium's FrozenLake,
stepped from its own transition table, so that the exact oracle and the env share one model)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite
from torchrl.envs import EnvBase

from torchrl_lp.mdp.finite_mdp import FiniteMDP

__all__ = ["FiniteMDPEnv"]


def _inverse_cdf(probs: torch.Tensor) -> torch.Tensor:
    """Cumulative probabilities over the last dim whose last positive entry (and any padding after it) is raised above
    1, so that ``(uniform >= cdf).sum(-1)`` indexes an outcome of positive probability even where rounding leaves the
    sum a hair below 1."""
    cdf = probs.cumsum(-1)
    positive = probs > 0
    last_positive = probs.shape[-1] - 1 - positive.flip(-1).to(torch.uint8).argmax(-1, keepdim=True)
    return cdf.masked_fill(torch.arange(probs.shape[-1]) >= last_positive, 2.0)


class FiniteMDPEnv(EnvBase):
    """A finite MDP, batched in torch: a step draws each sub-env's outcome from the model's table by one uniform.

    Reward 1 on entering a goal state (``success``), termination on a goal or failure state, truncation after the
    model's ``max_steps`` actions (a failure).

    Keys (``B`` = ``batch_size``):

    - ``action``: int64 ``[*B]``, the categorical action index (``Categorical(n_actions)``); a disallowed action (the
      model's ``action_mask``) raises.
    - ``observation``: int64 ``[*B]``, the state index (a tabular model's input, and the loop mask's ``ExactMatch``
      key).
    - ``observation_onehot``: float32 ``[*B, n_states]``, the same one-hot encoded (an MLP's input).
    - ``success``: bool ``[*B, 1]``, True exactly on the step that enters a goal; ``reward`` float32 ``[*B, 1]``
      equals it.
    - ``step_count``: int64 ``[*B, 1]``, actions taken in the current episode.
    - ``done`` / ``terminated`` / ``truncated``: bool ``[*B, 1]``.

    Partial resets (``"_reset"``) reset only the flagged envs, drawing new start states.

    Args:
        mdp: the model.

    Keyword Args:
        batch_size: the batch shape. Defaults to ``()`` (one env).
        seed: seed of the env's own ``torch.Generator``; ``None`` draws a non-deterministic seed.

    Examples:
        >>> import gymnasium as gym
        >>> from torchrl.envs.utils import check_env_specs
        >>> from torchrl_lp.analysis import FiniteMDP
        >>> from torchrl_lp.envs.finite import FiniteMDPEnv
        >>> env = FiniteMDPEnv(FiniteMDP.from_gymnasium(gym.make("FrozenLake-v1")), batch_size=[4], seed=0)
        >>> check_env_specs(env)
        >>> env.rollout(100, break_when_any_done=False)["next", "observation"].shape
        torch.Size([4, 100])
    """

    ACTION_ERR = (
        "FiniteMDPEnv expects an integer categorical 'action' of shape {shape} in [0, {n_actions}), got dtype {dtype} "
        "and values {values}."
    )
    MASK_ERR = "FiniteMDPEnv: actions {actions} are not allowed in states {states} (the model's action_mask)."

    batch_locked = True

    def __init__(self, mdp: FiniteMDP, *, batch_size: Sequence[int] | torch.Size = (), seed: int | None = None) -> None:
        super().__init__(device="cpu", batch_size=torch.Size(batch_size))
        self.mdp = mdp
        self.max_steps = mdp.max_steps
        # Flat tables indexed by ``state * n_actions + action``: one gather per quantity per step.
        self._next_flat = mdp.next_states.flatten(0, 1)
        self._cdf_flat = _inverse_cdf(mdp.probs).flatten(0, 1)
        self._start_cdf = _inverse_cdf(mdp.start)
        self._allowed_flat = mdp.action_mask.flatten()
        self._all_allowed = bool(mdp.action_mask.all())
        self._onehots = torch.eye(mdp.n_states, dtype=torch.float32)
        self._generator = torch.Generator()
        self._state = torch.zeros(self.batch_size, dtype=torch.long)
        self._step_count = torch.zeros(self.batch_size, dtype=torch.long)
        self._make_specs()
        self.set_seed(seed)

    def _make_specs(self) -> None:
        shape, mdp = self.batch_size, self.mdp
        flag = Binary(n=1, shape=(*shape, 1), dtype=torch.bool)
        self.observation_spec = Composite(
            observation=Categorical(mdp.n_states, shape=shape, dtype=torch.long),
            observation_onehot=Bounded(0.0, 1.0, shape=(*shape, mdp.n_states), dtype=torch.float32),
            success=flag.clone(),
            step_count=Bounded(0, mdp.max_steps, shape=(*shape, 1), dtype=torch.long),
            shape=shape,
        )
        self.action_spec = Categorical(mdp.n_actions, shape=shape, dtype=torch.long)
        self.reward_spec = Bounded(0.0, 1.0, shape=(*shape, 1), dtype=torch.float32)
        self.done_spec = Composite(done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=shape)

    def _observe(self, state: torch.Tensor, success: torch.Tensor) -> dict[str, torch.Tensor]:
        return {
            "observation": state,
            "observation_onehot": self._onehots.index_select(0, state.reshape(-1)).reshape(*self.batch_size, -1),
            "success": success,
            "step_count": self._step_count.unsqueeze(-1),
        }

    def _draw(self, cdf: torch.Tensor) -> torch.Tensor:
        """One outcome index per sub-env from ``cdf`` ``[*B, K]`` (or ``[K]``, shared)."""
        uniform = torch.rand(self.batch_size, generator=self._generator, dtype=torch.float64)
        return (uniform.unsqueeze(-1) >= cdf).sum(-1)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        n_actions = self.mdp.n_actions
        if (
            action.dtype.is_floating_point
            or action.dtype == torch.bool
            or action.shape != self.batch_size
            or ((action < 0) | (action >= n_actions)).any()
        ):
            values = action.unique().tolist()
            raise ValueError(
                self.ACTION_ERR.format(
                    shape=tuple(self.batch_size), n_actions=n_actions, dtype=action.dtype, values=values
                )
            )
        pair = self._state * n_actions + action
        if not self._all_allowed and not self._allowed_flat.take(pair).all():
            refused = ~self._allowed_flat.take(pair)
            raise ValueError(
                self.MASK_ERR.format(actions=action[refused].tolist(), states=self._state[refused].tolist())
            )
        outcome = self._draw(self._cdf_flat[pair])
        state = self._next_flat[pair].gather(-1, outcome.unsqueeze(-1)).squeeze(-1)
        self._state = state
        self._step_count = self._step_count + 1
        success = self.mdp.goal.take(state).unsqueeze(-1)
        terminated = self.mdp.terminal.take(state).unsqueeze(-1)
        truncated = (self._step_count >= self.max_steps).unsqueeze(-1) & ~terminated
        out = self._observe(state, success)
        out.update(
            reward=success.to(torch.float32), terminated=terminated, truncated=truncated, done=terminated | truncated
        )
        return TensorDict._new_unsafe(out, batch_size=self.batch_size, device=self.device)

    def _reset(self, tensordict: TensorDictBase | None, **kwargs) -> TensorDictBase:
        flags = None if tensordict is None else tensordict.get("_reset", None)
        reset = torch.ones(self.batch_size, dtype=torch.bool) if flags is None else flags.reshape(self.batch_size)
        self._state = torch.where(reset, self._draw(self._start_cdf), self._state)
        self._step_count = torch.where(reset, 0, self._step_count)
        not_done = torch.zeros((*self.batch_size, 1), dtype=torch.bool)
        out = self._observe(self._state, not_done)
        out.update(done=not_done, terminated=not_done.clone(), truncated=not_done.clone())
        return TensorDict._new_unsafe(out, batch_size=self.batch_size, device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        self._generator.seed() if seed is None else self._generator.manual_seed(seed)
