"""The slip cliff-walk as a native batched TorchRL env (the paper's grid-world, Fig. 1)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite
from torchrl.envs import EnvBase

from torchrl_lp.envs._common import RENDER_MODE_ERR
from torchrl_lp.mdp.cliff_layout import (
    DEFAULT_LAYOUT,
    N_ACTIONS,
    CliffLayout,
    parse_layout,
    validate_max_steps,
    validate_p_slip,
)

__all__ = ["DEFAULT_LAYOUT", "SlipCliffEnv"]


class SlipCliffEnv(EnvBase):
    """The slip cliff-walk, batched in torch: every step is a handful of table look-ups over the whole batch.

    The dynamics are those of :mod:`torchrl_lp.mdp.cliff_layout` (the oracle in :mod:`torchrl_lp.analysis` uses the
    same move tables): actions 0 up, 1 right, 2 down, 3 left; acting from a ``~`` cell executes "down" with probability
    ``p_slip``; entering ``C`` terminates as a failure, entering ``G`` terminates as a success with reward 1; after
    ``max_steps`` actions the episode is truncated (a failure, never a success).

    Keys (``B`` = ``batch_size``):

    - ``action``: int64 ``[*B]``, the categorical action index (``Categorical(4)`` spec). A ``QValueActor`` built with
      ``spec=env.action_spec_unbatched`` (or ``action_space="categorical"``) emits exactly this.
    - ``observation``: int64 ``[*B]``, the row-major cell index (a tabular model's input).
    - ``observation_onehot``: float32 ``[*B, n_cells]``, the same cell one-hot encoded (an MLP's input).
    - ``position``: int64 ``[*B, 2]``, ``(row, col)``: the privileged key for the loop mask's
      ``GridCell``/``ExactMatch``.
    - ``success``: bool ``[*B, 1]``, True exactly on the step that enters ``G``; ``reward`` float32 ``[*B, 1]`` equals
      it.
    - ``risk_area``: bool ``[*B, 1]``, True while the agent stands on a ``~`` cell.
    - ``step_count``: int64 ``[*B, 1]``, actions taken in the current episode.
    - ``done`` / ``terminated`` / ``truncated``: bool ``[*B, 1]``.
    - ``pixels`` (only with ``render_mode="rgb_array"``): uint8 ``[*B, H, W, 3]``, the map with the agent's cell
      marked, ``CELL_PIXELS`` pixels per cell (gym's ``from_pixels`` layout, so TorchRL's ``VideoRecorder`` records it).

    The env keeps its state (cell, step count) internally; partial resets (``"_reset"`` of shape ``[*B, 1]``) reset only
    the flagged envs. Stepping an env that is done without resetting it is outside the contract.

    Args:
        layout: the ASCII map (``S G C ~ . #``, see :func:`~torchrl_lp.mdp.cliff_layout.parse_layout`) or a parsed
            :class:`~torchrl_lp.mdp.cliff_layout.CliffLayout`. Defaults to the paper's reconstructed map.

    Keyword Args:
        p_slip: probability in [0, 1] that acting from a ``~`` cell executes "down". Defaults to 0.1.
        max_steps: actions per episode before truncation, >= 1. Defaults to 30.
        batch_size: the batch shape. Defaults to ``()`` (one env).
        device: where the state and outputs live. Defaults to ``"cpu"``.
        seed: seed of the env's own ``torch.Generator``; ``None`` draws a non-deterministic seed.
        render_mode: ``None`` (default: no image, the fast path) or ``"rgb_array"`` (adds the ``pixels`` key: one
            pre-drawn frame per cell, looked up like every other key).

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> from torchrl_lp.envs import SlipCliffEnv
        >>> env = SlipCliffEnv(batch_size=[8], seed=0)
        >>> check_env_specs(env)
        >>> td = env.rollout(30, break_when_any_done=False)
        >>> td.shape, td["next", "position"].shape
        (torch.Size([8, 30]), torch.Size([8, 30, 2]))
        >>> SlipCliffEnv(render_mode="rgb_array").reset()["pixels"].shape  # 5 x 6 cells of 16 pixels
        torch.Size([80, 96, 3])
    """

    ACTION_DTYPE_ERR = (
        "SlipCliffEnv expects an integer categorical 'action' of shape {shape}, got dtype {dtype} and shape {got}."
    )
    ACTION_RANGE_ERR = "SlipCliffEnv 'action' must be in {{0, 1, 2, 3}} (up, right, down, left); got {actions}."
    CELL_PIXELS = 16
    # RGB per cell type: free, slip (~), cliff (C), goal (G), wall (#); the start is drawn as free ground.
    COLORS = {
        "free": (235, 235, 225),
        "slip": (150, 200, 240),
        "cliff": (90, 40, 40),
        "goal": (80, 190, 90),
        "wall": (90, 90, 90),
    }
    AGENT_COLOR = (230, 120, 20)
    metadata = {"render_modes": ["rgb_array"]}

    batch_locked = True

    def __init__(
        self,
        layout: str | Sequence[str] | CliffLayout = DEFAULT_LAYOUT,
        *,
        p_slip: float = 0.1,
        max_steps: int = 30,
        batch_size: Sequence[int] | torch.Size = (),
        device: torch.device | str = "cpu",
        seed: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(device=device, batch_size=torch.Size(batch_size))
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(RENDER_MODE_ERR.format(env="SlipCliffEnv", modes="'rgb_array'", value=render_mode))
        self.render_mode = render_mode
        self.layout = parse_layout(layout)
        self.p_slip = validate_p_slip(p_slip)
        self.max_steps = validate_max_steps(max_steps)
        grid, dev = self.layout, self.device
        # Flat tables indexed by ``cell * N_ACTIONS + action`` / ``cell``: one gather per quantity per step.
        self._next_flat = grid.next_cell.reshape(-1).to(dev)
        self._slip_cell = grid.slip_cell.to(dev)
        self._slip_mask = grid.slip_mask.to(dev)
        # Compared with float32 uniforms: the slip rate is p_slip to within 2**-24.
        self._slip_prob = (grid.slip_mask.to(torch.float32) * self.p_slip).to(dev)
        self._goal_mask = grid.goal_mask.to(dev)
        self._terminal_mask = grid.terminal_mask.to(dev)
        self._positions = grid.positions.to(dev)
        self._onehots = torch.eye(grid.n_cells, dtype=torch.float32, device=dev)
        self._start = torch.tensor(grid.start_cell, device=dev)
        self._cell = self._start.expand(self.batch_size).clone()
        self._step_count = torch.zeros(self.batch_size, dtype=torch.long, device=dev)
        self._generator = torch.Generator(device=dev)
        self._frames = self._draw_frames() if render_mode == "rgb_array" else None
        self._make_specs()
        self.set_seed(seed)

    def _make_specs(self) -> None:
        grid, shape, dev = self.layout, self.batch_size, self.device
        flag = Binary(n=1, shape=(*shape, 1), dtype=torch.bool, device=dev)
        self.observation_spec = Composite(
            observation=Categorical(grid.n_cells, shape=shape, dtype=torch.long, device=dev),
            observation_onehot=Bounded(0.0, 1.0, shape=(*shape, grid.n_cells), dtype=torch.float32, device=dev),
            position=Bounded(
                low=torch.zeros(*shape, 2, dtype=torch.long),
                high=torch.tensor([grid.n_rows - 1, grid.n_cols - 1]).expand(*shape, 2).clone(),
                shape=(*shape, 2),
                dtype=torch.long,
                device=dev,
            ),
            success=flag.clone(),
            risk_area=flag.clone(),
            step_count=Bounded(0, self.max_steps, shape=(*shape, 1), dtype=torch.long, device=dev),
            shape=shape,
            device=dev,
        )
        if self._frames is not None:
            self.observation_spec["pixels"] = Bounded(
                0, 255, shape=(*shape, *self._frames.shape[1:]), dtype=torch.uint8, device=dev
            )
        self.action_spec = Categorical(N_ACTIONS, shape=shape, dtype=torch.long, device=dev)
        self.reward_spec = Bounded(0.0, 1.0, shape=(*shape, 1), dtype=torch.float32, device=dev)
        self.done_spec = Composite(
            done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=shape, device=dev
        )

    def _draw_frames(self) -> torch.Tensor:
        """uint8 ``[n_cells, H, W, 3]``: the map, with the agent drawn in each cell in turn."""
        grid, size = self.layout, self.CELL_PIXELS
        kinds = [
            ("goal", grid.goal_mask),
            ("cliff", grid.cliff_mask),
            ("slip", grid.slip_mask),
            ("wall", grid.wall_mask),
        ]
        colors = torch.tensor(self.COLORS["free"], dtype=torch.uint8).repeat(grid.n_cells, 1)
        for kind, mask in kinds:
            colors[mask] = torch.tensor(self.COLORS[kind], dtype=torch.uint8)
        board = colors.reshape(grid.n_rows, 1, grid.n_cols, 1, 3).expand(-1, size, -1, size, -1).clone()
        board[:, [0, -1]] = board[:, :, :, [0, -1]] = 200  # a light grid line around every cell
        frames = board.reshape(1, grid.n_rows * size, grid.n_cols * size, 3).repeat(grid.n_cells, 1, 1, 1)
        inset = slice(size // 4, size - size // 4)
        for cell, (row, col) in enumerate(grid.positions.tolist()):
            frames[cell, row * size : (row + 1) * size, col * size : (col + 1) * size][inset, inset] = torch.tensor(
                self.AGENT_COLOR, dtype=torch.uint8
            )
        return frames.to(self.device)

    def _observe(self, cell: torch.Tensor, success: torch.Tensor) -> dict[str, torch.Tensor]:
        # index_select / take: several times faster than advanced indexing on CPU.
        flat_cell = cell.reshape(-1)
        observed = {
            "observation": cell,
            "observation_onehot": self._onehots.index_select(0, flat_cell).reshape(*self.batch_size, -1),
            "position": self._positions.index_select(0, flat_cell).reshape(*self.batch_size, 2),
            "success": success,
            "risk_area": self._slip_mask.take(cell).unsqueeze(-1),
            "step_count": self._step_count.unsqueeze(-1),
        }
        if self._frames is not None:
            observed["pixels"] = self._frames.index_select(0, flat_cell).reshape(
                *self.batch_size, *self._frames.shape[1:]
            )
        return observed

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        if action.dtype.is_floating_point or action.dtype == torch.bool or action.shape != self.batch_size:
            raise ValueError(
                self.ACTION_DTYPE_ERR.format(shape=tuple(self.batch_size), dtype=action.dtype, got=tuple(action.shape))
            )
        # Valid actions 0..3 have no bit above the lowest two (negatives have them all): one op instead of two compares.
        if (action & ~(N_ACTIONS - 1)).any():
            invalid = (action < 0) | (action >= N_ACTIONS)
            raise ValueError(self.ACTION_RANGE_ERR.format(actions=action[invalid].unique().tolist()))
        cell = self._cell
        moved = self._next_flat.take(cell * N_ACTIONS + action)
        if self.p_slip > 0.0:
            uniform = torch.rand(self.batch_size, generator=self._generator, device=self.device)
            moved = torch.where(uniform < self._slip_prob.take(cell), self._slip_cell.take(cell), moved)
        self._cell = moved
        self._step_count = self._step_count + 1
        success = self._goal_mask.take(moved).unsqueeze(-1)
        terminated = self._terminal_mask.take(moved).unsqueeze(-1)
        truncated = (self._step_count >= self.max_steps).unsqueeze(-1) & ~terminated
        out = self._observe(moved, success)
        out["reward"] = success.to(torch.float32)
        out["terminated"] = terminated
        out["truncated"] = truncated
        out["done"] = terminated | truncated
        # _new_unsafe skips the per-entry shape checks (the specs fix the shapes), as TorchRL's gym and brax wrappers
        # do.
        return TensorDict._new_unsafe(out, batch_size=self.batch_size, device=self.device)

    def _reset(self, tensordict: TensorDictBase | None, **kwargs) -> TensorDictBase:
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is None:
            self._cell = self._start.expand(self.batch_size).clone()
            self._step_count = torch.zeros_like(self._step_count)
        else:
            reset = reset.reshape(self.batch_size)
            self._cell = torch.where(reset, self._start, self._cell)
            self._step_count = torch.where(reset, 0, self._step_count)
        not_done = torch.zeros((*self.batch_size, 1), dtype=torch.bool, device=self.device)
        out = self._observe(self._cell, not_done)
        out.update(done=not_done, terminated=not_done.clone(), truncated=not_done.clone())
        return TensorDict._new_unsafe(out, batch_size=self.batch_size, device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            self._generator.seed()
        else:
            self._generator.manual_seed(seed)
