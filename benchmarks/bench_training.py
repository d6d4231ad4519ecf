"""Training speed on the default slip cliff (issue 4, "Benchmarks"), measured in this run:

1. Loop-Penalty overhead per training iteration, for QL, MC and PPO: the loop of ``torchrl_lp.training.train``
   (``EpisodeCollector``: one whole episode per env -> ``LoopMaskTransform`` -> ``learner.update``) with LP on,
   against the same loop of the plain algorithm (LP off, no mask computed), run side by side with the order alternating
   every iteration so that machine load hits both alike. Target: at most 5 % per iteration.
   Because the two runs learn differently, their episodes (and so their update sizes) differ. The script therefore also
   times the LP part alone on the SAME batch: ``mask + LP update`` of the LP run against the update of a plain twin
   learner on a copy of that batch.
2. Time to solve: QL-LP (gamma 1, the default config) through ``train`` with a 10-episode evaluation after every update,
   for several seeds: the wall seconds and episodes at which the 10-episode evaluated success first reaches 0.99, and at
   which the exact greedy success (``exact_success``, from the cliff's exact oracle) first does; median over seeds.

Run outputs go to a temporary directory. Run:
``python benchmarks/bench_training.py [--iterations 80] [--seeds 5] [--episodes N]`` (``--episodes``: the training
budget of each time-to-solve run; default: the config's ``train.episodes``).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import tempfile
import time
import warnings
from pathlib import Path

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
warnings.filterwarnings("ignore", category=DeprecationWarning)
warnings.filterwarnings("ignore", message="The env passed to Collector is missing transforms", category=FutureWarning)

import torch  # noqa: E402
from hydra import compose, initialize_config_dir  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from torchrl_lp.recipes import CONFIG_DIR as RECIPES_CONFIG_DIR  # noqa: E402
from torchrl_lp.training import make_learner, train  # noqa: E402
from torchrl_lp.training.checkpoint import seed_everything  # noqa: E402
from torchrl_lp.training.collectors import EpisodeCollector  # noqa: E402
from torchrl_lp.training.loop import algo_config, build_task  # noqa: E402
from torchrl_lp.transforms import LoopMaskTransform  # noqa: E402

CONFIG_DIR = str(RECIPES_CONFIG_DIR)
FAMILIES = (("QL", "ql", "ql_lp"), ("MC", "mc", "mc_lp"), ("PPO", "ppo", "ppo_lp"))
WARMUP_ITERATIONS = 3
SOLVED = 0.99
OVERHEAD_TARGET = 0.05


def compose_config(*overrides: str) -> DictConfig:
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(config_name="config", overrides=["progress=false", "plots=false", *overrides])


class TimedRun:
    """One training run built as ``train`` builds it, stepped one iteration at a time with each stage timed."""

    def __init__(self, cfg: DictConfig):
        seed_everything(cfg.seed)
        self.seed = cfg.seed
        self.task = build_task(cfg)
        env = self.task.make_env(cfg.train.num_envs, cfg.seed)
        config = algo_config(cfg)
        self.learner = make_learner(self.task, env, config)
        # The plain algorithm needs no mask (train() still computes one, for its loop_rate log).
        self.loop_mask = LoopMaskTransform(self.task.metric) if config.loop_penalty else None
        self.collector = EpisodeCollector(env, self.learner.policy, max_steps=self.task.max_steps)
        self.batches = iter(self.collector)

    def twin(self, cfg: DictConfig):
        """A learner of ``cfg``'s algorithm on this run's env, to time its update on this run's batches."""
        seed_everything(cfg.seed)
        return make_learner(self.task, self.task.make_env(cfg.train.num_envs, cfg.seed), algo_config(cfg))

    def iteration(self, index: int, twin=None) -> dict[str, float]:
        """One iteration of train()'s loop; seconds per stage, and ``twin_update`` on a copy of the same batch (the copy
        and the twin's update are not part of ``iteration``)."""
        start = time.perf_counter()
        self.collector.set_seed(self.seed * 100_003 + index)
        episodes = next(self.batches)
        collected = time.perf_counter()
        timings = {"collect": collected - start, "transitions": float(episodes.batch_size.numel())}
        twin_first = index % 2 == 1  # alternate which of the pair runs first on the batch
        copy = episodes.clone() if twin is not None else None
        if twin is not None and twin_first:
            timings["twin_update"] = timed(twin.update, copy)
        masked_start = time.perf_counter()
        if self.loop_mask is not None:
            episodes = self.loop_mask(episodes)
        masked = time.perf_counter()
        self.learner.update(episodes)
        timings["mask"], timings["update"] = masked - masked_start, time.perf_counter() - masked
        timings["iteration"] = timings["collect"] + timings["mask"] + timings["update"]
        if twin is not None and not twin_first:
            timings["twin_update"] = timed(twin.update, copy)
        return timings

    def shutdown(self) -> None:
        self.collector.shutdown()


