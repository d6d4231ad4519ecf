"""Loop-mask speed: exact keys vs torch.sort, vs the literal Algorithm 1, the pairwise epsilon ball, and the transform's
share of a collector -> replay buffer loop on a real env. Prints figures and ratios measured in this run.

    python benchmarks/bench_loop_mask.py
"""

from __future__ import annotations

import os
import time
import warnings

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

import torch

warnings.filterwarnings("ignore", category=DeprecationWarning)

from _timing import best_times  # noqa: E402
from torchrl.collectors import Collector  # noqa: E402
from torchrl.data import LazyTensorStorage, ReplayBuffer  # noqa: E402

from torchrl_lp.envs import SlipCliffEnv  # noqa: E402
from torchrl_lp.transforms import EpsilonBall, ExactMatch, LoopMaskTransform  # noqa: E402
from torchrl_lp.transforms.functional import loop_mask, loop_mask_pairwise  # noqa: E402


def literal_algorithm_1(states, done):
    """Algorithm 1's phi loops, as written in the paper, on one row."""
    length = len(states)
    episode, current = [], 0
    for t in range(length):
        episode.append(current)
        current += done[t]
    phi = [True] * length
    for t in range(length):
        for i in range(t):
            for j in range(t + 1, length):
                if episode[i] == episode[t] == episode[j] and states[i] == states[j]:
                    phi[t] = False
    return phi


def bench_exact_keys(rows=1024, length=1000):
    generator = torch.Generator().manual_seed(0)
    keys = torch.randint(0, 200, (rows, length), generator=generator)
    done = torch.rand(rows, length, generator=generator) < 0.01
    n = keys.numel()
    flat = keys.reshape(-1)
    t_mask, t_sort = best_times(lambda: loop_mask(keys, done), lambda: torch.sort(flat))
    print(
        f"exact keys B={rows} T={length}: {n / t_mask / 1e6:.1f} M transitions/s; torch.sort of {n} int64 keys: "
        f"{n / t_sort / 1e6:.1f} M keys/s; ratio {t_sort / t_mask:.2f} (target >= 0.5)"
    )


def bench_vs_literal(length=1000):
    keys = torch.arange(length)  # loop-free: the literal loops can never stop early
    done = torch.zeros(length, dtype=torch.bool)
    done[-1] = True
    states, flags = keys.tolist(), done.tolist()
    start = time.perf_counter()
    expected = literal_algorithm_1(states, flags)
    t_literal = time.perf_counter() - start
    (t_fast,) = best_times(lambda: loop_mask(keys, done), repeats=20)
    assert loop_mask(keys, done).tolist() == expected
    print(
        f"literal Algorithm 1, loop-free T={length}: {t_literal:.2f} s; loop_mask {t_fast * 1e6:.0f} us; "
        f"speed-up {t_literal / t_fast:,.0f}x (target >= 10,000x)"
    )


def bench_pairwise(rows=64, length=500):
    generator = torch.Generator().manual_seed(0)
    positions = torch.randn(rows, length, 2, generator=generator).cumsum(1)  # random walks revisit nearby places
    done = torch.zeros(rows, length, dtype=torch.bool)
    done[:, -1] = True
    metric = EpsilonBall("position", eps=0.5)
    (t,) = best_times(lambda: loop_mask_pairwise(positions, done, metric.similar))
    print(f"pairwise epsilon ball B={rows} T={length}: {rows * length / t / 1e6:.2f} M transitions/s (target >= 1)")


def bench_transform_in_collector_loop(num_envs=64, frames_per_batch=64 * 30, batches=60):
    """Collector -> replay buffer on the batched cliff env with a random policy. Every batch is extended into a plain
    buffer and into one with the transform, one right after the other, so that machine load hits both alike; the
    overhead is the masked extend's extra time against the plain loop (collection + extend)."""
    env = SlipCliffEnv(batch_size=[num_envs], seed=0)
    plain_rb = ReplayBuffer(storage=LazyTensorStorage(frames_per_batch * batches))
    masked_rb = ReplayBuffer(
        storage=LazyTensorStorage(frames_per_batch * batches), transform=LoopMaskTransform(ExactMatch("observation"))
    )
    collector = Collector(env, None, frames_per_batch=frames_per_batch, total_frames=frames_per_batch * batches)
    collect = plain = masked = 0.0
    start = time.perf_counter()
    for batch in collector:
        collect += time.perf_counter() - start
        copy = batch.clone()
        start = time.perf_counter()
        plain_rb.extend(batch.reshape(-1))
        plain += time.perf_counter() - start
        start = time.perf_counter()
        masked_rb.extend(copy)
        masked += time.perf_counter() - start
        start = time.perf_counter()
    collector.shutdown()
    loop = collect + plain
    print(
        f"collector -> replay buffer, SlipCliffEnv B={num_envs}, {frames_per_batch * batches} frames: "
        f"loop {loop:.3f} s "
        f"(collection {collect:.3f} s, plain extend {plain:.3f} s), extend with LoopMaskTransform {masked:.3f} s; "
        f"overhead {100 * (masked - plain) / loop:.1f} % of the loop (target <= 5 %)"
    )


if __name__ == "__main__":
    torch.set_num_threads(1)
    bench_exact_keys()
    bench_vs_literal()
    bench_pairwise()
    bench_transform_in_collector_loop()
