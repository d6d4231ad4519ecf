"""Compare finished runs: ``python recipes/compare.py outputs/doom/mc_gamma1.0 outputs/doom/mc_lp_gamma1.0 --out cmp.png``.

Prints one line per run (success with its Wilson interval, the share of successes through the risk area, budget) and
plots their periodic greedy evaluations against training episodes.
"""

import argparse
import json
from pathlib import Path

from torchrl_lp.training.report import compare_table, plot_runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dirs", nargs="+", type=Path, help="run directories holding results.json")
    parser.add_argument("--out", type=Path, default=Path("comparison.png"), help="the figure to write")
    parser.add_argument("--key", default="eval_success", help="the history column to plot")
    parser.add_argument("--title", default="")
    args = parser.parse_args()
    missing = [str(d) for d in args.run_dirs if not (d / "results.json").is_file()]
    if missing:
        parser.error(f"no results.json in: {', '.join(missing)} (is the run finished?)")
    runs = [json.loads((d / "results.json").read_text()) for d in args.run_dirs]
    print(compare_table(runs))
    print(f"figure: {plot_runs(runs, args.out, key=args.key, title=args.title)}")


if __name__ == "__main__":
    main()
