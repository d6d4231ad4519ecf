"""The success-rate study over seeds, in sweeps that span sessions: named rows, resumable runs, one report.

:data:`ROWS` names every row of every env once: ``<row>`` is the directory of its runs everywhere
(``<out>/<env>/<row>/seed<k>/`` while running, ``<docs>/runs/<env>/<row>/seed<k>.json`` once finished) and each
:class:`Row` says which ``algo``, ``gamma`` and overrides it runs and what it changes. :data:`ROW_SETS` groups them
(``paper``: the paper's comparison; ``study``: the issue's rows; ``gamma``: the discount sweep).

:func:`plan_runs` decides, per (row, seed), whether a run is finished (its ``results.json`` exists and its saved
``config.yaml`` is the config the row resolves to now), published (no run directory, but ``runs/<env>/<row>/seed<k>.json``
holds a run of that config: a fresh clone continues a sweep from the committed files alone), interrupted (a checkpoint
of the same config: resumed), killed before its first checkpoint (started again in its directory) or new; a run
directory or a published run holding another config is refused, never overwritten. :func:`sweep_commands` turns the
pending runs into hydra multiruns of ``recipes/train.py``; :func:`publish_run` copies a finished run's ``results.json``
(history thinned) to ``runs/<env>/<row>/seed<k>.json`` through :func:`write_published`, the writer of every producer's
published runs; :func:`load_runs` reads such a tree back, one run per (env, row, seed).

A published run is a JSON object with at least ``seed``, ``success_rate`` (the final greedy evaluation) and ``config``
(what identifies the run: :func:`plan_runs` compares it with the row's); the report
also reads, where present, ``exact_greedy_success`` (the cliff's exact success of the greedy policy, used instead of
``success_rate`` where present), ``optimal_success_rate``, ``train_frames``, ``train_episodes``, ``wall_time_s`` and
``history`` (rows with ``episodes`` and ``exact_success`` or ``eval_success``). Other producers (the seed-batched
cliff engine) write the same files.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

from omegaconf import OmegaConf

from torchrl_lp.training.checkpoint import previous_checkpoint
from torchrl_lp.training.run_dir import CHECKPOINT_FILE, CONFIG_FILE, RESULTS_FILE

__all__ = ["Row", "ROWS", "ROW_SETS", "PlannedRun", "load_runs", "plan_runs", "publish_run", "published_path", "resolve_rows", "row_config",
           "run_success", "sweep_commands", "thin_history", "write_published"]

HISTORY_POINTS = 100  # a published run keeps at most this many history rows (evenly spaced, the last included)
SMALL_TABLE_ROWS = 64  # a published run keeps a Q-table of at most this many states (the cliff's 30 cells)
NOT_COMPARED = ("resume", "overwrite", "progress")  # keys that do not change what a run computes
PENDING = {"new": [], "resume": ["resume=true"], "restart": ["overwrite=true"]}  # a pending run's state -> its overrides

UNKNOWN_ENV_ERR = "No rows for env {env!r}; choose from {choices}."
UNKNOWN_ROW_ERR = "Unknown row {row!r} for env {env!r}; rows: {rows}; row sets: {sets}."
OTHER_CONFIG_ERR = ("{path} holds a run of another config (differing keys: {keys}); a sweep never overwrites a run: "
                    "pass another --out, or delete that directory to rerun it.")
UNVERIFIABLE_RUN_ERR = ("{path} holds no 'config', so it cannot be told apart from a run of another config: publish it "
                        "again from its run directory (--publish-only), or delete it to rerun it.")
NO_CONFIG_ERR = ("{path} was not written: a published run needs its 'config', or a later sweep cannot tell it from a run "
                 "of another config.")
NO_RUNS_ERR = "No published runs under {root}: run the sweeps first (recipes/reproduce.py without --aggregate-only)."


@dataclass(frozen=True)
class Row:
    """One row of the study: ``algo`` at ``gamma`` with hydra ``overrides``; ``what`` says what it changes."""

    algo: str
    gamma: float = 1.0
    overrides: tuple[str, ...] = ()
    what: str = ""


def _gammas(algo: str, what: str, gammas=(0.6, 0.9, 0.99, 0.999, 1.0)) -> dict[str, Row]:
    return {f"{algo}_gamma{g}": Row(algo, g, what=f"{what}, gamma {g}") for g in gammas}


TIME_AWARE = ("algo.time_aware=true",)
NEW_DOOM_METRIC = ("env.metric._target_=torchrl_lp.transforms.GridCellRevisits",)
ROWS: dict[str, dict[str, Row]] = {
    "cliff": {
        **_gammas("ql", "tabular Q-learning (episode-mean update)"),
        "ql_lp": Row("ql_lp", what="QL-LP, the paper's Eq. 10 (episode-mean update)"),
        "ql_sequential": Row("ql", overrides=("algo.update=sequential",), what="QL, Algorithm 1's update literally (one step per transition)"),
        "ql_lp_sequential": Row("ql_lp", overrides=("algo.update=sequential",), what="QL-LP, Algorithm 1 literally (one step per transition)"),
        "ql_time_aware": Row("ql", overrides=TIME_AWARE, what="QL at gamma 1 on a table indexed by (cell, steps left) (Pardo et al. 2018)"),
        "ql_lp_time_aware": Row("ql_lp", overrides=TIME_AWARE, what="QL-LP on the (cell, steps left) table"),
        "ql_living_penalty": Row("ql", overrides=("algo.living_penalty=0.01",), what="QL at gamma 1, reward - 0.01 per step"),
        "ql_revisit_penalty": Row("ql", overrides=("algo.revisit_penalty=0.05",), what="QL at gamma 1, reward - 0.05 per return to a visited cell"),
        "ql_lp_greedy_loops": Row("ql_lp", overrides=("algo.loop_mask_actions=greedy",), what="QL-LP masking only loops of greedy actions"),
        "ql_lp_epsilon_decay": Row("ql_lp", overrides=("algo.epsilon_decay_episodes=${train.episodes}",),
                                   what="QL-LP with epsilon falling linearly 0.3 -> 0 over the run"),
        "mc_gamma1.0": Row("mc", what="Monte-Carlo control, gamma 1"),
        "mc_lp": Row("mc_lp", what="MC-LP, the paper's Eq. 9"),
    },
    "doom": {
        **_gammas("mc", "MC on pixels", gammas=(0.9, 0.99, 1.0)),
        "mc_lp": Row("mc_lp", what="MC-LP, loop metric: the 32-unit cell (turns in place count as loops)"),
        "mc_lp_revisit": Row("mc_lp", overrides=NEW_DOOM_METRIC, what="MC-LP, loop metric: a cell entered again after leaving it"),
        "mc_time_aware": Row("mc", overrides=TIME_AWARE, what="MC at gamma 1, the fraction of steps left as a 4th image channel"),
        "mc_living_penalty": Row("mc", overrides=("algo.living_penalty=0.002",), what="MC at gamma 1, reward - 0.002 per step"),
    },
    "grasp": {
        **_gammas("ppo", "PPO on pixels", gammas=(0.7, 0.9, 0.99, 1.0)),
        "ppo_lp_eq11": Row("ppo_lp", overrides=("algo.mask_value_target=false",), what="PPO-LP, the paper's Eq. 11 alone (advantage x phi)"),
        "ppo_lp_masked_critic": Row("ppo_lp", overrides=("algo.mask_value_target=true",),
                                    what="PPO-LP with the critic's target masked too (this project's extension)"),
        "ppo_time_aware": Row("ppo", overrides=TIME_AWARE, what="PPO at gamma 1, the fraction of steps left as a 4th image channel"),
        "ppo_living_penalty": Row("ppo", overrides=("algo.living_penalty=0.01",), what="PPO at gamma 1, reward - 0.01 per step"),
    },
}
ROW_SETS: dict[str, dict[str, tuple[str, ...]]] = {
    "cliff": {
        "paper": ("ql_gamma0.6", "ql_gamma0.9", "ql_gamma1.0", "ql_lp", "mc_gamma1.0", "mc_lp"),
        "gamma": tuple(f"ql_gamma{g}" for g in (0.6, 0.9, 0.99, 0.999, 1.0)),
        "study": ("ql_gamma0.6", "ql_gamma0.9", "ql_gamma1.0", "ql_lp", "ql_sequential", "ql_lp_sequential", "ql_time_aware",
                  "ql_lp_time_aware", "ql_living_penalty", "ql_revisit_penalty", "ql_lp_greedy_loops", "ql_lp_epsilon_decay",
                  "mc_gamma1.0", "mc_lp"),
    },
    "doom": {
        "paper": ("mc_gamma1.0", "mc_gamma0.9", "mc_lp"),
        "gamma": ("mc_gamma0.9", "mc_gamma0.99", "mc_gamma1.0"),
        "study": ("mc_gamma1.0", "mc_gamma0.9", "mc_lp", "mc_lp_revisit", "mc_time_aware"),
    },
    "grasp": {
        "paper": ("ppo_gamma0.7", "ppo_gamma1.0", "ppo_lp_eq11"),
        "gamma": ("ppo_gamma0.7", "ppo_gamma0.9", "ppo_gamma0.99", "ppo_gamma1.0"),
        "study": ("ppo_gamma0.7", "ppo_gamma1.0", "ppo_lp_eq11", "ppo_lp_masked_critic", "ppo_time_aware"),
    },
}
# The cliff curves plot the exact greedy success, logged after every update, so its 10-episode Monte-Carlo check runs
# only every 10th update; the other envs keep their env_algo settings.
ENV_OVERRIDES: dict[str, tuple[str, ...]] = {"cliff": ("eval.every=10",)}


def resolve_rows(env: str, names: Iterable[str]) -> list[str]:
    """Row names from row and row-set names, in order, without repeats.

    Examples:
        >>> resolve_rows("doom", ["paper", "mc_lp_revisit", "mc_lp"])
        ['mc_gamma1.0', 'mc_gamma0.9', 'mc_lp', 'mc_lp_revisit']
    """
    if env not in ROWS:
        raise ValueError(UNKNOWN_ENV_ERR.format(env=env, choices=sorted(ROWS)))
    rows: list[str] = []
    for name in names:
        expanded = ROW_SETS[env].get(name, (name,))
        for row in expanded:
            if row not in ROWS[env]:
                raise ValueError(UNKNOWN_ROW_ERR.format(row=row, env=env, rows=sorted(ROWS[env]), sets=sorted(ROW_SETS[env])))
            if row not in rows:
                rows.append(row)
    return rows


def row_overrides(env: str, row: str, overrides: Iterable[str] = ()) -> list[str]:
    """The hydra overrides of one run of ``row`` (seed excluded): env, algo, gamma, the row's and the user's."""
    spec = ROWS[env][row]
    return [f"env={env}", f"algo={spec.algo}", f"gamma={spec.gamma}", "progress=false", *ENV_OVERRIDES.get(env, ()), *spec.overrides, *overrides]


def row_config(config_dir: str | Path, env: str, row: str, seed: int, overrides: Iterable[str] = ()) -> dict[str, Any]:
    """The resolved config that a run of ``row`` at ``seed`` trains with (what ``train()`` saves as config.yaml)."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(Path(config_dir).resolve()), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[*row_overrides(env, row, overrides), f"seed={seed}"])
    return OmegaConf.to_container(cfg, resolve=True)


