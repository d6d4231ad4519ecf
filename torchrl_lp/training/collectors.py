"""The training loop's TorchRL collectors: one process, local worker processes, or Ray actors.

Every kind yields the same thing each iteration: one ``max_steps``-frame row per env, each row starting with a reset
(``reset_at_each_iter=True``), so that :func:`~torchrl_lp.training.episodes.first_episodes` takes one complete episode
per env and the loop masks are exact whatever the collector. Workers split ``num_envs`` evenly and run the policy
themselves; the loop sends them the new weights after every update (:meth:`update_policy_weights_`).

- ``"sync"``: :class:`~torchrl.collectors.Collector` in this process (engine envs with ``num_envs > 1`` step in a
  ``ParallelEnv``);
- ``"multisync"``: :class:`~torchrl.collectors.MultiSyncCollector`, one process per worker on this machine;
- ``"ray"``: :class:`~torchrl.collectors.distributed.RayCollector`, one Ray actor per worker, on a local Ray instance
  (this machine's CPUs, no dashboard) or on the cluster at ``ray_address``. Needs ``pip install torchrl-lp[ray]``.
"""

from __future__ import annotations

import os
from typing import Callable

import torch
from tensordict import TensorDictBase
from torchrl.collectors import BaseCollector, Collector, MultiSyncCollector
from torchrl.envs import EnvBase

__all__ = ["COLLECTORS", "WorkerEnvFactory", "WorkerTrajIds", "check_collector", "make_collector"]

COLLECTORS = ("sync", "multisync", "ray")
UNKNOWN_COLLECTOR_ERR = "Unknown collector {name!r}; choose one of {choices}."
WORKERS_ERR = "collector {name!r}: collector.num_workers must be a positive integer, got {num_workers!r}."
UNEVEN_SPLIT_ERR = "collector {name!r}: train.num_envs={num_envs} must be a multiple of collector.num_workers={num_workers}."
RAY_MISSING_ERR = "collector 'ray' needs Ray: pip install 'torchrl-lp[ray]' (or pip install 'ray>=2.60')."
RAY_CPUS_ERR = "collector 'ray': worker_cpus must be > 0, got {value!r}."
TRAJ_IDS = ("collector", "traj_ids")


class WorkerEnvFactory:
    """Builds one worker's envs inside the worker and seeds that process's torch RNG, which samples its actions.

    Worker ``w`` gets env seed ``seed + w * num_envs`` (its sub-envs count on from there) and torch seed
    ``seed * 1_000 + w``, so a run with the same seed collects the same data. Picklable, as multi-process and Ray
    collectors require.

    Examples:
        >>> from torchrl_lp.envs.cliff import SlipCliffEnv
        >>> def make_env(num_envs, seed):
        ...     return SlipCliffEnv(batch_size=[num_envs], seed=seed)
        >>> WorkerEnvFactory(make_env, num_envs=2, seed=0, worker=1)().batch_size
        torch.Size([2])
    """

    def __init__(self, make_env: Callable[[int, int | None], EnvBase], *, num_envs: int, seed: int, worker: int):
        self.make_env, self.num_envs, self.seed, self.worker = make_env, num_envs, seed, worker

    def __call__(self) -> EnvBase:
        torch.manual_seed(self.seed * 1_000 + self.worker)
        return self.make_env(self.num_envs, self.seed + self.worker * self.num_envs)


class WorkerTrajIds:
    """A ``RayCollector`` postproc: makes trajectory ids unique across workers.

    Each Ray worker runs its own ``Collector``, which numbers trajectories from 0, so two workers' episodes share ids;
    :class:`~torchrl_lp.transforms.LoopMaskTransform` would (rightly) refuse them. The synchronous ``RayCollector``
    stacks the workers' batches along a new leading dim, and worker ``w``'s id ``i`` becomes ``i * num_workers + w``.

    Examples:
        >>> from tensordict import TensorDict
        >>> batch = TensorDict({("collector", "traj_ids"): torch.tensor([[0, 0, 1], [0, 1, 1]])}, [2, 3])
        >>> WorkerTrajIds(2)(batch)["collector", "traj_ids"]
        tensor([[0, 0, 2],
                [1, 3, 3]])
    """

    def __init__(self, num_workers: int):
        self.num_workers = num_workers

    def __call__(self, batch: TensorDictBase) -> TensorDictBase:
        ids = batch.get(TRAJ_IDS)
        worker = torch.arange(self.num_workers, dtype=ids.dtype).reshape(-1, *([1] * (ids.ndim - 1)))
        batch.set(TRAJ_IDS, ids * self.num_workers + worker)
        return batch


