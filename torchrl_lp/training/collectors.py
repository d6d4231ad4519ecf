"""The training loop's collectors: one process, local worker processes, or Ray actors.

Every kind yields the same thing each iteration: one whole episode per env, every env reset at the start of the
iteration, as one flat batch (episode after episode, time order within each) carrying ``("collector", "traj_ids")``, so
that the loop masks are exact whatever the collector. Each yields :attr:`frames_stepped`, the engine steps its last
batch cost.

- ``"sync"``: :class:`EpisodeCollector` in this process: it steps an env only while its episode runs (finished slots
  are skipped with TorchRL's partial steps, ``"_step"``), so the frames stepped are the frames learnt;
- ``"multisync"``: :class:`~torchrl.collectors.MultiSyncCollector`, one process per worker on this machine;
- ``"ray"``: :class:`~torchrl.collectors.distributed.RayCollector`, one Ray actor per worker, on a local Ray instance
  (this machine's CPUs, no dashboard) or on the cluster at ``ray_address``. Needs ``pip install torchrl-lp[ray]``.

The worker kinds collect ``max_steps`` frames per env (``reset_at_each_iter=True``) and keep each env's first episode
(:func:`~torchrl_lp.training.episodes.first_episodes`; :class:`FirstEpisodes`): TorchRL's worker collectors have no
"stop this env at its episode's end". Workers split ``num_envs`` evenly and run the policy themselves; the loop sends
them the new weights after every update (:meth:`update_policy_weights_`).
"""

from __future__ import annotations

import contextlib
import gc
import multiprocessing.connection
import os
import traceback
from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from torchrl.collectors import BaseCollector, MultiSyncCollector
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from torchrl_lp._torchrl_compat import worker_weight_sync_schemes
from torchrl_lp.training.episodes import first_episodes

__all__ = [
    "COLLECTORS",
    "DevicePolicy",
    "EpisodeCollector",
    "FirstEpisodes",
    "WorkerEnvFactory",
    "WorkerTrajIds",
    "check_collector",
    "make_collector",
]

COLLECTORS = ("sync", "multisync", "ray")
UNKNOWN_COLLECTOR_ERR = "Unknown collector {name!r}; choose one of {choices}."
WORKERS_ERR = "collector {name!r}: collector.num_workers must be a positive integer, got {num_workers!r}."
UNEVEN_SPLIT_ERR = (
    "collector {name!r}: train.num_envs={num_envs} must be a multiple of collector.num_workers={num_workers}."
)
RAY_MISSING_ERR = "collector 'ray' needs Ray: pip install 'torchrl-lp[ray]' (or pip install 'ray>=2.60')."
RAY_CPUS_ERR = "collector 'ray': worker_cpus must be > 0, got {value!r}."
TRAJ_IDS = ("collector", "traj_ids")
DONE = ("next", "done")


class DevicePolicy:
    """Runs ``policy`` on ``device`` for tensordicts that live on ``env_device``: moves the policy's inputs there once
    per call and its outputs back (nothing moves when the devices agree).

    Examples:
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> policy = DevicePolicy(TensorDictModule(lambda x: x + 1, ["x"], ["y"]), "cpu", "cpu")
        >>> policy(TensorDict({"x": torch.zeros(3)}, [3]))["y"].tolist()
        [1.0, 1.0, 1.0]
    """

    def __init__(self, policy, env_device, device):
        self.policy, self.env_device, self.device = (
            policy,
            torch.device(env_device or "cpu"),
            torch.device(device or "cpu"),
        )

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        if self.device == self.env_device:
            return self.policy(td)
        acted = self.policy(td.select(*self.policy.in_keys, strict=False).to(self.device))
        return td.update(acted.select(*self.policy.out_keys).to(self.env_device))


