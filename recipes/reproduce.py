"""The success-rate study over seeds, resumable across sessions: named rows (``torchrl_lp.study.rows.ROWS``),
hydra multiruns of ``recipes/train.py``, published runs and one report.

    # the paper's cliff rows, 5 seeds, into outputs/reproduce/
    python recipes/reproduce.py --envs cliff
    # continue the doom study; publish to docs/
    python recipes/reproduce.py --envs doom --rows study --seeds 5 --docs docs
    # rows + overrides
    python recipes/reproduce.py --envs cliff --rows ql_time_gamma1.0 ql_lp_gamma1.0 --seeds 3 train.episodes=2000
    # rebuild docs/results.md from docs/runs/ alone
    python recipes/reproduce.py --aggregate-only --docs docs
    # publish what a killed sweep finished
    python recipes/reproduce.py --envs cliff --rows study --docs docs --publish-only

A run that finished with the same resolved config is skipped (found in its run directory, or published with that
config: a fresh clone continues from the committed files), an interrupted one (a checkpoint) resumed, one killed before
its first checkpoint started again in its directory, and a new one started; every finished run's results.json (history
thinned, its config added) is published as ``<docs>/runs/<env>/<row>/seed<k>.json``.
Without ``--docs`` everything stays under ``--out`` (``outputs/reproduce``: runs, published copies, results.md).
``--also`` adds other published-run trees to the report; a seed found twice counts once. ``--readme README.md`` writes
the reproduction-status table between its ``<!-- status:start -->`` / ``<!-- status:end -->`` markers.

On SLURM: ``pip install hydra-submitit-launcher`` and pass ``--launcher submitit_slurm`` plus its settings as overrides
(e.g. ``hydra.launcher.partition=cpu hydra.launcher.timeout_min=120``): the same sweeps, one job per run.
"""

import argparse
import subprocess
from pathlib import Path

from torchrl_lp.study.published import publish_run
from torchrl_lp.study.report import write_report
from torchrl_lp.study.rows import ROW_SETS, ROWS, resolve_rows
from torchrl_lp.study.sweep import plan_runs, sweep_commands

HERE = Path(__file__).resolve().parent
TRAIN = HERE / "train.py"
CONFIG_DIR = HERE / "conf"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=list(ROWS), choices=list(ROWS))
    parser.add_argument(
        "--rows",
        nargs="+",
        default=["paper"],
        help="row or row-set names (" + "; ".join(f"{e}: {', '.join(s)}" for e, s in ROW_SETS.items()) + ")",
    )
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0 .. N-1 of every row")
    parser.add_argument("--jobs", type=int, default=2, help="runs at a time (joblib launcher)")
    parser.add_argument("--launcher", default="joblib", help="hydra launcher: joblib (local) or e.g. submitit_slurm")
    parser.add_argument("--out", type=Path, default=Path("outputs/reproduce"), help="the runs' directories")
    parser.add_argument(
        "--docs", type=Path, default=None, help="where runs/ and results.md go (default: --out); e.g. docs"
    )
    parser.add_argument(
        "--also", nargs="*", type=Path, default=[], help="more published-run trees (<root>/<env>/<row>/seed<k>.json)"
    )
    parser.add_argument(
        "--readme", type=Path, default=None, help="write the reproduction-status table into this README"
    )
    parser.add_argument("--aggregate-only", action="store_true", help="only rebuild the report from the published runs")
    parser.add_argument(
        "--publish-only", action="store_true", help="publish the finished runs under --out and report; start nothing"
    )
    parser.add_argument("overrides", nargs="*", help="hydra overrides for every run, e.g. train.episodes=2000")
    args = parser.parse_args()
    unknown = [n for n in args.rows if not any(n in ROW_SETS[e] or n in ROWS[e] for e in args.envs)]
    if unknown:
        parser.error(f"--rows {unknown} name no row or row set of --envs {args.envs}")
    docs = args.docs or args.out
    runs_root = docs / "runs"
    if not args.aggregate_only:
        for env in args.envs:
            rows = resolve_rows(env, [name for name in args.rows if name in ROW_SETS[env] or name in ROWS[env]])

            def publish(rows_done, env=env):  # a killed sweep keeps every row it finished published
                plan = plan_runs(
                    env,
                    rows_done,
                    range(args.seeds),
                    out_dir=args.out,
                    config_dir=CONFIG_DIR,
                    overrides=args.overrides,
                    published_root=runs_root,
                )
                for run in plan:
                    if run.state == "finished":
                        publish_run(run, runs_root)
                return plan

            plan = publish(rows)
            counts = {
                state: sum(run.state == state for run in plan)
                for state in ("finished", "published", "resume", "restart", "new")
            }
            print(
                f"{env}: {len(rows)} rows x {args.seeds} seeds: {counts['finished']} finished, "
                f"{counts['published']} published (no run directory), {counts['resume']} to resume, "
                f"{counts['restart']} to restart (killed before a checkpoint), {counts['new']} new",
                flush=True,
            )
            if args.publish_only:
                continue
            for row in rows:
                for command in sweep_commands(
                    [run for run in plan if run.row == row],
                    jobs=args.jobs,
                    out_dir=args.out,
                    train_script=TRAIN,
                    launcher=args.launcher,
                    overrides=args.overrides,
                ):
                    print("$", " ".join(command[1:]), flush=True)
                    subprocess.run(command, check=True)
                publish([row])
    report = write_report([runs_root, *args.also], docs, readme=args.readme)
    for judged in report["judged"]:
        claim = judged["claim"]
        print(f"{claim.env}: {claim.statement}: {judged['verdict']} ({judged['figures']})")
    print("report: " + ", ".join(report["pages"]))


if __name__ == "__main__":
    main()
