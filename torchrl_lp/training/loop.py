"""The training loop shared by every env and algorithm: collect whole episodes, mask loops, update, evaluate, log.

Read :func:`train` top to bottom: that is the whole algorithm. The rest of this module is set-up and book-keeping.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import time
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torchrl.envs.utils import ExplorationType
from tqdm.auto import tqdm

from torchrl_lp.envs.batched import check_device
from torchrl_lp.evaluation import evaluate_success
from torchrl_lp.plotting.curves import plot_learning_curve
from torchrl_lp.training.algorithms import Learner, make_learner
from torchrl_lp.training.checkpoint import (
    RunDirLock,
    check_writable,
    load_checkpoint,
    load_resumable_checkpoint,
    previous_checkpoint,
    rng_state,
    save_checkpoint,
    seed_everything,
    set_rng_state,
)
from torchrl_lp.training.collectors import DevicePolicy, check_collector, make_collector
from torchrl_lp.training.configs import BAD_VALUE_ERR, AlgoConfig, check_values, make_algo_config
from torchrl_lp.training.loggers import flat_hparams, make_logger
from torchrl_lp.training.provenance import run_provenance, with_resume
from torchrl_lp.training.run_dir import (
    CHECKPOINT_FILE,
    CONFIG_FILE,
    LEARNING_CURVE_FILE,
    Q_VALUES_FILE,
    RESULTS_FILE,
    claim_run_dir,
)
from torchrl_lp.training.tasks import Task, make_task
from torchrl_lp.training.variants import apply_variants, episode_shaping
from torchrl_lp.transforms import LoopMaskTransform

__all__ = ["algo_config", "build_task", "resolve_device", "train", "validate_config"]

STOPPED_NOTE = (
    "Training env={env} ({algo}, seed {seed}) stopped in {run_dir}. {checkpoint} Fix the cause, then rerun with "
    "resume=true and the same hydra.run.dir."
)
LAST_CHECKPOINT = "Its last checkpoint, {path}, is intact."
NO_CHECKPOINT = "It wrote no checkpoint yet: resume=true would have nothing to start from, start it again instead."
MISSING_ENV_ALGO_ERR = (
    "Config error: env={env} sets per-algorithm settings (torchrl_lp/recipes/conf/env_algo/{env}_<family>.yaml), but "
    "none for the {family} family of algo={algo}: add env_algo/{env}_{family}.yaml there (or to your --config-dir)."
)
EVAL_EXPLORATION = {"deterministic": ExplorationType.DETERMINISTIC, "random": ExplorationType.RANDOM}
STARTING_WORKER_ERR = (
    "train() was called while this process was starting as a worker process of another: under the 'spawn' and "
    "'forkserver' start methods a worker imports the script's main module, which called train() again. Put the "
    'script\'s call to train() under `if __name__ == "__main__":`.'
)
CONFIG_ERROR_OWNER = "Config error"  # how a bad ``device`` key is named by :func:`check_device`


def resolve_device(name: str) -> torch.device:
    """The torch device of the ``device`` config key: ``auto`` (CUDA when there is one, else the CPU), ``cpu``,
    ``cuda`` or ``cuda:<index>``; a device this machine does not have is refused (:func:`check_device`).

    Examples:
        >>> resolve_device("cpu")
        device(type='cpu')
    """
    return check_device(name, owner=CONFIG_ERROR_OWNER, allow_auto=True)


def validate_config(cfg: DictConfig) -> None:
    """Rejects bad values before anything is built or trained (the ``algo`` keys: :func:`algo_config`)."""
    check_values(
        [
            ("gamma", cfg.gamma, lambda v: 0.0 < v <= 1.0, "in (0, 1]"),
            ("train.episodes", cfg.train.episodes, lambda v: isinstance(v, int) and v > 0, "a positive integer"),
            ("train.num_envs", cfg.train.num_envs, lambda v: isinstance(v, int) and v > 0, "a positive integer"),
            ("eval.episodes", cfg.eval.episodes, lambda v: isinstance(v, int) and v > 0, "a positive integer"),
            (
                "eval.final_episodes",
                cfg.eval.final_episodes,
                lambda v: isinstance(v, int) and v > 0,
                "a positive integer",
            ),
            (
                "eval.final_num_envs",
                cfg.eval.final_num_envs,
                lambda v: isinstance(v, int) and v > 0,
                "a positive integer",
            ),
            ("eval.every", cfg.eval.every, lambda v: isinstance(v, int) and v > 0, "a positive integer"),
            ("checkpoint.every", cfg.checkpoint.every, lambda v: isinstance(v, int) and v > 0, "a positive integer"),
        ]
    )
    if cfg.eval.exploration not in EVAL_EXPLORATION:
        raise ValueError(
            BAD_VALUE_ERR.format(
                name="eval.exploration", rule=f"one of {list(EVAL_EXPLORATION)}", value=cfg.eval.exploration
            )
        )
    algo_config(cfg)
    # An env with per-algorithm settings declares env.algo_settings: ??? and each env_algo/<env>_<family>.yaml fills it.
    if OmegaConf.is_missing(cfg.env, "algo_settings"):
        raise ValueError(MISSING_ENV_ALGO_ERR.format(env=cfg.env.name, family=cfg.algo.family, algo=cfg.algo.name))
    check_collector(cfg.collector.name, num_envs=cfg.train.num_envs, num_workers=cfg.collector.num_workers)
    resolve_device(cfg.device)


def algo_config(cfg: DictConfig) -> AlgoConfig:
    """The learner's config of a recipe config: its ``algo`` keys (but ``name``, the run's label) and ``gamma``."""
    values = OmegaConf.to_container(cfg.algo, resolve=True)
    values.pop("name")
    return make_algo_config(values.pop("family"), gamma=float(cfg.gamma), **values)


def build_task(cfg: DictConfig) -> Task:
    """The env's task with the ``algo`` variants that change it (time-aware inputs, the greedy-loops metric)."""
    kwargs = OmegaConf.to_container(cfg.env.kwargs, resolve=True) if "kwargs" in cfg.env else {}
    return apply_variants(make_task(cfg.env.name, metric=instantiate(cfg.env.metric), **kwargs), algo_config(cfg))