class EpisodeCollector:
    """Collects one whole episode per env per batch, stepping an env only while its episode runs.

    Each batch resets every env, then steps the envs whose episode is still running: the policy acts for all of them
    at once (one call per step, so its random draws do not depend on which slots are live), and a finished slot is left
    out of the env's step with TorchRL's partial-step mask ``"_step"`` (a ``ParallelEnv`` or a batched engine env then
    skips its engine). Every transition of the batch is learnt from: :attr:`frames_stepped` equals the batch size.
    Reseeding with :meth:`set_seed` before a batch makes it a function of that seed and the policy alone, which is
    what makes a resumed run continue exactly.

    Args:
        env: a batched env (``batch_size=[N]``, or ``[]`` for one) whose episodes end within ``max_steps`` steps.
        policy: the exploring policy (run under ``ExplorationType.RANDOM``, without gradients).

    Keyword Args:
        max_steps (int): the env's step limit.
        batches (int): batches to yield when iterated (default: without end).
        device: where the policy runs; the policy's inputs are moved there once per step and its outputs back to the
            env's device (the episodes stay where the env is). Default: the env's device.

    Examples:
        >>> from torchrl_lp.envs.cliff import SlipCliffEnv
        >>> from torchrl.envs.utils import RandomPolicy
        >>> env = SlipCliffEnv(batch_size=[4], seed=0)
        >>> collector = EpisodeCollector(env, RandomPolicy(env.action_spec), max_steps=30, batches=1)
        >>> episodes = next(iter(collector))
        >>> int(episodes["next", "done"].sum()), collector.frames_stepped == episodes.batch_size.numel()
        (4, True)
        >>> collector.shutdown()
    """

    UNFINISHED_ERR = (
        "EpisodeCollector: env slots {slots} were still running after max_steps={max_steps} steps; the env must end "
        "every episode within its step limit (a truncation)."
    )

    def __init__(self, env: EnvBase, policy, *, max_steps: int, batches: int | None = None, device=None):
        self.env, self.max_steps, self.batches = env, max_steps, batches
        self.policy = DevicePolicy(policy, env.device, env.device if device is None else device)
        self.num_envs = max(1, env.batch_size.numel())
        self.frames_stepped = 0
        self._next_traj_id = 0
        self._step_keys = [*env.action_keys, *env.full_state_spec.keys(True, True)]

    def set_seed(self, seed: int) -> None:
        self.env.set_seed(seed)

    def update_policy_weights_(self) -> None:
        """Nothing to send: the collector acts with the learner's own policy."""

    def shutdown(self) -> None:
        self.env.close()

    def __iter__(self):
        count = 0
        while self.batches is None or count < self.batches:
            yield self.collect()
            count += 1

    @torch.no_grad()
    def collect(self) -> TensorDictBase:
        """One whole episode per env, as a flat batch (env after env, time order within each)."""
        env, shape = self.env, self.env.batch_size
        live = torch.ones(shape, dtype=torch.bool, device=env.device)
        steps, stepped = [], []
        with set_exploration_type(ExplorationType.RANDOM):
            td = env.reset()
            for _ in range(self.max_steps):
                td = self.policy(td)
                # A step reads the action and the env's state, nothing else: stepping only those keeps the partial
                # step's placeholders for skipped slots (a ParallelEnv copies them from its input) to the base env's own
                # keys.
                step_input = td.select(*self._step_keys)
                if not bool(live.all()):
                    step_input.set("_step", live)
                td.set("next", env.step(step_input).get("next"))
                steps.append(td)
                stepped.append(live)
                live = live & ~td.get(DONE).reshape(shape)
                if not bool(live.any()):
                    break
                td = step_mdp(td, exclude_action=False)
        if bool(live.any()):
            raise RuntimeError(
                self.UNFINISHED_ERR.format(
                    slots=live.reshape(-1).nonzero().squeeze(-1).tolist()[:10], max_steps=self.max_steps
                )
            )
        stepped = torch.stack(stepped, -1)
        episodes = torch.stack(steps, len(shape))[stepped]
        slots = torch.arange(self.num_envs, device=env.device).reshape(*shape, 1).expand(stepped.shape)[stepped]
        episodes.set(TRAJ_IDS, slots + self._next_traj_id)
        self._next_traj_id += self.num_envs
        self.frames_stepped = episodes.batch_size.numel()
        return episodes


class FirstEpisodes:
    """Wraps a TorchRL collector of ``max_steps``-frame rows (``reset_at_each_iter=True``): yields each row's first
    episode, flat, as :class:`EpisodeCollector` does, and counts every frame the workers stepped.

    Examples:
        >>> from torchrl.collectors import Collector
        >>> from torchrl.envs.utils import RandomPolicy
        >>> from torchrl_lp.envs.cliff import SlipCliffEnv
        >>> env = SlipCliffEnv(batch_size=[4], seed=0)
        >>> rows = Collector(
        ...     env, RandomPolicy(env.action_spec), frames_per_batch=120, total_frames=120, reset_at_each_iter=True
        ... )
        >>> collector = FirstEpisodes(rows)
        >>> episodes = next(iter(collector))
        >>> int(episodes["next", "done"].sum()), collector.frames_stepped
        (4, 120)
        >>> collector.shutdown()
    """

    # TorchRL's own wording, for the death it finds when it polls its workers first.
    WORKER_DIED_ERR = "The collector's {workers} died: {error}"

    def __init__(self, collector: BaseCollector):
        self.collector = collector
        self.frames_stepped = 0

    def set_seed(self, seed: int) -> None:
        with self._naming_dead_workers():
            self.collector.set_seed(seed)

    def update_policy_weights_(self) -> None:
        with self._naming_dead_workers():
            self.collector.update_policy_weights_()

    def shutdown(self) -> None:
        self.collector.shutdown()

    def __iter__(self):
        batches = iter(self.collector)
        while True:
            with self._naming_dead_workers():
                batch = next(batches, None)
            if batch is None:
                return
            self.frames_stepped = batch.batch_size.numel()
            yield first_episodes(batch)

    @contextlib.contextmanager
    def _naming_dead_workers(self):
        """A killed worker process (SIGKILL, the OOM killer) can break its pipe before TorchRL polls the workers: the
        pipe's error then says nothing of which worker died. Name it, with its exit code, as TorchRL does."""
        try:
            yield
        except (ConnectionError, EOFError) as error:
            dead = [
                f"worker {i} (exit code {code})"
                for i, code in enumerate(_exit_codes(self.collector))
                if code is not None
            ]
            if not dead:
                raise
            raise RuntimeError(self.WORKER_DIED_ERR.format(workers=", ".join(dead), error=error)) from error


