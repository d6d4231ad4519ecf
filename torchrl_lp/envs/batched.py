"""``BatchedEngineEnv``: N engine-backed gymnasium envs (ViZDoom games, PyBullet clients) as one batched TorchRL env.

The game logic stays in the per-engine gymnasium class (``DoomTwoRoutesEnv``, ``JacoGraspEnv``, which outside users and
SB3 keep using); this class owns N instances in this process, steps them in one ``_step`` call and returns stacked
tensors, so that a policy runs once per step for all N, without worker processes or their pipes.

Conventions (those of :class:`~torchrl_lp.envs.cliff.SlipCliffEnv` and TorchRL's batched envs):

- ``batch_size=[N]``; ``action`` is a categorical int64 ``[N]`` (``Discrete`` engines) or a float ``[N, *shape]``
  (``Box``).
- Every observation key of the engine's ``Dict`` space becomes ``[N, *shape]``; ``pixels`` (uint8 ``[H, W, C]``)
  becomes float32 ``[N, C, H, W]`` in [0, 1] (what ``ToTensorImage`` gives on the ``GymEnv`` path).
- Partial resets: ``"_reset"`` (bool ``[N, 1]``) resets only the flagged slots; the others report their current
  observation. Partial steps: ``"_step"`` (bool ``[N]``, TorchRL's partial-step mask) steps only the flagged slots; the
  others take no engine step and report their last observation with reward 0 and done False (TorchRL's skip
  convention). A slot whose episode ended must be reset (or left out with ``"_step"``) before it is stepped again.
- Seeding: ``set_seed(s)`` gives slot ``k`` its own generator from ``numpy.random.SeedSequence(s, spawn_key=(k,))``,
  i.e. the ``k``-th child of ``SeedSequence(s).spawn(N)``: slot ``k``'s episode sequence (for the same actions) depends
  on ``(s, k)`` only, not on ``N``, and a seed fixes the whole sequence of every slot.
- Faults: an engine failure in slot ``k`` raises :class:`EngineSlotError` naming the env and ``k``; ``close()`` releases
  every engine (and its scratch directory), also after an error, and is idempotent.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_lp.envs._common import CLOSED_ERR

__all__ = ["BatchedEngineEnv", "EngineSlotError", "check_device"]

DEVICES = "'cpu', 'cuda' or 'cuda:<index>'"  # what check_device accepts (and 'auto' where allowed)
DEVICE_ERR = "{owner}: device must be {choices}, got {device!r}."
MISSING_DEVICE_ERR = (
    "{owner}: device={device!r}, but torch sees {count} CUDA device(s) on this machine; use {fallback}."
)


def _close_all(engines: list[gym.Env]) -> None:
    """Closes every engine, also those after one whose ``close`` raised; then re-raises the first error."""
    errors = []
    for engine in engines:
        try:
            engine.close()
        except Exception as error:
            errors.append(error)
    if errors:
        raise errors[0]


class EngineSlotError(RuntimeError):
    """One slot's engine of a :class:`BatchedEngineEnv` died (crashed, killed, disconnected).

    Attributes:
        slot: the slot index, in ``[0, N)``.
    """

    def __init__(self, message: str, *, slot: int):
        super().__init__(message)
        self.slot = slot


def check_device(device: torch.device | str, *, owner: str, allow_auto: bool = False) -> torch.device:
    """``device`` as a ``torch.device``: ``cpu``, ``cuda`` or ``cuda:<index>`` of this machine (and, with
    ``allow_auto``, ``auto``: CUDA when there is one, else the CPU); anything else raises a ``ValueError`` that begins
    with ``owner``. The one device check of the project: the envs' ``device`` argument and the ``device`` config key.

    Examples:
        >>> check_device("cpu", owner="MyEnv")
        device(type='cpu')
        >>> check_device("tpu", owner="MyEnv")
        Traceback (most recent call last):
        ...
        ValueError: MyEnv: device must be 'cpu', 'cuda' or 'cuda:<index>', got 'tpu'.
        >>> check_device("cuda:7", owner="MyEnv") if not torch.cuda.is_available() else None
        Traceback (most recent call last):
        ...
        ValueError: MyEnv: device='cuda:7', but torch sees 0 CUDA device(s) on this machine; use 'cpu'.
    """
    if allow_auto and device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    choices = "'auto', " + DEVICES if allow_auto else DEVICES
    fallback = "'cpu' or 'auto'" if allow_auto else "'cpu'"
    try:
        parsed = torch.device(device)
    except (RuntimeError, TypeError):
        raise ValueError(DEVICE_ERR.format(owner=owner, choices=choices, device=device)) from None
    if parsed.type not in ("cpu", "cuda") or (parsed.type == "cpu" and parsed.index is not None):
        raise ValueError(DEVICE_ERR.format(owner=owner, choices=choices, device=device))
    if parsed.type == "cuda" and (parsed.index or 0) >= torch.cuda.device_count():  # no CUDA at all: 0 devices
        raise ValueError(
            MISSING_DEVICE_ERR.format(owner=owner, device=device, count=torch.cuda.device_count(), fallback=fallback)
        )
    return parsed


def _observation_spec(key: str, space: gym.spaces.Box, batch: tuple[int, ...], device: torch.device):
    """The TorchRL spec of one stacked observation key (``pixels`` as float32 ``[*B, C, H, W]`` in [0, 1])."""
    if key == "pixels":
        height, width, channels = space.shape
        return Bounded(0.0, 1.0, shape=(*batch, channels, height, width), dtype=torch.float32, device=device)
    if space.dtype == np.bool_:
        return Binary(n=space.shape[-1], shape=(*batch, *space.shape), dtype=torch.bool, device=device)
    dtype = torch.from_numpy(np.zeros((), space.dtype)).dtype
    if np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high)):
        low = torch.as_tensor(space.low, dtype=dtype).expand(*batch, *space.shape).clone()
        high = torch.as_tensor(space.high, dtype=dtype).expand(*batch, *space.shape).clone()
        return Bounded(low, high, shape=(*batch, *space.shape), dtype=dtype, device=device)
    return Unbounded(shape=(*batch, *space.shape), dtype=dtype, device=device)


class BatchedEngineEnv(EnvBase):
    """N gymnasium engine envs in this process as one TorchRL env with ``batch_size=[N]`` (see the module docstring).

    Subclasses name the engine class and the errors that mean "this engine is gone"; :class:`BatchedDoomEnv
    <torchrl_lp.envs.doom.BatchedDoomEnv>` and :class:`BatchedGraspEnv <torchrl_lp.envs.grasp.BatchedGraspEnv>` are
    the two in this project.

    Args:
        make_engine: ``() -> gymnasium.Env`` with a ``Dict`` observation space of ``Box`` entries and a ``Discrete``
            or ``Box`` action space; called ``num_envs`` times.

    Keyword Args:
        num_envs: number of engines (slots), >= 1; checked before any engine starts.
        seed: passed to :meth:`set_seed` (``None``: unseeded).
        device: where the outputs go (``"cpu"`` or an existing CUDA device, checked before any engine starts).
        engine_errors: exception types by which an engine reports that it died.
        threads: engine calls of different slots run concurrently in up to this many threads: worth it for engines
            that compute in another process and release the GIL while they wait (ViZDoom); 1 steps the slots one after
            the other. Results are gathered in slot order, so the outputs do not depend on it.

    Examples:
        >>> import gymnasium as gym
        >>> from torchrl.envs.utils import check_env_specs
        >>> class Coin(gym.Env):  # a one-step engine: heads (action 1) succeeds
        ...     observation_space = gym.spaces.Dict({"success": gym.spaces.Box(0, 1, (1,), dtype=bool)})
        ...     action_space = gym.spaces.Discrete(2)
        ...     def reset(self, *, seed=None, options=None):
        ...         super().reset(seed=seed)
        ...         return {"success": np.array([False])}, {}
        ...     def step(self, action):
        ...         return {"success": np.array([action == 1])}, float(action == 1), True, False, {}
        >>> env = BatchedEngineEnv(Coin, num_envs=3, seed=0)
        >>> check_env_specs(env)
        >>> td = env.reset()
        >>> td["action"] = torch.tensor([1, 0, 1])
        >>> env.step(td)["next", "success"].squeeze(-1).tolist()
        [True, False, True]
        >>> td = env.reset().set("action", torch.tensor([1, 1, 1])).set("_step", torch.tensor([True, False, True]))
        >>> before = env.engine_steps
        >>> env.step(td)["next", "reward"].squeeze(-1).tolist(), env.engine_steps - before  # slot 1 left out
        ([1.0, 0.0, 1.0], 2)
        >>> env.close()
    """

    batch_locked = True
    NUM_ENVS_ERR = "{env}: num_envs must be an int >= 1, got {value!r}."
    THREADS_ERR = "{env}: threads must be an int >= 1, got {value!r}."
    SEED_ERR = "{env}: seed must be a non-negative int or None, got {seed!r}."
    ACTION_SHAPE_ERR = "{env}: 'action' must have shape {expected}, got {shape}."
    STEP_DONE_ERR = (
        '{env}: slot(s) {slots} finished their episode and were not reset; reset them ("_reset") or leave them out '
        'of the step ("_step").'
    )
    SLOT_FAILED_ERR = (
        "{env}: the engine of slot {slot} failed during {phase} ({error}); close() this env and build a new one."
    )
    SPACE_ERR = "{env}: unsupported observation space {key!r}: {space}."

    def __init__(
        self,
        make_engine: Callable[[], gym.Env],
        *,
        num_envs: int,
        seed: int | None = None,
        device: torch.device | str = "cpu",
        engine_errors: tuple[type[BaseException], ...] = (),
        threads: int = 1,
    ) -> None:
        name = type(self).__name__
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(self.NUM_ENVS_ERR.format(env=name, value=num_envs))
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
            raise ValueError(self.THREADS_ERR.format(env=name, value=threads))
        device = check_device(device, owner=name)
        super().__init__(device=device, batch_size=torch.Size([int(num_envs)]))
        self.num_envs = int(num_envs)
        self._engine_errors = tuple(engine_errors)
        self.engines: list[gym.Env] = []
        self._pool = ThreadPoolExecutor(min(int(threads), self.num_envs)) if min(threads, num_envs) > 1 else None
        try:
            for _ in range(self.num_envs):
                self.engines.append(make_engine())
        except BaseException:
            self._shutdown_pool()
            _close_all(self.engines)
            raise
        self.is_closed = False
        self.engine_steps = 0  # agent steps taken, all slots together: what an evaluation or a benchmark counts
        first = self.engines[0]
        self._keys = list(first.observation_space.spaces)
        self._categorical = isinstance(first.action_space, gym.spaces.Discrete)
        self._last = {
            key: np.zeros((self.num_envs, *space.shape), space.dtype)
            for key, space in first.observation_space.spaces.items()
        }
        self._needs_reset = np.ones(self.num_envs, dtype=bool)
        self._make_specs(first)
        self.set_seed(seed)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(num_envs={self.num_envs})"

    def _make_specs(self, engine: gym.Env) -> None:
        batch, dev = tuple(self.batch_size), self.device
        specs = {}
        for key, space in engine.observation_space.spaces.items():
            if not isinstance(space, gym.spaces.Box) or (key == "pixels" and len(space.shape) != 3):
                raise TypeError(self.SPACE_ERR.format(env=self, key=key, space=space))
            specs[key] = _observation_spec(key, space, batch, dev)
        self.observation_spec = Composite(specs, shape=batch, device=dev)
        space = engine.action_space
        if self._categorical:
            self.action_spec = Categorical(int(space.n), shape=batch, dtype=torch.long, device=dev)
        else:
            self.action_spec = Bounded(
                torch.as_tensor(space.low).expand(*batch, *space.shape).clone(),
                torch.as_tensor(space.high).expand(*batch, *space.shape).clone(),
                shape=(*batch, *space.shape),
                dtype=torch.float32,
                device=dev,
            )
        self.reward_spec = Unbounded(shape=(*batch, 1), dtype=torch.float32, device=dev)
        flag = Binary(n=1, shape=(*batch, 1), dtype=torch.bool, device=dev)
        self.done_spec = Composite(
            done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=batch, device=dev
        )

    # ------------------------------------------------------------------ engine calls
    def _run(self, phase: str, slots: list[int], call: Callable[[int], Any]) -> list[Any]:
        """``call(slot)`` for every slot, in slot order (in the thread pool when there is one); an engine failure
        raises :class:`EngineSlotError` naming its slot."""

        def guarded(slot: int):
            try:
                return call(slot)
            except self._engine_errors as error:
                message = self.SLOT_FAILED_ERR.format(env=self, slot=slot, phase=phase, error=error)
                raise EngineSlotError(message, slot=slot) from error

        if self._pool is None or len(slots) < 2:
            return [guarded(slot) for slot in slots]
        return list(self._pool.map(guarded, slots))

    def _store(self, slot: int, obs: dict[str, np.ndarray]) -> None:
        for key in self._keys:
            self._last[key][slot] = obs[key]

    def _observations(self) -> dict[str, torch.Tensor]:
        out = {}
        for key, value in self._last.items():
            if key == "pixels":  # [N, H, W, C] uint8 -> a fresh contiguous [N, C, H, W] float32 in [0, 1]
                channels_first = torch.from_numpy(value).permute(0, 3, 1, 2)
                out[key] = channels_first.to(torch.float32, memory_format=torch.contiguous_format).div_(255.0)
            else:
                out[key] = torch.from_numpy(value.copy())
        return out

    def _output(self, out: dict[str, torch.Tensor]) -> TensorDictBase:
        # _new_unsafe skips the per-entry shape checks (the specs fix the shapes), as TorchRL's own wrappers do.
        td = TensorDict._new_unsafe(out, batch_size=self.batch_size)
        return td if self.device.type == "cpu" else td.to(self.device, non_blocking=True)

    def _require_open(self) -> None:
        if self.is_closed:
            raise RuntimeError(CLOSED_ERR.format(env=self))

    # ------------------------------------------------------------------ EnvBase API
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._require_open()
        action = tensordict.get("action")
        expected = self.action_spec.shape
        if action.shape != expected:
            raise ValueError(
                self.ACTION_SHAPE_ERR.format(env=self, expected=tuple(expected), shape=tuple(action.shape))
            )
        partial = tensordict.get("_step", None)
        active = np.ones(self.num_envs, bool) if partial is None else partial.reshape(-1).cpu().numpy()
        slots = np.flatnonzero(active)
        stale = slots[self._needs_reset[slots]]
        if stale.size:
            raise RuntimeError(self.STEP_DONE_ERR.format(env=self, slots=stale.tolist()))
        actions = action.cpu().tolist() if self._categorical else action.cpu().numpy()
        reward = np.zeros((self.num_envs, 1), np.float32)
        terminated = np.zeros((self.num_envs, 1), bool)
        truncated = np.zeros((self.num_envs, 1), bool)
        slots = slots.tolist()
        results = self._run("step", slots, lambda slot: self.engines[slot].step(actions[slot]))
        for slot, (obs, slot_reward, slot_terminated, slot_truncated, _) in zip(slots, results):
            reward[slot, 0], terminated[slot, 0], truncated[slot, 0] = slot_reward, slot_terminated, slot_truncated
            self._store(slot, obs)
        self.engine_steps += len(slots)
        done = terminated | truncated
        self._needs_reset |= done[:, 0]
        out = self._observations()
        out.update(
            reward=torch.from_numpy(reward),
            terminated=torch.from_numpy(terminated),
            truncated=torch.from_numpy(truncated),
            done=torch.from_numpy(done),
        )
        return self._output(out)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        self._require_open()
        reset = None if tensordict is None else tensordict.get("_reset", None)
        slots = range(self.num_envs) if reset is None else np.flatnonzero(reset.reshape(-1).cpu().numpy()).tolist()
        for slot, (obs, _) in zip(slots, self._run("reset", slots, lambda slot: self.engines[slot].reset())):
            self._store(slot, obs)
            self._needs_reset[slot] = False
        out = self._observations()
        not_done = torch.zeros((self.num_envs, 1), dtype=torch.bool)
        out.update(done=not_done, terminated=not_done.clone(), truncated=not_done.clone())
        return self._output(out)

    def _set_seed(self, seed: int | None) -> None:
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(self.SEED_ERR.format(env=self, seed=seed))
        root = np.random.SeedSequence(None if seed is None else int(seed))
        for slot, engine in enumerate(self.engines):
            # The slot-th child of SeedSequence(seed).spawn(N), built directly: the same for any N > slot.
            child = np.random.SeedSequence(root.entropy, spawn_key=(slot,))
            engine.np_random = np.random.Generator(np.random.PCG64(child))

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Closes every engine (also the ones after a failing one) and their scratch directories; idempotent."""
        self.is_closed = True
        self._shutdown_pool()
        engines, self.engines = getattr(self, "engines", []), []
        _close_all(engines)

    def _shutdown_pool(self) -> None:
        pool, self._pool = getattr(self, "_pool", None), None
        if pool is not None:
            pool.shutdown(wait=True)
