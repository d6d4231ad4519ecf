"""The study's rows: every row of every env declared once, as a :class:`Row`, and named by :func:`row_name` alone.

A row's name is ``<algo>[_<variant>...]_gamma<g>[_eps<e>_ep<episodes>]``: ``algo`` as in ``recipes/conf/algo``
(``ql``, ``ql_lp``, ``mc``, ``mc_lp``, ``ppo``, ``ppo_lp``), then what the row changes, in this order: the update rule
where the row pins it (``sequential``, ``mean`` for ``episode_mean``), ``time`` (the time-aware table or input),
``greedy`` (LP on loops of greedy actions only), ``decay`` (epsilon falling linearly to 0 over the run),
``living<c>``, ``revisit<c>`` (the penalties), ``lr<lr>`` (a rate the row pins) and an env's own variants
(:attr:`Row.variants`); then the discount. The name is the directory of the row's runs everywhere
(``<out>/<env>/<row>/seed<k>/`` while running, ``docs/runs/<env>/<row>/seed<k>.json`` once published).

A row runs on one of the study's two paths, which its declaration decides:

- a row that pins its training budget (``episodes``, with ``epsilon``) runs on the seed-batched tabular engine
  (:func:`tabular_config`), so its name ends in ``_eps<e>_ep<episodes>``: the cliff study's rows, in the row sets of
  :data:`ENGINE_ROW_SETS` (``recipes/study_cliff.py --rows``);
- any other row runs through ``recipes/train.py`` (:func:`row_overrides`, :func:`row_config`) at its env's configured
  budget and exploration: the rows of :data:`ROWS`, grouped by :data:`ROW_SETS` (``recipes/reproduce.py --rows``;
  ``paper``: the paper's comparison, ``study``: the issue's rows, ``gamma``: the discount sweep).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from torchrl_lp.tabular.engine import TabularConfig
from torchrl_lp.training.configs import algo_name

__all__ = [
    "DEFAULT_LR",
    "ENGINE_ROW_SETS",
    "ROWS",
    "ROW_SETS",
    "Row",
    "demo_rows",
    "known_rows",
    "resolve_rows",
    "row_config",
    "row_name",
    "row_overrides",
    "search_rows",
    "study_rows",
    "tabular_config",
]

#: The paper's Table 2: QL 0.1, MC 0.01 (the engine's rates when a row pins none).
DEFAULT_LR = {"ql": 0.1, "mc": 0.01}
UPDATE_TOKENS = {"sequential": "sequential", "episode_mean": "mean"}

UNKNOWN_ENV_ERR = "No rows for env {env!r}; choose from {choices}."
UNKNOWN_ROW_ERR = "Unknown row {row!r} for env {env!r}; rows: {rows}; row sets: {sets}."
RECIPE_ROW_ERR = (
    "Row {row!r} {why}: it runs through recipes/train.py (row_overrides), not on the seed-batched engine, "
    "which needs a tabular family (ql, mc), epsilon and episodes and no env-specific variants."
)


@dataclass(frozen=True)
class Row:
    """One row of the study: what it trains, on which path (see the module), and what it changes.

    Args:
        family: the algorithm family, ``ql``, ``mc`` or ``ppo``.

    Keyword Args:
        loop_penalty: the LP variant of the family.
        gamma: the discount.
        update: the tabular update rule (``sequential``, ``episode_mean``), or None for the path's default (the
            engine: Algorithm 1's ``sequential``; the recipes: ``recipes/conf/algo``'s).
        time_aware: the table (or network input) indexed by the steps left too.
        greedy_loops: LP masks only loops made of greedy actions.
        epsilon_decay: epsilon falls linearly to 0 over the run's training episodes.
        living_penalty: a cost per step.
        revisit_penalty: a cost per transition into a state visited before in the episode.
        lr: the learning rate, or None for the family's (:data:`DEFAULT_LR` on the engine, the config's in the recipes).
        variants: an env's own changes, ``(token, hydra override)`` pairs (the recipe path only).
        epsilon: the exploration rate the row pins (the engine's rows), or None.
        episodes: the training budget the row pins (the engine's rows), or None: the env's configured one.
        what: what the row runs, in words (the report's table; empty: the row's name says it).

    Examples:
        >>> Row("ql", loop_penalty=True).algo, row_name(Row("ql", loop_penalty=True))
        ('ql_lp', 'ql_lp_gamma1.0')
    """

    family: str
    loop_penalty: bool = False
    gamma: float = 1.0
    update: str | None = None
    time_aware: bool = False
    greedy_loops: bool = False
    epsilon_decay: bool = False
    living_penalty: float = 0.0
    revisit_penalty: float = 0.0
    lr: float | None = None
    variants: tuple[tuple[str, str], ...] = ()
    epsilon: float | None = None
    episodes: int | None = None
    what: str = ""

    @property
    def algo(self) -> str:
        """The hydra ``algo=`` choice of the row (``recipes/conf/algo``)."""
        return algo_name(self.family, self.loop_penalty)


def _number(value: float) -> str:
    return f"{value:g}" if value != int(value) or value < 1 else f"{float(value):.1f}"


def row_name(row: Row) -> str:
    """The row's name (see the module): its directory under ``docs/runs/<env>/``.

    Examples:
        >>> row_name(Row("ql", loop_penalty=True, update="episode_mean", epsilon=0.3, episodes=10000))
        'ql_lp_mean_gamma1.0_eps0.3_ep10000'
        >>> row_name(Row("ql", time_aware=True, living_penalty=0.01, gamma=0.9, epsilon=0.3, episodes=1000))
        'ql_time_living0.01_gamma0.9_eps0.3_ep1000'
        >>> row_name(Row("mc", loop_penalty=True, variants=(("cellrevisits", "env.metric._target_=..."),)))
        'mc_lp_cellrevisits_gamma1.0'
    """
    parts = [row.algo]
    if row.update is not None:
        parts.append(UPDATE_TOKENS[row.update])
    if row.time_aware:
        parts.append("time")
    if row.loop_penalty and row.greedy_loops:
        parts.append("greedy")
    if row.epsilon_decay:
        parts.append("decay")
    if row.living_penalty:
        parts.append(f"living{row.living_penalty:g}")
    if row.revisit_penalty:
        parts.append(f"revisit{row.revisit_penalty:g}")
    if row.lr is not None:
        parts.append(f"lr{row.lr:g}")
    parts += [token for token, _ in row.variants]
    parts.append(f"gamma{_number(row.gamma)}")
    if row.episodes is not None:
        parts += [f"eps{row.epsilon:g}", f"ep{row.episodes}"]
    return "_".join(parts)


def tabular_config(row: Row) -> TabularConfig:
    """The seed-batched engine's config of an engine row (one that pins ``epsilon`` and ``episodes``).

    Examples:
        >>> tabular_config(Row("mc", epsilon_decay=True, epsilon=0.3, episodes=1000)).epsilon_decay_episodes
        1000
    """
    why = (
        "has no tabular family"
        if row.family not in DEFAULT_LR
        else "pins no epsilon and episodes"
        if row.epsilon is None or row.episodes is None
        else "has env-specific variants"
        if row.variants
        else None
    )
    if why is not None:
        raise ValueError(RECIPE_ROW_ERR.format(row=row_name(row), why=why))
    return TabularConfig(
        family=row.family,
        loop_penalty=row.loop_penalty,
        gamma=row.gamma,
        epsilon=row.epsilon,
        episodes=row.episodes,
        lr=DEFAULT_LR[row.family] if row.lr is None else row.lr,
        time_aware=row.time_aware,
        living_penalty=row.living_penalty,
        revisit_penalty=row.revisit_penalty,
        epsilon_decay_episodes=row.episodes if row.epsilon_decay else 0,
        **({"loop_mask_actions": "greedy"} if row.greedy_loops else {}),
        **({} if row.update is None else {"update": row.update}),
    )


def _recipe_overrides(row: Row) -> list[str]:
    """The hydra overrides of what ``row`` changes from ``recipes/conf``'s defaults (algo and gamma excluded)."""
    overrides = [] if row.update is None else [f"algo.update={row.update}"]
    overrides += ["algo.time_aware=true"] if row.time_aware else []
    overrides += [f"algo.living_penalty={row.living_penalty:g}"] if row.living_penalty else []
    overrides += [f"algo.revisit_penalty={row.revisit_penalty:g}"] if row.revisit_penalty else []
    overrides += ["algo.loop_mask_actions=greedy"] if row.greedy_loops else []
    overrides += ["algo.epsilon_decay_episodes=${train.episodes}"] if row.epsilon_decay else []
    overrides += [] if row.lr is None else [f"algo.lr={row.lr:g}"]
    return overrides + [override for _, override in row.variants]


def _named(*rows: Row) -> dict[str, Row]:
    return {row_name(row): row for row in rows}


def _gammas(family: str, what: str, gammas=(0.6, 0.9, 0.99, 0.999, 1.0)) -> dict[str, Row]:
    return _named(*(Row(family, gamma=g, what=f"{what}, gamma {g}") for g in gammas))


NEW_DOOM_METRIC = ("cellrevisits", "env.metric._target_=torchrl_lp.transforms.GridCellRevisits")
#: The recipe path's rows of every env, by name.
ROWS: dict[str, dict[str, Row]] = {
    "cliff": {
        **_gammas("ql", "tabular Q-learning (episode-mean update)"),
        **_named(
            Row("ql", loop_penalty=True, what="QL-LP, the paper's Eq. 10 (episode-mean update)"),
            Row("ql", update="sequential", what="QL, Algorithm 1's update literally (one step per transition)"),
            Row(
                "ql",
                loop_penalty=True,
                update="sequential",
                what="QL-LP, Algorithm 1 literally (one step per transition)",
            ),
            Row(
                "ql", time_aware=True, what="QL at gamma 1 on a table indexed by (cell, steps left) (Pardo et al. 2018)"
            ),
            Row("ql", loop_penalty=True, time_aware=True, what="QL-LP on the (cell, steps left) table"),
            Row("ql", living_penalty=0.01, what="QL at gamma 1, reward - 0.01 per step"),
            Row("ql", revisit_penalty=0.05, what="QL at gamma 1, reward - 0.05 per return to a visited cell"),
            Row("ql", loop_penalty=True, greedy_loops=True, what="QL-LP masking only loops of greedy actions"),
            Row(
                "ql",
                loop_penalty=True,
                epsilon_decay=True,
                what="QL-LP with epsilon falling linearly 0.3 -> 0 over the run",
            ),
            Row("mc", what="Monte-Carlo control, gamma 1"),
            Row("mc", loop_penalty=True, what="MC-LP, the paper's Eq. 9"),
        ),
    },
    "doom": {
        **_gammas("mc", "MC on pixels", gammas=(0.9, 0.99, 1.0)),
        **_named(
            Row("mc", loop_penalty=True, what="MC-LP, loop metric: the 32-unit cell (turns in place count as loops)"),
            Row(
                "mc",
                loop_penalty=True,
                variants=(NEW_DOOM_METRIC,),
                what="MC-LP, loop metric: a cell entered again after leaving it",
            ),
            Row("mc", time_aware=True, what="MC at gamma 1, the fraction of steps left as a 4th image channel"),
            Row("mc", living_penalty=0.002, what="MC at gamma 1, reward - 0.002 per step"),
        ),
    },
    "grasp": {
        **_gammas("ppo", "PPO on pixels", gammas=(0.7, 0.9, 0.99, 1.0)),
        **_named(
            Row(
                "ppo",
                loop_penalty=True,
                variants=(("eq11", "algo.mask_value_target=false"),),
                what="PPO-LP, the paper's Eq. 11 alone (advantage x phi)",
            ),
            Row(
                "ppo",
                loop_penalty=True,
                variants=(("maskedcritic", "algo.mask_value_target=true"),),
                what="PPO-LP with the critic's target masked too (this project's extension)",
            ),
            Row("ppo", time_aware=True, what="PPO at gamma 1, the fraction of steps left as a 4th image channel"),
            Row("ppo", living_penalty=0.01, what="PPO at gamma 1, reward - 0.01 per step"),
        ),
    },
}
#: The recipe path's row sets of every env (``recipes/reproduce.py --rows``), rows of :data:`ROWS` by name.
ROW_SETS: dict[str, dict[str, tuple[str, ...]]] = {
    "cliff": {
        "paper": ("ql_gamma0.6", "ql_gamma0.9", "ql_gamma1.0", "ql_lp_gamma1.0", "mc_gamma1.0", "mc_lp_gamma1.0"),
        "gamma": tuple(f"ql_gamma{g}" for g in (0.6, 0.9, 0.99, 0.999, 1.0)),
        "study": (
            "ql_gamma0.6",
            "ql_gamma0.9",
            "ql_gamma1.0",
            "ql_lp_gamma1.0",
            "ql_sequential_gamma1.0",
            "ql_lp_sequential_gamma1.0",
            "ql_time_gamma1.0",
            "ql_lp_time_gamma1.0",
            "ql_living0.01_gamma1.0",
            "ql_revisit0.05_gamma1.0",
            "ql_lp_greedy_gamma1.0",
            "ql_lp_decay_gamma1.0",
            "mc_gamma1.0",
            "mc_lp_gamma1.0",
        ),
    },
    "doom": {
        "paper": ("mc_gamma1.0", "mc_gamma0.9", "mc_lp_gamma1.0"),
        "gamma": ("mc_gamma0.9", "mc_gamma0.99", "mc_gamma1.0"),
        "study": ("mc_gamma1.0", "mc_gamma0.9", "mc_lp_gamma1.0", "mc_lp_cellrevisits_gamma1.0", "mc_time_gamma1.0"),
    },
    "grasp": {
        "paper": ("ppo_gamma0.7", "ppo_gamma1.0", "ppo_lp_eq11_gamma1.0"),
        "gamma": ("ppo_gamma0.7", "ppo_gamma0.9", "ppo_gamma0.99", "ppo_gamma1.0"),
        "study": (
            "ppo_gamma0.7",
            "ppo_gamma1.0",
            "ppo_lp_eq11_gamma1.0",
            "ppo_lp_maskedcritic_gamma1.0",
            "ppo_time_gamma1.0",
        ),
    },
}
# The cliff curves plot the exact greedy success, logged after every update, so its 10-episode Monte-Carlo check runs
# only every 10th update; the other envs keep their env_algo settings.
ENV_OVERRIDES: dict[str, tuple[str, ...]] = {"cliff": ("eval.every=10",)}


def resolve_rows(env: str, names: Iterable[str]) -> list[str]:
    """Row names from row and row-set names, in order, without repeats.

    Examples:
        >>> resolve_rows("doom", ["paper", "mc_lp_cellrevisits_gamma1.0", "mc_lp_gamma1.0"])
        ['mc_gamma1.0', 'mc_gamma0.9', 'mc_lp_gamma1.0', 'mc_lp_cellrevisits_gamma1.0']
    """
    if env not in ROWS:
        raise ValueError(UNKNOWN_ENV_ERR.format(env=env, choices=sorted(ROWS)))
    rows: list[str] = []
    for name in names:
        expanded = ROW_SETS[env].get(name, (name,))
        for row in expanded:
            if row not in ROWS[env]:
                raise ValueError(
                    UNKNOWN_ROW_ERR.format(row=row, env=env, rows=sorted(ROWS[env]), sets=sorted(ROW_SETS[env]))
                )
            if row not in rows:
                rows.append(row)
    return rows


def row_overrides(env: str, row: str, overrides: Iterable[str] = ()) -> list[str]:
    """The hydra overrides of one run of ``row`` (seed excluded): env, algo, gamma, the row's and the user's."""
    spec = ROWS[env][row]
    return [
        f"env={env}",
        f"algo={spec.algo}",
        f"gamma={spec.gamma}",
        "progress=false",
        *ENV_OVERRIDES.get(env, ()),
        *_recipe_overrides(spec),
        *overrides,
    ]


def row_config(config_dir: str | Path, env: str, row: str, seed: int, overrides: Iterable[str] = ()) -> dict[str, Any]:
    """The resolved config that a run of ``row`` at ``seed`` trains with (what ``train()`` saves as config.yaml)."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(Path(config_dir).resolve()), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[*row_overrides(env, row, overrides), f"seed={seed}"])
    return OmegaConf.to_container(cfg, resolve=True)


# -- The cliff study's rows on the seed-batched engine, per training budget ------------------------------------------


def _at(episodes: int, epsilon: float, rows: Iterable[Row]) -> list[Row]:
    return [dataclasses.replace(row, episodes=episodes, epsilon=epsilon) for row in rows]


QL_LP_ROWS = (
    Row("ql", loop_penalty=True),
    Row("ql", loop_penalty=True, greedy_loops=True),
    Row("ql", loop_penalty=True, epsilon_decay=True),
    Row("ql", loop_penalty=True, time_aware=True),
)


def study_rows(
    budgets: Sequence[int] = (1000, 10000),
    sweep_epsilons: Sequence[float] = (0.05, 0.1),
    best_baseline: Row = Row("ql", time_aware=True),
) -> list[Row]:
    """The rows of issue 12 item 3: at epsilon 0.3 every baseline and LP variant under each budget (both update rules
    for QL-LP, QL gamma 0.9 and MC/MC-LP), then the epsilon sweep for QL-LP, its variants and ``best_baseline``
    (default time-aware QL).

    Examples:
        >>> [row_name(row) for row in study_rows((1000,), ())][:2]
        ['ql_gamma1.0_eps0.3_ep1000', 'ql_gamma0.999_eps0.3_ep1000']
    """
    main = [Row("ql", gamma=g) for g in (1.0, 0.999, 0.99, 0.9, 0.6)]
    main += QL_LP_ROWS
    main += [
        Row("ql", time_aware=True),
        Row("mc"),
        Row("mc", loop_penalty=True),
        Row("ql", living_penalty=0.01),
        Row("ql", revisit_penalty=0.01),
    ]
    main += [
        Row("ql", loop_penalty=True, update="episode_mean"),
        Row("ql", gamma=0.9, update="episode_mean"),
        Row("mc", update="episode_mean"),
        Row("mc", loop_penalty=True, update="episode_mean"),
    ]
    rows = []
    for episodes in budgets:
        rows += _at(episodes, 0.3, main)
        for epsilon in sweep_epsilons:
            rows += _at(episodes, epsilon, (*QL_LP_ROWS, best_baseline))
    return rows


def demo_rows(episodes: int = 1000) -> list[Row]:
    """``make demo``'s rows: QL at gamma 0.6, 0.9 and 1, QL-LP, time-aware QL, MC and MC-LP (Algorithm 1's rule)."""
    rows = [Row("ql", gamma=g) for g in (0.6, 0.9, 1.0)]
    rows += [Row("ql", loop_penalty=True), Row("ql", time_aware=True), Row("mc"), Row("mc", loop_penalty=True)]
    return _at(episodes, 0.3, rows)


def search_rows(budgets: Sequence[int] = (1000, 10000)) -> list[Row]:
    """Rows beyond the issue's list, in search of a method at 0.99 on every seed: Monte-Carlo (the best baseline at
    1000 episodes) at the QL rate, time-aware, and with epsilon decaying to 0."""
    rows = [
        Row("mc", lr=0.1),
        Row("mc", loop_penalty=True, lr=0.1),
        Row("mc", time_aware=True),
        Row("mc", time_aware=True, lr=0.1),
        Row("mc", lr=0.1, epsilon_decay=True),
        Row("mc", loop_penalty=True, lr=0.1, epsilon_decay=True),
        Row("mc", time_aware=True, lr=0.1, epsilon_decay=True),
        Row("ql", time_aware=True, epsilon_decay=True),
    ]
    return [row for episodes in budgets for row in _at(episodes, 0.3, rows)]


#: The engine's row sets (``recipes/study_cliff.py --rows``): ``(budgets, sweep epsilons) -> rows``.
ENGINE_ROW_SETS: dict[str, Callable[[Sequence[int], Sequence[float]], list[Row]]] = {
    "study": study_rows,
    "search": lambda budgets, _epsilons: search_rows(budgets),
    "demo": lambda budgets, _epsilons: [r for b in budgets for r in demo_rows(b)],
}


def known_rows(env: str) -> set[str]:
    """Every row name of ``env`` that a producer of the study writes: the recipe path's :data:`ROWS` and, for the
    cliff, the engine's rows of every row set at the study's budgets (1000, 3000 and 10000 episodes).

    Examples:
        >>> "ql_lp_gamma1.0_eps0.3_ep1000" in known_rows("cliff"), "mc_gamma1.0" in known_rows("doom")
        (True, True)
    """
    if env not in ROWS:
        raise ValueError(UNKNOWN_ENV_ERR.format(env=env, choices=sorted(ROWS)))
    names = set(ROWS[env])
    if env == "cliff":
        names |= {row_name(r) for rows in ENGINE_ROW_SETS.values() for r in rows((1000, 3000, 10000), (0.05, 0.1))}
    return names
