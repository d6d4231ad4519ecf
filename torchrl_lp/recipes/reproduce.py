"""The success-rate study over seeds, resumable across sessions: named rows (``torchrl_lp.study.rows.ROWS``),
hydra multiruns of ``torchrl-lp-train``, published runs and one report. ``torchrl-lp-reproduce`` (in a clone:
``python recipes/reproduce.py``):

    # the paper's cliff rows, 5 seeds, into outputs/reproduce/
    torchrl-lp-reproduce --envs cliff
    # continue the doom study; publish to docs/
    torchrl-lp-reproduce --envs doom --rows study --seeds 5 --docs docs
    # rows + overrides
    torchrl-lp-reproduce --envs cliff --rows ql_time_gamma1.0 ql_lp_gamma1.0 --seeds 3 train.episodes=2000
    # rebuild docs/results.md from docs/runs/ alone
    torchrl-lp-reproduce --aggregate-only --docs docs
    # publish what a killed sweep finished
    torchrl-lp-reproduce --envs cliff --rows study --docs docs --publish-only
    # every run a task on a Ray cluster; or a SLURM job each (print them first: --dry-run)
    torchrl-lp-reproduce --envs cliff --launcher ray --ray-address head-node:6379 --out /shared/reproduce
    torchrl-lp-reproduce --envs cliff --launcher submitit_slurm hydra.launcher.partition=cpu --dry-run

A run that finished with the same resolved config is skipped (found in its run directory, or published with that
config: a fresh clone continues from the committed files), an interrupted one (a checkpoint) resumed, one killed before
its first checkpoint started again in its directory, and a new one started; every finished run's results.json (history
thinned, its config added) is published as ``<docs>/runs/<env>/<row>/seed<k>.json``.
Without ``--docs`` everything stays under ``--out`` (``outputs/reproduce``: runs, published copies, results.md).
``--also`` adds other published-run trees to the report; a seed found twice counts once. ``--readme README.md`` writes
the reproduction-status table between its ``<!-- status:start -->`` / ``<!-- status:end -->`` markers.

Launchers. ``joblib`` (default): ``--jobs`` runs at a time on this machine. ``ray``: every pending run is one task
(one CPU) of Ray's task API on the cluster at ``--ray-address`` (default ``$RAY_ADDRESS``; neither: a Ray instance on
this machine), which runs ``python -m torchrl_lp.recipes.train`` for that run on whichever node has a CPU free; this
process plans, skips, resumes and publishes as with joblib, a row as soon as its last run ends. The nodes need this
package installed and ``--out`` on a file system they share. An address that does not answer is an error within 30 s,
before any run starts. Any other hydra launcher gets each row's multirun: ``submitit_slurm``
(``pip install 'torchrl-lp[slurm]'``) submits one SLURM job per run, with its settings as overrides
(``hydra.launcher.partition=cpu hydra.launcher.timeout_min=120 ...``). ``--dry-run`` prints what would run (and a
hydra launcher's resolved settings) and starts nothing.
"""

import argparse
import os
import socket
import subprocess
import sys
from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from torchrl_lp.recipes import CONFIG_DIR
from torchrl_lp.study.published import publish_run
from torchrl_lp.study.report import write_report
from torchrl_lp.study.rows import ROW_SETS, ROWS, resolve_rows
from torchrl_lp.study.sweep import plan_runs, sweep_commands

TRAIN_MODULE = "torchrl_lp.recipes.train"
RAY_ANSWER_TIMEOUT_S = 10.0  # for the connection, then again for the server's first bytes: 20 s at most in all
HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"  # + an empty SETTINGS
RAY_MISSING_ERR = "--launcher ray needs Ray: pip install 'torchrl-lp[ray]' (or pip install 'ray>=2.60')."
RAY_ADDRESS_ERR = "--ray-address must be host:port (or ray://host:port), got {address!r}."
RAY_UNREACHABLE_ERR = (
    "--ray-address {address}: no Ray cluster answers there ({reason}); no run was started. Start one there "
    "(ray start --head --port=...) or pass the address of one that runs."
)
RAY_RUNS_FAILED_ERR = "{count} run(s) failed on the Ray cluster (the finished rows are published):\n{failures}"
LAUNCHER_ERR = (
    "--launcher {launcher}: hydra cannot set up that launcher ({reason}); the SLURM launcher needs "
    "pip install 'torchrl-lp[slurm]'."
)


