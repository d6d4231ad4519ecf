"""``JacoGraspEnv``: the Kinova Jaco2 grasping task with a noisy area next to an obstacle, as a gymnasium env."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from torchrl_lp.envs.grasp.scene import RENDERERS, CameraSpec, GraspLayout, JacoScene

__all__ = ["ACTION_NAMES", "GRASP_ACTION", "OBS_MODES", "SUCCESS_MODES", "JacoGraspEnv"]

ACTION_NAMES = ("+x", "-x", "+y", "-y", "+z", "-z", "grasp")
GRASP_ACTION = ACTION_NAMES.index("grasp")
_MOVES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)
OBS_MODES = ("pixels", "state")
SUCCESS_MODES = ("lift", "reach")
STATE_SIZE = 7


class JacoGraspEnv(gym.Env):
    """Reach over or around a wall, grasp a red cube and lift it, with a Kinova Jaco2 in PyBullet (DIRECT mode).

    Layout (:class:`~torchrl_lp.envs.grasp.scene.GraspLayout`, metres, robot base at the origin): the hand starts 23 cm
    above the table on one side of a wall (the obstacle: 18 cm high, 10 cm thick, running outward from 25 cm in front
    of the base); the cube lies 40 cm away on the other side. The workspace ceiling is the start height. The **risky
    route** goes straight over the wall through the **noisy area** (the whole column above the wall and 12.5 cm beside
    it): 15 steps (8 across, 4 down, grasp, 2 up). The **safe route** goes around the wall's inner end next to the
    robot base, outside the noisy area: 27 steps (1.8x). Inside the noisy area, with probability ``p_noise`` per step,
    the commanded end-effector target is displaced by a random lattice vector, uniform over the non-zero vectors of
    ``{-disturbance_steps, ..., disturbance_steps}^3`` times ``step`` (then clamped to the workspace), so positions
    stay on the action lattice; the policy has to correct it, and a push down over the wall makes the hand touch it.
    Any contact of the arm with the wall ends the episode as a failure.

    Control: each action moves the commanded end-effector target by one ``step`` (5 cm); the arm goes there through
    inverse kinematics (hand pointing down), positioned kinematically in joint-space sub-moves of about 1 cm of hand
    travel, with contacts against the wall checked on the real collision meshes after every sub-move (see
    :class:`~torchrl_lp.envs.grasp.scene.JacoScene`). Discrete actions (default): 0 ``+x``, 1 ``-x``, 2 ``+y``,
    3 ``-y``, 4 ``+z``, 5 ``-z``, 6 ``grasp``. Continuous (``continuous=True``): ``Box(-1, 1, (4,))``, the first three
    entries times ``step`` displace the target, a fourth entry > 0 is the grasp. The model's fingers are fixed joints,
    so the grasp is modelled: the grasp action, with the end effector within ``grasp_radius`` (3 cm) of the cube's
    centre, fixes the cube to the hand (it then moves with the hand; the action does nothing elsewhere); the robot
    does not collide with the cube or the table.

    Success (reward 1.0, ``terminated``): ``success_mode="lift"`` (default): the cube grasped and lifted
    ``lift_height`` above its resting height; ``"reach"``: the end effector within ``reach_radius`` of the cube's centre.
    Failure: wall contact (``terminated``, reward 0, ``info["collision"]``) or ``max_steps`` actions (``truncated``).

    Observation (``Dict``):

    - ``pixels`` (``obs_mode="pixels"``): uint8 RGB ``(height, width, 3)`` from the fixed camera of
      :class:`~torchrl_lp.envs.grasp.scene.CameraSpec` (beyond the wall's outer end, 0.95 m out along the wall and 0.65 m
      up, looking back down at the robot: the wall runs up the middle of the image, the start side left, the cube
      right, the noisy area drawn as a yellow patch on the table);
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
        max_steps: actions before truncation. Defaults to 40.
        success_mode: ``"lift"`` or ``"reach"``.
        layout: the geometry; camera: the camera placement.
        render_mode: ``None`` or ``"rgb_array"`` (``render()`` returns the camera image).

    Examples:
        >>> import gymnasium as gym
        >>> import torchrl_lp.envs  # registers the ids
        >>> env = gym.make("torchrl_lp/JacoGrasp-v0", obs_mode="state")
        >>> obs, info = env.reset(seed=0)
        >>> sorted(obs), obs["ee_pose"].round(2).tolist()
        (['ee_pose', 'observation', 'risk_area', 'success'], [0.45, -0.15, 0.23])
        >>> for action in [2] * 8 + [5] * 4 + [6] + [4] * 2:  # the risky route: over the wall
        ...     obs, reward, terminated, truncated, info = env.step(action)
        ...     if terminated:
        ...         break
        >>> terminated, reward in (0.0, 1.0)
        (True, True)
        >>> env.close()
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    OBS_MODE_ERROR = "obs_mode must be one of {}, got {!r}."
    SUCCESS_MODE_ERROR = "success_mode must be one of {}, got {!r}."
    RENDERER_ERROR = "renderer must be one of {}, got {!r}."
    RENDER_MODE_ERROR = "render_mode must be None or 'rgb_array', got {!r}."
    PROBABILITY_ERROR = "p_noise must lie in [0, 1], got {!r}."
    POSITIVE_ERROR = "{} must be > 0, got {!r}."
    DISTURBANCE_ERROR = "disturbance_steps must be an integer >= 1, got {!r}."
    ACTION_ERROR = "action {!r} is not in the action space {}."
    STEP_BEFORE_RESET_ERROR = "call reset() before step()."
    CLOSED_ERROR = "this JacoGraspEnv is closed."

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
        max_steps: int = 40,
        success_mode: str = "lift",
        layout: GraspLayout | None = None,
        camera: CameraSpec | None = None,
        render_mode: str | None = None,
    ) -> None:
        if obs_mode not in OBS_MODES:
            raise ValueError(self.OBS_MODE_ERROR.format(OBS_MODES, obs_mode))
        if success_mode not in SUCCESS_MODES:
            raise ValueError(self.SUCCESS_MODE_ERROR.format(SUCCESS_MODES, success_mode))
        if renderer not in RENDERERS:
            raise ValueError(self.RENDERER_ERROR.format(RENDERERS, renderer))
        if render_mode not in (None, "rgb_array"):
            raise ValueError(self.RENDER_MODE_ERROR.format(render_mode))
        if not 0.0 <= p_noise <= 1.0:
            raise ValueError(self.PROBABILITY_ERROR.format(p_noise))
        for name, value in (("width", width), ("height", height), ("max_steps", max_steps)):
            if not value > 0:
                raise ValueError(self.POSITIVE_ERROR.format(name, value))
        self.obs_mode = obs_mode
        self.layout = layout if layout is not None else GraspLayout()
        self.width, self.height = int(width), int(height)
        self.continuous = continuous
        self.p_noise = float(p_noise)
        if not (isinstance(disturbance_steps, (int, np.integer)) and disturbance_steps >= 1):
            raise ValueError(self.DISTURBANCE_ERROR.format(disturbance_steps))
        self.disturbance_steps = int(disturbance_steps)
        span = np.arange(-self.disturbance_steps, self.disturbance_steps + 1)
        lattice = np.stack(np.meshgrid(span, span, span, indexing="ij"), -1).reshape(-1, 3)
        self._disturbances = lattice[np.any(lattice != 0, axis=1)].astype(np.float64) * self.layout.step
        self.max_steps = int(max_steps)
        self.success_mode = success_mode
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

        # The camera renders only in pixel mode or for render(); state-mode envs still build it (cheap) for render().
        self._scene: JacoScene | None = JacoScene(self.layout, renderer=renderer, camera=camera)
        self._target: np.ndarray | None = None
        self._steps = 0
        self._object_rest_z = self.layout.object_center[2]

    # ------------------------------------------------------------------ helpers
    def _require_scene(self) -> JacoScene:
        if self._scene is None:
            raise RuntimeError(self.CLOSED_ERROR)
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
            raise ValueError(self.ACTION_ERROR.format(action, self.action_space))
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

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        scene = self._require_scene()
        scene.reset()
        self._target = np.asarray(self.layout.start, dtype=np.float64)
        self._steps = 0
        return self._observation(success=False), {"collision": False, "disturbed": False, "grasped": False}

    def step(self, action):
        scene = self._require_scene()
        if self._target is None:
            raise RuntimeError(self.STEP_BEFORE_RESET_ERROR)
        displacement, grasp = self._decode(action)
        ee = scene.end_effector_position()
        disturbed = self.layout.in_noisy_area(ee) and bool(self.np_random.random() < self.p_noise)
        if disturbed:
            displacement = displacement + self._disturbances[self.np_random.integers(len(self._disturbances))]
        if grasp and np.linalg.norm(ee - scene.object_position()) <= self.layout.grasp_radius:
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
