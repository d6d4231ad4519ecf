"""``BatchedGraspEnv``: N PyBullet Jaco2 grasp scenes in this process, as one TorchRL env with ``batch_size=[N]``."""

from __future__ import annotations

import functools

import pybullet
import torch

from torchrl_lp.envs.batched import BatchedEngineEnv
from torchrl_lp.envs.grasp.env import JacoGraspEnv

__all__ = ["BatchedGraspEnv"]


class BatchedGraspEnv(BatchedEngineEnv):
    """``num_envs`` :class:`~torchrl_lp.envs.grasp.env.JacoGraspEnv` scenes (one PyBullet ``DIRECT`` client each)
    stepped in one call, with the batching, seeding and fault conventions of
    :class:`~torchrl_lp.envs.batched.BatchedEngineEnv`.

    Keys (``N = num_envs``): ``action`` int64 ``[N]`` (one of the 7 discrete actions; float32 ``[N, 4]`` with
    ``continuous=True``); ``pixels`` float32 ``[N, 3, H, W]`` in [0, 1] (``obs_mode="pixels"``) or ``observation``
    float32 ``[N, 7]`` (``"state"``); the privileged ``ee_pose`` float32 ``[N, 3]``; ``success`` and ``risk_area`` bool
    ``[N, 1]``; ``reward``, ``done``, ``terminated``, ``truncated`` ``[N, 1]``. The task logic (noisy area, wall
    contacts, grasp, random starts) is the gymnasium env's, unchanged.

    Keyword Args:
        num_envs: the number of scenes, >= 1 (checked before any client connects).
        seed: slot ``k`` plays the episodes of ``SeedSequence(seed).spawn(N)[k]``, whatever ``N``.
        device: where the outputs go.
        threads: slots stepped concurrently. Defaults to 1: PyBullet releases the GIL while it renders, but does not
            document calls into different clients from several threads as safe (``benchmarks/bench_experiments.py``
            measures ``threads=2``); the outputs do not depend on it.
        **engine_kwargs: :class:`~torchrl_lp.envs.grasp.env.JacoGraspEnv` arguments (``obs_mode``, ``width``,
            ``height``, ``start``, ``max_steps``, ``p_noise``, ...).

    Examples:
        >>> env = BatchedGraspEnv(num_envs=2, seed=0, obs_mode="state", max_steps=4)
        >>> td = env.rollout(4, break_when_any_done=False)
        >>> td["next", "ee_pose"].shape, td["next", "done"].any(-2).squeeze(-1).tolist()
        (torch.Size([2, 4, 3]), [True, True])
        >>> env.close()
    """

    def __init__(
        self,
        *,
        num_envs: int,
        seed: int | None = None,
        device: torch.device | str = "cpu",
        threads: int = 1,
        **engine_kwargs,
    ):
        super().__init__(
            functools.partial(JacoGraspEnv, **engine_kwargs),
            num_envs=num_envs,
            seed=seed,
            device=device,
            engine_errors=(pybullet.error,),
            threads=threads,
        )
