"""The PyBullet Kinova Jaco2 grasping env (``torchrl_lp/JacoGrasp-v0``) and its TorchRL factory.

Importing this package imports ``torchrl_lp.envs`` first, which registers the gymnasium ids (in worker processes too).
No physics client starts before an env is built. The scripted controllers and route statistics live in
:mod:`torchrl_lp.envs.grasp.calibration` (``python -m torchrl_lp.envs.grasp.calibration``).
"""

from __future__ import annotations

from torchrl.envs import EnvBase, EnvCreator, GymEnv, ParallelEnv, ToTensorImage, TransformedEnv

from torchrl_lp.envs._common import NUM_WORKERS_ERR
from torchrl_lp.envs.grasp.batched import BatchedGraspEnv
from torchrl_lp.envs.grasp.env import (
    ACTION_NAMES,
    GRASP_ACTION,
    GRASP_MODES,
    OBS_MODES,
    START_MODES,
    SUCCESS_MODES,
    JacoGraspEnv,
)
from torchrl_lp.envs.grasp.scene import RENDERERS, CameraSpec, GraspLayout, JacoScene

__all__ = [
    "ACTION_NAMES",
    "BatchedGraspEnv",
    "ENV_ID",
    "GRASP_ACTION",
    "GRASP_MODES",
    "OBS_MODES",
    "RENDERERS",
    "START_MODES",
    "SUCCESS_MODES",
    "CameraSpec",
    "GraspLayout",
    "JacoGraspEnv",
    "JacoScene",
    "make_grasp_env",
]

ENV_ID = "torchrl_lp/JacoGrasp-v0"


class _GymEnvFactory:
    """A picklable ``GymEnv`` builder (``EnvCreator`` sends it to worker processes)."""

    def __init__(self, categorical_action_encoding: bool, env_kwargs: dict) -> None:
        self.categorical_action_encoding = categorical_action_encoding
        self.env_kwargs = env_kwargs

    def __call__(self) -> GymEnv:
        return GymEnv(ENV_ID, categorical_action_encoding=self.categorical_action_encoding, **self.env_kwargs)


def make_grasp_env(
    *,
    num_workers: int = 1,
    seed: int | None = None,
    categorical_action_encoding: bool = False,
    mp_start_method: str | None = None,
    **env_kwargs,
) -> EnvBase:
    """The grasping env as a TorchRL env: ``GymEnv``, or a ``ParallelEnv`` of ``num_workers`` processes.

    In pixel mode a ``ToTensorImage`` turns ``pixels`` into float32 ``[*B, 3, H, W]`` in [0, 1]. ``ee_pose`` (float32
    ``[*B, 3]``), ``success`` and ``risk_area`` (bool ``[*B, 1]``) pass through unchanged, as do ``observation`` in
    state mode and the usual ``reward``, ``done``, ``terminated``, ``truncated``.

    Keyword Args:
        num_workers: 1 for a single in-process ``GymEnv``; more for a ``ParallelEnv`` over ``EnvCreator`` (call it
            under an ``if __name__ == "__main__":`` guard).
        seed: seeds the env (each worker gets its own seed derived from it); unseeded when ``None``.
        categorical_action_encoding: discrete actions as int64 indices instead of one-hot.
        mp_start_method: the ``ParallelEnv`` start method (``"fork"`` starts workers several times faster than
            TorchRL's default ``"spawn"``); ignored for one worker.
        **env_kwargs: :class:`~torchrl_lp.envs.grasp.env.JacoGraspEnv` keyword arguments (``obs_mode``, ``renderer``,
            ``continuous``, ``p_noise``, ...).

    Examples:
        >>> env = make_grasp_env(seed=0, obs_mode="state")
        >>> td = env.rollout(3)
        >>> td["next", "ee_pose"].shape, td["next", "success"].dtype, td["next", "risk_area"].shape
        (torch.Size([3, 3]), torch.bool, torch.Size([3, 1]))
        >>> env.close()
        >>> env = make_grasp_env(seed=0)
        >>> env.reset()["pixels"].shape, env.reset()["pixels"].dtype
        (torch.Size([3, 64, 64]), torch.float32)
        >>> env.close()
    """
    if isinstance(num_workers, bool) or not isinstance(num_workers, int) or num_workers < 1:
        raise ValueError(NUM_WORKERS_ERR.format(factory="make_grasp_env", value=num_workers))
    factory = _GymEnvFactory(categorical_action_encoding, dict(env_kwargs))
    if num_workers == 1:
        env: EnvBase = factory()
    else:
        env = ParallelEnv(num_workers, EnvCreator(factory), mp_start_method=mp_start_method)
    if env_kwargs.get("obs_mode", "pixels") == "pixels":
        env = TransformedEnv(env, ToTensorImage(in_keys=["pixels"]))
    if seed is not None:
        env.set_seed(seed)
    return env