def check_collector(name: str, *, num_envs: int, num_workers: int) -> None:
    """Raises a clear error for an unknown collector or ``num_envs`` that ``num_workers`` cannot split evenly."""
    if name not in COLLECTORS:
        raise ValueError(UNKNOWN_COLLECTOR_ERR.format(name=name, choices=list(COLLECTORS)))
    if name == "sync":
        return
    if isinstance(num_workers, bool) or not isinstance(num_workers, int) or num_workers < 1:
        raise ValueError(WORKERS_ERR.format(name=name, num_workers=num_workers))
    if num_envs % num_workers:
        raise ValueError(UNEVEN_SPLIT_ERR.format(name=name, num_envs=num_envs, num_workers=num_workers))


def make_collector(
    name: str,
    make_env: Callable[[int, int | None], EnvBase],
    policy,
    *,
    env: EnvBase | None = None,
    num_envs: int,
    max_steps: int,
    seed: int,
    total_frames: int,
    num_workers: int = 1,
    ray_address: str | None = None,
    worker_cpus: float | None = None,
) -> BaseCollector:
    """A collector whose every batch holds one whole episode per env (see the module docstring).

    Args:
        name: ``"sync"``, ``"multisync"`` or ``"ray"``.
        make_env: ``(num_envs, seed) -> EnvBase``, e.g. a :class:`~torchrl_lp.training.tasks.Task`'s ``make_env``.
        policy: the exploring policy.

    Keyword Args:
        env: ``"sync"``: an already built ``make_env(num_envs, seed)`` to collect from (default: builds it).
        num_envs: envs in all (one episode each per batch); split evenly over ``num_workers``.
        max_steps: the env's step limit: one row of this many frames holds an episode.
        seed: the run's seed (the envs' seeds; the loop also reseeds them every iteration with ``set_seed``).
        total_frames: frames to collect in all.
        num_workers: ``"multisync"`` / ``"ray"``: worker processes or actors (ignored by ``"sync"``).
        ray_address: ``"ray"``: an existing cluster's address; ``None`` starts a local Ray instance.
        worker_cpus: ``"ray"``: CPUs each actor asks for. Defaults to 1 on a cluster and, locally, to this machine's
            CPUs shared among the workers (at most 1), so that any number of workers can be scheduled.

    Examples:
        >>> from torchrl_lp.envs.cliff import SlipCliffEnv
        >>> from torchrl.envs.utils import RandomPolicy
        >>> def make_env(num_envs, seed):
        ...     return SlipCliffEnv(batch_size=[num_envs], seed=seed)
        >>> collector = make_collector("sync", make_env, RandomPolicy(make_env(4, 0).action_spec), num_envs=4,
        ...                            max_steps=30, seed=0, total_frames=120)
        >>> next(iter(collector)).shape
        torch.Size([4, 30])
        >>> collector.shutdown()
    """
    check_collector(name, num_envs=num_envs, num_workers=num_workers)
    frames_per_batch = num_envs * max_steps
    common = dict(frames_per_batch=frames_per_batch, total_frames=total_frames, reset_at_each_iter=True)
    if name == "sync":
        return Collector(env if env is not None else make_env(num_envs, seed), policy, auto_register_policy_transforms=False, **common)
    factories = [WorkerEnvFactory(make_env, num_envs=num_envs // num_workers, seed=seed, worker=w) for w in range(num_workers)]
    if name == "multisync":
        return MultiSyncCollector(factories, policy, **common)
    try:
        from torchrl.collectors.distributed import RayCollector
        import ray  # noqa: F401  (RayCollector imports lazily; fail here, clearly)
    except ImportError as err:
        raise ImportError(RAY_MISSING_ERR) from err
    if worker_cpus is None:
        worker_cpus = 1.0 if ray_address else min(1.0, (os.cpu_count() or 1) / num_workers)
    if not worker_cpus > 0:
        raise ValueError(RAY_CPUS_ERR.format(value=worker_cpus))
    init = {"address": ray_address} if ray_address else {"num_cpus": os.cpu_count(), "include_dashboard": False}
    collector = RayCollector(
        factories,
        policy,
        **common,
        sync=True,  # one batch from every worker per iteration, stacked: the loop's "one episode per env"
        num_collectors=num_workers,
        collector_kwargs={"auto_register_policy_transforms": False},
        ray_init_config=init,
        remote_configs={"num_cpus": worker_cpus, "num_gpus": 0},
        postproc=WorkerTrajIds(num_workers),
    )
    collector.update_policy_weights_()  # the actors start from the policy's current weights
    return collector
