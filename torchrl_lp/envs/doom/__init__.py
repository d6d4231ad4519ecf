"""The ViZDoom two-route navigation env (gymnasium id ``torchrl_lp/DoomTwoRoutes-v0``) and its TorchRL factory.

Examples:
    >>> import torch
    >>> from torchrl_lp.envs.doom import make_doom_env
    >>> env = make_doom_env(seed=0)
    >>> td = env.rollout(3)
    >>> td["pixels"].shape, td["pixels"].dtype, td["next", "success"].dtype
    (torch.Size([3, 3, 64, 64]), torch.float32, torch.bool)
    >>> env.close()
"""

from __future__ import annotations

import functools

from torchrl.envs import EnvBase, EnvCreator, GymEnv, ParallelEnv, ToTensorImage, TransformedEnv

from torchrl_lp.envs._common import NUM_WORKERS_ERR
from torchrl_lp.envs.doom.batched import BatchedDoomEnv
from torchrl_lp.envs.doom.env import ACTIONS, DoomEngineError, DoomTwoRoutesEnv
from torchrl_lp.envs.doom.mapgen import DoomMapConfig, MapGeometry, Rect, Scenario, write_scenario

__all__ = [
    "ACTIONS",
    "BatchedDoomEnv",
    "ENV_ID",
    "DoomEngineError",
    "DoomMapConfig",
    "DoomTwoRoutesEnv",
    "MapGeometry",
    "Rect",
    "Scenario",
    "make_doom_env",
    "write_scenario",
]

ENV_ID = "torchrl_lp/DoomTwoRoutes-v0"


def _make_gym_env(categorical_action_encoding: bool, env_kwargs: dict) -> GymEnv:
    return GymEnv(ENV_ID, categorical_action_encoding=categorical_action_encoding, **env_kwargs)


def make_doom_env(
    *,
    num_workers: int = 1,
    seed: int | None = None,
    categorical_action_encoding: bool = False,
    mp_start_method: str | None = None,
    **env_kwargs,
) -> EnvBase:
    """The Doom env as a TorchRL env: ``GymEnv`` for one worker, a ``ParallelEnv`` of them for more.

    ``pixels`` becomes float32 ``[*B, C, H, W]`` in ``[0, 1]`` (``ToTensorImage``, applied in the main process so that
    workers ship uint8 frames); ``position`` (float32 ``[*B, 2]``), ``health`` (float32 ``[*B, 1]``), ``success`` and
    ``risk_area`` (bool ``[*B, 1]``) pass through.

    Args:
        num_workers: number of env processes; 1 builds a plain in-process ``GymEnv``.
        seed: if given, ``env.set_seed(seed)`` (a ``ParallelEnv`` seeds worker ``i`` with a seed derived from it).
        categorical_action_encoding: int64 action indices (``Categorical(5)``) instead of TorchRL's one-hot encoding.
        mp_start_method: the ``ParallelEnv`` start method (``"fork"`` starts workers several times faster than
            TorchRL's default ``"spawn"``); ignored for one worker.
        **env_kwargs: keyword arguments of :class:`DoomTwoRoutesEnv` (``config``, ``frame_size``, ``grayscale``, ...).

    Examples:
        >>> env = make_doom_env(seed=1, frame_size=(32, 32), grayscale=True, categorical_action_encoding=True)
        >>> env.rollout(2)["action"].dtype, env.observation_spec["pixels"].shape
        (torch.int64, torch.Size([1, 32, 32]))
        >>> env.close()
    """
    if not isinstance(num_workers, int) or num_workers < 1:
        raise ValueError(NUM_WORKERS_ERR.format(factory="make_doom_env", value=num_workers))
    make_one = functools.partial(_make_gym_env, categorical_action_encoding, env_kwargs)
    base = (
        make_one()
        if num_workers == 1
        else ParallelEnv(num_workers, EnvCreator(make_one), mp_start_method=mp_start_method)
    )
    env = TransformedEnv(base, ToTensorImage(in_keys=["pixels"]))
    if seed is not None:
        env.set_seed(seed)
    return env
