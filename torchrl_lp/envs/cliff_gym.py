"""The slip cliff-walk as a single gymnasium env (numpy), registered as ``torchrl_lp/SlipCliff-v0``."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from torchrl_lp.envs._common import RENDER_MODE_ERR, STEP_BEFORE_RESET_ERR
from torchrl_lp.mdp.cliff_layout import (
    DEFAULT_LAYOUT,
    N_ACTIONS,
    CliffLayout,
    parse_layout,
    validate_max_steps,
    validate_p_slip,
)

__all__ = ["SlipCliffGymEnv"]


class SlipCliffGymEnv(gym.Env):
    """The slip cliff-walk of :class:`~torchrl_lp.envs.SlipCliffEnv` as a gymnasium env, same dynamics and move tables.

    Observation: a ``Dict`` so that ``torchrl.envs.GymEnv`` exposes every key of the project's env contract:

    - ``observation``: ``Discrete(n_cells)``, the row-major cell index (``GymEnv`` turns it into a one-hot unless
      built with ``categorical_action_encoding=True``, which keeps the int64 index for observation and action alike);
    - ``position``: int64 ``Box`` of shape ``(2,)``, ``(row, col)``, the privileged key for the loop mask;
    - ``success``: bool ``Box`` of shape ``(1,)``, True exactly on the step that enters ``G``;
    - ``risk_area``: bool ``Box`` of shape ``(1,)``, True while the agent stands on a ``~`` cell.

    Action: ``Discrete(4)`` (0 up, 1 right, 2 down, 3 left). Reward 1.0 on entering ``G``, else 0.0. ``terminated`` on
    ``C`` or ``G``; ``truncated`` after ``max_steps`` actions (the env counts them itself: no ``TimeLimit`` needed).

    Args:
        layout: the ASCII map or a parsed :class:`~torchrl_lp.mdp.cliff_layout.CliffLayout`.

    Keyword Args:
        p_slip: probability in [0, 1] that acting from a ``~`` cell executes "down". Defaults to 0.1.
        max_steps: actions per episode before truncation, >= 1. Defaults to 30.
        render_mode: ``None`` or ``"ansi"`` (the map as text with the agent drawn as ``A``).

    Examples:
        >>> import gymnasium as gym
        >>> import torchrl_lp.envs  # registers the ids
        >>> env = gym.make("torchrl_lp/SlipCliff-v0", p_slip=0.0)
        >>> obs, info = env.reset(seed=0)
        >>> obs["observation"], obs["position"].tolist()
        (18, [3, 0])
        >>> for _ in range(5):
        ...     obs, reward, terminated, truncated, info = env.step(1)
        >>> reward, terminated, bool(obs["success"][0])
        (1.0, True, True)
    """

    metadata = {"render_modes": ["ansi"]}
    ACTION_ERR = "SlipCliffGymEnv action must be an integer in {{0, 1, 2, 3}} (up, right, down, left); got {action!r}."

    def __init__(
        self,
        layout: str | Sequence[str] | CliffLayout = DEFAULT_LAYOUT,
        *,
        p_slip: float = 0.1,
        max_steps: int = 30,
        render_mode: str | None = None,
    ) -> None:
        if render_mode not in (None, "ansi"):
            raise ValueError(RENDER_MODE_ERR.format(env="SlipCliffGymEnv", modes="'ansi'", value=render_mode))
        self.layout = parse_layout(layout)
        self.p_slip = validate_p_slip(p_slip)
        self.max_steps = validate_max_steps(max_steps)
        self.render_mode = render_mode
        grid = self.layout
        self._next_cell = grid.next_cell.numpy()
        self._slip_cell = grid.slip_cell.numpy()
        self._slip_mask = grid.slip_mask.numpy()
        self._goal_mask = grid.goal_mask.numpy()
        self._terminal_mask = grid.terminal_mask.numpy()
        self._positions = grid.positions.numpy()

        def flag() -> gym.spaces.Box:
            return gym.spaces.Box(0, 1, shape=(1,), dtype=np.bool_)

        self.observation_space = gym.spaces.Dict(
            {
                "observation": gym.spaces.Discrete(grid.n_cells),
                "position": gym.spaces.Box(
                    low=0, high=np.array([grid.n_rows - 1, grid.n_cols - 1]), shape=(2,), dtype=np.int64
                ),
                "success": flag(),
                "risk_area": flag(),
            }
        )
        self.action_space = gym.spaces.Discrete(N_ACTIONS)
        self._cell: int | None = None
        self._step_count = 0

    def _observation(self, success: bool) -> dict[str, Any]:
        cell = self._cell
        return {
            "observation": cell,
            "position": self._positions[cell].copy(),
            "success": np.array([success]),
            "risk_area": np.array([self._slip_mask[cell]]),
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._cell = self.layout.start_cell
        self._step_count = 0
        return self._observation(False), {}

    def step(self, action):
        if self._cell is None:
            raise RuntimeError(STEP_BEFORE_RESET_ERR.format(env="SlipCliffGymEnv"))
        if not self.action_space.contains(action):
            raise ValueError(self.ACTION_ERR.format(action=action))
        cell = self._cell
        # The slip draw happens only on slip cells, so the random stream is consumed as the dynamics require.
        if self._slip_mask[cell] and self.np_random.random() < self.p_slip:
            self._cell = int(self._slip_cell[cell])
        else:
            self._cell = int(self._next_cell[cell, int(action)])
        self._step_count += 1
        success = bool(self._goal_mask[self._cell])
        terminated = bool(self._terminal_mask[self._cell])
        truncated = self._step_count >= self.max_steps and not terminated
        return self._observation(success), float(success), terminated, truncated, {}

    def render(self) -> str | None:
        if self.render_mode != "ansi":
            return None
        rows = [list(row) for row in self.layout.rows]
        if self._cell is not None:
            row, col = self._positions[self._cell]
            rows[row][col] = "A"
        return "\n".join("".join(row) for row in rows)
