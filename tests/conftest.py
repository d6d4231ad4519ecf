"""Shared test helpers: the brute-force reference of the loop mask (a literal transcription of Algorithm 1)."""

import os
import warnings

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
warnings.filterwarnings("ignore", category=DeprecationWarning, module="torchrl")

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)


def brute_force_loop_mask(states, done, same=lambda a, b: a == b):
    """Algorithm 1's inner loops: phi_t = AND over i < t < j of the same episode of (s_i != s_j).

    ``states`` is a sequence of per-step states of one row, ``done`` a sequence of bools; returns a list of bools.
    """
    episode, current = [], 0
    for t in range(len(states)):
        episode.append(current)
        if done[t]:
            current += 1
    phi = []
    for t in range(len(states)):
        keep = True
        for i in range(t):
            for j in range(t + 1, len(states)):
                if episode[i] == episode[t] == episode[j] and same(states[i], states[j]):
                    keep = False
        phi.append(keep)
    return phi


def without_wall_time(history):
    """A run's history without its wall-clock column: what two runs of one seed must share exactly."""
    return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in history]


@pytest.fixture
def brute_force():
    return brute_force_loop_mask