def _differing_keys(saved: Any, wanted: Any, prefix: str = "") -> list[str]:
    """The keys whose values differ. Only keys both configs hold are compared: a key added to the configs since the
    run was made (a new option, off by default) or removed from them does not make a finished run another one."""
    if isinstance(saved, dict) and isinstance(wanted, dict):
        return [k for key in sorted(set(saved) & set(wanted)) if not (not prefix and key in NOT_COMPARED)
                for k in _differing_keys(saved[key], wanted[key], f"{prefix}{key}.")]
    return [] if saved == wanted else [prefix.rstrip(".")]


@dataclass(frozen=True)
class PlannedRun:
    env: str
    row: str
    seed: int
    run_dir: Path
    state: str  # "finished" | "published" | "resume" | "new"


def published_path(runs_root: str | Path, env: str, row: str, seed: int) -> Path:
    return Path(runs_root) / env / row / f"seed{seed}.json"


def plan_runs(env: str, rows: Iterable[str], seeds: Iterable[int], *, out_dir: str | Path, config_dir: str | Path,
              overrides: Iterable[str] = (), published_root: str | Path | None = None) -> list[PlannedRun]:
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


def sweep_commands(plan: Iterable[PlannedRun], *, jobs: int, out_dir: str | Path, train_script: str | Path, launcher: str = "joblib",
                   overrides: Iterable[str] = ()) -> list[list[str]]:
    """Hydra multiruns of the pending runs of ``plan``: per row, one over its new seeds, one (``resume=true``) over its
    interrupted ones and one (``overwrite=true``) over those killed before their first checkpoint.
    ``launcher="joblib"`` runs ``jobs`` runs at a time here; another hydra launcher (e.g. ``submitit_slurm``) gets them
    as its jobs.

    Examples:
        >>> plan = [PlannedRun("doom", "mc_lp", s, Path("o/doom/mc_lp/seed%d" % s), state) for s, state in
        ...         enumerate(["finished", "resume", "new", "new", "restart"])]
        >>> for command in sweep_commands(plan, jobs=2, out_dir="o", train_script="t.py"):
        ...     print(command[5], [o for o in command if o in ("resume=true", "overwrite=true")], command[-2])
        env=doom ['resume=true'] seed=1
        env=doom [] seed=2,3
        env=doom ['overwrite=true'] seed=4
    """
    launch = ["hydra/launcher=joblib", f"hydra.launcher.n_jobs={jobs}"] if launcher == "joblib" else [f"hydra/launcher={launcher}"]
    groups: dict[tuple[str, str, str], list[int]] = {}
    for run in plan:
        if run.state in PENDING:
            groups.setdefault((run.env, run.row, run.state), []).append(run.seed)
    commands = []
    for (env, row, state), seeds in groups.items():
        commands.append([sys.executable, str(train_script), "-m", *launch, *row_overrides(env, row, overrides), *PENDING[state],
                         f"hydra.sweep.dir={Path(out_dir) / env / row}", "seed=" + ",".join(map(str, seeds)), "hydra.sweep.subdir=seed${seed}"])
    return commands


