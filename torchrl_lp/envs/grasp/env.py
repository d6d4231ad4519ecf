"""``JacoGraspEnv``: the Kinova Jaco2 grasping task with a noisy area next to an obstacle, as a gymnasium env."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from torchrl_lp.envs._common import CLOSED_ERR, RENDER_MODE_ERR, STEP_BEFORE_RESET_ERR
from torchrl_lp.envs.grasp.scene import RENDERERS, CameraSpec, GraspLayout, JacoScene

__all__ = [
    "ACTION_NAMES",
    "GRASP_ACTION",
    "GRASP_MODES",
    "OBS_MODES",
    "START_MODES",
    "SUCCESS_MODES",
    "JacoGraspEnv",
]

ACTION_NAMES = ("+x", "-x", "+y", "-y", "+z", "-z", "grasp")
GRASP_ACTION = ACTION_NAMES.index("grasp")
_MOVES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)
OBS_MODES = ("pixels", "state")
SUCCESS_MODES = ("lift", "reach")
GRASP_MODES = ("primitive", "manual")
START_MODES = ("fixed", "random")
STATE_SIZE = 7


class JacoGraspEnv(gym.Env):
    """Reach over or around a wall, grasp a red cube and lift it, with a Kinova Jaco2 in PyBullet (DIRECT mode).

    Layout (:class:`~torchrl_lp.envs.grasp.scene.GraspLayout`, metres, robot base at the origin, one action = one
    10 cm lattice step): the hand starts 23 cm above the table (the workspace ceiling) on one side of a wall (the
    obstacle: 10 cm thick, running outward from 25 cm in front of the base, 38 cm high, taller than the ceiling)
    that has a gap (18 cm high, 16 cm wide) on the straight line to the cube, 40 cm away on the other side. The
    **risky route** goes straight through the gap, which with 10 cm of its approach on either side of the wall is
    the **noisy area**: 5 steps (4 across, grasp). The
    **safe route** goes around the wall's inner end next to the robot base, outside the noisy area: 11 steps (2.2x;
    with ``grasp_mode="manual"`` 8 and 14 steps). Inside the noisy area, with probability ``p_noise`` per step, the
    commanded end-effector target is displaced by a random lattice vector, uniform over the non-zero vectors of
    ``{-disturbance_steps, ..., disturbance_steps}^3`` times ``step`` (then clamped to the workspace), so positions
    stay on the action lattice; a push sideways or down makes the hand touch the wall (a push along the gap only
    needs correcting). Any contact of the arm with the wall ends the episode as a failure. The scripted risky
    controller collides in 34 % of episodes, the safe one never (:mod:`~torchrl_lp.envs.grasp.calibration`).

    Control: each action moves the commanded end-effector target by one ``step`` (10 cm); the arm goes there through
    inverse kinematics (hand pointing down), positioned kinematically in joint-space sub-moves of about 1 cm of hand
    travel, with contacts against the wall checked on the real collision meshes after every sub-move (see
    :class:`~torchrl_lp.envs.grasp.scene.JacoScene`). Discrete actions (default): 0 ``+x``, 1 ``-x``, 2 ``+y``,
    3 ``-y``, 4 ``+z``, 5 ``-z``, 6 ``grasp``. Continuous (``continuous=True``): ``Box(-1, 1, (4,))``, the first three
    entries times ``step`` displace the target, a fourth entry > 0 is the grasp. The model's fingers are fixed joints,
    so the grasp is modelled, as a fixed attachment of the cube to the hand (the cube then moves with the hand; the
    robot never collides with the cube or the table):

    - ``grasp_mode="primitive"`` (default, like the scripted grasp of PyBullet's ``KukaDiverseObjectEnv``): the grasp
      action, with the hand within ``grasp_radius`` (3 cm) of the cube horizontally at any height, lowers the hand
      to the cube, attaches it and lifts it by ``lift_height``, all in that one step (wall contacts checked all the
      way). This keeps the search two-dimensional, so that random exploration can find the reward;
    - ``grasp_mode="manual"``: the grasp action attaches the cube when the end effector is within ``grasp_radius``
      of its centre; lowering and lifting are the policy's ``-z`` / ``+z`` moves.

    Elsewhere the grasp action does nothing (a wasted step).

    Success (reward 1.0, ``terminated``): ``success_mode="lift"`` (default): the cube grasped and lifted
    ``lift_height`` above its resting height; ``"reach"``: the end effector within ``reach_radius`` of the cube's
    centre (the grasp primitive then stops after lowering the hand).
    Failure: wall contact (``terminated``, reward 0, ``info["collision"]``) or ``max_steps`` actions (``truncated``).

    Observation (``Dict``):

    - ``pixels`` (``obs_mode="pixels"``): uint8 RGB ``(height, width, 3)`` from the fixed camera of
      :class:`~torchrl_lp.envs.grasp.scene.CameraSpec`: above the wall's line, 0.85 m out from the base and 1.1 m
      up, looking back down at the gap at about 60 degrees (steep enough that the tall wall hides neither the gap
      nor the cube); the wall runs up the middle of the image, the start side left, the cube right, the robot at the
      top, the noisy area marked yellow on the table;
    - ``observation`` (``obs_mode="state"``): float32 ``(7,)``: end-effector xyz, cube xyz, grasped flag;
    - ``ee_pose``: float32 ``(3,)``, the end-effector position (privileged: for the loop mask, not a policy input);
    - ``success``: bool ``(1,)``, True exactly on the successful step;
    - ``risk_area``: bool ``(1,)``, True while the end effector is inside the noisy area.

    ``info``: ``collision``, ``disturbed`` (a disturbance was applied this step), ``grasped``.

    Keyword Args:
        obs_mode: ``"pixels"`` (default) or ``"state"``.
        width, height: image size (default 64x64).
        renderer: ``"proxy"`` (low-polygon boxes for the camera, default) or ``"mesh"`` (stock meshes, ~20x slower).
        continuous: continuous actions instead of the 7 discrete ones.
        p_noise: disturbance probability per step inside the noisy area. Defaults to 0.2 (the paper's).
        disturbance_steps: largest disturbance per axis, in steps. Defaults to 1.
        max_steps: actions before truncation. Defaults to 30.
        success_mode: ``"lift"`` or ``"reach"``.
        grasp_mode: ``"primitive"`` or ``"manual"``.
        start: ``"fixed"`` (the layout's start, default) or ``"random"``: each episode starts at a lattice point of
            the start height drawn uniformly among those outside the noisy area, clear of the wall and not above the
            cube (both sides of the wall), an exploration aid for training; evaluate with ``"fixed"``.
        layout: the geometry; camera: the camera placement.
        render_mode: ``None`` or ``"rgb_array"`` (``render()`` returns the camera image).

    Examples:
        >>> import gymnasium as gym
        >>> import torchrl_lp.envs  # registers the ids
        >>> env = gym.make("torchrl_lp/JacoGrasp-v0", obs_mode="state")
        >>> obs, info = env.reset(seed=2)
        >>> sorted(obs), [round(float(v), 2) for v in obs["ee_pose"]]
        (['ee_pose', 'observation', 'risk_area', 'success'], [0.45, -0.2, 0.23])
        >>> for action in [2] * 4 + [6]:  # the risky route: 4 x "+y" through the gap, then grasp
        ...     obs, reward, terminated, truncated, info = env.step(action)
        >>> reward, terminated, info["grasped"], bool(obs["success"][0])
        (1.0, True, True, True)
        >>> obs, info = env.reset(seed=0)  # with this seed a push in the gap sends the hand into the wall
        >>> for action in [2] * 4:
        ...     obs, reward, terminated, truncated, info = env.step(action)
        ...     if terminated:
        ...         break
        >>> reward, terminated, info["collision"], info["disturbed"]
        (0.0, True, True, True)
        >>> env.close()
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    CHOICE_ERR = "{name} must be one of {choices}, got {value!r}."
    PROBABILITY_ERR = "p_noise must lie in [0, 1], got {p_noise!r}."
    POSITIVE_ERR = "{name} must be > 0, got {value!r}."
    DISTURBANCE_ERR = "disturbance_steps must be an integer >= 1, got {disturbance_steps!r}."
    ACTION_ERR = "action {action!r} is not in the action space {space}."

    def __init__(
        self,
        *,
        obs_mode: str = "pixels",
        width: int = 64,
        height: int = 64,
        renderer: str = "proxy",
        continuous: bool = False,
        p_noise: float = 0.2,
        disturbance_steps: int = 1,
        max_steps: int = 30,
        success_mode: str = "lift",
        grasp_mode: str = "primitive",
        start: str = "fixed",
        layout: GraspLayout | None = None,
        camera: CameraSpec | None = None,
        render_mode: str | None = None,
    ) -> None:
        if obs_mode not in OBS_MODES:
            raise ValueError(self.CHOICE_ERR.format(name="obs_mode", choices=OBS_MODES, value=obs_mode))
        if success_mode not in SUCCESS_MODES:
            raise ValueError(self.CHOICE_ERR.format(name="success_mode", choices=SUCCESS_MODES, value=success_mode))
        if start not in START_MODES:
            raise ValueError(self.CHOICE_ERR.format(name="start", choices=START_MODES, value=start))
        if grasp_mode not in GRASP_MODES:
            raise ValueError(self.CHOICE_ERR.format(name="grasp_mode", choices=GRASP_MODES, value=grasp_mode))
        if renderer not in RENDERERS:
            raise ValueError(JacoScene.RENDERER_ERR.format(renderers=RENDERERS, renderer=renderer))
        if render_mode not in (None, "rgb_array"):
            raise ValueError(RENDER_MODE_ERR.format(env="JacoGraspEnv", modes="'rgb_array'", value=render_mode))
        if not 0.0 <= p_noise <= 1.0:
            raise ValueError(self.PROBABILITY_ERR.format(p_noise=p_noise))
        for name, value in (("width", width), ("height", height), ("max_steps", max_steps)):
            if not value > 0:
                raise ValueError(self.POSITIVE_ERR.format(name=name, value=value))
        self.obs_mode = obs_mode
        self.layout = layout if layout is not None else GraspLayout()
        self.width, self.height = int(width), int(height)
        self.continuous = continuous
        self.p_noise = float(p_noise)
        if not (isinstance(disturbance_steps, (int, np.integer)) and disturbance_steps >= 1):
            raise ValueError(self.DISTURBANCE_ERR.format(disturbance_steps=disturbance_steps))
        self.disturbance_steps = int(disturbance_steps)
        span = np.arange(-self.disturbance_steps, self.disturbance_steps + 1)
        lattice = np.stack(np.meshgrid(span, span, span, indexing="ij"), -1).reshape(-1, 3)
        self._disturbances = lattice[np.any(lattice != 0, axis=1)].astype(np.float64) * self.layout.step
        self.max_steps = int(max_steps)
        self.success_mode = success_mode
        self.grasp_mode = grasp_mode
        self.start = start
        self._start_positions: np.ndarray | None = None
        self.render_mode = render_mode

        if continuous:
            self.action_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        else:
            self.action_space = spaces.Discrete(len(ACTION_NAMES))
        flag = spaces.Box(0, 1, shape=(1,), dtype=bool)
        far = 10.0
        observation = {
            "ee_pose": spaces.Box(-far, far, shape=(3,), dtype=np.float32),
            "success": flag,
            "risk_area": flag,
        }
        if obs_mode == "pixels":
            observation["pixels"] = spaces.Box(0, 255, shape=(self.height, self.width, 3), dtype=np.uint8)
        else:
            observation["observation"] = spaces.Box(-far, far, shape=(STATE_SIZE,), dtype=np.float32)
        self.observation_space = spaces.Dict(observation)

        # State mode builds the same scene: the camera costs only when an image is rendered.
        self._scene: JacoScene | None = JacoScene(self.layout, renderer=renderer, camera=camera)
        self._target: np.ndarray | None = None
        self._steps = 0
        self._object_rest_z = self.layout.object_center[2]

    # ------------------------------------------------------------------ helpers
    def _require_scene(self) -> JacoScene:
        if self._scene is None:
            raise RuntimeError(CLOSED_ERR.format(env="JacoGraspEnv"))
        return self._scene

    def _observation(self, *, success: bool) -> dict[str, np.ndarray]:
        scene = self._require_scene()
        ee = scene.end_effector_position()
        obs = {
            "ee_pose": ee.astype(np.float32),
            "success": np.array([success]),
            "risk_area": np.array([self.layout.in_noisy_area(ee)]),
        }
        if self.obs_mode == "pixels":
            obs["pixels"] = scene.render(self.width, self.height)
        else:
            state = np.concatenate([ee, scene.object_position(), [float(scene.holding_object)]])
            obs["observation"] = state.astype(np.float32)
        return obs

    def _decode(self, action) -> tuple[np.ndarray, bool]:
        """(target displacement in metres, grasp?) of an action."""
        if not self.action_space.contains(action if self.continuous else np.int64(action)):
            raise ValueError(self.ACTION_ERR.format(action=action, space=self.action_space))
        if self.continuous:
            action = np.asarray(action, dtype=np.float64)
            return action[:3] * self.layout.step, bool(action[3] > 0)
        action = int(action)
        if action == GRASP_ACTION:
            return np.zeros(3), True
        return _MOVES[action] * self.layout.step, False

    def _succeeded(self, scene: JacoScene, ee: np.ndarray) -> bool:
        if self.success_mode == "reach":
            return bool(np.linalg.norm(ee - scene.object_position()) <= self.layout.reach_radius)
        lifted = scene.object_position()[2] - self._object_rest_z >= self.layout.lift_height
        return scene.holding_object and bool(lifted)

    def _grasp_primitive(self, scene: JacoScene) -> bool:
        """Lower the hand to the cube, attach it and lift it (in reach mode: only lower); True on wall contact."""
        layout = self.layout
        self._target = np.array([layout.object_center[0], layout.object_center[1], layout.workspace_min[2]])
        if scene.move_end_effector(self._target):
            return True
        if self.success_mode == "reach":
            return False
        scene.attach_object()
        lift_steps = np.ceil(layout.lift_height / layout.step - 1e-9)
        self._target = self._target + [0.0, 0.0, lift_steps * layout.step]
        return scene.move_end_effector(self._target)

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        scene = self._require_scene()
        if self.start == "random":
            if self._start_positions is None:
                self._start_positions = scene.free_start_positions()
            self._target = self._start_positions[self.np_random.integers(len(self._start_positions))].copy()
        else:
            self._target = np.asarray(self.layout.start, dtype=np.float64)
        scene.reset(self._target)
        self._steps = 0
        return self._observation(success=False), {"collision": False, "disturbed": False, "grasped": False}

    def step(self, action):
        scene = self._require_scene()
        if self._target is None:
            raise RuntimeError(STEP_BEFORE_RESET_ERR.format(env="JacoGraspEnv"))
        displacement, grasp = self._decode(action)
        ee = scene.end_effector_position()
        disturbed = self.layout.in_noisy_area(ee) and bool(self.np_random.random() < self.p_noise)
        if disturbed:
            displacement = displacement + self._disturbances[self.np_random.integers(len(self._disturbances))]
        to_object = scene.object_position() - ee
        if grasp and self.grasp_mode == "primitive" and np.linalg.norm(to_object[:2]) <= self.layout.grasp_radius:
            collision = self._grasp_primitive(scene)
        else:
            if grasp and np.linalg.norm(to_object) <= self.layout.grasp_radius:
                scene.attach_object()
            self._target = self.layout.clamp(self._target + displacement)
            collision = scene.move_end_effector(self._target)
        self._steps += 1
        ee = scene.end_effector_position()
        success = not collision and self._succeeded(scene, ee)
        terminated = collision or success
        truncated = not terminated and self._steps >= self.max_steps
        info = {"collision": collision, "disturbed": disturbed, "grasped": scene.holding_object}
        if terminated or truncated:
            self._target = None
        return self._observation(success=success), float(success), terminated, truncated, info

    def render(self):
        """The camera image (uint8 RGB) when ``render_mode="rgb_array"``, else ``None``."""
        if self.render_mode == "rgb_array":
            return self._require_scene().render(self.width, self.height)
        return None

    def close(self) -> None:
        """Disconnect PyBullet; safe to call more than once."""
        if self._scene is not None:
            self._scene.close()
            self._scene = None
