"""Environments for success-rate RL, each with a binary success reward and a privileged key for the loop mask.

Every env (native TorchRL or gymnasium behind ``GymEnv``) emits, per step:

- the policy's observation (``observation`` / ``pixels``),
- a privileged key for the similarity metric (``position`` or ``ee_pose``), used in training only,
- ``success`` (bool, shape ``[*batch, 1]``): True exactly on the step that reaches the goal,
- ``risk_area`` (bool, shape ``[*batch, 1]``): True while the agent is in the env's dangerous area (slip cells, the
  monster's line of fire, the noisy area), so that evaluation can tell which route an episode took,
- a binary reward (1 only on reaching the goal), ``terminated`` on goal or failure and ``truncated`` on timeout.

The gymnasium ids are registered on import of this package. The ViZDoom and PyBullet envs are imported lazily, so that
``import torchrl_lp.envs`` starts neither engine.
"""

from __future__ import annotations

import importlib

import gymnasium as gym

NO_ATTRIBUTE_ERR = "module 'torchrl_lp.envs' has no attribute {name!r}"

_GYM_IDS = {
    "torchrl_lp/SlipCliff-v0": "torchrl_lp.envs.cliff_gym:SlipCliffGymEnv",
    "torchrl_lp/DoomTwoRoutes-v0": "torchrl_lp.envs.doom.env:DoomTwoRoutesEnv",
    "torchrl_lp/JacoGrasp-v0": "torchrl_lp.envs.grasp.env:JacoGraspEnv",
}
for _env_id, _entry_point in _GYM_IDS.items():
    if _env_id not in gym.registry:
        gym.register(id=_env_id, entry_point=_entry_point)

_LAZY = {
    "SlipCliffEnv": "torchrl_lp.envs.cliff",
    "DEFAULT_LAYOUT": "torchrl_lp.envs.cliff",
    "SlipCliffGymEnv": "torchrl_lp.envs.cliff_gym",
    "DoomTwoRoutesEnv": "torchrl_lp.envs.doom.env",
    "BatchedDoomEnv": "torchrl_lp.envs.doom.batched",
    "BatchedGraspEnv": "torchrl_lp.envs.grasp.batched",
    "JacoGraspEnv": "torchrl_lp.envs.grasp.env",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(NO_ATTRIBUTE_ERR.format(name=name))
