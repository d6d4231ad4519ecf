"""Compare finished runs: ``torchrl-lp-compare outputs/doom/mc_gamma1.0 outputs/doom/mc_lp_gamma1.0 --out cmp.png``
(in a clone: ``python recipes/compare.py``).

Each argument is a run directory (holding ``results.json``) or any folder above run directories (every
``results.json`` below it counts, once). Prints one line per run (success with its Wilson interval, the share of
successes through the risk area, budget) and plots their periodic greedy evaluations against training episodes.
"""

import argparse
import json
from pathlib import Path

from torchrl_lp.evaluation.compare import compare_table
from torchrl_lp.plotting.curves import plot_runs
from torchrl_lp.training.run_dir import RESULTS_FILE

NO_RESULTS_ERR = "no results.json in or below: {paths} (is the run finished? a run writes results.json at its end)"


def results_files(paths: list[Path]) -> tuple[list[Path], list[Path]]:
    """The ``results.json`` files in or below each path (each file once, in argument then path order), and the paths
    that hold none.

    Examples:
        >>> import tempfile
        >>> root = Path(tempfile.mkdtemp())
        >>> for run in ("a/seed0", "a/seed1"):
        ...     (root / run).mkdir(parents=True)
        ...     _ = (root / run / RESULTS_FILE).write_text("{}")
        >>> found, missing = results_files([root / "a", root / "a/seed1", root / "b"])
        >>> [f.relative_to(root).as_posix() for f in found], [m.relative_to(root).as_posix() for m in missing]
        (['a/seed0/results.json', 'a/seed1/results.json'], ['b'])
    """
    found, missing = {}, []
    for path in paths:
        files = [path / RESULTS_FILE] if (path / RESULTS_FILE).is_file() else sorted(path.glob(f"**/{RESULTS_FILE}"))
        if not files:
            missing.append(path)
        found.update((file.resolve(), file) for file in files)
    return list(found.values()), missing


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dirs", nargs="+", type=Path, help="run directories, or folders above them")
    parser.add_argument("--out", type=Path, default=Path("comparison.png"), help="the figure to write")
    parser.add_argument("--key", default="eval_success", help="the history column to plot")
    parser.add_argument("--title", default="")
    args = parser.parse_args()
    files, missing = results_files(args.run_dirs)
    if missing:
        parser.error(NO_RESULTS_ERR.format(paths=", ".join(map(str, missing))))
    runs = [json.loads(file.read_text()) for file in files]
    print(compare_table(runs))
    print(f"figure: {plot_runs(runs, args.out, key=args.key, title=args.title)}")


if __name__ == "__main__":
    main()
