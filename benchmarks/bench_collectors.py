"""Frames per second of the training loop's collectors on the ViZDoom env: 1 and 2 workers, local processes and Ray.

Every collector is built by :func:`torchrl_lp.training.collectors.make_collector`, as ``recipes/train.py collector=...``
builds it, with the training loop's batches (one whole ``max_steps``-frame row per env, ``reset_at_each_iter``) and
the paper's MC network on 64x64 pixels under epsilon-greedy exploration (the ``env=doom algo=mc`` learner), so a frame
costs what it costs in training. Measured in one run, interleaved round by round: ``sync`` (one process, one env: the
baseline), ``multisync`` and ``ray`` with 1 and 2 workers (one env each). Start-up (processes, Ray) is timed apart from
the steady state. On a 2-core machine 2 workers can at best double the frames/s of 1, and only if the cores are free:
the load average is printed next to the figures.

Run: ``python benchmarks/bench_collectors.py [--batches 4 --rounds 3 --max-steps 100]``.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

from hydra import compose, initialize_config_dir

from torchrl_lp.recipes import CONFIG_DIR
from torchrl_lp.training import make_learner
from torchrl_lp.training.collectors import make_collector
from torchrl_lp.training.loop import algo_config, build_task

KINDS = (("sync", 1), ("multisync", 1), ("multisync", 2), ("ray", 1), ("ray", 2))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batches", type=int, default=4, help="batches per round and collector")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--max-steps", type=int, default=100, help="the doom step limit: frames per env per batch")
    args = parser.parse_args()
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["env=doom", "algo=mc", f"env.kwargs.max_steps={args.max_steps}"])
    task = build_task(cfg)
    spec_env = task.make_env(1, 0)
    policy = make_learner(task, spec_env, algo_config(cfg)).policy
    spec_env.close()

    collectors, startup = {}, {}
    for name, workers in KINDS:
        started = time.perf_counter()
        # All five collectors stay alive side by side: 0.4 CPU per Ray actor lets the 3 actors fit on 2 cores (Ray
        # would otherwise wait for free CPUs forever).
        collector = make_collector(
            name,
            task.make_env,
            policy,
            num_envs=workers,
            max_steps=task.max_steps,
            seed=0,
            total_frames=10**12,
            num_workers=workers,
            worker_cpus=0.4,
        )
        iterator = iter(collector)
        next(iterator)  # the first batch: envs and workers up, policy weights delivered
        startup[name, workers] = time.perf_counter() - started
        collectors[name, workers] = (collector, iterator)
    rates = {kind: [] for kind in KINDS}
    for _ in range(args.rounds):
        for kind, (collector, iterator) in collectors.items():
            started, frames = time.perf_counter(), 0
            for _ in range(args.batches):
                frames += next(iterator).numel()
                collector.update_policy_weights_()  # as the training loop does after every update
            rates[kind].append(frames / (time.perf_counter() - started))
    for collector, _ in collectors.values():
        collector.shutdown()

    base = max(rates["sync", 1])
    print(
        f"doom, {args.max_steps}-frame rows, MC pixel policy; best of {args.rounds} rounds x {args.batches} batches; "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )
    print(
        f"{'collector':<10} {'workers':>7} {'frames/s':>9} {'x sync':>7} {'x same kind, 1 worker':>22} "
        f"{'start-up s':>10}"
    )
    for name, workers in KINDS:
        rate = max(rates[name, workers])
        scaling = rate / max(rates[name, 1])
        print(
            f"{name:<10} {workers:>7} {rate:>9.0f} {rate / base:>7.2f} {scaling:>22.2f} {startup[name, workers]:>10.1f}"
        )
    overhead = {w: 1 - max(rates["ray", w]) / max(rates["multisync", w]) for w in (1, 2)}
    print(
        "Ray overhead vs multisync (share of frames/s lost): "
        + ", ".join(f"{w} worker(s) {o:+.1%}" for w, o in overhead.items())
    )


if __name__ == "__main__":
    main()
