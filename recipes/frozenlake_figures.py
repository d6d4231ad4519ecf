"""The exact figures of gymnasium's slippery FrozenLake (docs/frozenlake.md): the optimal success rate within the step
limit and the success of the greedy policy optimal for the discounted binary return, per gamma.

Run ``python recipes/frozenlake_figures.py`` to print the table, ``--write docs/frozenlake.md`` to replace the table
between the page's markers (a test checks that the page holds what this prints).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym

from torchrl_lp.analysis import FiniteMDP, discounted_greedy_success, optimal_success_rate

GAMMAS = (0.6, 0.9, 0.99, 0.999)
ENVS = (("4x4", "FrozenLake-v1"), ("8x8", "FrozenLake8x8-v1"))  # slippery, gymnasium's step limits (100, 200)
BEGIN, END = "<!-- frozenlake_figures: begin -->", "<!-- frozenlake_figures: end -->"
MARKERS_ERR = "{path} has no {begin} ... {end} block to replace."


def figures_table() -> str:
    """The markdown table: one row per map, the optimum then the discounted-greedy success per gamma."""
    header = "| map | step limit | optimum | " + " | ".join(f"gamma {g}" for g in GAMMAS) + " |"
    lines = [header, "|" + " --- |" * (3 + len(GAMMAS))]
    for map_name, env_id in ENVS:
        mdp = FiniteMDP.from_gymnasium(gym.make(env_id))
        greedy = [discounted_greedy_success(mdp, gamma=gamma) for gamma in GAMMAS]
        lines.append(
            f"| {map_name} | {mdp.max_steps} | {optimal_success_rate(mdp).success_rate:.4f} | "
            + " | ".join(f"{value:.4f}" for value in greedy)
            + " |"
        )
    return "\n".join(lines)


def replace_block(text: str, table: str, path: Path) -> str:
    if BEGIN not in text or END not in text:
        raise ValueError(MARKERS_ERR.format(path=path, begin=BEGIN, end=END))
    head, rest = text.split(BEGIN, 1)
    return f"{head}{BEGIN}\n{table}\n{END}{rest.split(END, 1)[1]}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--write", type=Path, help="the markdown page whose marked table to replace")
    args = parser.parse_args()
    table = figures_table()
    if args.write is None:
        print(table)
    else:
        args.write.write_text(replace_block(args.write.read_text(), table, args.write))


if __name__ == "__main__":
    main()