def module_command(command: list[str]) -> list[str]:
    """A command of :func:`~torchrl_lp.study.sweep.sweep_commands` (``python <script> ...``) with the training recipe
    run as the installed module instead, as a worker node that has the package installed runs it.

    Examples:
        >>> module_command(["python", TRAIN_MODULE, "-m", "seed=0,1"])
        ['python', '-m', 'torchrl_lp.recipes.train', '-m', 'seed=0,1']
    """
    return [command[0], "-m", *command[1:]]


def ray_address_answers(address: str) -> str | None:
    """Why no Ray cluster answers at ``address`` (None: one does). Ray's own connect retries for minutes; this asks
    the address's server for its HTTP/2 settings, which every gRPC server (Ray's GCS, the Ray client server) sends at
    once, with a timeout.

    Examples:
        >>> with socket.socket() as closed:  # a port that nothing listens on
        ...     closed.bind(("127.0.0.1", 0))
        ...     port = closed.getsockname()[1]
        >>> ray_address_answers(f"127.0.0.1:{port}")
        '[Errno 111] Connection refused'
    """
    host, sep, port = address.split("://", 1)[-1].rpartition(":")
    if not sep or not host or not port.isdigit():
        raise SystemExit(RAY_ADDRESS_ERR.format(address=address))
    try:
        with socket.create_connection((host, int(port)), timeout=RAY_ANSWER_TIMEOUT_S) as connection:
            connection.sendall(HTTP2_PREFACE)
            answered = connection.recv(9)  # a frame header
    except OSError as err:  # refused, unreachable, timed out
        return str(err) or type(err).__name__
    return None if answered else "it closed the connection without a word"


def run_training(args: list[str]) -> dict:
    """One run of a sweep, as a Ray task: ``python -m torchrl_lp.recipes.train *args`` on the node it landed on;
    that node's address, the exit status and the end of the run's error output."""
    import ray

    completed = subprocess.run([sys.executable, "-m", TRAIN_MODULE, *args], capture_output=True, text=True)
    return {"node": ray.util.get_node_ip_address(), "returncode": completed.returncode, "stderr": completed.stderr}


def connect_ray(address: str | None) -> None:
    try:
        import ray
    except ImportError as err:
        raise SystemExit(RAY_MISSING_ERR) from err
    if address not in (None, "auto", "local"):
        reason = ray_address_answers(address)
        if reason is not None:
            raise SystemExit(RAY_UNREACHABLE_ERR.format(address=address, reason=reason))
    if address is None:
        ray.init(num_cpus=os.cpu_count(), include_dashboard=False)
    else:
        ray.init(address=address)


def ray_commands(plan, *, out_dir: Path, overrides: list[str]) -> list[tuple]:
    """``(run, command)`` of every pending run of ``plan``: a multirun of one job on hydra's basic launcher, into the
    run's own directory, with ``resume=true`` or ``overwrite=true`` as its state asks (a Ray task each)."""
    return [
        (run, module_command(command))
        for run in plan
        for command in sweep_commands(
            [run], jobs=1, out_dir=out_dir, train_script=TRAIN_MODULE, launcher="basic", overrides=overrides
        )
    ]


def run_on_ray(commands: list[tuple], rows: list[str], *, publish) -> None:
    """Every command of :func:`ray_commands` as a Ray task (:func:`run_training`, one CPU each); a row is published
    when its last run ends, and the failed runs are named at the end."""
    import ray

    task = ray.remote(num_cpus=1)(run_training)
    running = {}
    for run, command in commands:
        print("$", " ".join(command[1:]), flush=True)
        running[task.remote(command[3:])] = run  # after python -m torchrl_lp.recipes.train
    left = {row: sum(run.row == row for run in running.values()) for row in rows}
    failures = []
    while running:
        (done,), _ = ray.wait(list(running), num_returns=1)
        run, outcome = running.pop(done), ray.get(done)
        ended = "finished" if outcome["returncode"] == 0 else f"failed (exit code {outcome['returncode']})"
        print(f"{run.env}/{run.row}/seed{run.seed}: {ended} on node {outcome['node']} -> {run.run_dir}", flush=True)
        if outcome["returncode"] != 0:
            failures.append(f"{run.run_dir}: {outcome['stderr'][-1500:]}")
        left[run.row] -= 1
        if left[run.row] == 0:
            publish([run.row])
    if failures:
        raise SystemExit(RAY_RUNS_FAILED_ERR.format(count=len(failures), failures="\n".join(failures)))


