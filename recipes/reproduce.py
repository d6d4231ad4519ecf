"""The paper's comparisons over seeds in one command: hydra multiruns of ``recipes/train.py``, then ``docs/results.md``.

    python recipes/reproduce.py                    # cliff, doom, grasp: 5 seeds each, 2 runs at a time (joblib)
    python recipes/reproduce.py --envs cliff --out outputs/demo --docs outputs/demo   # `make demo`
    python recipes/reproduce.py --aggregate-only   # rewrite the report from the runs already under --out
    python recipes/reproduce.py --envs doom train.episodes=800   # trailing hydra overrides reach every run

On SLURM: ``pip install hydra-submitit-launcher`` and pass ``--launcher submitit_slurm`` plus its settings as overrides
(e.g. ``hydra.launcher.partition=cpu hydra.launcher.timeout_min=120``): the same sweeps, one job per run.
"""

import argparse
import json
import os
import platform
import subprocess
import time
from pathlib import Path

from torchrl_lp.training.reproduce import (COMPARISONS, format_markdown_table, load_results, summarise, sweep_commands, write_heatmaps,
                                          write_results_markdown)

TRAIN = Path(__file__).resolve().parent / "train.py"
SWEEP_TIME = "sweep_time.json"  # the last sweep's wall time, kept for --aggregate-only


def machine() -> str:
    memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    return f"{platform.machine()}, {os.cpu_count()} CPU cores, {memory:.0f} GiB, {platform.system()}, Python {platform.python_version()}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=list(COMPARISONS), choices=list(COMPARISONS))
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--jobs", type=int, default=2, help="runs at a time (joblib launcher)")
    parser.add_argument("--launcher", default="joblib", help="hydra launcher: joblib (local) or e.g. submitit_slurm")
    parser.add_argument("--out", type=Path, default=Path("multirun/reproduce"), help="the sweeps' run directories")
    parser.add_argument("--docs", type=Path, default=Path("docs"), help="where results.md and its figures go")
    parser.add_argument("--also", nargs="*", type=Path, default=[], help="more finished runs to report (e.g. outputs/doom)")
    parser.add_argument("--aggregate-only", action="store_true", help="only rebuild the report from finished runs")
    parser.add_argument("overrides", nargs="*", help="hydra overrides for every run, e.g. train.episodes=2000")
    args = parser.parse_args()
    if not args.aggregate_only:
        for env in args.envs:
            started = time.perf_counter()
            for command in sweep_commands(env, seeds=args.seeds, jobs=args.jobs, out_dir=args.out, train_script=TRAIN,
                                          launcher=args.launcher, overrides=args.overrides):
                print("$", " ".join(command[1:]), flush=True)
                subprocess.run(command, check=True)
            (args.out / env / SWEEP_TIME).write_text(json.dumps({"seconds": time.perf_counter() - started, "jobs": args.jobs}))
    times = {env: args.out / env / SWEEP_TIME for env in args.envs}
    durations = {env: json.loads(path.read_text())["seconds"] for env, path in times.items() if path.is_file()}
    results = [r for root in [args.out, *args.also] for r in load_results(root) if r["env"] in args.envs]
    report = write_results_markdown(results, args.docs / "results.md", machine=machine(), durations=durations)
    figures = write_heatmaps(results, args.docs)
    for env in args.envs:
        print(f"\n## {env}\n{format_markdown_table(summarise(results, env))}")
    print(f"\nreport: {report}; heatmaps: {', '.join(str(f) for f in figures) or '-'}; "
          + ", ".join(f"{env} {seconds / 60:.1f} min" for env, seconds in durations.items()))


if __name__ == "__main__":
    main()
