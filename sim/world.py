"""Worlds as data: walls, landmarks, moving people, named places and the robot's start pose.

`teachbot sim --world NAME|FILE` loads one of these JSON files (the shipped ones live in
`sim/worlds/`). They set the scenes of the paper's examples: `follow_sign` for §5.1 / Figure 4,
`get_coffee` and `get_coffee_closed` for §5.2 / Figure 5, and `empty` for tests.

File format (version 1; angles in degrees in files, radians in code; lengths in meters):

    {"format": "teachbot-world", "version": 1, "name": "...", "description": "...",
     "robot": {"x": 0, "y": 0, "theta_deg": 0},
     "walls": [{"from": [x, y], "to": [x, y], "thickness": 0.1, "height": 2.0}],
     "landmarks": [{"id": 1, "x": 2, "y": 0, "z": 0.8, "facing_deg": 180}],
     "movers": [{"name": "person", "radius": 0.2, "height": 1.7, "speed": 0.3,
                 "start_delay": 2.0, "path": [{"x": 1, "y": 0, "pause": 0}, ...],
                 "sign": {"id": 1, "z": 0.8}}],
     "places": {"counter": {"x": 9.5, "y": 5, "theta_deg": 90}}}

Several robots in one world (`teachbot sim --robots cobot1,cobot2`) start where `start_poses`
puts them: at the place named after the robot when the world has one (`"places": {"cobot2":
{...}}`), else the first at `robot` and the others beside it, FLEET_SPACING_M apart, alternately
to its left and right (the second 1 m to the left, the third 1 m to the right, ...).

A landmark's `facing_deg` is the direction its printed face looks (its normal); its `x, y, z` is
the centre of the black marker square. A mover walks its path at `speed`, turning towards each
waypoint, pausing `pause` seconds there; its sign (a landmark) is on its back, facing backwards.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from api import jsonio
from api.errors import JSONFormatError, WorldError
from api.ranges import Range, shown
from api.robot import Pose2D

FORMAT = "teachbot-world"
VERSION = 1
WORLDS_FOLDER = "worlds"  # inside the sim package (package data)
DEFAULT_LANDMARK_Z_M = 0.8
MAX_WORLD_NUMBER = 1e5  # any number in a world file (m, deg, m/s, s); more is a mistake
WORLD_NUMBER = Range(-MAX_WORLD_NUMBER, MAX_WORLD_NUMBER)
FLEET_SPACING_M = 1.0  # between the start poses of robots that share a world (see above)


@dataclass(frozen=True)
class Wall:
    """A straight wall segment from `start` to `end` (meters), as a box of given thickness."""

    start: tuple[float, float]
    end: tuple[float, float]
    thickness: float = 0.1
    height: float = 2.0

    @property
    def length(self) -> float:
        return math.dist(self.start, self.end)

    @property
    def yaw(self) -> float:
        return math.atan2(self.end[1] - self.start[1], self.end[0] - self.start[0])

    @property
    def centre(self) -> tuple[float, float]:
        return ((self.start[0] + self.end[0]) / 2, (self.start[1] + self.end[1]) / 2)


@dataclass(frozen=True)
class Landmark:
    """A numbered ArUco marker on a flat panel; `facing` (radians) is the face's normal."""

    id: int
    x: float
    y: float
    z: float = DEFAULT_LANDMARK_Z_M
    facing: float = 0.0


@dataclass(frozen=True)
class Waypoint:
    x: float
    y: float
    pause: float = 0.0  # seconds to stand still on arrival


@dataclass(frozen=True)
class Mover:
    """A person (a cylinder) walking a scripted path, optionally carrying a sign on their back."""

    name: str
    path: tuple[Waypoint, ...]
    speed: float = 0.3  # m/s walking speed
    turn_rate: float = 1.5  # rad/s when turning towards the next waypoint
    radius: float = 0.2
    height: float = 1.7
    start_delay: float = 0.0  # seconds standing at the first waypoint before walking
    loop: bool = False
    sign_id: int | None = None
    sign_z: float = DEFAULT_LANDMARK_Z_M


