"""``BatchedDoomEnv``: N ViZDoom games of the two-route task in this process, as one TorchRL env with
``batch_size=[N]``."""

from __future__ import annotations

import functools
import os

import torch

from torchrl_lp.envs.batched import BatchedEngineEnv
from torchrl_lp.envs.doom.env import DoomEngineError, DoomTwoRoutesEnv

__all__ = ["BatchedDoomEnv"]


class BatchedDoomEnv(BatchedEngineEnv):
    """``num_envs`` :class:`~torchrl_lp.envs.doom.env.DoomTwoRoutesEnv` games stepped in one call (one engine process
    each, one scratch directory each), with the batching, seeding and fault conventions of
    :class:`~torchrl_lp.envs.batched.BatchedEngineEnv`.

    Keys (``N = num_envs``): ``action`` int64 ``[N]`` (an index of :data:`~torchrl_lp.envs.doom.env.ACTIONS`);
    ``pixels`` float32 ``[N, C, H, W]`` in [0, 1]; the privileged ``position`` float32 ``[N, 2]`` and ``health``
    float32 ``[N, 1]``; ``success`` and ``risk_area`` bool ``[N, 1]``; ``reward``, ``done``, ``terminated``,
    ``truncated`` ``[N, 1]``. The game logic (random initial health, success by position, death, timeout) is the
    gymnasium env's, unchanged.

    Keyword Args:
        num_envs: the number of games, >= 1 (checked before any engine starts).
        seed: slot ``k`` plays the episodes of ``SeedSequence(seed).spawn(N)[k]``, whatever ``N``.
        device: where the outputs go.
        threads: slots stepped concurrently (each engine computes in its own process and ViZDoom releases the GIL
            while it waits); defaults to ``min(num_envs, os.cpu_count())``. The outputs do not depend on it.
        **engine_kwargs: :class:`~torchrl_lp.envs.doom.env.DoomTwoRoutesEnv` arguments (``config``, ``frame_size``,
            ``grayscale``, ``frame_skip``, ``engine_resolution``, ``max_steps``).

    Examples:
        >>> env = BatchedDoomEnv(num_envs=2, seed=0, frame_size=(32, 32), max_steps=5)
        >>> td = env.rollout(5, break_when_any_done=False)
        >>> (
        ...     td["next", "pixels"].shape,
        ...     td["next", "position"].shape,
        ...     td["next", "truncated"][:, -1].squeeze(-1).tolist(),
        ... )
        (torch.Size([2, 5, 3, 32, 32]), torch.Size([2, 5, 2]), [True, True])
        >>> env.close()
    """

    def __init__(
        self,
        *,
        num_envs: int,
        seed: int | None = None,
        device: torch.device | str = "cpu",
        threads: int | None = None,
        **engine_kwargs,
    ):
        threads = min(num_envs, os.cpu_count() or 1) if threads is None and isinstance(num_envs, int) else threads
        super().__init__(
            functools.partial(DoomTwoRoutesEnv, **engine_kwargs),
            num_envs=num_envs,
            seed=seed,
            device=device,
            engine_errors=(DoomEngineError,),
            threads=threads or 1,
        )
