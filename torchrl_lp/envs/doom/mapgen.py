"""A pure generator for the two-route ViZDoom map: parameters -> UDMF TEXTMAP + DECORATE text -> PWAD bytes.

Layout (Doom units, x east, y north; ``R`` = ``room_size``, ``L`` = ``short_corridor_length``,
``W`` = ``corridor_width``)::

        +-------------------- detour (top corridor) --------------------+
        |  +----+                                               +----+  |
        |  |    |  detour leg                        detour leg |    |  |
    +---+--+----+---+                                       +---+----+--+---+
    |               |                                       |  GOAL room    |
    |  START  >     +========= short corridor ==============+  (blue walls, |
    |               |              |  M  |  monster alcove  |   bright)     |
    +---------------+              +-----+                  +---------------+

The monster stands in an alcove on the south side of the short corridor: through the alcove's mouth it sees (and shoots)
a window of the corridor whose width is set by ``alcove_depth``; it sees neither room nor the detour. Walls are
generated from axis-aligned rectangles (one sector each): shared edges become two-sided lines, the rest one-sided walls,
so any touching, non-overlapping rectangle set yields a valid map (the engine builds the nodes itself).

Examples:
    >>> import tempfile
    >>> from torchrl_lp.envs.doom.mapgen import DoomMapConfig, write_scenario
    >>> with tempfile.TemporaryDirectory() as scratch:
    ...     scenario = write_scenario(DoomMapConfig(), scratch)
    ...     scenario.wad_path.read_bytes()[:4]
    b'PWAD'
    >>> scenario.geometry.goal.contains(*scenario.geometry.goal.center), scenario.geometry.risk_area.contains(0.0, 0.0)
    (True, False)
"""

from __future__ import annotations

import dataclasses
import struct
from collections import defaultdict
from pathlib import Path

__all__ = [
    "DoomMapConfig",
    "MapGeometry",
    "Rect",
    "Scenario",
    "build_geometry",
    "decorate_text",
    "pack_wad",
    "textmap_text",
    "write_scenario",
]

OVERLAP_ERR = "build_geometry: sectors {a} and {b} overlap for {config}."
SEGMENT_ERR = "textmap_text: segment {segment} bounds more than two sectors."
LUMP_NAME_ERR = "pack_wad: lump name {name!r} is longer than 8 characters."
DIRECTORY_ERR = "write_scenario: directory {directory!r} does not exist."

#: DoomEdNum of the DECORATE-defined stationary shooter (any number unused by freedoom2 works).
MONSTER_TYPE = 20001
PLAYER_START_TYPE = 1
MAP_NAME = "MAP01"

#: Textures / flats verified to exist in the bundled freedoom2.wad.
WALL_TEXTURE = "STARTAN2"
GOAL_WALL_TEXTURE = "COMPBLUE"
FLOOR_FLAT = "FLOOR0_1"
CEILING_FLAT = "CEIL1_1"
GOAL_FLOOR_FLAT = "FLAT14"
GOAL_CEILING_FLAT = "GRNLITE1"
CORRIDOR_FLOOR_FLAT = "FLOOR4_8"