def launcher_settings(launcher: str, overrides: list[str]) -> str:
    """A hydra launcher's settings as hydra resolves them with the ``hydra.launcher.*`` overrides: what each job
    of the sweep is submitted with (a SLURM job's partition, time limit, CPUs, memory)."""
    chosen = [o for o in overrides if o.startswith("hydra.launcher.")]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        try:
            cfg = compose("config", overrides=[f"hydra/launcher={launcher}", *chosen], return_hydra_config=True)
        except Exception as err:  # hydra's MissingConfigException and override errors share no narrower base
            raise SystemExit(LAUNCHER_ERR.format(launcher=launcher, reason=err)) from None
    return OmegaConf.to_yaml(cfg.hydra.launcher, resolve=False)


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
    parser.add_argument(
        "--launcher",
        default="joblib",
        help="joblib (this machine), ray (a task per run on a Ray cluster) or a hydra launcher, e.g. submitit_slurm",
    )
    parser.add_argument(
        "--ray-address",
        default=os.environ.get("RAY_ADDRESS"),
        help="the Ray cluster of --launcher ray, host:port (default: $RAY_ADDRESS; none: Ray on this machine)",
    )
    parser.add_argument("--dry-run", action="store_true", help="print the runs (and the launcher's settings); run none")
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
    on_ray = args.launcher == "ray"
    out = args.out.resolve() if on_ray else args.out  # a Ray task runs in a directory of its node's own
    docs = args.docs or out
    runs_root = docs / "runs"
    starts_runs = not (args.aggregate_only or args.publish_only or args.dry_run)
    if on_ray and starts_runs:
        connect_ray(args.ray_address)
    elif not on_ray and not args.aggregate_only:
        settings = launcher_settings(args.launcher, args.overrides)  # a launcher hydra lacks fails before any run
        if args.dry_run:
            print(f"hydra/launcher={args.launcher}, each job submitted with:\n{settings}")
    job_overrides = [o for o in args.overrides if not o.startswith("hydra.")]  # hydra's own: not in a run's config
    if not args.aggregate_only:
        for env in args.envs:
            rows = resolve_rows(env, [name for name in args.rows if name in ROW_SETS[env] or name in ROWS[env]])

            def publish(rows_done, env=env):  # a killed sweep keeps every row it finished published
                plan = plan_runs(
                    env,
                    rows_done,
                    range(args.seeds),
                    out_dir=out,
                    config_dir=CONFIG_DIR,
                    overrides=job_overrides,
                    published_root=runs_root,
                )
                if not args.dry_run:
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
            if on_ray:
                commands = ray_commands(plan, out_dir=out, overrides=args.overrides)
                if args.dry_run:
                    print("\n".join("$ " + " ".join(command[1:]) for _, command in commands), flush=True)
                else:
                    run_on_ray(commands, rows, publish=publish)
                continue
            for row in rows:
                for command in sweep_commands(
                    [run for run in plan if run.row == row],
                    jobs=args.jobs,
                    out_dir=out,
                    train_script=TRAIN_MODULE,
                    launcher=args.launcher,
                    overrides=args.overrides,
                ):
                    command = module_command(command)
                    print("$", " ".join(command[1:]), flush=True)
                    if not args.dry_run:
                        subprocess.run(command, check=True)
                if not args.dry_run:
                    publish([row])
    if args.dry_run:
        print("dry run: nothing was started, published or reported")
        return
    report = write_report([runs_root, *args.also], docs, readme=args.readme)
    for judged in report["judged"]:
        claim = judged["claim"]
        print(f"{claim.env}: {claim.statement}: {judged['verdict']} ({judged['figures']})")
    print("report: " + ", ".join(report["pages"]))


if __name__ == "__main__":
    main()