def train(cfg: DictConfig, run_dir: str | Path) -> dict[str, Any]:
    """Trains one (env, algo, gamma, seed) run in ``run_dir`` and returns its ``results.json`` content.

    The run holds ``run_dir``'s lock (:class:`~torchrl_lp.training.checkpoint.RunDirLock`) throughout: a second run on
    the same directory is refused. An unwritable directory fails here, before anything is built. With worker processes
    (``collector=multisync``), a script calls it under ``if __name__ == "__main__":``, as for any multiprocessing: a
    worker imports the script, and a call made there is refused.
    """
    # The check multiprocessing makes before starting a process, made before anything is built: a worker that trains in
    # its import would fail later, and TorchRL's collector it built then hangs the worker's exit (its parent waits).
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        raise RuntimeError(STARTING_WORKER_ERR)
    validate_config(cfg)
    run_dir = check_writable(run_dir)
    with RunDirLock(run_dir):  # before the claim, so that overwrite=true cannot delete a directory another run is using
        claim_run_dir(run_dir, resume=cfg.resume, overwrite=cfg.overwrite)  # a finished run is never touched by a rerun
        if (
            cfg.resume
            and not (run_dir / CHECKPOINT_FILE).is_file()
            and not previous_checkpoint(run_dir / CHECKPOINT_FILE).is_file()
        ):
            load_checkpoint(
                run_dir / CHECKPOINT_FILE
            )  # raises the clear "no checkpoint" error before anything is built
        try:
            return train_locked(cfg, run_dir)
        except Exception as error:  # an engine that died, a full disk...: say which run stopped and how to go on
            checkpoint = next(
                (p for p in (run_dir / CHECKPOINT_FILE, previous_checkpoint(run_dir / CHECKPOINT_FILE)) if p.is_file()),
                None,
            )
            found = NO_CHECKPOINT if checkpoint is None else LAST_CHECKPOINT.format(path=checkpoint)
            error.add_note(
                STOPPED_NOTE.format(
                    env=cfg.env.name, algo=cfg.algo.name, seed=cfg.seed, run_dir=run_dir, checkpoint=found
                )
            )
            raise


