"""The study's figures: every row's learning curves over seeds (:func:`plot_row_bands`, for ``docs/results.md``), and
why the cliff study comes out as it does, in exact numbers and pictures (:func:`write_study_figures`).

The hypothesis under test (shared/notes/study.md): LP's target estimates the probability of a *loop-free* success
under the *exploring* policy, which charges a longer route for every exploratory detour on it.
:func:`loop_free_success` computes that probability exactly on a :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`
(a forward pass over (state, set of visited states), merging equal pairs), :func:`route_analysis` does so for the
cliff's two routes (the short risky one, optimal at gamma 0.6, and the long safe one, optimal at gamma 0.99) under
epsilon-greedy exploration around each, and the plots put the learned LP values next to it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from torchrl_lp.analysis import discounted_optimal_policy, epsilon_greedy_policy, evaluate_policy
from torchrl_lp.evaluation import bootstrap_band
from torchrl_lp.mdp.cliff_layout import N_ACTIONS, parse_layout
from torchrl_lp.plotting.curves import history_points
from torchrl_lp.plotting.grid import plot_value_heatmap
from torchrl_lp.study.cliff import summarise
from torchrl_lp.study.published import load_row
from torchrl_lp.study.rows import Row, row_name
from torchrl_lp.tabular.engine import tables_by_step

__all__ = [
    "ROUTES",
    "loop_free_success",
    "plot_loop_rates",
    "plot_route_values",
    "plot_row_bands",
    "route_analysis",
    "time_slice_at_distance",
    "write_q_heatmaps",
    "write_study_figures",
]

#: The cliff's two routes, each as the greedy policy that is optimal for the discounted binary return at this gamma.
ROUTES = {"short, risky": 0.6, "long, safe": 0.99}
BITMASK_ERR = "loop_free_success tracks visited states in an int64 bitmask: at most 62 states, got {n_states}."
TOO_MANY_STATES_ERR = (
    "loop_free_success: more than {limit} (state, visited set) pairs at step {step}; the model is too large for it."
)


def loop_free_success(mdp, action_probs: torch.Tensor, *, limit: int = 5_000_000) -> float:
    """The exact probability that the stationary policy ``action_probs [S, A]`` enters a goal within the step limit
    without ever entering a state it has already visited (the paper's Eq. 6 objective, ``p(tau_-1^no-loop in S_g)``).

    A forward pass over the pairs (current state, visited states as a bitmask of ``S <= 62`` states), summing the
    probability of equal pairs; a transition into a visited state ends the path (it is not loop-free).

    Examples:
        >>> import torch
        >>> from torchrl_lp.mdp.finite_mdp import FiniteMDP
        >>> mdp = FiniteMDP.from_cliff("S.G", p_slip=0.0, max_steps=10)
        >>> right_or_left = torch.tensor([[0.0, 0.5, 0.0, 0.5]] * 3, dtype=torch.float64)
        >>> loop_free_success(mdp, right_or_left)  # right, right; any left revisits a state (or stays in place)
        0.25
    """
    n_states = mdp.next_states.shape[0]
    if n_states > 62:
        raise ValueError(BITMASK_ERR.format(n_states=n_states))
    state = mdp.start.nonzero().squeeze(-1)
    visited = torch.ones_like(state) << state
    prob = mdp.start[state].clone()
    terminal = mdp.goal | mdp.failure
    success = torch.zeros((), dtype=torch.float64)
    for step in range(mdp.max_steps):
        if state.numel() == 0:
            break
        if state.numel() > limit:
            raise ValueError(TOO_MANY_STATES_ERR.format(limit=limit, step=step))
        mass = prob.view(-1, 1, 1) * action_probs[state].unsqueeze(-1) * mdp.probs[state]  # [F, A, K]
        following = mdp.next_states[state]
        seen = visited.view(-1, 1, 1).expand_as(following)
        fresh = (((seen >> following) & 1) == 0) & (mass > 0)
        success = success + mass[fresh & mdp.goal[following]].sum()
        going_on = fresh & ~terminal[following]
        keys = (seen | (torch.ones_like(following) << following))[going_on] * n_states + following[going_on]
        keys, inverse = torch.unique(keys, return_inverse=True)
        prob = torch.zeros(keys.numel(), dtype=torch.float64).scatter_add_(0, inverse, mass[going_on])
        state, visited = keys % n_states, keys // n_states
    return float(success)


def route_analysis(layout, mdp, epsilons: Sequence[float], *, p_slip: float) -> dict[str, dict[str, Any]]:
    """Per route of :data:`ROUTES`: its first action from the start, its exact greedy success, and for each epsilon
    the exact success of epsilon-greedy exploration around it and the exact loop-free success of that exploration."""
    start = parse_layout(layout).start_cell
    out = {}
    for name, gamma in ROUTES.items():
        policy = discounted_optimal_policy(layout, p_slip=p_slip, gamma=gamma).policy
        one_hot = torch.nn.functional.one_hot(policy, N_ACTIONS).to(torch.float64)
        exploring = {eps: epsilon_greedy_policy(one_hot, epsilon=float(eps)) for eps in epsilons}
        out[name] = {
            "gamma": gamma,
            "first_action": int(policy[start]),
            "greedy_success": evaluate_policy(layout, policy, p_slip=p_slip, max_steps=mdp.max_steps).success_rate,
            "exploring_success": {
                eps: evaluate_policy(layout, p, p_slip=p_slip, max_steps=mdp.max_steps).success_rate
                for eps, p in exploring.items()
            },
            "loop_free_success": {eps: loop_free_success(mdp, p) for eps, p in exploring.items()},
        }
    return out


def _figure(width: float, height: float, columns: int = 1):
    figure = Figure(figsize=(width, height))
    FigureCanvasAgg(figure)
    return figure, [figure.add_subplot(1, columns, i + 1) for i in range(columns)]


def _save(figure: Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    return path


def plot_route_values(
    analysis: dict[str, dict[str, Any]], learned: dict[float, dict[str, tuple[float, float]]], path: str | Path
) -> Path:
    """The two routes' exact loop-free success under exploration (lines) against epsilon, their exact greedy success
    (dashed), and the learned QL-LP values of their first actions from the start (markers: mean and min-max over seeds).

    Args:
        analysis: :func:`route_analysis`'s output.
        learned: ``epsilon -> route name -> (mean, low, high)`` of the learned ``Q(S, first action of the route)``.
    """
    figure, (axes,) = _figure(6.4, 4.0)
    for (name, route), color, shift in zip(analysis.items(), ("tab:red", "tab:green"), (-0.004, 0.004)):
        eps = sorted(route["loop_free_success"])
        axes.plot(
            eps,
            [route["loop_free_success"][e] for e in eps],
            color=color,
            label=f"{name}: loop-free success, exploring (exact)",
        )
        axes.plot(
            eps,
            [route["exploring_success"][e] for e in eps],
            color=color,
            ls=":",
            lw=1,
            label=f"{name}: success, exploring (exact)",
        )
        axes.axhline(
            route["greedy_success"],
            color=color,
            ls="--",
            lw=0.8,
            label=f"{name}: greedy success {route['greedy_success']:.3f}",
        )
        points = [(e, *values[name]) for e, values in sorted(learned.items()) if name in values]
        if points:
            x, mean, low, high = zip(*points)
            axes.errorbar(
                [e + shift for e in x],
                mean,
                yerr=[[m - lo for m, lo in zip(mean, low)], [hi - m for m, hi in zip(mean, high)]],
                fmt="o",
                color=color,
                capsize=3,
                label=f"{name}: learned QL-LP Q(S, first action)",
            )
    axes.set(
        xlabel="epsilon (exploration)",
        ylabel="probability / value",
        ylim=(0, 1.05),
        title="LP's target vs the routes' loop-free success under exploration",
    )
    axes.legend(fontsize=6.5, loc="lower left")
    return _save(figure, path)


def plot_loop_rates(series: dict[str, list[tuple[float, float, float]]], path: str | Path) -> Path:
    """Training loop rate and exact greedy success against epsilon, one line per row family.

    Args:
        series: ``label -> [(epsilon, mean loop rate, mean exact greedy success), ...]``.
    """
    figure, (loops, success) = _figure(9.0, 3.6, columns=2)
    for label, points in series.items():
        points = sorted(points)
        x = [p[0] for p in points]
        loops.plot(x, [p[1] for p in points], marker="o", label=label)
        success.plot(x, [p[2] for p in points], marker="o", label=label)
    loops.set(xlabel="epsilon", ylabel="fraction of training steps inside a loop", title="loop rate", ylim=(0, None))
    success.set(
        xlabel="epsilon", ylabel="mean exact greedy success", title="success of the learned policy", ylim=(0, 1.02)
    )
    success.legend(fontsize=7)
    return _save(figure, path)


def time_slice_at_distance(mdp, q_time: torch.Tensor) -> torch.Tensor:
    """A ``[S, A]`` view of a time-aware table ``[T, S, A]``: each state's row at the step it is first reachable from
    the start (its shortest distance), the time a direct route reaches it."""
    n_states = q_time.shape[1]
    distance = torch.full((n_states,), q_time.shape[0] - 1, dtype=torch.int64)
    reached = mdp.start > 0
    distance[reached] = 0
    possible = (mdp.probs > 0) & mdp.action_mask.unsqueeze(-1)
    for step in range(1, q_time.shape[0]):
        frontier = reached & ~(mdp.goal | mdp.failure)
        targets = torch.zeros(n_states, dtype=torch.bool)
        targets[mdp.next_states[frontier.view(-1, 1, 1) & possible]] = True
        new = targets & ~reached
        distance[new] = step
        reached = reached | new
    return q_time[distance, torch.arange(n_states)]


def write_q_heatmaps(layout, tables: dict[str, torch.Tensor], out_dir: str | Path, *, mdp=None) -> list[Path]:
    """One heatmap per learned table (``[S, A]``, or time-aware ``[T, S, A]`` shown at each state's shortest
    distance), with all four action values written in each cell, as ``<out_dir>/cliff_q_<name>.png``."""
    paths = []
    for name, table in tables.items():
        title = name
        if table.ndim == 3:
            table = time_slice_at_distance(mdp, table)
            title += " (at t = shortest distance from S)"
        paths.append(
            plot_value_heatmap(
                layout, table.to(torch.float64), Path(out_dir) / f"cliff_q_{name}.png", show_q_values=True, title=title
            )
        )
    return paths


def _learned_first_action_values(runs: list[dict[str, Any]], start: int, action: int) -> tuple[float, float, float]:
    values = [r["q_table"][start][action] for r in runs]
    return sum(values) / len(values), min(values), max(values)


def write_study_figures(
    runs_dir: str | Path,
    out_dir: str | Path,
    *,
    mdp,
    layout,
    p_slip: float,
    episodes: int,
    route_epsilons: Sequence[float] = (0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5),
) -> tuple[list[Path], str]:
    """The study's pictures for one training budget, from the per-seed files under ``runs_dir``, and a markdown table of
    the hypothesis test. Writes ``cliff_q_<row>.png`` (QL-LP and time-aware QL, seed 0, from their published
    tables), ``cliff_loop_rate_vs_epsilon_ep<episodes>.png`` (when the study has
    several epsilons) and ``cliff_route_values_ep<episodes>.png`` into ``out_dir``."""
    runs_dir, out_dir = Path(runs_dir), Path(out_dir)
    rows = {p.name: p for p in runs_dir.iterdir() if p.is_dir() and p.name.endswith(f"_ep{episodes}")}

    def row(variant: Row, epsilon: float) -> str:
        return row_name(dataclasses.replace(variant, epsilon=epsilon, episodes=episodes))

    ql_lp, time_aware_ql = Row("ql", loop_penalty=True), Row("ql", time_aware=True)
    paths = []
    tables = {}
    if row(ql_lp, 0.3) in rows:
        tables[row(ql_lp, 0.3)] = torch.tensor(load_row(rows[row(ql_lp, 0.3)])[0]["q_table"])
    if row(time_aware_ql, 0.3) in rows:
        first = load_row(rows[row(time_aware_ql, 0.3)])[0]
        tables[row(time_aware_ql, 0.3)] = tables_by_step(mdp, torch.tensor([first["q_table"]], dtype=torch.float64))[0]
    paths += write_q_heatmaps(layout, tables, out_dir, mdp=mdp)

    families = {
        "QL-LP": ql_lp,
        "QL-LP greedy loops": Row("ql", loop_penalty=True, greedy_loops=True),
        "QL-LP epsilon decay": Row("ql", loop_penalty=True, epsilon_decay=True),
        "time-aware QL-LP": Row("ql", loop_penalty=True, time_aware=True),
        "time-aware QL": time_aware_ql,
    }
    epsilons = sorted({float(name.split("_eps")[1].split("_")[0]) for name in rows})
    series = {}
    for label, variant in families.items():
        summary = {
            s["row"]: s for s in summarise(runs_dir, [row(variant, e) for e in epsilons if row(variant, e) in rows])
        }
        series[label] = [
            (e, summary[name]["loop_rate"], summary[name]["exact_mean"])
            for e in epsilons
            if (name := row(variant, e)) in summary
        ]
    if any(len(points) > 1 for points in series.values()):
        paths.append(plot_loop_rates(series, out_dir / f"cliff_loop_rate_vs_epsilon_ep{episodes}.png"))

    analysis = route_analysis(layout, mdp, sorted({*route_epsilons, *epsilons}), p_slip=p_slip)
    start = int(mdp.start.argmax())
    learned, table = (
        {},
        [
            "| epsilon | route | loop-free success, exploring (exact) | success, exploring (exact) | learned QL-LP "
            "Q(S, first action), mean [min, max] | seeds whose greedy policy takes it |",
            "| --- | --- | --- | --- | --- | --- |",
        ],
    )
    for epsilon in epsilons:
        if row(ql_lp, epsilon) not in rows:
            continue
        runs = load_row(rows[row(ql_lp, epsilon)])
        learned[epsilon] = {}
        for name, route in analysis.items():
            mean, low, high = _learned_first_action_values(runs, start, route["first_action"])
            learned[epsilon][name] = (mean, low, high)
            takes = sum(r["greedy_policy"][start] == route["first_action"] for r in runs)
            table.append(
                f"| {epsilon:g} | {name} | {route['loop_free_success'][epsilon]:.3f} | "
                f"{route['exploring_success'][epsilon]:.3f} | {mean:.3f} [{low:.3f}, {high:.3f}] | "
                f"{takes} of {len(runs)} |"
            )
    paths.append(plot_route_values(analysis, learned, out_dir / f"cliff_route_values_ep{episodes}.png"))
    return paths, "\n".join(table)


def plot_row_bands(runs: list[dict[str, Any]], env: str, rows: list[dict[str, Any]], path: str | Path) -> Path:
    """One panel per row: each seed's learning curve (thin), their mean (thick) and its 95 % bootstrap band across
    seeds (grey; :func:`~torchrl_lp.evaluation.bootstrap_band`; the min-max band for one seed), against training
    episodes. The exact greedy success where logged (the cliff), else the periodic greedy evaluation; the dashed
    line is the exact optimum where known."""
    columns = min(4, len(rows))
    height = math.ceil(len(rows) / columns)
    figure = Figure(figsize=(3.4 * columns, 2.5 * height))
    FigureCanvasAgg(figure)
    panels = figure.subplots(height, columns, sharey=True, squeeze=False)
    for axes in panels.flat[len(rows) :]:
        axes.set_visible(False)
    for axes, row in zip(panels.flat, rows):
        seeds = [r for r in runs if r["env"] == env and r["row"] == row["row"] and r.get("history")]
        key = "exact_success" if seeds and any("exact_success" in h for h in seeds[0]["history"]) else "eval_success"
        curves = [c for c in (history_points(r["history"], key) for r in seeds) if c]
        if curves:
            length = min(len(c) for c in curves)
            episodes = np.array([e for e, _ in curves[0][:length]])
            values = np.array([[v for _, v in c[:length]] for c in curves])
            for curve in values:
                axes.plot(episodes, curve, lw=0.6, alpha=0.5)
            if len(values) > 1:
                low, high = bootstrap_band(values)
            else:
                low, high = values.min(0), values.max(0)
            axes.fill_between(episodes, low, high, color="grey", alpha=0.25, lw=0)
            axes.plot(episodes, values.mean(0), color="k", lw=1.6)
        if row["optimum"] is not None:
            axes.axhline(row["optimum"], color="k", ls="--", lw=0.8)
        axes.set_title(f"{row['row']} ({row['seeds']} seed{'s' if row['seeds'] != 1 else ''})", fontsize=7)
        axes.set_ylim(-0.02, 1.05)
        axes.set_xlabel("training episodes", fontsize=8)
        axes.set_ylabel("exact greedy success" if key == "exact_success" else "greedy eval success", fontsize=8)
    figure.suptitle(f"{env}: per seed (thin), mean (thick), 95 % bootstrap interval across seeds (grey)")
    figure.tight_layout()
    figure.savefig(path, dpi=60)
    return Path(path)