def timed(fn, *args) -> float:
    start = time.perf_counter()
    fn(*args)
    return time.perf_counter() - start


def median_of(rows: list[dict[str, float]], key: str) -> float:
    return statistics.median(row[key] for row in rows[WARMUP_ITERATIONS:])


def bench_lp_overhead(family: str, plain_algo: str, lp_algo: str, iterations: int) -> None:
    plain_cfg, lp_cfg = compose_config(f"algo={plain_algo}"), compose_config(f"algo={lp_algo}")
    plain_run, lp_run = TimedRun(plain_cfg), TimedRun(lp_cfg)
    plain_twin = lp_run.twin(plain_cfg)
    plain_rows, lp_rows = [], []
    for index in range(iterations):
        if index % 2 == 0:  # alternate the order so that neither run always goes first
            lp_rows.append(lp_run.iteration(index, twin=plain_twin))
            plain_rows.append(plain_run.iteration(index))
        else:
            plain_rows.append(plain_run.iteration(index))
            lp_rows.append(lp_run.iteration(index, twin=plain_twin))
    plain_run.shutdown()
    lp_run.shutdown()

    plain_iter, lp_iter = median_of(plain_rows, "iteration"), median_of(lp_rows, "iteration")
    # Each LP iteration ran back to back with a plain one: the median of their ratios is the least load-dependent
    # figure.
    pairs = zip(lp_rows[WARMUP_ITERATIONS:], plain_rows[WARMUP_ITERATIONS:])
    whole = statistics.median(lp["iteration"] / plain["iteration"] for lp, plain in pairs) - 1
    print(
        f"{family}: whole iteration (collect + mask + update), median of {iterations - WARMUP_ITERATIONS} "
        f"(after {WARMUP_ITERATIONS} warm-up), {plain_cfg.train.num_envs} episodes/iteration"
    )
    print(
        f"  {plain_algo:<7} {plain_iter * 1e3:7.2f} ms/iter (collect {median_of(plain_rows, 'collect') * 1e3:6.2f}, "
        f"update {median_of(plain_rows, 'update') * 1e3:6.2f}), "
        f"{median_of(plain_rows, 'transitions'):5.0f} transitions/iter"
    )
    print(
        f"  {lp_algo:<7} {lp_iter * 1e3:7.2f} ms/iter (collect {median_of(lp_rows, 'collect') * 1e3:6.2f}, "
        f"mask {median_of(lp_rows, 'mask') * 1e3:5.2f}, update {median_of(lp_rows, 'update') * 1e3:6.2f}), "
        f"{median_of(lp_rows, 'transitions'):5.0f} transitions/iter"
    )
    print(
        f"  LP overhead, whole iteration (median of back-to-back ratios): {100 * whole:+.1f} % "
        f"({'meets' if whole <= OVERHEAD_TARGET else 'MISSES'} the <= {100 * OVERHEAD_TARGET:.0f} % target; "
        f"the two runs' policies, hence episodes, differ)"
    )
    for row in lp_rows:
        row["lp_cost"] = (
            row["mask"] + row["update"] - row["twin_update"]
        )  # paired: both ran on one batch, moments apart
    lp_cost, twin_update = median_of(lp_rows, "lp_cost"), median_of(lp_rows, "twin_update")
    # Against the same iteration with the plain update in place of mask + LP update: what LP alone adds, free of the two
    # policies' different episodes (a shorter episode also means more auto-resets in the collector's fixed-length rows).
    same_data = lp_cost / (median_of(lp_rows, "collect") + twin_update)
    print(
        f"  same batch: mask {median_of(lp_rows, 'mask') * 1e3:.2f} ms + {lp_algo} update "
        f"{median_of(lp_rows, 'update') * 1e3:.2f} ms "
        f"vs {plain_algo} update {twin_update * 1e3:.2f} ms; median paired extra {lp_cost * 1e3:+.2f} ms = "
        f"{100 * same_data:+.1f} % "
        f"per iteration ({'meets' if same_data <= OVERHEAD_TARGET else 'MISSES'} the target)"
    )