def train_locked(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """:func:`train`'s body, run while the run directory's lock is held."""
    provenance = run_provenance(
        run_dir=run_dir
    )  # this start's: a resumed run keeps its first start's and lists this one
    logger = make_logger(cfg.logger, run_dir, f"{cfg.env.name}_{cfg.algo.name}_g{cfg.gamma}_s{cfg.seed}")
    OmegaConf.save(cfg, run_dir / CONFIG_FILE, resolve=True)
    logger.log_hparams(flat_hparams(cfg))
    torch.set_num_threads(cfg.torch_threads)
    seed_everything(cfg.seed)
    device = resolve_device(cfg.device)
    task = build_task(cfg)
    in_process = cfg.collector.name == "sync"
    env = task.make_env(
        cfg.train.num_envs if in_process else 1, cfg.seed
    )  # the sync collector's env; else the specs only
    learner = make_learner(task, env, algo_config(cfg)).to(device)  # in place: the optimiser keeps the same parameters
    if not in_process:
        env.close()  # worker processes build their own envs
    eval_env = task.eval_env(cfg.eval.num_envs, cfg.seed + 1)
    loop_mask = LoopMaskTransform(task.metric)
    shape_rewards = episode_shaping(task, algo_config(cfg))  # living / revisit penalties; the identity by default
    iterations = math.ceil(cfg.train.episodes / cfg.train.num_envs)
    state = {
        "iteration": 0,
        "episodes": 0,
        "frames": 0,
        "env_frames": 0,
        "eval_frames": 0,
        "wall_time_s": 0.0,
        "history": [],
        "provenance": provenance,
    }
    collector = None
    try:
        collector = make_collector(
            cfg.collector.name,
            task.make_env,
            learner.policy,
            env=env if in_process else None,
            num_envs=cfg.train.num_envs,
            max_steps=task.max_steps,
            seed=cfg.seed,
            total_frames=iterations * cfg.train.num_envs * task.max_steps,
            num_workers=cfg.collector.num_workers,
            ray_address=cfg.collector.ray_address,
            worker_cpus=cfg.collector.worker_cpus,
            device=device,
        )
        if cfg.resume:  # after the collector, whose construction runs the policy once (and so draws random numbers)
            state = restore(run_dir / CHECKPOINT_FILE, learner)
            state["provenance"] = with_resume(state.get("provenance"), provenance)
            if not in_process:
                collector.update_policy_weights_()
        started = time.perf_counter() - state["wall_time_s"]
        batches = iter(collector)
        with tqdm(
            total=iterations,
            initial=state["iteration"],
            desc=f"{cfg.env.name}/{cfg.algo.name} seed {cfg.seed}",
            disable=not cfg.progress,
        ) as progress:
            for iteration in range(state["iteration"], iterations):
                collector.set_seed(cfg.seed * 100_003 + iteration)  # env randomness is a function of (seed, iteration)
                episodes = shape_rewards(loop_mask(next(batches)))
                state["env_frames"] += collector.frames_stepped
                metrics = learner.update(episodes.to(device))
                if (
                    not in_process
                ):  # worker processes / Ray actors act with a copy; the sync collector shares the policy
                    collector.update_policy_weights_()
                row = record_iteration(
                    cfg, task, learner, eval_env, episodes, metrics, loop_mask.last_loop_rate, state, iteration
                )
                state["wall_time_s"] = row["wall_time_s"] = time.perf_counter() - started
                for name, value in row.items():
                    logger.log_scalar(name, value, step=state["episodes"])
                state["iteration"] = iteration + 1
                if state["iteration"] % cfg.checkpoint.every == 0 or state["iteration"] == iterations:
                    save_checkpoint(checkpoint_state(state, learner), run_dir / CHECKPOINT_FILE)
                progress.set_postfix(success=row.get("eval_success", float("nan")), loops=f"{row['loop_rate']:.2f}")
                progress.update()
    finally:
        if collector is not None:
            collector.shutdown()  # closes the training env(s) and worker processes; engine-backed envs hold processes
        elif in_process:
            env.close()
        eval_env.close()
    return finish(cfg, task, learner, state, run_dir)


def record_iteration(
    cfg,
    task: Task,
    learner: Learner,
    eval_env,
    episodes,
    metrics,
    loop_rate: float,
    state: dict[str, Any],
    iteration: int,
) -> dict[str, Any]:
    """Advances the counters and appends this iteration's row (evaluation included, when due) to the history."""
    state["episodes"] += cfg.train.num_envs
    state["frames"] += episodes.batch_size.numel()
    row = {
        "iteration": iteration + 1,
        "episodes": state["episodes"],
        "frames": state["frames"],
        "loss": metrics["loss"],
        "loop_rate": loop_rate,
        "train_success": float(episodes["next", "success"].float().sum() / cfg.train.num_envs),
    }
    if (iteration + 1) % cfg.eval.every == 0:
        eval_env.set_seed(cfg.seed * 100_003 + iteration + 50_000_017)
        row["eval_success"] = evaluate(cfg, task, learner, eval_env, cfg.eval.episodes, state).success_rate
    if task.exact_success is not None and getattr(learner, "tabular", False):
        row["exact_success"] = task.exact_success(learner.q_table())
    state["history"].append(row)
    return row


def evaluate(cfg, task: Task, learner: Learner, env, episodes: int, state: dict[str, Any]):
    """:func:`evaluate_success` of the greedy policy (on the learner's device); adds the engine steps it took to
    ``state["eval_frames"]``."""
    policy = DevicePolicy(learner.greedy, env.device, next(learner.parameters()).device)
    result = evaluate_success(
        env,
        policy,
        episodes=episodes,
        max_steps=task.max_steps,
        exploration_type=EVAL_EXPLORATION[cfg.eval.exploration],
    )
    state["eval_frames"] += result.frames
    return result


def checkpoint_state(state: dict[str, Any], learner: Learner) -> dict[str, Any]:
    return {**state, "learner": learner.state_dict(), "optimizer": learner.optimizer.state_dict(), "rng": rng_state()}


def restore(path: Path, learner: Learner) -> dict[str, Any]:
    checkpoint = load_resumable_checkpoint(path)
    learner.load_state_dict(checkpoint.pop("learner"))
    learner.optimizer.load_state_dict(checkpoint.pop("optimizer"))
    set_rng_state(checkpoint.pop("rng"))
    return checkpoint


def finish(cfg: DictConfig, task: Task, learner: Learner, state: dict[str, Any], run_dir: Path) -> dict[str, Any]:
    """The final 1000-episode evaluation, results.json, and the plots."""
    final_env = task.eval_env(cfg.eval.final_num_envs, cfg.seed + 999_983)
    try:
        final = evaluate(cfg, task, learner, final_env, cfg.eval.final_episodes, state)
    finally:
        final_env.close()
    results = {
        "env": cfg.env.name,
        "algo": cfg.algo.name,
        "gamma": float(cfg.gamma),
        "seed": int(cfg.seed),
        "success_rate": final.success_rate,
        "ci_low": final.ci_low,
        "ci_high": final.ci_high,
        "eval_episodes": final.episodes,
        "eval_exploration": cfg.eval.exploration,
        "mean_episode_length": final.mean_length,
        "risky_success_fraction": final.risky_success_fraction,
        "train_episodes": state["episodes"],
        "train_frames": state["frames"],
        "env_frames": state["env_frames"],
        "eval_frames": state["eval_frames"],
        "wall_time_s": state["wall_time_s"],
        "history": state["history"],
        "provenance": state["provenance"],
    }
    if task.final_analysis is not None:
        q_table = learner.q_table() if getattr(learner, "tabular", False) else None
        results.update(
            task.final_analysis(
                q_table, gamma=float(cfg.gamma), plot_path=run_dir / Q_VALUES_FILE if cfg.plots else None
            )
        )
    if cfg.plots:
        plot_learning_curve(
            state["history"],
            run_dir / LEARNING_CURVE_FILE,
            title=f"{cfg.env.name} {cfg.algo.name} gamma={cfg.gamma} seed={cfg.seed}",
            optimum=task.optimal_success_rate,
        )
    (run_dir / RESULTS_FILE).write_text(json.dumps(results, indent=2))
    return results