def thin_history(history: list[dict[str, Any]], points: int = HISTORY_POINTS) -> list[dict[str, Any]]:
    """At most ``points`` rows of ``history``, evenly spaced, the last one kept; rows with an evaluation are preferred
    only through the spacing (every row keeps all its keys).

    Examples:
        >>> [row["episodes"] for row in thin_history([{"episodes": e} for e in range(1, 11)], points=4)]
        [1, 4, 7, 10]
    """
    if len(history) <= points:
        return list(history)
    step = (len(history) - 1) / (points - 1)
    return [history[round(i * step)] for i in range(points)]


def publish_run(run: PlannedRun, runs_root: str | Path) -> Path:
    """Copies the finished run's results.json, its history thinned (and a large Q-table dropped), with its resolved
    config to ``<runs_root>/<env>/<row>/seed<k>.json``: the config lets a later sweep skip it without the run directory."""
    results = json.loads((run.run_dir / RESULTS_FILE).read_text())
    results["history"] = thin_history(results.get("history", []))
    if len(results.get("q_table", [])) > SMALL_TABLE_ROWS:
        del results["q_table"]  # a time-indexed table: kilobytes per seed, and no heatmap reads it
    results["row"] = run.row
    results["config"] = OmegaConf.to_container(OmegaConf.load(run.run_dir / CONFIG_FILE), resolve=True)
    return write_published(published_path(runs_root, run.env, run.row, run.seed), results)