def first_reaching(history: list[dict[str, float]], key: str) -> dict[str, float] | None:
    return next((row for row in history if row[key] >= SOLVED), None)


def describe(row: dict[str, float] | None, budget: int) -> str:
    if row is None:
        return f"NEVER within {budget} episodes"
    return (
        f"{row['wall_time_s']:6.1f} s at episode {row['episodes']:5d} (exact success then {row['exact_success']:.3f})"
    )


def median_hit(rows: list[dict[str, float] | None], key: str) -> float:
    """The median over seeds, a seed that never reached the goal counting as infinitely slow."""
    return statistics.median(math.inf if row is None else row[key] for row in rows)


def format_median(rows: list[dict[str, float] | None], budget: int) -> str:
    seconds, episodes = median_hit(rows, "wall_time_s"), median_hit(rows, "episodes")
    reached = sum(row is not None for row in rows)
    if math.isinf(seconds):
        return f"not reached by the median seed ({reached}/{len(rows)} seeds reached it within {budget} episodes)"
    return f"{seconds:.1f} s, {episodes:.0f} episodes ({reached}/{len(rows)} seeds reached it)"


def bench_time_to_solve(seeds: int, episodes: int | None) -> None:
    # Checkpoints only at the end (train() always writes the last one): their writes are not what is timed.
    overrides = ["algo=ql_lp", "eval.every=1", "eval.episodes=10", "logger=csv", "checkpoint.every=1000000"]
    if episodes is not None:
        overrides.append(f"train.episodes={episodes}")
    eval_hits, exact_hits = [], []
    with tempfile.TemporaryDirectory(prefix="bench_training_") as scratch:
        for seed in range(seeds):
            results = train(compose_config(*overrides, f"seed={seed}"), Path(scratch) / f"seed{seed}")
            budget = results["train_episodes"]
            eval_hits.append(first_reaching(results["history"], "eval_success"))
            exact_hits.append(first_reaching(results["history"], "exact_success"))
            print(
                f"  seed {seed}: 10-episode eval >= {SOLVED}: {describe(eval_hits[-1], budget)}; exact >= {SOLVED}: "
                f"{describe(exact_hits[-1], budget)}; final: {results['success_rate']:.3f} over "
                f"{results['eval_episodes']} "
                f"episodes (exact {results['exact_greedy_success']:.3f}; best exact during training "
                f"{max(row['exact_success'] for row in results['history']):.3f}), run {results['wall_time_s']:.1f} s"
            )
    print(f"  median over {seeds} seeds, 10-episode eval >= {SOLVED}: {format_median(eval_hits, budget)}")
    print(f"  median over {seeds} seeds, exact greedy success >= {SOLVED}: {format_median(exact_hits, budget)}")
    print(
        "  (wall seconds include the 10-episode evaluation and the exact analysis after every update; a 10/10 "
        "evaluation also happens by chance for a policy of true success p with probability p^10 per evaluation)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--iterations", type=int, default=80, help="training iterations per run in the overhead benchmark"
    )
    parser.add_argument("--seeds", type=int, default=5, help="seeds of the time-to-solve benchmark")
    parser.add_argument(
        "--episodes", type=int, default=None, help="training episodes per time-to-solve run (default: the config's)"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    started = time.perf_counter()
    print(
        f"load average at start (1, 5, 15 min): {', '.join(f'{x:.2f}' for x in os.getloadavg())} "
        f"on {os.cpu_count()} cores"
    )
    print("== LP overhead per training iteration, default cliff ==")
    for family, plain_algo, lp_algo in FAMILIES:
        bench_lp_overhead(family, plain_algo, lp_algo, args.iterations)
    print(f"== Time to solve: QL-LP, gamma 1, default cliff, {args.seeds} seeds ==")
    bench_time_to_solve(args.seeds, args.episodes)
    print(
        f"load average at end: {', '.join(f'{x:.2f}' for x in os.getloadavg())}; "
        f"total {time.perf_counter() - started:.0f} s"
    )


if __name__ == "__main__":
    main()
