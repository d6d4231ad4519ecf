"""``DoomTwoRoutesEnv``: first-person navigation from pixels with a short risky route and a long safe one.

The map is generated at construction time (:mod:`torchrl_lp.envs.doom.mapgen`) into a per-env scratch directory, which
also receives the files ViZDoom writes into its working directory (``_vizdoom.ini``, ``_vizdoom/``); ``close()``
removes it. The env holds a lock on it while it lives, so the directory of an env whose process was killed (SIGKILL,
the OOM killer: no ``close()`` ran) is recognised and removed when the next env starts
(:func:`remove_stale_scratch_dirs`). Success, death and timeout are decided in Python: success = the player's position
inside the goal room (reward 1, ``terminated``), death = the engine reports the player dead (reward 0, ``terminated``),
timeout = the engine ended the episode otherwise (reward 0, ``truncated``).

Random initial health (the paper's source of risk besides the monster): at every reset the env draws an extra health
``e ~ U{0, ..., extra_health_max}`` from its seeded generator and applies it in-engine with the console command
``give health e`` (cheats are enabled for this; verified on ViZDoom 1.3.2 to raise health from 100 to ``100 + e``
before the first step).

Seeding: ``reset(seed=s)`` reseeds the env's generator, which then draws the engine seed (``DoomGame.set_seed``, taking
effect at ``new_episode``) and the extra health of each episode, so a seed fixes the whole episode sequence for the
same actions.

Examples:
    >>> import gymnasium as gym
    >>> import torchrl_lp.envs  # registers the ids
    >>> env = gym.make("torchrl_lp/DoomTwoRoutes-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs["pixels"].shape, obs["pixels"].dtype.name, obs["position"].tolist()
    ((64, 64, 3), 'uint8', [128.0, 128.0])
    >>> obs, reward, terminated, truncated, info = env.step(0)  # MOVE_FORWARD
    >>> bool(obs["success"][0]), reward, terminated, truncated
    (False, 0.0, False, False)
    >>> env.close()
"""

from __future__ import annotations

import fcntl
import operator
import os
import shutil
import tempfile
import threading
import weakref
from collections.abc import Mapping
from pathlib import Path

import gymnasium as gym
import numpy as np
import vizdoom as vzd

from torchrl_lp.envs._common import CLOSED_ERR, RENDER_MODE_ERR
from torchrl_lp.envs.doom.mapgen import MAP_NAME, DoomMapConfig, write_scenario

__all__ = ["ACTIONS", "DoomEngineError", "DoomTwoRoutesEnv", "remove_stale_scratch_dirs"]

SCRATCH_PREFIX = "torchrl_lp_doom_"
#: The file of a scratch directory whose ``flock`` its env holds while it lives. The kernel drops the lock when the
#: process dies, however it dies, so a directory whose lock can be taken is a leftover.
SCRATCH_LOCK = "owner.lock"

_BUTTONS = (vzd.Button.MOVE_FORWARD, vzd.Button.TURN_LEFT, vzd.Button.TURN_RIGHT)

#: The discrete actions, as (name, button vector over MOVE_FORWARD, TURN_LEFT, TURN_RIGHT). Measured at frame skip 4:
#: held turning rotates about 14 degrees per action (a full turn takes about 26 actions), an isolated turn action about
#: 7 degrees (the engine's slow-turn tics), and an action's effect shows partly in the next observation; walking reaches
#: about 32 map units per action after 4 actions of acceleration and slides on after the button is released.
ACTIONS: tuple[tuple[str, tuple[int, int, int]], ...] = (
    ("forward", (1, 0, 0)),
    ("turn_left", (0, 1, 0)),
    ("turn_right", (0, 0, 1)),
    ("forward_left", (1, 1, 0)),
    ("forward_right", (1, 0, 1)),
)

_GAME_VARIABLES = (
    vzd.GameVariable.POSITION_X,
    vzd.GameVariable.POSITION_Y,
    vzd.GameVariable.ANGLE,
    vzd.GameVariable.HEALTH,
)
_ENGINE_FAILURES = (
    vzd.ViZDoomErrorException,
    vzd.ViZDoomUnexpectedExitException,
    vzd.ViZDoomIsNotRunningException,
    vzd.SharedMemoryException,
    vzd.MessageQueueException,
)
# ViZDoom starts its engine (and writes its ini file) relative to the process's working directory, which is global:
# the lock keeps two envs built from threads of one process from interleaving their chdir calls.
_CWD_LOCK = threading.Lock()


