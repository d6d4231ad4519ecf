"""Timing shared by the benchmark scripts (run as ``python benchmarks/<script>.py``, so this folder is on sys.path)."""

import time


def best_times(*fns, repeats: int = 7) -> list[float]:
    """Best wall time of each function over ``repeats`` interleaved rounds (after a warm-up): the least disturbed by
    other processes, and load affects every function alike."""
    for fn in fns:
        fn()
    times = [[] for _ in fns]
    for _ in range(repeats):
        for fn, record in zip(fns, times):
            start = time.perf_counter()
            fn()
            record.append(time.perf_counter() - start)
    return [min(record) for record in times]