@dataclass(frozen=True)
class World:
    name: str
    robot: Pose2D
    walls: tuple[Wall, ...] = ()
    landmarks: tuple[Landmark, ...] = ()
    movers: tuple[Mover, ...] = ()
    places: dict[str, Pose2D] = field(default_factory=dict)
    description: str = ""
    source: str = "<memory>"

    def landmark(self, landmark_id: int) -> Landmark | None:
        return next((m for m in self.landmarks if m.id == landmark_id), None)

    def landmark_ids(self) -> list[int]:
        ids = [m.id for m in self.landmarks] + [m.sign_id for m in self.movers if m.sign_id is not None]
        return sorted(ids)


def start_poses(world: World, names: list[str]) -> list[Pose2D]:
    """Where each of these robots starts in `world` (see the module docstring)."""
    start, poses = world.robot, []
    left = (-math.sin(start.theta), math.cos(start.theta))
    for index, name in enumerate(names):
        if name in world.places:
            poses.append(world.places[name])
            continue
        side = (index + 1) // 2 * (1 if index % 2 else -1) * FLEET_SPACING_M
        poses.append(Pose2D(start.x + side * left[0], start.y + side * left[1], start.theta))
    return poses


def world_names() -> list[str]:
    """The shipped worlds, by name."""
    folder = resources.files("sim") / WORLDS_FOLDER
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".json"))


