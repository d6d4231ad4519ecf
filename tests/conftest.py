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


# Markers for subsets (registered in pyproject.toml): by file or name for the engines; for Ray, the tests that start
# a Ray collector (collector name "ray" as a parameter, or a name ending in "_through_ray").
ENGINE_TEST_FILES = {"test_batched_engines.py", "test_doom_env.py", "test_doom_training.py", "test_engine_faults.py", "test_grasp_env.py",
                     "test_grasp_training.py"}


def pytest_collection_modifyitems(items):
    for item in items:
        if item.path.name in ENGINE_TEST_FILES or "doom" in item.name or "grasp" in item.name:
            item.add_marker(pytest.mark.engine)
        params = getattr(getattr(item, "callspec", None), "params", {})
        if (params.get("name") == "ray" and "message" not in params) or item.originalname.endswith("_through_ray"):
            item.add_marker(pytest.mark.ray)
