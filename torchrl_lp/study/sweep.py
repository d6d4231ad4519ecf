"""The recipe path's sweeps: which runs of the study's rows are pending, and the hydra multiruns that run them.

:func:`plan_runs` decides, per (row, seed), whether a run is finished (its ``results.json`` exists and its saved
``config.yaml`` is the config the row resolves to now, :func:`~torchrl_lp.study.rows.row_config`), published (no run
directory, but ``runs/<env>/<row>/seed<k>.json`` holds a run of that config: a fresh clone continues a sweep from the
committed files alone), interrupted (a checkpoint of the same config: resumed), killed before its first checkpoint
(started again in its directory) or new; a run directory or a published run holding another config is refused, never
overwritten. :func:`sweep_commands` turns the pending runs into hydra multiruns of ``recipes/train.py``; the finished
ones are published by :func:`~torchrl_lp.study.published.publish_run`.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from torchrl_lp.study.published import PlannedRun, published_path
from torchrl_lp.study.rows import row_config, row_overrides
from torchrl_lp.training.checkpoint import previous_checkpoint
from torchrl_lp.training.run_dir import CHECKPOINT_FILE, CONFIG_FILE, RESULTS_FILE

__all__ = ["plan_runs", "sweep_commands"]

NOT_COMPARED = ("resume", "overwrite", "progress")  # keys that do not change what a run computes
PENDING = {
    "new": [],
    "resume": ["resume=true"],
    "restart": ["overwrite=true"],
}  # a pending run's state -> its overrides

OTHER_CONFIG_ERR = (
    "{path} holds a run of another config (differing keys: {keys}); a sweep never overwrites a run: "
    "pass another --out, or delete that directory to rerun it."
)
UNVERIFIABLE_RUN_ERR = (
    "{path} holds no 'config', so it cannot be told apart from a run of another config: publish it "
    "again from its run directory (--publish-only), or delete it to rerun it."
)


def _differing_keys(saved: Any, wanted: Any, prefix: str = "") -> list[str]:
    """The keys whose values differ. Only keys both configs hold are compared: a key added to the configs since the
    run was made (a new option, off by default) or removed from them does not make a finished run another one."""
    if isinstance(saved, dict) and isinstance(wanted, dict):
        return [
            k
            for key in sorted(set(saved) & set(wanted))
            if not (not prefix and key in NOT_COMPARED)
            for k in _differing_keys(saved[key], wanted[key], f"{prefix}{key}.")
        ]
    return [] if saved == wanted else [prefix.rstrip(".")]


def plan_runs(
    env: str,
    rows: Iterable[str],
    seeds: Iterable[int],
    *,
    out_dir: str | Path,
    config_dir: str | Path,
    overrides: Iterable[str] = (),
    published_root: str | Path | None = None,
) -> list[PlannedRun]:
    """Every (row, seed) run's state: ``finished`` (results.json of the same config), ``published`` (no run directory,
    but a run of the same config under ``published_root``), ``resume`` (a checkpoint of the same config), ``restart``
    (the same config, killed before its first checkpoint: nothing to resume from) or ``new``.
    A run directory or a published run that holds another config raises a ValueError naming the differing keys."""
    overrides = list(overrides)
    plan = []
    for row in rows:
        for seed in seeds:
            run_dir = Path(out_dir) / env / row / f"seed{seed}"
            published = None if published_root is None else published_path(published_root, env, row, seed)
            state = "new"
            if (run_dir / CONFIG_FILE).is_file():
                saved = OmegaConf.to_container(OmegaConf.load(run_dir / CONFIG_FILE), resolve=True)
                _refuse_other_config(run_dir, saved, row_config(config_dir, env, row, seed, overrides))
                checkpoint = run_dir / CHECKPOINT_FILE
                resumable = checkpoint.is_file() or previous_checkpoint(checkpoint).is_file()
                state = "finished" if (run_dir / RESULTS_FILE).is_file() else "resume" if resumable else "restart"
            elif published is not None and published.is_file():
                saved = json.loads(published.read_text()).get("config")
                if saved is None:
                    raise ValueError(UNVERIFIABLE_RUN_ERR.format(path=published))
                _refuse_other_config(published, saved, row_config(config_dir, env, row, seed, overrides))
                state = "published"
            plan.append(PlannedRun(env, row, seed, run_dir, state))
    return plan


def _refuse_other_config(path: Path, saved: dict[str, Any], wanted: dict[str, Any]) -> None:
    differing = _differing_keys(saved, wanted)
    if differing:
        raise ValueError(OTHER_CONFIG_ERR.format(path=path, keys=differing))


def sweep_commands(
    plan: Iterable[PlannedRun],
    *,
    jobs: int,
    out_dir: str | Path,
    train_script: str | Path,
    launcher: str = "joblib",
    overrides: Iterable[str] = (),
) -> list[list[str]]:
    """Hydra multiruns of the pending runs of ``plan``: per row, one over its new seeds, one (``resume=true``) over its
    interrupted ones and one (``overwrite=true``) over those killed before their first checkpoint.
    ``launcher="joblib"`` runs ``jobs`` runs at a time here; another hydra launcher (e.g. ``submitit_slurm``) gets them
    as its jobs.

    Examples:
        >>> plan = [
        ...     PlannedRun("doom", "mc_lp_gamma1.0", s, Path("o/doom/mc_lp_gamma1.0/seed%d" % s), state)
        ...     for s, state in enumerate(["finished", "resume", "new", "new", "restart"])
        ... ]
        >>> for command in sweep_commands(plan, jobs=2, out_dir="o", train_script="t.py"):
        ...     print(command[5], [o for o in command if o in ("resume=true", "overwrite=true")], command[-2])
        env=doom ['resume=true'] seed=1
        env=doom [] seed=2,3
        env=doom ['overwrite=true'] seed=4
    """
    launch = (
        ["hydra/launcher=joblib", f"hydra.launcher.n_jobs={jobs}"]
        if launcher == "joblib"
        else [f"hydra/launcher={launcher}"]
    )
    groups: dict[tuple[str, str, str], list[int]] = {}
    for run in plan:
        if run.state in PENDING:
            groups.setdefault((run.env, run.row, run.state), []).append(run.seed)
    commands = []
    for (env, row, state), seeds in groups.items():
        commands.append(
            [
                sys.executable,
                str(train_script),
                "-m",
                *launch,
                *row_overrides(env, row, overrides),
                *PENDING[state],
                f"hydra.sweep.dir={Path(out_dir) / env / row}",
                "seed=" + ",".join(map(str, seeds)),
                "hydra.sweep.subdir=seed${seed}",
            ]
        )
    return commands
