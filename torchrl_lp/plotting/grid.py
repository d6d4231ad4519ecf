"""Figures of the slip cliff-walk: a state-value heatmap with greedy arrows (the paper's Fig. 2, 5d, 9) and a trajectory
overlay. Drawn with matplotlib's object API on the Agg canvas (no pyplot state, no display needed) and saved to a file.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from torchrl_lp.analysis.oracle import LayoutLike, _check_q_table, greedy_policy
from torchrl_lp.mdp.cliff_layout import CliffLayout, parse_layout

__all__ = ["plot_trajectories", "plot_value_heatmap"]

# (d_col, d_row) arrow directions per action in image coordinates (row grows downwards).
_ARROWS = ((0.0, -1.0), (1.0, 0.0), (0.0, 1.0), (-1.0, 0.0))
# Where each action's value is written inside a cell for show_q_values (up, right, down, left).
_Q_OFFSETS = ((0.0, -0.3), (0.28, 0.0), (0.0, 0.3), (-0.28, 0.0))
_CELL_STYLE = {"C": ("#303030", "C"), "G": ("#2e8b57", "G"), "#": ("#9e9e9e", "")}
TRAJECTORY_ERR = (
    "trajectory {index} must be a 1-D int tensor of cell indices in [0, {n_cells}), got dtype {dtype} and shape "
    "{shape}."
)


def _new_axes(grid: CliffLayout, title: str | None):
    figure = Figure(figsize=(1.1 * grid.n_cols + 1.5, 1.1 * grid.n_rows + 0.6))
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    axes.set_xlim(-0.5, grid.n_cols - 0.5)
    axes.set_ylim(grid.n_rows - 0.5, -0.5)
    axes.set_aspect("equal")
    axes.set_xticks(range(grid.n_cols))
    axes.set_yticks(range(grid.n_rows))
    if title:
        axes.set_title(title)
    return figure, axes


def _draw_cells(axes, grid: CliffLayout) -> None:
    """Cliff, goal and wall cells filled; slip cells hatched; the start outlined."""
    for row, line in enumerate(grid.rows):
        for col, char in enumerate(line):
            corner = (col - 0.5, row - 0.5)
            if char in _CELL_STYLE:
                color, label = _CELL_STYLE[char]
                axes.add_patch(Rectangle(corner, 1, 1, facecolor=color, edgecolor="white", zorder=2))
                axes.text(col, row, label, ha="center", va="center", color="white", fontsize=12, zorder=3)
            elif char == "~":
                axes.add_patch(Rectangle(corner, 1, 1, fill=False, hatch="///", edgecolor="#5b7bb5", lw=0, zorder=2))
            elif char == "S":
                axes.add_patch(Rectangle(corner, 1, 1, fill=False, edgecolor="black", lw=2.5, zorder=3))


def _save(figure: Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=100, bbox_inches="tight")
    return path


def plot_value_heatmap(
    layout: LayoutLike,
    q_values: torch.Tensor,
    path: str | Path,
    *,
    show_q_values: bool = False,
    title: str | None = None,
) -> Path:
    """Draws ``V(s) = max_a Q(s, a)`` as a heatmap with the greedy action as an arrow in every non-terminal cell.

    Args:
        layout: the ASCII map or a parsed :class:`~torchrl_lp.mdp.cliff_layout.CliffLayout`.
        q_values: ``[n_cells, 4]`` action values (a learned Q-table, or ``DiscountedSolution.q_values``).
        path: the image file to write (format from its suffix, e.g. ``.png``); parent folders are created.

    Keyword Args:
        show_q_values: also write all four action values in each cell, at the side of their direction (Fig. 9).
        title: an optional title.

    Returns:
        The path written.

    Examples:
        >>> import tempfile
        >>> from torchrl_lp.analysis import discounted_optimal_policy
        >>> from torchrl_lp.plotting.grid import plot_value_heatmap
        >>> from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT
        >>> q = discounted_optimal_policy(DEFAULT_LAYOUT, p_slip=0.1, gamma=0.9).q_values
        >>> out = plot_value_heatmap(DEFAULT_LAYOUT, q, tempfile.mkdtemp() + "/values.png", show_q_values=True)
        >>> out.stat().st_size > 0
        True
    """
    grid = parse_layout(layout)
    _check_q_table(q_values, grid.n_cells)
    q_values = q_values.detach().to(torch.float64).cpu()
    acting = ~(grid.terminal_mask | grid.wall_mask)
    values = torch.where(acting, q_values.max(dim=-1).values, torch.nan).reshape(grid.n_rows, grid.n_cols)
    figure, axes = _new_axes(grid, title)
    image = axes.imshow(values.numpy(), cmap="viridis", zorder=1)
    figure.colorbar(image, ax=axes, fraction=0.046, pad=0.04, label="V(s) = max_a Q(s, a)")
    _draw_cells(axes, grid)
    actions = greedy_policy(q_values)
    for cell in acting.nonzero().flatten().tolist():
        row, col = grid.positions[cell].tolist()
        d_col, d_row = _ARROWS[actions[cell]]
        axes.annotate(
            "",
            xy=(col + 0.32 * d_col, row + 0.32 * d_row),
            xytext=(col - 0.12 * d_col, row - 0.12 * d_row),
            arrowprops={"arrowstyle": "->", "color": "white", "lw": 1.8},
            zorder=4,
        )
        if show_q_values:
            for action, (dx, dy) in enumerate(_Q_OFFSETS):
                axes.text(
                    col + dx,
                    row + dy,
                    f"{q_values[cell, action]:.2f}",
                    ha="center",
                    va="center",
                    fontsize=6,
                    color="white",
                    zorder=5,
                )
        else:
            axes.text(
                col,
                row + 0.36,
                f"{values[row, col]:.3f}",
                ha="center",
                va="center",
                fontsize=7,
                color="white",
                zorder=5,
            )
    return _save(figure, path)


def plot_trajectories(
    layout: LayoutLike,
    trajectories: Sequence[torch.Tensor],
    path: str | Path,
    *,
    title: str | None = None,
    jitter: float = 0.12,
    seed: int = 0,
) -> Path:
    """Overlays episodes on the map, each a line through the cell centres with a small per-episode offset.

    Args:
        layout: the ASCII map or a parsed :class:`~torchrl_lp.mdp.cliff_layout.CliffLayout`.
        trajectories: a sequence of 1-D int tensors of cell indices, one per episode, e.g. the start cell followed by
            ``td["next", "observation"]`` of a rollout until its first ``done``.
        path: the image file to write; parent folders are created.

    Keyword Args:
        title: an optional title.
        jitter: the largest offset (in cells) that separates overlapping episodes.
        seed: seed of the offsets, so the figure is reproducible.

    Returns:
        The path written.

    Examples:
        >>> import tempfile, torch
        >>> from torchrl_lp.plotting.grid import plot_trajectories
        >>> from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT
        >>> short_path = torch.tensor([18, 19, 20, 21, 22, 23])
        >>> plot_trajectories(DEFAULT_LAYOUT, [short_path], tempfile.mkdtemp() + "/paths.png").suffix
        '.png'
    """
    grid = parse_layout(layout)
    for index, cells in enumerate(trajectories):
        if (
            not isinstance(cells, torch.Tensor)
            or cells.ndim != 1
            or cells.is_floating_point()
            or ((cells < 0) | (cells >= grid.n_cells)).any()
        ):
            shape = tuple(cells.shape) if isinstance(cells, torch.Tensor) else type(cells).__name__
            raise ValueError(
                TRAJECTORY_ERR.format(
                    index=index, n_cells=grid.n_cells, dtype=getattr(cells, "dtype", None), shape=shape
                )
            )
    figure, axes = _new_axes(grid, title)
    _draw_cells(axes, grid)
    axes.grid(True, color="#dddddd", zorder=0)
    generator = torch.Generator().manual_seed(seed)
    colors = [f"C{i % 10}" for i in range(len(trajectories))]
    for cells, color in zip(trajectories, colors):
        offset = (torch.rand(2, generator=generator, dtype=torch.float64) * 2 - 1) * jitter
        points = grid.positions[cells.long().cpu()].to(torch.float64) + offset
        rows, cols = points[:, 0].numpy(), points[:, 1].numpy()
        axes.plot(cols, rows, color=color, lw=1.5, alpha=0.8, zorder=4)
        axes.plot(cols[-1:], rows[-1:], marker="o", color=color, zorder=5)
    return _save(figure, path)
