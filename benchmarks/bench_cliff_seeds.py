"""Many cliff seeds at once (issue 11 item 6): the seed-batched tabular engine against the recipe path, in one run.

1. ``torchrl_lp.tabular``: ``--seeds`` seeds of one QL-LP row of 1000 training episodes, each followed by a
   ``--eval-episodes`` sampled greedy evaluation and the exact greedy success, all in one batch, twice: with the recipe
   path's default rule (``episode_mean``, 8 episodes per update) and with Algorithm 1 literally (``sequential``, one
   episode per update, the slower). Target: 100 seeds in <= 120 s.
2. The recipe path: ``torchrl_lp.training.train`` (what ``recipes/train.py env=cliff algo=ql_lp`` runs, its defaults)
   for one seed, in-process, with the same budget and its final evaluation; its time x seeds is what the same study
   costs that way.

Prints both, the ratio per seed, and the load average. Run: ``python benchmarks/bench_cliff_seeds.py`` (``--quick``: 10
seeds, 100 episodes, a check that the script runs).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
import warnings

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
warnings.filterwarnings("ignore", category=DeprecationWarning)
warnings.filterwarnings("ignore", category=FutureWarning)

import torch  # noqa: E402
from hydra import compose, initialize_config_dir  # noqa: E402

from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT  # noqa: E402
from torchrl_lp.mdp.finite_mdp import FiniteMDP  # noqa: E402
from torchrl_lp.recipes import CONFIG_DIR as RECIPES_CONFIG_DIR  # noqa: E402
from torchrl_lp.tabular import TabularConfig, evaluate_sampled, exact_greedy_success, train_seeds  # noqa: E402
from torchrl_lp.training import train  # noqa: E402

CONFIG_DIR = str(RECIPES_CONFIG_DIR)
TARGET_S = 120.0


def engine_time(seeds: int, episodes: int, eval_episodes: int, **rule) -> tuple[float, float]:
    mdp = FiniteMDP.from_cliff(DEFAULT_LAYOUT, p_slip=0.1, max_steps=30)
    config = TabularConfig(family="ql", loop_penalty=True, episodes=episodes, **rule)
    start = time.perf_counter()
    result = train_seeds(mdp, config, range(seeds))
    evaluate_sampled(mdp, result.policy, result.seeds, episodes=eval_episodes)
    success = exact_greedy_success(mdp, result.policy)
    return time.perf_counter() - start, float(success.mean())


def recipe_time(episodes: int, eval_episodes: int) -> tuple[float, float]:
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(
            config_name="config",
            overrides=[
                "env=cliff",
                "algo=ql_lp",
                "progress=false",
                "plots=false",
                "logger=csv",
                f"train.episodes={episodes}",
                f"eval.final_episodes={eval_episodes}",
                "seed=0",
            ],
        )
    with tempfile.TemporaryDirectory() as run_dir:
        start = time.perf_counter()
        results = train(cfg, run_dir)
        return time.perf_counter() - start, float(results["exact_greedy_success"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--eval-episodes", type=int, default=1000)
    parser.add_argument("--quick", action="store_true", help="10 seeds, 100 episodes: check that the script runs")
    args = parser.parse_args()
    if args.quick:
        args.seeds, args.episodes, args.eval_episodes = 10, 100, 100
    torch.set_num_threads(1)
    load_before = os.getloadavg()
    rules = {
        "episode_mean, 8 per update": dict(update="episode_mean", envs_per_update=8),
        "sequential, 1 per update": dict(update="sequential", envs_per_update=1),
    }
    engine = {name: engine_time(args.seeds, args.episodes, args.eval_episodes, **rule) for name, rule in rules.items()}
    recipe_s, recipe_success = recipe_time(args.episodes, args.eval_episodes)
    print(
        f"load average before: {load_before[0]:.2f} {load_before[1]:.2f} {load_before[2]:.2f}; after: "
        + " ".join(f"{v:.2f}" for v in os.getloadavg())
        + f" ({os.cpu_count()} CPUs)"
    )
    print(
        f"recipe path (train env=cliff algo=ql_lp, defaults): 1 seed: {recipe_s:.1f} s, "
        f"exact success {recipe_success:.3f}; "
        f"x {args.seeds} seeds ~ {recipe_s * args.seeds:.0f} s"
    )
    for name, (engine_s, engine_success) in engine.items():
        print(
            f"tabular engine ({name}): {args.seeds} seeds x {args.episodes} episodes "
            f"(+ {args.eval_episodes}-episode evaluation + exact success): {engine_s:.1f} s "
            f"({engine_s / args.seeds:.3f} s per seed), mean exact success {engine_success:.3f}; "
            f"speed-up per seed vs the recipe path: {recipe_s * args.seeds / engine_s:.1f}x"
        )
    slowest = max(engine_s for engine_s, _ in engine.values())
    verdict = "quick mode: not a measurement" if args.quick else ("met" if slowest <= TARGET_S else "missed")
    print(f"target {args.seeds} seeds <= {TARGET_S:.0f} s (slower rule: {slowest:.1f} s): {verdict}")


if __name__ == "__main__":
    main()
