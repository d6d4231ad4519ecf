"""The PyBullet scene of the Jaco2 grasping task: model loading, layout geometry, kinematic arm moves, fast camera.

The Kinova Jaco2 (j2s6s200) is the URDF shipped by the ``example-robot-data`` distribution; its ``package://`` mesh
paths are rewritten into a temporary copy (the project ships no copy of the model). Physics and contacts always use the
real collision meshes. For the camera, :class:`JacoScene` can hide the real visual meshes (TinyRenderer skips fully
transparent shapes) and draw one box per link instead, fitted to that link's collision mesh and posed from the real
link each frame: a 64x64 frame then costs ~1.5 ms instead of ~20-30 ms (``benchmarks/bench_grasp.py``).
"""

from __future__ import annotations

import functools
import importlib.metadata
import math
import re
import tempfile
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet

__all__ = ["RENDERERS", "CameraSpec", "GraspLayout", "JacoScene", "jaco_urdf_path", "write_resolved_urdf"]

NOT_INSTALLED_ERR = "the Jaco2 model needs the '{distribution}' package (pip install it)"
NO_URDF_ERR = "'{distribution}' is installed but holds no file ending in {suffix!r}"
MESH_PATHS_ERR = "the Jaco2 URDF has mesh paths outside '{prefix}': {paths}"

RENDERERS = ("proxy", "mesh")
_DISTRIBUTION = "example-robot-data"
_URDF_SUFFIX = "kinova_description/robots/kinova.urdf"
_PACKAGE_PREFIX = "package://example-robot-data"
_MOVABLE_JOINTS = (1, 2, 3, 4, 5, 6)
_HAND_LINK = 6
_END_EFFECTOR_LINK = 7
# Hand pointing straight down (found by IK: link 6 sits 16 cm above the end effector).
_HAND_DOWN = pybullet.getQuaternionFromEuler((0.0, math.pi / 2, 0.0))
_IK_SEED = (-1.55, 3.61, 1.23, 0.0, 3.9, 0.02)