def _claim_scratch_dir() -> tuple[str, int]:
    """A new scratch directory and the descriptor of its lock, held. The lock file is locked before it gets its name,
    so that no other process ever finds a living env's lock free."""
    scratch_dir = tempfile.mkdtemp(prefix=SCRATCH_PREFIX)
    handle = None
    try:
        handle, unnamed = tempfile.mkstemp(dir=scratch_dir)
        fcntl.flock(handle, fcntl.LOCK_EX)
        os.replace(unnamed, os.path.join(scratch_dir, SCRATCH_LOCK))
    except BaseException:
        _remove_scratch_dir(scratch_dir, handle)
        raise
    return scratch_dir, handle


def _remove_scratch_dir(scratch_dir: str, lock: int | None) -> None:
    shutil.rmtree(scratch_dir, ignore_errors=True)
    if lock is not None:
        os.close(lock)  # after the removal: until then, no other process may take the directory for a leftover


def remove_stale_scratch_dirs(root: str | Path | None = None) -> list[Path]:
    """Removes the scratch directories under ``root`` (default: :func:`tempfile.gettempdir`) of envs whose process
    died without closing them, and returns them. A directory whose lock is held (a living env, in any process) is
    kept, and so is one without a lock file (being created or removed, or made by an earlier version, which may be
    running). Every :class:`DoomTwoRoutesEnv` calls it when it starts.

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as root:
        ...     remove_stale_scratch_dirs(root)
        []
    """
    removed = []
    for scratch_dir in sorted(Path(root or tempfile.gettempdir()).glob(SCRATCH_PREFIX + "*")):
        try:
            lock = os.open(scratch_dir / SCRATCH_LOCK, os.O_RDONLY)
        except OSError:
            continue
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(lock)  # its env is alive
            continue
        _remove_scratch_dir(str(scratch_dir), lock)
        removed.append(scratch_dir)
    return removed


def _release_engine(game: vzd.DoomGame, scratch_dir: str, lock: int) -> None:
    try:
        game.close()
    except _ENGINE_FAILURES:
        pass  # the engine is already gone: nothing left to shut down
    finally:
        _remove_scratch_dir(scratch_dir, lock)


class DoomEngineError(RuntimeError):
    """The ViZDoom engine process of a ``DoomTwoRoutesEnv`` crashed, was killed or is not running."""