def _exit_codes(collector, *, wait_s: float = 2.0) -> list[int | None]:
    """The exit code of each worker process of ``collector`` (None: running or closed); none without processes. A
    dead worker's pipe can close a moment before its exit can be read: wait up to ``wait_s`` for one to end."""
    processes = [None if getattr(process, "_closed", False) else process for process in getattr(collector, "procs", ())]
    sentinels = [process.sentinel for process in processes if process is not None]
    if sentinels:
        multiprocessing.connection.wait(sentinels, timeout=wait_s)
    return [None if process is None else process.exitcode for process in processes]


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
    device=None,
) -> EpisodeCollector | FirstEpisodes:
    """A collector whose every batch holds one whole episode per env, flat (see the module docstring).

    Args:
        name: ``"sync"``, ``"multisync"`` or ``"ray"``.
        make_env: ``(num_envs, seed) -> EnvBase``, e.g. a :class:`~torchrl_lp.training.tasks.Task`'s ``make_env``.
        policy: the exploring policy.

    Keyword Args:
        env: ``"sync"``: an already built ``make_env(num_envs, seed)`` to collect from (default: builds it).
        num_envs: envs in all (one episode each per batch); split evenly over ``num_workers``.
        max_steps: the env's step limit: one row of this many frames holds an episode.
        seed: the run's seed (the envs' seeds; the loop also reseeds them every iteration with ``set_seed``).
        total_frames: frames to collect in all (at most ``num_envs * max_steps`` per batch).
        num_workers: ``"multisync"`` / ``"ray"``: worker processes or actors (ignored by ``"sync"``).
        ray_address: ``"ray"``: an existing cluster's address; ``None`` starts a local Ray instance.
        worker_cpus: ``"ray"``: CPUs each actor asks for. Defaults to 1 on a cluster and, locally, to this machine's
            CPUs shared among the workers (at most 1), so that any number of workers can be scheduled.
        device: ``"sync"``: where the policy runs (see :class:`EpisodeCollector`); workers act on their own CPU.

    Examples:
        >>> from torchrl_lp.envs.cliff import SlipCliffEnv
        >>> from torchrl.envs.utils import RandomPolicy
        >>> def make_env(num_envs, seed):
        ...     return SlipCliffEnv(batch_size=[num_envs], seed=seed)
        >>> collector = make_collector("sync", make_env, RandomPolicy(make_env(4, 0).action_spec), num_envs=4,
        ...                            max_steps=30, seed=0, total_frames=120)
        >>> int(next(iter(collector))["next", "done"].sum())
        4
        >>> collector.shutdown()
    """
    check_collector(name, num_envs=num_envs, num_workers=num_workers)
    frames_per_batch = num_envs * max_steps
    if name == "sync":
        return EpisodeCollector(
            env if env is not None else make_env(num_envs, seed),
            policy,
            max_steps=max_steps,
            batches=-(-total_frames // frames_per_batch),
            device=device,
        )
    common = dict(frames_per_batch=frames_per_batch, total_frames=total_frames, reset_at_each_iter=True)
    factories = [
        WorkerEnvFactory(make_env, num_envs=num_envs // num_workers, seed=seed, worker=w) for w in range(num_workers)
    ]
    if name == "multisync":
        try:
            return FirstEpisodes(
                MultiSyncCollector(factories, policy, weight_sync_schemes=worker_weight_sync_schemes(policy), **common)
            )
        except Exception as err:
            # A worker that died before it started leaves a half-built collector in the traceback's frames. Left to
            # the interpreter's exit, its weight-sync scheme's __del__ starts a thread there and hangs the process:
            # collected now instead (the traceback keeps its lines, not its locals).
            traceback.clear_frames(err.__traceback__)
            gc.collect()
            raise
    try:
        import ray  # noqa: F401  (RayCollector imports lazily; fail here, clearly)
        from torchrl.collectors.distributed import RayCollector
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
    return FirstEpisodes(collector)