def dense_json(results: dict[str, Any]) -> str:
    """A published run as one line of JSON without spaces (what :func:`publish_run` writes)."""
    return json.dumps(results, separators=(",", ":"))


def write_published(path: str | Path, results: dict[str, Any], *, dumps: Callable[[dict[str, Any]], str] = dense_json) -> Path:
    """Writes one published run, ``dumps(results)``, to ``path`` atomically: a writer killed midway leaves the previous
    file (or none), never half of one. A run without its ``config`` is refused (:data:`NO_CONFIG_ERR`).

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as root:
        ...     write_published(Path(root, "cliff", "row", "seed0.json"), {"seed": 0, "success_rate": 1.0, "config": {}}).name
        'seed0.json'
    """
    path = Path(path)
    if results.get("config") is None:
        raise ValueError(NO_CONFIG_ERR.format(path=path))
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(".json.tmp")
    temporary.write_text(dumps(results))
    temporary.replace(path)
    return path


def run_success(run: dict[str, Any]) -> float:
    """A run's success: the exact success of its greedy policy where known (the cliff), else its final evaluation."""
    exact = run.get("exact_greedy_success")
    return float(run["success_rate"] if exact is None else exact)


def load_runs(*roots: str | Path) -> list[dict[str, Any]]:
    """Every published run ``<root>/<env>/<row>/seed<k>.json`` of ``roots``, one per (env, row, seed): a seed found
    under several roots counts once (the first root wins). Each run gets ``env``, ``row`` and ``seed`` from its path."""
    seen: dict[tuple[str, str, int], dict[str, Any]] = {}
    for root in roots:
        for path in sorted(Path(root).glob("*/*/seed*.json")):
            env, row, seed = path.parent.parent.name, path.parent.name, int(path.stem.removeprefix("seed"))
            if (env, row, seed) not in seen:
                seen[env, row, seed] = {**json.loads(path.read_text()), "env": env, "row": row, "seed": seed}
    if not seen:
        raise FileNotFoundError(NO_RUNS_ERR.format(root=", ".join(map(str, roots))))
    return [seen[key] for key in sorted(seen, key=lambda k: (k[0], k[1], k[2]))]


def seed_interval(values: list[float]) -> tuple[float, float]:
    """The Student-t 95 % interval of the mean over seeds, clipped to [0, 1] (NaN for one seed)."""
    from torchrl_lp.evaluation import mean_interval

    low, high = mean_interval(values)
    return (low, high) if math.isnan(low) else (max(0.0, low), min(1.0, high))
