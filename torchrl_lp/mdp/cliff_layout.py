"""The slip cliff-walk's layout and exact transition model: the pure functional core shared by the envs and the oracle.

A layout is an ASCII map, one string per row, top row first:

- ``S`` start (exactly one), ``G`` goal (at least one), ``C`` cliff, ``~`` slip cell, ``.`` free cell, ``#`` wall.

Dynamics (defined once here, in :func:`parse_layout`'s move tables and :func:`transition_probabilities`):

- actions ``0`` up, ``1`` right, ``2`` down, ``3`` left; moving off the grid or into ``#`` leaves the agent in place;
- acting from a ``~`` cell, with probability ``p_slip`` the executed move is "down" instead of the chosen one;
- entering ``C`` ends the episode as a failure, entering ``G`` as a success (reward 1, the only non-zero reward).

Cells are numbered row-major over the whole grid (``cell = row * n_cols + col``), walls and terminal cells included, so
a tabular model indexes ``[n_cells, 4]``. Terminal and wall cells are absorbing in the move tables, which makes the
transition matrix of any policy a proper Markov chain.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

__all__ = [
    "ACTION_NAMES",
    "DEFAULT_LAYOUT",
    "DOWN",
    "LEFT",
    "N_ACTIONS",
    "RIGHT",
    "UP",
    "CliffLayout",
    "parse_layout",
    "transition_probabilities",
    "validate_max_steps",
    "validate_p_slip",
]

DEFAULT_LAYOUT = """\
......
......
.~~~~.
S~~~~G
CCCCCC
"""

UP, RIGHT, DOWN, LEFT = 0, 1, 2, 3
N_ACTIONS = 4
ACTION_NAMES = ("up", "right", "down", "left")
# (d_row, d_col) per action, in action order.
_ACTION_DELTAS = ((-1, 0), (0, 1), (1, 0), (0, -1))
_CELL_CHARS = frozenset("SGC~.#")

TYPE_ERR = "layout must be a multi-line string, a sequence of row strings or a CliffLayout, got {type_name}."
EMPTY_ERR = "layout has no rows."
RAGGED_ERR = (
    "layout rows must all have the same length: row 0 has {n_cols} characters, row {row} has {length} ({text!r})."
)
CHAR_ERR = "layout has unknown character {char!r} at (row {row}, col {col}); allowed: 'S' 'G' 'C' '~' '.' '#'."
START_ERR = "layout must have exactly one start 'S', found {count}."
GOAL_ERR = "layout must have at least one goal 'G', found none."
P_SLIP_ERR = "p_slip must be a number in [0, 1], got {p_slip!r}."
MAX_STEPS_ERR = "max_steps must be an integer >= 1, got {max_steps!r}."


@dataclass(frozen=True, eq=False)
class CliffLayout:
    """A parsed, validated layout with its move tables (build it with :func:`parse_layout`).

    Attributes:
        rows: the ASCII rows, top first.
        n_rows, n_cols: grid size; ``n_cells = n_rows * n_cols``.
        start_cell: the row-major index of ``S``.
        goal_mask, cliff_mask, slip_mask, wall_mask: bool ``[n_cells]`` cell-type masks.
        positions: int64 ``[n_cells, 2]``, the ``(row, col)`` of each cell.
        next_cell: int64 ``[n_cells, 4]``, the cell reached by executing each action (no slip); terminal and wall
            cells map to themselves.
        slip_cell: int64 ``[n_cells]``, the cell reached when a slip turns the move into "down".
    """

    rows: tuple[str, ...]
    n_rows: int
    n_cols: int
    start_cell: int
    goal_mask: torch.Tensor
    cliff_mask: torch.Tensor
    slip_mask: torch.Tensor
    wall_mask: torch.Tensor
    positions: torch.Tensor
    next_cell: torch.Tensor
    slip_cell: torch.Tensor

    @property
    def n_cells(self) -> int:
        return self.n_rows * self.n_cols

    @property
    def terminal_mask(self) -> torch.Tensor:
        """Cells that end the episode on entry (goal or cliff)."""
        return self.goal_mask | self.cliff_mask

    @property
    def free_mask(self) -> torch.Tensor:
        """Deterministic, non-terminal cells (``.`` and ``S``): where the gamma = 1 plateau forms."""
        return ~(self.goal_mask | self.cliff_mask | self.slip_mask | self.wall_mask)

    def cell_index(self, row: int, col: int) -> int:
        """The row-major cell index of ``(row, col)``."""
        return row * self.n_cols + col

    def __str__(self) -> str:
        return "\n".join(self.rows)


def _split_rows(layout: str | Sequence[str]) -> tuple[str, ...]:
    if isinstance(layout, str):
        return tuple(line.strip() for line in layout.strip().split("\n"))
    if isinstance(layout, Sequence) and all(isinstance(row, str) for row in layout):
        return tuple(layout)
    raise TypeError(TYPE_ERR.format(type_name=type(layout).__name__))


def parse_layout(layout: str | Sequence[str] | CliffLayout) -> CliffLayout:
    """Parses and validates an ASCII layout and builds its move tables.

    Args:
        layout: a multi-line string (surrounding blank lines and indentation are ignored), a sequence of row strings, or
            an already parsed :class:`CliffLayout` (returned as is).

    Raises:
        ValueError: no rows, ragged rows, an unknown character, not exactly one ``S``, or no ``G``.

    Examples:
        >>> from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT, RIGHT, parse_layout
        >>> grid = parse_layout(DEFAULT_LAYOUT)
        >>> grid.n_rows, grid.n_cols, grid.start_cell
        (5, 6, 18)
        >>> grid.next_cell[grid.start_cell, RIGHT].item(), grid.slip_mask[19].item()
        (19, True)
    """
    if isinstance(layout, CliffLayout):
        return layout
    rows = _split_rows(layout)
    if not rows or not rows[0]:
        raise ValueError(EMPTY_ERR)
    n_cols = len(rows[0])
    for r, row in enumerate(rows):
        if len(row) != n_cols:
            raise ValueError(RAGGED_ERR.format(n_cols=n_cols, row=r, length=len(row), text=row))
        for c, char in enumerate(row):
            if char not in _CELL_CHARS:
                raise ValueError(CHAR_ERR.format(char=char, row=r, col=c))
    chars = [char for row in rows for char in row]
    n_starts = chars.count("S")
    if n_starts != 1:
        raise ValueError(START_ERR.format(count=n_starts))
    if "G" not in chars:
        raise ValueError(GOAL_ERR)

    n_rows = len(rows)

    def mask(char: str) -> torch.Tensor:
        return torch.tensor([ch == char for ch in chars], dtype=torch.bool)

    wall_mask = mask("#")
    terminal_or_wall = mask("G") | mask("C") | wall_mask
    rr, cc = torch.meshgrid(torch.arange(n_rows), torch.arange(n_cols), indexing="ij")
    rr, cc = rr.reshape(-1), cc.reshape(-1)
    cells = torch.arange(n_rows * n_cols)
    next_cell = torch.empty(n_rows * n_cols, N_ACTIONS, dtype=torch.long)
    for action, (d_row, d_col) in enumerate(_ACTION_DELTAS):
        row, col = rr + d_row, cc + d_col
        inside = (row >= 0) & (row < n_rows) & (col >= 0) & (col < n_cols)
        target = torch.where(inside, row.clamp(0, n_rows - 1) * n_cols + col.clamp(0, n_cols - 1), cells)
        blocked = wall_mask[target] | terminal_or_wall
        next_cell[:, action] = torch.where(blocked, cells, target)
    return CliffLayout(
        rows=rows,
        n_rows=n_rows,
        n_cols=n_cols,
        start_cell=chars.index("S"),
        goal_mask=mask("G"),
        cliff_mask=mask("C"),
        slip_mask=mask("~"),
        wall_mask=wall_mask,
        positions=torch.stack([rr, cc], dim=-1),
        next_cell=next_cell,
        slip_cell=next_cell[:, DOWN].clone(),
    )


def validate_p_slip(p_slip: float) -> float:
    """Returns ``p_slip`` as a float, raising ``ValueError`` unless it is a number in [0, 1]."""
    if isinstance(p_slip, bool) or not isinstance(p_slip, (int, float)) or not 0.0 <= p_slip <= 1.0:
        raise ValueError(P_SLIP_ERR.format(p_slip=p_slip))
    return float(p_slip)


def validate_max_steps(max_steps: int) -> int:
    """Returns ``max_steps``, raising ``ValueError`` unless it is an integer >= 1."""
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
        raise ValueError(MAX_STEPS_ERR.format(max_steps=max_steps))
    return max_steps


def transition_probabilities(
    layout: str | Sequence[str] | CliffLayout, *, p_slip: float, dtype: torch.dtype = torch.float64
) -> torch.Tensor:
    """The exact transition model ``P[s, a, s']`` of the slip cliff-walk.

    Args:
        layout: the ASCII layout or a parsed :class:`CliffLayout`.
        p_slip: probability that acting from a ``~`` cell executes "down" instead of the chosen action.
        dtype: floating dtype of the result (float64 keeps the oracle exact to rounding).

    Returns:
        A ``[n_cells, 4, n_cells]`` tensor whose rows sum to 1; terminal and wall cells are absorbing.

    Examples:
        >>> from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT, RIGHT, transition_probabilities
        >>> P = transition_probabilities(DEFAULT_LAYOUT, p_slip=0.1)
        >>> P.shape, P[19, RIGHT, 20].item(), P[19, RIGHT, 25].item()  # from the first slip cell: on, or into C
        (torch.Size([30, 4, 30]), 0.9, 0.1)
    """
    grid = parse_layout(layout)
    p_slip = validate_p_slip(p_slip)
    slip_prob = grid.slip_mask.to(dtype) * p_slip
    probs = torch.zeros(grid.n_cells, N_ACTIONS, grid.n_cells, dtype=dtype)
    keep_prob = (1.0 - slip_prob).view(-1, 1, 1).expand(-1, N_ACTIONS, 1)
    probs.scatter_add_(2, grid.next_cell.unsqueeze(-1), keep_prob)
    slip_target = grid.slip_cell.view(-1, 1, 1).expand(-1, N_ACTIONS, 1)
    probs.scatter_add_(2, slip_target, slip_prob.view(-1, 1, 1).expand(-1, N_ACTIONS, 1))
    return probs