@dataclasses.dataclass(frozen=True)
class Rect:
    """An axis-aligned rectangle ``[x0, x1] x [y0, y1]`` in Doom map units."""

    x0: float
    y0: float
    x1: float
    y1: float

    BOUNDS_ERR = "Rect needs x0 < x1 and y0 < y1, got {rect}."

    def __post_init__(self):
        if not (self.x0 < self.x1 and self.y0 < self.y1):
            raise ValueError(self.BOUNDS_ERR.format(rect=self))

    def contains(self, x: float, y: float) -> bool:
        """Whether the point ``(x, y)`` lies inside or on the border."""
        return self.x0 <= x <= self.x1 and self.y0 <= y <= self.y1

    @property
    def center(self) -> tuple[float, float]:
        return ((self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2)

    def overlaps(self, other: Rect) -> bool:
        """Whether the two interiors intersect (touching edges do not count)."""
        return self.x0 < other.x1 and other.x0 < self.x1 and self.y0 < other.y1 and other.y0 < self.y1


@dataclasses.dataclass(frozen=True)
class DoomMapConfig:
    """Parameters of the generated two-route scenario.

    Args:
        room_size: side of the square start and goal rooms.
        short_corridor_length: length of the short corridor joining the rooms (the risky route).
        corridor_width: width of every corridor (the player's diameter is 32).
        detour_clearance: how far north of the rooms the detour's top corridor runs; the long route is about
            ``2 * detour_clearance + short_corridor_length + room_size`` long.
        monster_offset: the monster alcove's position along the short corridor, as a fraction in ``(0, 1)``.
        alcove_depth: depth of the monster's alcove; deeper alcoves narrow the window of corridor it sees.
        alcove_width: width of the alcove's mouth; wider mouths widen the window.
        monster_damage: damage per bullet (the engine multiplies it by a random 1..3).
        monster_spread: horizontal bullet spread in degrees.
        skill: Doom skill level 1..5 (1 and 5 change damage taken).
        episode_timeout_tics: the episode's time limit in tics (35 per second); the env's default ``max_steps`` is
            this divided by its frame skip.
        extra_health_max: the player's initial health is drawn uniformly from ``100 .. 100 + extra_health_max``
            at every reset (the paper's "random initial health"); 0 disables it.

    Examples:
        >>> DoomMapConfig(monster_damage=6).monster_damage
        6
    """

    room_size: int = 256
    short_corridor_length: int = 512
    corridor_width: int = 96
    detour_clearance: int = 256
    monster_offset: float = 0.5
    alcove_depth: int = 64
    alcove_width: int = 128
    monster_damage: int = 9
    monster_spread: float = 8.0
    skill: int = 3
    episode_timeout_tics: int = 2100
    extra_health_max: int = 30

    POSITIVE_ERR = "DoomMapConfig.{name} must be > 0, got {value!r}."
    NON_NEGATIVE_ERR = "DoomMapConfig.{name} must be >= 0, got {value}."
    CORRIDOR_WIDTH_ERR = "DoomMapConfig.corridor_width must lie in [40, room_size], got {corridor_width}."
    MONSTER_OFFSET_ERR = "DoomMapConfig.monster_offset must lie in (0, 1), got {monster_offset}."
    ALCOVE_ERR = (
        "DoomMapConfig: the alcove (width {alcove_width}) at monster_offset {monster_offset} does not fit inside the "
        "short corridor (length {short_corridor_length})."
    )
    SKILL_ERR = "DoomMapConfig.skill must be one of 1..5, got {skill!r}."

    def __post_init__(self):
        positive = (
            "room_size",
            "short_corridor_length",
            "corridor_width",
            "detour_clearance",
            "alcove_depth",
            "alcove_width",
            "monster_damage",
            "episode_timeout_tics",
        )
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(self.POSITIVE_ERR.format(name=name, value=getattr(self, name)))
        if self.corridor_width < 40 or self.corridor_width > self.room_size:
            raise ValueError(self.CORRIDOR_WIDTH_ERR.format(corridor_width=self.corridor_width))
        if not 0.0 < self.monster_offset < 1.0:
            raise ValueError(self.MONSTER_OFFSET_ERR.format(monster_offset=self.monster_offset))
        half_alcove = self.alcove_width / 2
        centre = self.monster_offset * self.short_corridor_length
        if centre - half_alcove <= 0 or centre + half_alcove >= self.short_corridor_length:
            raise ValueError(
                self.ALCOVE_ERR.format(
                    alcove_width=self.alcove_width,
                    monster_offset=self.monster_offset,
                    short_corridor_length=self.short_corridor_length,
                )
            )
        if self.skill not in (1, 2, 3, 4, 5):
            raise ValueError(self.SKILL_ERR.format(skill=self.skill))
        if self.extra_health_max < 0:
            raise ValueError(self.NON_NEGATIVE_ERR.format(name="extra_health_max", value=self.extra_health_max))
        if self.monster_spread < 0:
            raise ValueError(self.NON_NEGATIVE_ERR.format(name="monster_spread", value=self.monster_spread))


@dataclasses.dataclass(frozen=True)
class MapGeometry:
    """What the env and the scripted controllers need to know about a generated map.

    ``sectors`` lists ``(rectangle, style)`` pairs, ``style`` one of ``"room"``, ``"corridor"``, ``"goal"``,
    ``"alcove"``. ``short_route`` / ``long_route`` are waypoints from the start to the goal room's centre.
    """

    sectors: tuple[tuple[Rect, str], ...]
    start: tuple[float, float]
    start_angle: int
    goal: Rect
    risk_area: Rect
    monster: tuple[float, float]
    short_route: tuple[tuple[float, float], ...]
    long_route: tuple[tuple[float, float], ...]

    @property
    def bounds(self) -> Rect:
        """The bounding box of all sectors."""
        rects = [rect for rect, _ in self.sectors]
        return Rect(
            min(r.x0 for r in rects), min(r.y0 for r in rects), max(r.x1 for r in rects), max(r.y1 for r in rects)
        )


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A written scenario: the PWAD on disk, its config and geometry."""

    wad_path: Path
    config: DoomMapConfig
    geometry: MapGeometry


def build_geometry(config: DoomMapConfig) -> MapGeometry:
    """Lay out the rooms, corridors and alcove for ``config`` (pure)."""
    size, length, width, clear = (
        config.room_size,
        config.short_corridor_length,
        config.corridor_width,
        config.detour_clearance,
    )
    mid = size / 2
    half = width / 2
    start_room = Rect(0, 0, size, size)
    corridor = Rect(size, mid - half, size + length, mid + half)
    goal_room = Rect(size + length, 0, 2 * size + length, size)
    alcove_x = size + config.monster_offset * length
    alcove = Rect(
        alcove_x - config.alcove_width / 2,
        mid - half - config.alcove_depth,
        alcove_x + config.alcove_width / 2,
        mid - half,
    )
    west_leg_x = mid
    east_leg_x = size + length + mid
    west_leg = Rect(west_leg_x - half, size, west_leg_x + half, size + clear)
    east_leg = Rect(east_leg_x - half, size, east_leg_x + half, size + clear)
    top = Rect(west_leg_x - half, size + clear, east_leg_x + half, size + clear + width)
    sectors = (
        (start_room, "room"),
        (corridor, "corridor"),
        (goal_room, "goal"),
        (alcove, "alcove"),
        (west_leg, "corridor"),
        (top, "corridor"),
        (east_leg, "corridor"),
    )
    for i, (a, _) in enumerate(sectors):
        for b, _ in sectors[i + 1 :]:
            if a.overlaps(b):
                raise ValueError(OVERLAP_ERR.format(a=a, b=b, config=config))
    # The start sits below the detour's first leg: the long route begins with a turn in place, not a corner to round.
    start = (mid, mid)
    goal_centre = goal_room.center
    top_y = size + clear + half
    return MapGeometry(
        sectors=sectors,
        start=start,
        start_angle=0,
        goal=goal_room,
        risk_area=corridor,
        # The monster stands near the back wall of its alcove, clear of the walls by more than its radius (20).
        monster=(alcove_x, alcove.y0 + 24),
        short_route=(start, (size, mid), (size + length, mid), goal_centre),
        long_route=(start, (west_leg_x, top_y), (east_leg_x, top_y), (east_leg_x, size), goal_centre),
    )


def _style_textures(style: str) -> dict[str, object]:
    if style == "goal":
        return {"wall": GOAL_WALL_TEXTURE, "floor": GOAL_FLOOR_FLAT, "ceiling": GOAL_CEILING_FLAT, "light": 255}
    if style == "corridor":
        return {"wall": WALL_TEXTURE, "floor": CORRIDOR_FLOOR_FLAT, "ceiling": CEILING_FLAT, "light": 176}
    return {"wall": WALL_TEXTURE, "floor": FLOOR_FLAT, "ceiling": CEILING_FLAT, "light": 160}


def _boundary_segments(rects: list[Rect]):
    """Split every rectangle edge at all corners lying on it; map each elementary segment to the rectangles it bounds.

    Edges are walked clockwise (in a y-up frame), so a rectangle's interior lies on the right of each directed segment:
    the side Doom calls the front.
    """
    corners = {(x, y) for r in rects for x in (r.x0, r.x1) for y in (r.y0, r.y1)}
    owners: dict[frozenset, list[tuple[int, tuple, tuple]]] = defaultdict(list)
    for index, r in enumerate(rects):
        clockwise = [(r.x0, r.y0), (r.x0, r.y1), (r.x1, r.y1), (r.x1, r.y0)]
        for p, q in zip(clockwise, clockwise[1:] + clockwise[:1]):
            vertical = p[0] == q[0]
            lo, hi = sorted((p[1], q[1]) if vertical else (p[0], q[0]))
            cuts = {lo, hi} | {
                (c[1] if vertical else c[0])
                for c in corners
                if (c[0] == p[0] if vertical else c[1] == p[1]) and lo < (c[1] if vertical else c[0]) < hi
            }
            points = [(p[0], t) if vertical else (t, p[1]) for t in sorted(cuts)]
            forward = (q[1] > p[1]) if vertical else (q[0] > p[0])
            if not forward:
                points.reverse()
            for a, b in zip(points, points[1:]):
                owners[frozenset((a, b))].append((index, a, b))
    return owners


def textmap_text(config: DoomMapConfig, geometry: MapGeometry | None = None) -> str:
    """The UDMF ``TEXTMAP`` lump (namespace ``zdoom``) for ``config``."""
    geometry = geometry or build_geometry(config)
    rects = [rect for rect, _ in geometry.sectors]
    styles = [_style_textures(style) for _, style in geometry.sectors]
    vertex_ids: dict[tuple, int] = {}
    vertices, linedefs, sidedefs = [], [], []

    def vertex(point):
        if point not in vertex_ids:
            vertex_ids[point] = len(vertices)
            vertices.append(f"vertex {{ x = {float(point[0])}; y = {float(point[1])}; }}")
        return vertex_ids[point]

    def sidedef(sector: int, texture: str | None) -> int:
        middle = f' texturemiddle = "{texture}";' if texture else ""
        sidedefs.append(f"sidedef {{ sector = {sector};{middle} }}")
        return len(sidedefs) - 1

    owners = _boundary_segments(rects)
    for key in sorted(owners, key=lambda k: sorted(k)):
        sides = owners[key]
        if len(sides) > 2:
            raise ValueError(SEGMENT_ERR.format(segment=sorted(key)))
        front_index, a, b = sides[0]
        v1, v2 = vertex(a), vertex(b)
        if len(sides) == 1:
            front = sidedef(front_index, styles[front_index]["wall"])
            linedefs.append(f"linedef {{ v1 = {v1}; v2 = {v2}; sidefront = {front}; blocking = true; }}")
        else:
            back_index = sides[1][0]
            front, back = sidedef(front_index, None), sidedef(back_index, None)
            linedefs.append(
                f"linedef {{ v1 = {v1}; v2 = {v2}; sidefront = {front}; sideback = {back}; twosided = true; }}"
            )
    sectors = [
        f'sector {{ heightfloor = 0; heightceiling = 128; texturefloor = "{s["floor"]}"; '
        f'textureceiling = "{s["ceiling"]}"; lightlevel = {s["light"]}; }}'
        for s in styles
    ]
    flags = (
        "skill1 = true; skill2 = true; skill3 = true; skill4 = true; skill5 = true; "
        "single = true; coop = true; dm = true;"
    )
    things = [
        f"thing {{ x = {float(geometry.start[0])}; y = {float(geometry.start[1])}; type = {PLAYER_START_TYPE}; "
        f"angle = {geometry.start_angle}; {flags} }}",
        # Facing north: out of the alcove's mouth into the corridor.
        f"thing {{ x = {float(geometry.monster[0])}; y = {float(geometry.monster[1])}; type = {MONSTER_TYPE}; "
        f"angle = 90; {flags} }}",
    ]
    return "\n".join(['namespace = "zdoom";', *vertices, *sidedefs, *linedefs, *sectors, *things]) + "\n"


def decorate_text(config: DoomMapConfig) -> str:
    """The ``DECORATE`` lump: a stationary zombieman that fires chaingun-style while it sees its target.

    Stock monsters barely shoot when they cannot move (A_Chase rarely reaches its attack check), so this one's See state
    only checks line of sight and its Missile state refires like a chaingunner.
    """
    return (
        f"actor LPTurret : ZombieMan {MONSTER_TYPE}\n"
        "{\n"
        "  Speed 0\n"
        "  +NEVERRESPAWN\n"
        "  +LOOKALLAROUND\n"
        "  States\n"
        "  {\n"
        "  See:\n"
        '    POSS A 2 A_JumpIfTargetInLOS("Missile")\n'
        "    Loop\n"
        "  Missile:\n"
        "    POSS E 6 A_FaceTarget\n"
        "  Fire:\n"
        f"    POSS F 3 Bright A_CustomBulletAttack({float(config.monster_spread)}, 0, 1, {config.monster_damage}, "
        '"BulletPuff")\n'
        "    POSS E 3 A_CPosRefire\n"
        "    Goto Fire\n"
        "  }\n"
        "}\n"
    )


def pack_wad(lumps: list[tuple[str, bytes]]) -> bytes:
    """Pack named lumps into PWAD bytes (header ``<4sii``, directory entries ``<ii8s``)."""
    header_size = 12
    body = b"".join(data for _, data in lumps)
    directory, offset = [], header_size
    for name, data in lumps:
        encoded = name.encode("ascii")
        if len(encoded) > 8:
            raise ValueError(LUMP_NAME_ERR.format(name=name))
        directory.append(struct.pack("<ii8s", offset, len(data), encoded))
        offset += len(data)
    return struct.pack("<4sii", b"PWAD", len(lumps), header_size + len(body)) + body + b"".join(directory)


def write_scenario(config: DoomMapConfig, directory: str | Path) -> Scenario:
    """Write ``two_routes.wad`` for ``config`` into ``directory`` (which must exist) and return it with its geometry."""
    directory = Path(directory)
    if not directory.is_dir():
        raise ValueError(DIRECTORY_ERR.format(directory=str(directory)))
    geometry = build_geometry(config)
    wad = pack_wad(
        [
            (MAP_NAME, b""),
            ("TEXTMAP", textmap_text(config, geometry).encode("ascii")),
            ("ENDMAP", b""),
            ("DECORATE", decorate_text(config).encode("ascii")),
        ]
    )
    path = directory / "two_routes.wad"
    path.write_bytes(wad)
    return Scenario(wad_path=path, config=config, geometry=geometry)