@functools.cache  # the lookup lists the distribution's ~1000 files: ~0.1 s of every scene's construction (measured)
def jaco_urdf_path() -> Path:
    """The installed ``kinova.urdf`` of the ``example-robot-data`` distribution.

    Raises:
        FileNotFoundError: the distribution is not installed or lacks the Kinova model.

    Examples:
        >>> jaco_urdf_path().name
        'kinova.urdf'
    """
    try:
        distribution = importlib.metadata.distribution(_DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError as err:
        raise FileNotFoundError(NOT_INSTALLED_ERR.format(distribution=_DISTRIBUTION)) from err
    for file in distribution.files or ():
        if str(file).endswith(_URDF_SUFFIX):
            return Path(distribution.locate_file(file))
    raise FileNotFoundError(NO_URDF_ERR.format(distribution=_DISTRIBUTION, suffix=_URDF_SUFFIX))


def write_resolved_urdf(directory: str | Path) -> Path:
    """Write a copy of the Jaco2 URDF into ``directory`` with ``package://`` mesh paths made absolute.

    Args:
        directory: an existing folder (a scratch dir); the copy is ``directory/kinova.urdf``.

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     text = write_resolved_urdf(tmp).read_text()
        >>> "package://" in text, ".dae" in text
        (False, True)
    """
    source = jaco_urdf_path()
    share_dir = str(source).split("/robots/kinova_description/")[0]
    text = source.read_text().replace(_PACKAGE_PREFIX, share_dir)
    unresolved = re.findall(r"package://[^\"']+", text)
    if unresolved:
        raise ValueError(MESH_PATHS_ERR.format(prefix=_PACKAGE_PREFIX, paths=unresolved[:3]))
    target = Path(directory) / "kinova.urdf"
    target.write_text(text)
    return target


@dataclass(frozen=True)
class GraspLayout:
    """Geometry of the task in metres (world frame: robot base at the origin, table top at ``z = 0``).

    The hand starts above the start spot on one side of a long wall (the obstacle); the object lies on the other side.
    The wall is taller than the workspace ceiling (the start height) except for a gap (a notch, the wall's low part)
    on the straight line from start to object. Two routes: through the gap (short, through the noisy area that fills
    it: a push sideways or down makes the hand touch the wall) or around the wall's inner end near the robot base
    (long, noise-free).

    Attributes:
        step: the end-effector displacement of one discrete move.
        start: initial end-effector position.
        object_center: centre of the cube to grasp; ``object_half``: its half side.
        wall_min, wall_max: opposite corners of the wall's bounding box.
        gap_x: the x range of the gap; gap_height: the wall's height there.
        noisy_min, noisy_max: opposite corners of the noisy area (a box).
        workspace_min, workspace_max: the end-effector target is clamped into this box.
        grasp_radius: the grasp action attaches the object when the end effector is this close to its centre.
        lift_height: success once the grasped object is this far above its resting height.
        reach_radius: ``success_mode="reach"``: success once the end effector is this close to the object centre.

    Examples:
        >>> layout = GraspLayout()
        >>> layout.in_noisy_area((0.45, 0.0, 0.2)), layout.in_noisy_area(layout.start)
        (True, False)
    """

    step: float = 0.10
    start: tuple[float, float, float] = (0.45, -0.20, 0.23)
    object_center: tuple[float, float, float] = (0.45, 0.20, 0.02)
    object_half: float = 0.02
    wall_min: tuple[float, float, float] = (0.25, -0.05, 0.0)
    wall_max: tuple[float, float, float] = (0.80, 0.05, 0.38)
    gap_x: tuple[float, float] = (0.37, 0.53)
    gap_height: float = 0.18
    noisy_min: tuple[float, float, float] = (0.40, -0.15, 0.0)
    noisy_max: tuple[float, float, float] = (0.50, 0.15, 0.40)
    workspace_min: tuple[float, float, float] = (0.15, -0.30, 0.03)
    workspace_max: tuple[float, float, float] = (0.55, 0.30, 0.23)
    table_min: tuple[float, float, float] = (-0.25, -0.50, -0.04)
    table_max: tuple[float, float, float] = (0.95, 0.50, 0.0)
    grasp_radius: float = 0.03
    lift_height: float = 0.08
    reach_radius: float = 0.03

    def wall_boxes(self) -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
        """The wall as three boxes ``(min, max)``: tall part, the low gap, tall part."""
        (x0, y0, z0), (x1, y1, z1) = self.wall_min, self.wall_max
        (g0, g1) = self.gap_x
        return [
            ((x0, y0, z0), (g0, y1, z1)),
            ((g0, y0, z0), (g1, y1, self.gap_height)),
            ((g1, y0, z0), (x1, y1, z1)),
        ]

    def in_noisy_area(self, position) -> bool:
        """Whether ``position`` (x, y, z) lies inside the noisy area (bounds included)."""
        position = np.asarray(position, dtype=np.float64)
        return bool(np.all(position >= self.noisy_min) and np.all(position <= self.noisy_max))

    def clamp(self, position) -> np.ndarray:
        """``position`` clamped into the workspace box."""
        return np.clip(np.asarray(position, dtype=np.float64), self.workspace_min, self.workspace_max)


def _release(client: int) -> None:
    """Disconnect ``client``."""
    try:
        pybullet.disconnect(physicsClientId=client)
    except pybullet.error:
        pass


def _box_center_half(box_min, box_max) -> tuple[list[float], list[float]]:
    low, high = np.asarray(box_min), np.asarray(box_max)
    return ((low + high) / 2).tolist(), ((high - low) / 2).tolist()


@dataclass(frozen=True)
class CameraSpec:
    """A fixed pinhole camera looking at the workspace (the README's grasp section shows the view).

    Attributes:
        eye: camera position; target: the point it looks at; up: image up direction.
        fov_deg: vertical field of view; near, far: clipping distances.
    """

    eye: tuple[float, float, float] = (0.85, 0.0, 1.10)
    target: tuple[float, float, float] = (0.33, 0.0, 0.05)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fov_deg: float = 45.0
    near: float = 0.05
    far: float = 3.0


class JacoScene:
    """One PyBullet DIRECT client holding the Jaco2, the table, the wall (obstacle), the object and the noisy-area mark.

    The arm is positioned kinematically: a move solves IK for the hand pointing down at the target (cached per target,
    see :meth:`joint_angles_for`) and steps the joint angles there in sub-moves of about 1 cm of hand travel; contacts
    with the wall are queried on the real collision meshes after every sub-move (no dynamics are simulated, which keeps
    the env deterministic and cheap). The robot never touches the object or the table physically (collisions filtered):
    the grasp is the modelled one of :meth:`attach_object`, a fixed attachment that carries the object with the hand.

    Args:
        layout: the task geometry.

    Keyword Args:
        renderer: ``"proxy"`` (one box per link for the camera, fast) or ``"mesh"`` (the stock meshes).
        camera: the camera placement.
        scratch_dir: where the resolved URDF copy goes (and stays); when ``None``, a temp dir removed as soon as
            pybullet has read the file, so that a killed process leaves nothing behind.

    Examples:
        >>> scene = JacoScene(GraspLayout(), renderer="proxy")
        >>> scene.reset()
        >>> np.round(scene.end_effector_position(), 2).tolist()
        [0.45, -0.2, 0.23]
        >>> scene.render(64, 64).shape
        (64, 64, 3)
        >>> scene.close()
    """

    RENDERER_ERR = "renderer must be one of {renderers}, got {renderer!r}."
    CLOSED_ERR = "this JacoScene is closed."
    SUBMOVE_LENGTH = 0.01
    IK_ROUNDS = 20
    _CACHE_DECIMALS = 4

    def __init__(
        self,
        layout: GraspLayout,
        *,
        renderer: str = "proxy",
        camera: CameraSpec | None = None,
        scratch_dir: str | Path | None = None,
    ) -> None:
        if renderer not in RENDERERS:
            raise ValueError(self.RENDERER_ERR.format(renderers=RENDERERS, renderer=renderer))
        self.layout = layout
        self.renderer = renderer
        self.camera = camera if camera is not None else CameraSpec()
        self._scratch_dir = None if scratch_dir is None else Path(scratch_dir)
        self._client: int | None = pybullet.connect(pybullet.DIRECT)
        # Also released when the scene is garbage-collected without close().
        self._release = weakref.finalize(self, _release, self._client)
        self._grasp_offset = None
        self._ik_cache: dict[tuple[float, ...], np.ndarray] = {}
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ construction
    def _call(self, function, *args, **kwargs):
        if self._client is None:
            raise RuntimeError(self.CLOSED_ERR)
        return function(*args, **kwargs, physicsClientId=self._client)

    def _static_box(self, box_min, box_max, rgba, *, collide: bool) -> int:
        center, half = _box_center_half(box_min, box_max)
        visual = self._call(pybullet.createVisualShape, pybullet.GEOM_BOX, halfExtents=half, rgbaColor=rgba)
        collision = self._call(pybullet.createCollisionShape, pybullet.GEOM_BOX, halfExtents=half) if collide else -1
        return self._call(pybullet.createMultiBody, 0.0, collision, visual, center)

    def _load_robot(self) -> int:
        if self._scratch_dir is not None:
            return self._call(pybullet.loadURDF, str(write_resolved_urdf(self._scratch_dir)), useFixedBase=True)
        with tempfile.TemporaryDirectory(prefix="jaco_grasp_") as scratch:  # pybullet reads the file once, here
            return self._call(pybullet.loadURDF, str(write_resolved_urdf(scratch)), useFixedBase=True)

    def _build(self) -> None:
        layout = self.layout
        self.robot = self._load_robot()
        self.num_links = self._call(pybullet.getNumJoints, self.robot)
        joint_info = [self._call(pybullet.getJointInfo, self.robot, j) for j in _MOVABLE_JOINTS]
        self._lower = [info[8] for info in joint_info]
        self._upper = [info[9] for info in joint_info]
        self._ranges = [hi - lo for lo, hi in zip(self._lower, self._upper)]

        self.table = self._static_box(layout.table_min, layout.table_max, (0.85, 0.80, 0.70, 1.0), collide=True)
        blue = (0.15, 0.25, 0.85, 1.0)
        self.wall_parts = [self._static_box(low, high, blue, collide=True) for low, high in layout.wall_boxes()]
        # The noisy area drawn as a thin yellow patch on the table, so the camera shows where it lies.
        noisy_floor_min = (layout.noisy_min[0], layout.noisy_min[1], 0.0)
        noisy_floor_max = (min(layout.noisy_max[0], layout.table_max[0]), layout.noisy_max[1], 0.002)
        self.noisy_patch = self._static_box(noisy_floor_min, noisy_floor_max, (0.95, 0.85, 0.2, 1.0), collide=False)

        half = [layout.object_half] * 3
        red = (0.9, 0.1, 0.1, 1.0)
        object_visual = self._call(pybullet.createVisualShape, pybullet.GEOM_BOX, halfExtents=half, rgbaColor=red)
        object_collision = self._call(pybullet.createCollisionShape, pybullet.GEOM_BOX, halfExtents=half)
        # Mass 0: nothing is simulated, the object rests until attached and is then moved with the hand.
        self.object = self._call(pybullet.createMultiBody, 0.0, object_collision, object_visual, layout.object_center)

        for link in range(-1, self.num_links):
            for other in (self.object, self.table):
                self._call(pybullet.setCollisionFilterPair, self.robot, other, link, -1, 0)

        # Joint angles of the start pose, solved from a fixed seed; IK's null space then pulls towards them, which keeps
        # the elbow up on every route.
        self._rest_pose = list(_IK_SEED)
        self._home_joints = np.asarray(self._solve_ik_from(_IK_SEED, layout.start, rounds=2 * self.IK_ROUNDS))
        self._rest_pose = self._home_joints.tolist()

        self._proxies: list[tuple[int, int]] = []
        if self.renderer == "proxy":
            self._build_proxies()
        width_to_height = 1.0
        self._view = self._call(pybullet.computeViewMatrix, self.camera.eye, self.camera.target, self.camera.up)
        self._projection = self._call(
            pybullet.computeProjectionMatrixFOV, self.camera.fov_deg, width_to_height, self.camera.near, self.camera.far
        )

    def _build_proxies(self) -> None:
        """Hide the stock meshes; add one box per link, fitted to its collision mesh (in the link's inertial frame)."""
        finger_links = {
            link
            for link in range(self.num_links)
            if b"finger" in self._call(pybullet.getJointInfo, self.robot, link)[12]
        }
        for link in range(-1, self.num_links):
            self._call(pybullet.changeVisualShape, self.robot, link, rgbaColor=(0, 0, 0, 0))
            if link < 0:
                continue
            num_vertices, vertices = self._call(pybullet.getMeshData, self.robot, link)
            if num_vertices == 0:
                continue
            vertices = np.asarray(vertices)
            center, half = _box_center_half(vertices.min(0), vertices.max(0))
            rgba = (0.75, 0.78, 0.9, 1.0) if link in finger_links else (0.25, 0.25, 0.28, 1.0)
            visual = self._call(
                pybullet.createVisualShape,
                pybullet.GEOM_BOX,
                halfExtents=half,
                rgbaColor=rgba,
                visualFramePosition=center,
            )
            self._proxies.append((link, self._call(pybullet.createMultiBody, 0.0, -1, visual, (0, 0, 0))))

    # ------------------------------------------------------------------ arm
    def _solve_ik_from(self, seed, position, *, rounds: int) -> list[float]:
        """IK for the hand pointing down at ``position``, iterated ``rounds`` times from joint angles ``seed``."""
        self._set_joints(seed)
        for _ in range(rounds):
            solution = self._call(
                pybullet.calculateInverseKinematics,
                self.robot,
                _END_EFFECTOR_LINK,
                list(position),
                _HAND_DOWN,
                lowerLimits=self._lower,
                upperLimits=self._upper,
                jointRanges=self._ranges,
                restPoses=self._rest_pose,
                maxNumIterations=20,
                residualThreshold=1e-4,
            )
            self._set_joints(solution)
        return list(solution)

    def joint_angles_for(self, position) -> np.ndarray:
        """Joint angles placing the end effector at ``position`` (hand down), a function of the position alone.

        Solved from the start pose (so the result does not depend on the path that led there) and cached: targets on
        the action lattice repeat, which makes IK nearly free after the first visit. Leaves the arm where it was.
        """
        key = tuple(np.round(np.asarray(position, dtype=np.float64), self._CACHE_DECIMALS))
        cached = self._ik_cache.get(key)
        if cached is None:
            current = self._joint_angles()
            cached = np.asarray(self._solve_ik_from(self._home_joints, key, rounds=self.IK_ROUNDS))
            self._ik_cache[key] = cached
            self._set_joints(current)
        return cached

    def _set_joints(self, angles) -> None:
        self._call(
            pybullet.resetJointStatesMultiDof, self.robot, list(_MOVABLE_JOINTS), [[float(angle)] for angle in angles]
        )

    def _joint_angles(self) -> np.ndarray:
        states = self._call(pybullet.getJointStates, self.robot, list(_MOVABLE_JOINTS))
        return np.asarray([state[0] for state in states])

    def free_start_positions(self) -> np.ndarray:
        """Lattice points at the start height, ``(n, 3)``: inside the workspace, outside the noisy area, the arm clear
        of the wall and the hand not already above the object (so that every episode needs at least one move)."""
        layout = self.layout
        axes = []
        for axis in range(2):
            low, high, origin = layout.workspace_min[axis], layout.workspace_max[axis], layout.start[axis]
            first = np.ceil((low - origin) / layout.step - 1e-9)
            last = np.floor((high - origin) / layout.step + 1e-9)
            axes.append(origin + np.arange(first, last + 1) * layout.step)
        current = self._joint_angles()
        free = []
        for x in axes[0]:
            for y in axes[1]:
                position = np.array([x, y, layout.start[2]])
                above_object = np.linalg.norm(position[:2] - layout.object_center[:2]) <= layout.grasp_radius
                if above_object or layout.in_noisy_area(position):
                    continue
                self._set_joints(self.joint_angles_for(position))
                if not self.touches_wall():
                    free.append(position)
        self._set_joints(current)
        return np.asarray(free)

    def end_effector_position(self) -> np.ndarray:
        """World position of the end-effector link (between the fingers), shape ``(3,)`` float64."""
        state = self._call(pybullet.getLinkState, self.robot, _END_EFFECTOR_LINK, computeForwardKinematics=True)
        return np.asarray(state[4], dtype=np.float64)

    def touches_wall(self) -> bool:
        """Whether any robot link touches or penetrates the wall (real collision meshes)."""
        return any(self._call(pybullet.getClosestPoints, self.robot, part, 0.0) for part in self.wall_parts)

    def move_end_effector(self, target) -> bool:
        """Move the arm to the joint angles of ``target`` in joint-space sub-moves of about ``SUBMOVE_LENGTH`` each.

        Contacts with the wall are checked after every sub-move; a held object is carried along.

        Returns:
            True when the arm touched the wall on the way (the arm stops at the first contact).
        """
        start_position = self.end_effector_position()
        start_angles = self._joint_angles()
        goal_angles = self.joint_angles_for(target)
        distance = float(np.linalg.norm(np.asarray(target, dtype=np.float64) - start_position))
        num_submoves = max(1, math.ceil(distance / self.SUBMOVE_LENGTH))
        for fraction in np.arange(1, num_submoves + 1) / num_submoves:
            self._set_joints(start_angles + fraction * (goal_angles - start_angles))
            self._carry_object()
            if self.touches_wall():
                return True
        return False

    # ------------------------------------------------------------------ object
    def object_position(self) -> np.ndarray:
        """World position of the object's centre, shape ``(3,)`` float64."""
        return np.asarray(self._call(pybullet.getBasePositionAndOrientation, self.object)[0], dtype=np.float64)

    @property
    def holding_object(self) -> bool:
        """Whether the object is attached to the hand."""
        return self._grasp_offset is not None

    def _hand_pose(self):
        state = self._call(pybullet.getLinkState, self.robot, _HAND_LINK, computeForwardKinematics=True)
        return state[4], state[5]

    def attach_object(self) -> None:
        """Model the grasp: fix the object to the hand, keeping their current relative pose."""
        if self._grasp_offset is not None:
            return
        hand_position, hand_orientation = self._hand_pose()
        inverse = self._call(pybullet.invertTransform, hand_position, hand_orientation)
        object_pose = self._call(pybullet.getBasePositionAndOrientation, self.object)
        self._grasp_offset = self._call(pybullet.multiplyTransforms, *inverse, *object_pose)

    def _carry_object(self) -> None:
        if self._grasp_offset is None:
            return
        pose = self._call(pybullet.multiplyTransforms, *self._hand_pose(), *self._grasp_offset)
        self._call(pybullet.resetBasePositionAndOrientation, self.object, *pose)

    # ------------------------------------------------------------------ episode
    def reset(self, start=None) -> None:
        """Arm to ``start`` (the layout's start when ``None``), object back on the table at rest, no grasp."""
        self._grasp_offset = None
        self._set_joints(self._home_joints if start is None else self.joint_angles_for(start))
        self._call(pybullet.resetBasePositionAndOrientation, self.object, self.layout.object_center, (0, 0, 0, 1))

    def _camera_image(self, width: int, height: int, flags: int):
        if self._proxies:
            links = [link for link, _ in self._proxies]
            states = self._call(pybullet.getLinkStates, self.robot, links, computeForwardKinematics=True)
            for (_, body), state in zip(self._proxies, states):
                # state[0], state[1]: the link's inertial frame, the frame getMeshData's vertices are expressed in.
                self._call(pybullet.resetBasePositionAndOrientation, body, state[0], state[1])
        projection = self._projection
        if width != height:
            camera = self.camera
            projection = self._call(
                pybullet.computeProjectionMatrixFOV, camera.fov_deg, width / height, camera.near, camera.far
            )
        renderer = pybullet.ER_TINY_RENDERER
        return self._call(
            pybullet.getCameraImage, width, height, self._view, projection, renderer=renderer, flags=flags
        )

    def render(self, width: int, height: int) -> np.ndarray:
        """The camera image, uint8 RGB of shape ``(height, width, 3)`` (TinyRenderer, no segmentation mask)."""
        rgba = self._camera_image(width, height, pybullet.ER_NO_SEGMENTATION_MASK)[2]
        return np.ascontiguousarray(np.reshape(rgba, (height, width, 4))[..., :3], dtype=np.uint8)

    def robot_mask(self, width: int, height: int) -> np.ndarray:
        """Bool ``(height, width)``: the camera pixels that show the robot (its proxies or its meshes)."""
        segmentation = np.reshape(self._camera_image(width, height, 0)[4], (height, width))
        bodies = [body for _, body in self._proxies] if self._proxies else [self.robot]
        return np.isin(segmentation, bodies)

    def close(self) -> None:
        """Disconnect the client; safe to call twice."""
        self._release()
        self._client = None