def world_path(name_or_path: str | Path) -> Path:
    """A shipped world's file by name, or the given file path."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".json" or candidate.exists() or "/" in str(name_or_path):
        if not candidate.is_file():
            raise WorldError(f"world file {candidate} does not exist")
        return candidate
    shipped = resources.files("sim") / WORLDS_FOLDER / f"{name_or_path}.json"
    if not shipped.is_file():
        raise WorldError(f"no world named {name_or_path!r}; shipped worlds are "
                         f"{', '.join(world_names())} (or give a path to a .json file)")
    return Path(str(shipped))


def load_world(name_or_path: str | Path) -> World:
    """Load and validate a world by name (sim/worlds/NAME.json) or file path."""
    path = world_path(name_or_path)
    try:
        data = jsonio.loads(path.read_bytes())
    except OSError as error:
        raise WorldError(f"{path}: cannot read the world file ({error})") from None
    except JSONFormatError as error:
        raise WorldError(f"{path}: not a strict JSON file ({error})") from None
    return world_from_dict(data, str(path))


class _Reader:
    """Checks one JSON object of a world file, with the file and key path in every message."""

    def __init__(self, source: str, where: str, data: Any, allowed: tuple[str, ...],
                 required: tuple[str, ...] = ()):
        self.source, self.where = source, where
        if not isinstance(data, dict):
            self.fail(f"expected an object, got {type(data).__name__}")
        unknown = sorted(set(data) - set(allowed))
        if unknown:
            self.fail(f"unknown key(s) {', '.join(unknown)}; allowed keys are {', '.join(allowed)}")
        missing = [k for k in required if k not in data]
        if missing:
            self.fail(f"missing key(s) {', '.join(missing)}")
        self.data = data

    def fail(self, message: str):
        raise WorldError(f"{self.source}: {self.where}: {message}")

    def number(self, key: str, default: float | None = None) -> float:
        value = self.data.get(key, default)
        if not _in_range(value):
            self.fail(f"{key!r} must be a finite number within ±{MAX_WORLD_NUMBER:g}, "
                      f"got {shown(value)}")
        return float(value) + 0.0

    def point(self, key: str) -> tuple[float, float]:
        value = self.data.get(key)
        if not isinstance(value, list) or len(value) != 2 or not all(map(_in_range, value)):
            self.fail(f"{key!r} must be [x, y] in meters within ±{MAX_WORLD_NUMBER:g}, "
                      f"got {shown(value)}")
        return (float(value[0]) + 0.0, float(value[1]) + 0.0)

    def flag(self, key: str, default: bool) -> bool:
        value = self.data.get(key, default)
        if not isinstance(value, bool):
            self.fail(f"{key!r} must be true or false, got {shown(value)}")
        return value

    def items(self, key: str) -> list:
        value = self.data.get(key, [])
        if not isinstance(value, list):
            self.fail(f"{key!r} must be a list")
        return value


def _in_range(value: Any) -> bool:
    """A JSON number (not a bool), finite and within ±MAX_WORLD_NUMBER (exact for huge ints)."""
    return value in WORLD_NUMBER  # False for NaN and infinities


def _pose(source: str, where: str, data: Any) -> Pose2D:
    reader = _Reader(source, where, data, ("x", "y", "theta_deg"), ("x", "y"))
    return Pose2D(reader.number("x"), reader.number("y"), math.radians(reader.number("theta_deg", 0.0)))


def world_from_dict(data: Any, source: str = "<memory>") -> World:
    top = _Reader(source, "top level", data,
                  ("format", "version", "name", "description", "robot", "walls", "landmarks",
                   "movers", "places"), ("format", "version", "name", "robot"))
    if data["format"] != FORMAT or data["version"] != VERSION:
        top.fail(f"format must be {FORMAT!r} version {VERSION}, got {data['format']!r} "
                 f"version {data['version']!r}")
    walls = []
    for i, item in enumerate(top.items("walls")):
        r = _Reader(source, f"walls[{i}]", item, ("from", "to", "thickness", "height", "note"),
                    ("from", "to"))
        wall = Wall(r.point("from"), r.point("to"), r.number("thickness", 0.1), r.number("height", 2.0))
        if wall.length <= 0 or wall.thickness <= 0 or wall.height <= 0:
            r.fail("a wall needs a positive length, thickness and height")
        walls.append(wall)
    landmarks = []
    for i, item in enumerate(top.items("landmarks")):
        r = _Reader(source, f"landmarks[{i}]", item, ("id", "x", "y", "z", "facing_deg", "note"),
                    ("id", "x", "y", "facing_deg"))
        landmarks.append(Landmark(_marker_id(r, item["id"]), r.number("x"), r.number("y"),
                                  r.number("z", DEFAULT_LANDMARK_Z_M),
                                  math.radians(r.number("facing_deg"))))
    movers = []
    for i, item in enumerate(top.items("movers")):
        r = _Reader(source, f"movers[{i}]", item,
                    ("name", "path", "speed", "turn_rate_deg", "radius", "height", "start_delay",
                     "loop", "sign", "note"), ("name", "path"))
        path = []
        for j, point in enumerate(r.items("path")):
            pr = _Reader(source, f"movers[{i}].path[{j}]", point, ("x", "y", "pause"), ("x", "y"))
            path.append(Waypoint(pr.number("x"), pr.number("y"), pr.number("pause", 0.0)))
        if not path:
            r.fail("a mover needs at least one waypoint")
        sign_id, sign_z = None, DEFAULT_LANDMARK_Z_M
        if "sign" in item:
            sr = _Reader(source, f"movers[{i}].sign", item["sign"], ("id", "z"), ("id",))
            sign_id, sign_z = _marker_id(sr, item["sign"]["id"]), sr.number("z", DEFAULT_LANDMARK_Z_M)
        movers.append(Mover(str(item["name"]), tuple(path), r.number("speed", 0.3),
                            math.radians(r.number("turn_rate_deg", 90.0)), r.number("radius", 0.2),
                            r.number("height", 1.7), r.number("start_delay", 0.0),
                            r.flag("loop", False), sign_id, sign_z))
    places_data = data.get("places", {})
    if not isinstance(places_data, dict):
        top.fail("'places' must be an object of name -> {x, y, theta_deg}")
    places = {str(k): _pose(source, f"places.{k}", v) for k, v in places_data.items()}
    world = World(str(data["name"]), _pose(source, "robot", data["robot"]), tuple(walls),
                  tuple(landmarks), tuple(movers), places, str(data.get("description", "")), source)
    ids = world.landmark_ids()
    if len(ids) != len(set(ids)):
        top.fail(f"landmark ids must be unique, got {ids}")
    return world


def _marker_id(reader: _Reader, value: Any) -> int:
    from sim.perception import MAX_MARKER_ID  # the dictionary's size bounds the ids

    if value not in Range(0, MAX_MARKER_ID, integer=True):
        reader.fail(f"landmark id must be an integer 0..{MAX_MARKER_ID}, got {shown(value)}")
    return value