class DoomTwoRoutesEnv(gym.Env):
    """The two-route ViZDoom task as a gymnasium env (id ``torchrl_lp/DoomTwoRoutes-v0``).

    Observation (``Dict``): ``pixels`` uint8 ``[H, W, C]`` (RGB, or grayscale with ``C = 1``), ``position`` float32
    ``[2]`` (x, y in map units; privileged, for the loop mask only), ``health`` float32 ``[1]``, ``success`` bool
    ``[1]`` (True on the step that reaches the goal room) and ``risk_area`` bool ``[1]`` (True while inside the short
    corridor, the monster's line of fire). Actions: ``Discrete(5)``, see :data:`ACTIONS`. ``info`` carries the
    privileged ``angle`` (degrees, 0 = east, counter-clockwise), ``dead`` and the episode's ``initial_health``.

    Args:
        config: the map and scenario parameters: a :class:`~torchrl_lp.envs.doom.mapgen.DoomMapConfig`, or a mapping
            of its fields (handy from ``gym.make`` or hydra, e.g. ``{"monster_damage": 9}``); defaults to
            ``DoomMapConfig()``.
        frame_size: ``(height, width)`` of ``pixels``; frames are rendered at ``engine_resolution`` and resized by
            nearest-neighbour sampling.
        grayscale: render GRAY8 and emit ``pixels`` with one channel.
        frame_skip: engine tics per agent step (the action is repeated).
        engine_resolution: a ``vizdoom.ScreenResolution`` member name, e.g. ``"RES_160X120"``.
        max_steps: the time limit in agent steps (``truncated`` on the step that reaches it); defaults to
            ``config.episode_timeout_tics // frame_skip`` (525 steps = 60 s of game time).
        render_mode: ``None`` or ``"rgb_array"`` (``render()`` returns the last engine frame).

    Examples:
        >>> env = DoomTwoRoutesEnv(frame_size=(84, 84), grayscale=True, config={"monster_damage": 9})
        >>> obs, info = env.reset(seed=1)
        >>> obs["pixels"].shape, info["angle"]
        ((84, 84, 1), 0.0)
        >>> env.close(); env.close()  # idempotent
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 35 // 4}
    ENGINE_CRASH_ERR = (
        "{env!r}: the ViZDoom engine process is gone ({error}); it crashed or was killed. Create a new env."
    )
    CONFIG_ERR = "DoomTwoRoutesEnv: config must be a DoomMapConfig, a mapping of its fields or None, got {config!r}."
    ACTION_ERR = "{env!r}: action must be an int in [0, {n}), got {action!r}."
    FRAME_SIZE_ERR = "DoomTwoRoutesEnv: frame_size must be two positive ints, got {frame_size!r}."
    FRAME_SKIP_ERR = "DoomTwoRoutesEnv: frame_skip must be >= 1, got {frame_skip!r}."
    ENGINE_RESOLUTION_ERR = "DoomTwoRoutesEnv: unknown engine_resolution {engine_resolution!r}."
    MAX_STEPS_ERR = "DoomTwoRoutesEnv: max_steps must be an int >= 1, got {max_steps!r}."

    def __init__(
        self,
        *,
        config: DoomMapConfig | Mapping | None = None,
        frame_size: tuple[int, int] = (64, 64),
        grayscale: bool = False,
        frame_skip: int = 4,
        engine_resolution: str = "RES_160X120",
        max_steps: int | None = None,
        render_mode: str | None = None,
    ):
        if config is None:
            config = DoomMapConfig()
        elif isinstance(config, Mapping):
            config = DoomMapConfig(**config)
        elif not isinstance(config, DoomMapConfig):
            raise TypeError(self.CONFIG_ERR.format(config=config))
        height, width = (int(v) for v in frame_size)
        if height <= 0 or width <= 0:
            raise ValueError(self.FRAME_SIZE_ERR.format(frame_size=frame_size))
        if frame_skip < 1:
            raise ValueError(self.FRAME_SKIP_ERR.format(frame_skip=frame_skip))
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(RENDER_MODE_ERR.format(env="DoomTwoRoutesEnv", modes="'rgb_array'", value=render_mode))
        if not hasattr(vzd.ScreenResolution, engine_resolution):
            raise ValueError(self.ENGINE_RESOLUTION_ERR.format(engine_resolution=engine_resolution))
        if max_steps is None:
            max_steps = config.episode_timeout_tics // frame_skip
        if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
            raise ValueError(self.MAX_STEPS_ERR.format(max_steps=max_steps))
        self.max_steps = max_steps
        self.config = config
        self.frame_skip = int(frame_skip)
        self.render_mode = render_mode
        self._closed = True  # until the engine is up, so that close() from a failed __init__ is safe
        self._game = None

        remove_stale_scratch_dirs()  # those of envs killed before they could close
        self.scratch_dir, scratch_lock = _claim_scratch_dir()
        try:
            self.scenario = write_scenario(config, self.scratch_dir)
            self._game = self._start_game(grayscale, engine_resolution)
        except BaseException:
            _remove_scratch_dir(self.scratch_dir, scratch_lock)
            raise
        # Runs on close(), or when a never-closed env is collected or the interpreter exits: engine first (it saves its
        # ini file into the scratch dir on exit), then the scratch dir.
        self._release = weakref.finalize(self, _release_engine, self._game, self.scratch_dir, scratch_lock)
        self._closed = False
        channels = 1 if grayscale else 3
        bounds = self.scenario.geometry.bounds
        self.observation_space = gym.spaces.Dict(
            {
                "pixels": gym.spaces.Box(0, 255, (height, width, channels), dtype=np.uint8),
                "position": gym.spaces.Box(
                    np.array([bounds.x0, bounds.y0], np.float32),
                    np.array([bounds.x1, bounds.y1], np.float32),
                    dtype=np.float32,
                ),
                "health": gym.spaces.Box(-np.inf, np.inf, (1,), dtype=np.float32),
                "success": gym.spaces.Box(0, 1, (1,), dtype=bool),
                "risk_area": gym.spaces.Box(0, 1, (1,), dtype=bool),
            }
        )
        self.action_space = gym.spaces.Discrete(len(ACTIONS))
        self._buttons = [list(buttons) for _, buttons in ACTIONS]
        src_h, src_w = self._game.get_screen_height(), self._game.get_screen_width()
        # Nearest-neighbour sampling grid: row indices as a column, so that frame[rows, cols] is [H, W(, C)].
        self._rows = ((np.arange(height) + 0.5) * src_h / height).astype(np.intp)[:, None]
        self._cols = ((np.arange(width) + 0.5) * src_w / width).astype(np.intp)
        self._last_frame = None
        self._last_pixels = np.zeros((height, width, channels), np.uint8)
        self._initial_health = 100.0
        self._steps = 0

    @property
    def game(self) -> vzd.DoomGame:
        """The underlying ``vizdoom.DoomGame`` (for benchmarks and debugging; stepping it bypasses the env's
        bookkeeping)."""
        return self._game

    def __repr__(self) -> str:
        return f"DoomTwoRoutesEnv(scratch_dir={self.scratch_dir!r})"

    def _start_game(self, grayscale: bool, engine_resolution: str) -> vzd.DoomGame:
        game = vzd.DoomGame()
        game.set_doom_scenario_path(str(self.scenario.wad_path))
        game.set_doom_map(MAP_NAME.lower())
        game.set_window_visible(False)
        game.set_sound_enabled(False)
        game.set_mode(vzd.Mode.PLAYER)
        game.set_screen_resolution(getattr(vzd.ScreenResolution, engine_resolution))
        game.set_screen_format(vzd.ScreenFormat.GRAY8 if grayscale else vzd.ScreenFormat.RGB24)
        game.set_render_hud(False)
        game.set_render_weapon(False)
        game.set_render_crosshair(False)
        game.set_available_buttons(list(_BUTTONS))
        game.set_available_game_variables(list(_GAME_VARIABLES))
        # The step limit is counted here; the engine's own timeout (2 spare tics: the health tic at reset) never fires
        # first.
        game.set_episode_timeout(self.max_steps * self.frame_skip + 2)
        game.set_doom_skill(self.config.skill)
        game.add_game_args("+sv_cheats 1")  # for the in-engine random initial health (`give health`)
        with _CWD_LOCK:
            previous = os.getcwd()
            os.chdir(self.scratch_dir)
            try:
                game.init()
            finally:
                os.chdir(previous)
        return game

    def _engine(self, call, *args):
        """Run one engine call; an engine that died raises ``DoomEngineError`` naming this env."""
        if self._closed:
            raise RuntimeError(CLOSED_ERR.format(env=repr(self)))
        try:
            return call(*args)
        except _ENGINE_FAILURES as error:
            raise DoomEngineError(self.ENGINE_CRASH_ERR.format(env=self, error=error)) from error

    def _observe(self, finished: bool, dead: bool):
        game = self._game
        if finished:
            # No state once the episode ended: the variables still hold the last values; pixels keep the last frame.
            x, y, angle, health = (self._engine(game.get_game_variable, v) for v in _GAME_VARIABLES)
            pixels = self._last_pixels.copy()
        else:
            state = self._engine(game.get_state)
            x, y, angle, health = state.game_variables
            self._last_frame = frame = state.screen_buffer
            pixels = frame[self._rows, self._cols]  # one fancy-index copy: [H, 1] x [W] -> [H, W(, 3)]
            if pixels.ndim == 2:
                pixels = pixels[..., None]
            self._last_pixels = pixels
        geometry = self.scenario.geometry
        obs = {
            "pixels": pixels,
            "position": np.array([x, y], np.float32),
            "health": np.array([health], np.float32),
            "success": np.array([not dead and geometry.goal.contains(x, y)]),
            "risk_area": np.array([geometry.risk_area.contains(x, y)]),
        }
        return obs, float(angle)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        engine_seed = int(self.np_random.integers(2**31 - 1))
        extra_health = int(self.np_random.integers(self.config.extra_health_max + 1))
        self._engine(self._game.set_seed, engine_seed)
        self._engine(self._game.new_episode)
        if extra_health:
            self._engine(self._game.send_game_command, f"give health {extra_health}")
            # Console commands run on the next tic: advance one so that the first observation shows the new health.
            self._engine(self._game.advance_action, 1)
        obs, angle = self._observe(finished=False, dead=False)
        self._steps = 0
        self._initial_health = float(obs["health"][0])
        return obs, {"angle": angle, "dead": False, "initial_health": self._initial_health}

    def step(self, action):
        try:
            index = operator.index(action)  # ints, numpy integers and 0-d integer arrays
        except TypeError:
            index = -1
        if not 0 <= index < len(self._buttons):
            raise ValueError(self.ACTION_ERR.format(env=self, n=len(self._buttons), action=action))
        game = self._game
        self._engine(game.make_action, self._buttons[index], self.frame_skip)
        finished = self._engine(game.is_episode_finished)
        dead = bool(self._engine(game.is_player_dead))
        obs, angle = self._observe(finished, dead)
        self._steps += 1
        success = bool(obs["success"][0])
        terminated = success or dead
        truncated = not terminated and (finished or self._steps >= self.max_steps)
        info = {"angle": angle, "dead": dead, "initial_health": self._initial_health}
        return obs, float(success), terminated, truncated, info

    def render(self):
        if self.render_mode != "rgb_array" or self._last_frame is None:
            return None
        frame = self._last_frame
        return np.repeat(frame[..., None], 3, axis=-1) if frame.ndim == 2 else frame.copy()

    def close(self):
        if self._closed:
            return
        self._closed = True
        self._release()
