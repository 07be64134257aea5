"""The robot API: zenoh key expressions and message types the sim serves and the executor uses.

This is the project's robot interface (issue 3's table; contracts §4). It sits between
`executor/` and `sim/` and is deliberately free of pybullet and zenoh, so any process (and any
real robot that serves the same keys) can import it. Everything lives under
`teachbot/robot/<name>/<leaf>`; payloads are UTF-8 JSON objects except `camera` (JPEG bytes).

Units: meters, radians, m/s, rad/s, seconds of SIM time (`t`). Angles follow REP-103: x forward,
y left, z up, counter-clockwise positive. Landmark `distance` is measured from the robot BODY
(the edge of its round footprint, `ROBOT_RADIUS_M`) to the marker centre, in the plane (§7 of the
team contracts: "0.1 meters from landmark 1" means the robot's front is 10 cm from the sign).

The paper's CoBot (§4) serves the same primitives over ROS: Move(dx, dy, dtheta, vt, vr) run by
the robot's own controller, and AR tags recognised at 30 Hz, converted to the base frame because
people speak relative to the robot body.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields
from enum import StrEnum
from typing import Any

from graph.errors import TeachbotError

PREFIX = "teachbot/robot"
DEFAULT_ROBOT = "cobot"


class Leaf(StrEnum):
    """The last part of every robot key expression."""

    CMD_VEL = "cmd_vel"  # subscriber: Twist, base frame, watchdog WATCHDOG_S
    MOVE = "move"  # queryable: MoveRequest -> MoveReply (after the motion ends)
    STOP = "stop"  # subscriber: EStop, latching
    STATE = "state"  # publisher: RobotState (odometry), STATE_RATE_HZ
    LANDMARKS = "landmarks"  # publisher: Landmarks (perception from the camera), PERCEPTION_RATE_HZ
    CAMERA = "camera"  # queryable: latest frame, JPEG bytes
    TRUTH = "truth"  # publisher: Truth (ground truth, for tests only; executors must never read it)
    ALIVE = "alive"  # liveliness token, present while the robot process runs


CMD_VEL = Leaf.CMD_VEL
MOVE = Leaf.MOVE
STOP = Leaf.STOP
STATE = Leaf.STATE
LANDMARKS = Leaf.LANDMARKS
CAMERA = Leaf.CAMERA
TRUTH = Leaf.TRUTH
ALIVE = Leaf.ALIVE

# The robot's published limits (the sim enforces them; a real robot would publish its own).
ROBOT_RADIUS_M = 0.25  # round footprint; landmark distance is measured from this edge
MAX_LINEAR_SPEED_MPS = 0.75  # |(vx, vy)|
MAX_ANGULAR_SPEED_RADPS = 1.0  # |wz|
MAX_LINEAR_ACCEL_MPS2 = 1.0
MAX_ANGULAR_ACCEL_RADPS2 = 2.0
BRAKE_LINEAR_DECEL_MPS2 = 10.0  # watchdog and e-stop stops
BRAKE_ANGULAR_DECEL_RADPS2 = 20.0
WATCHDOG_S = 0.5  # cmd_vel silence (sim time) after which the base stops
STATE_RATE_HZ = 60.0
PERCEPTION_RATE_HZ = 30.0
MAX_MOVE_DISTANCE_M = 100.0  # larger |dx|, |dy| in a move request are refused
MAX_MOVE_ROTATION_RAD = 8 * math.pi  # larger |dtheta| is refused (four full turns)


class RobotError(TeachbotError):
    """A robot-side failure: the robot is not there, a reply timed out, a request was refused."""


class MessageError(RobotError):
    """A payload that is not a valid message: names the message, the key and what is allowed."""


def robot_key(name: str, leaf: Leaf | str) -> str:
    """`teachbot/robot/<name>/<leaf>`; `name` must be a single key-expression chunk."""
    if not name or any(c in name for c in "/*$?#") or name != name.strip():
        raise RobotError(f"robot name {name!r} must be one non-empty key chunk without / * $ ? #")
    return f"{PREFIX}/{name}/{Leaf(leaf)}"


def wrap_angle(angle_rad: float) -> float:
    """An angle in (-pi, pi]."""
    wrapped = math.atan2(math.sin(angle_rad), math.cos(angle_rad))
    return math.pi if wrapped == -math.pi else wrapped


def _finite(message: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MessageError(f"{message}: {key!r} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise MessageError(f"{message}: {key!r} must be finite, got {value!r}")
    return value


def _object(message: str, data: Any, allowed: tuple[str, ...], required: tuple[str, ...] = ()) -> dict:
    if not isinstance(data, dict):
        raise MessageError(f"{message}: expected a JSON object, got {type(data).__name__}")
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise MessageError(f"{message}: unknown key(s) {', '.join(unknown)}; "
                           f"allowed keys are {', '.join(allowed)}")
    missing = [key for key in required if key not in data]
    if missing:
        raise MessageError(f"{message}: missing key(s) {', '.join(missing)}")
    return data


def decode_json(payload: bytes | bytearray | memoryview | str, message: str) -> Any:
    """Parse a JSON payload, raising MessageError (never another exception) when it is not JSON."""
    try:
        text = payload if isinstance(payload, str) else bytes(payload).decode("utf-8")
        return json.loads(text, parse_constant=lambda c: float(c))  # NaN/Infinity rejected later
    except (UnicodeDecodeError, ValueError, RecursionError) as error:
        raise MessageError(f"{message}: payload is not JSON ({error})") from None


def encode(message: Any) -> bytes:
    """A message (anything with to_dict) as compact UTF-8 JSON bytes."""
    return json.dumps(message.to_dict(), separators=(",", ":"), allow_nan=False).encode()


@dataclass(frozen=True)
class Pose2D:
    """A planar pose: x, y in meters, theta in radians (wrapped to (-pi, pi] on the wire)."""

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0

    def to_dict(self) -> dict:
        return {"x": self.x, "y": self.y, "theta": self.theta}

    @classmethod
    def from_dict(cls, data: Any, message: str = "pose") -> Pose2D:
        data = _object(message, data, ("x", "y", "theta"), ("x", "y", "theta"))
        return cls(*(_finite(message, k, data[k]) for k in ("x", "y", "theta")))


@dataclass(frozen=True)
class Twist:
    """A base-frame velocity command or measurement: vx forward, vy left (m/s), wz left (rad/s).

    The payload of `cmd_vel`: `{"vx": m/s, "vy": m/s, "wz": rad/s}`; absent keys are 0.
    """

    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0

    KEYS = ("vx", "vy", "wz")

    def to_dict(self) -> dict:
        return {"vx": self.vx, "vy": self.vy, "wz": self.wz}

    @classmethod
    def from_dict(cls, data: Any, message: str = "cmd_vel") -> Twist:
        data = _object(message, data, cls.KEYS)
        return cls(*(_finite(message, k, data.get(k, 0.0)) for k in cls.KEYS))


CmdVel = Twist


@dataclass(frozen=True)
class MoveRequest:
    """The `move` query payload: Move(dx, dy, dtheta, vt, vr) of §3.4.

    dx, dy: meters in the base frame at the start of the motion; dtheta: radians, left positive
    (not wrapped: 2*pi is a full turn); vt (m/s) and vr (rad/s): the speed caps for this motion,
    further capped by the robot's limits. Absent keys default as in `graph.vertices.Move`.
    """

    dx: float = 0.0
    dy: float = 0.0
    dtheta: float = 0.0
    vt: float = 0.5
    vr: float = 0.5

    KEYS = ("dx", "dy", "dtheta", "vt", "vr")

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.KEYS}

    @classmethod
    def from_dict(cls, data: Any, message: str = "move") -> MoveRequest:
        data = _object(message, data, cls.KEYS)
        values = {k: _finite(message, k, data[k]) for k in cls.KEYS if k in data}
        request = cls(**values)
        request.check(message)
        return request

    def check(self, message: str = "move") -> None:
        """Refuse requests the robot cannot do: huge displacements, a speed cap that is not > 0."""
        if math.hypot(self.dx, self.dy) > MAX_MOVE_DISTANCE_M:
            raise MessageError(f"{message}: displacement {math.hypot(self.dx, self.dy):g} m is "
                               f"more than {MAX_MOVE_DISTANCE_M:g} m")
        if abs(self.dtheta) > MAX_MOVE_ROTATION_RAD:
            raise MessageError(f"{message}: rotation {self.dtheta:g} rad is more than "
                               f"{MAX_MOVE_ROTATION_RAD:g} rad")
        if (self.dx or self.dy) and self.vt <= 0:
            raise MessageError(f"{message}: vt must be > 0 m/s to translate, got {self.vt:g}")
        if self.dtheta and self.vr <= 0:
            raise MessageError(f"{message}: vr must be > 0 rad/s to rotate, got {self.vr:g}")


class MoveStatus(StrEnum):
    """How a move ended. Only DONE is a success; the others come with `error` text."""

    DONE = "done"
    BLOCKED = "blocked"  # a wall (or another body) is in the way; the robot stopped in front of it
    ESTOPPED = "estopped"  # the e-stop latched during the move, or was latched when it came
    CANCELLED = "cancelled"  # a newer move or a cmd_vel took over
    REJECTED = "rejected"  # the request was malformed or out of range (see `error`)
    SHUTDOWN = "shutdown"  # the robot process is shutting down


@dataclass(frozen=True)
class MoveReply:
    """The reply to `move`: sent when the motion ends, however it ends (never an exception).

    `pose` is the odometry pose at the end, `t` the sim time, `error` a human-readable reason
    when `status` is not "done".
    """

    status: MoveStatus
    pose: Pose2D
    t: float
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.status is MoveStatus.DONE

    def to_dict(self) -> dict:
        return {"ok": self.ok, "status": str(self.status), "pose": self.pose.to_dict(),
                "t": self.t, "error": self.error}

    @classmethod
    def from_dict(cls, data: Any, message: str = "move reply") -> MoveReply:
        data = _object(message, data, ("ok", "status", "pose", "t", "error"), ("status", "pose", "t"))
        try:
            status = MoveStatus(data["status"])
        except ValueError:
            raise MessageError(f"{message}: status {data['status']!r} is not one of "
                               f"{', '.join(MoveStatus)}") from None
        return cls(status, Pose2D.from_dict(data["pose"], f"{message} pose"),
                   _finite(message, "t", data["t"]), data.get("error"))


@dataclass(frozen=True)
class EStop:
    """The `stop` payload: `{"estop": true}` latches, `{"estop": false}` releases (restarts nothing)."""

    estop: bool = True

    def to_dict(self) -> dict:
        return {"estop": self.estop}

    @classmethod
    def from_dict(cls, data: Any, message: str = "stop") -> EStop:
        data = _object(message, data, ("estop",), ("estop",))
        if not isinstance(data["estop"], bool):
            raise MessageError(f"{message}: 'estop' must be true or false, got {data['estop']!r}")
        return cls(data["estop"])


@dataclass(frozen=True)
class RobotState:
    """The `state` payload (odometry): sim time, pose in the odometry frame, base-frame velocity."""

    t: float
    pose: Pose2D
    vel: Twist
    estop: bool = False
    moving: bool = False  # a `move` is in progress

    def to_dict(self) -> dict:
        return {"t": self.t, "pose": self.pose.to_dict(), "vel": self.vel.to_dict(),
                "estop": self.estop, "moving": self.moving}

    @classmethod
    def from_dict(cls, data: Any, message: str = "state") -> RobotState:
        data = _object(message, data, ("t", "pose", "vel", "estop", "moving"), ("t", "pose", "vel"))
        return cls(_finite(message, "t", data["t"]), Pose2D.from_dict(data["pose"], f"{message} pose"),
                   Twist.from_dict(data["vel"], f"{message} vel"),
                   bool(data.get("estop", False)), bool(data.get("moving", False)))


@dataclass(frozen=True)
class Pose3D:
    """A 6-DoF pose: position (m) and orientation as a unit quaternion (x, y, z, w)."""

    x: float
    y: float
    z: float
    qx: float = 0.0
    qy: float = 0.0
    qz: float = 0.0
    qw: float = 1.0

    KEYS = ("x", "y", "z", "qx", "qy", "qz", "qw")

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.KEYS}

    @classmethod
    def from_dict(cls, data: Any, message: str = "pose") -> Pose3D:
        data = _object(message, data, cls.KEYS, ("x", "y", "z"))
        return cls(**{k: _finite(message, k, data[k]) for k in cls.KEYS if k in data})


@dataclass(frozen=True)
class LandmarkObservation:
    """One landmark seen in one camera frame, in the robot base frame.

    id: the ArUco marker id (= the landmark number users say); distance: meters from the robot
    body's edge to the marker centre, in the plane; bearing: radians, atan2(y, x), left positive;
    pose: the marker's 6-DoF pose in the base frame (origin at the base centre on the floor; the
    marker's z axis points out of its face, towards the viewer).
    """

    id: int
    distance: float
    bearing: float
    pose: Pose3D

    def to_dict(self) -> dict:
        return {"id": self.id, "distance": self.distance, "bearing": self.bearing,
                "pose": self.pose.to_dict()}

    @classmethod
    def from_dict(cls, data: Any, message: str = "landmark") -> LandmarkObservation:
        data = _object(message, data, ("id", "distance", "bearing", "pose"),
                       ("id", "distance", "bearing", "pose"))
        if isinstance(data["id"], bool) or not isinstance(data["id"], int):
            raise MessageError(f"{message}: 'id' must be an integer, got {data['id']!r}")
        return cls(data["id"], _finite(message, "distance", data["distance"]),
                   _finite(message, "bearing", data["bearing"]),
                   Pose3D.from_dict(data["pose"], f"{message} pose"))


@dataclass(frozen=True)
class Landmarks:
    """The `landmarks` payload: every landmark detected in the camera frame taken at sim time t.

    Published once per perception frame (PERCEPTION_RATE_HZ), also when the list is empty.
    """

    t: float
    landmarks: tuple[LandmarkObservation, ...] = ()

    def to_dict(self) -> dict:
        return {"t": self.t, "landmarks": [m.to_dict() for m in self.landmarks]}

    @classmethod
    def from_dict(cls, data: Any, message: str = "landmarks") -> Landmarks:
        data = _object(message, data, ("t", "landmarks"), ("t", "landmarks"))
        if not isinstance(data["landmarks"], list):
            raise MessageError(f"{message}: 'landmarks' must be a list")
        return cls(_finite(message, "t", data["t"]),
                   tuple(LandmarkObservation.from_dict(m, f"{message}[{i}]")
                         for i, m in enumerate(data["landmarks"])))

    def get(self, landmark_id: int) -> LandmarkObservation | None:
        """The observation of one landmark, or None when it is not in this frame."""
        return next((m for m in self.landmarks if m.id == landmark_id), None)


@dataclass(frozen=True)
class LandmarkTruth:
    """Ground truth of one landmark: its marker centre in the world frame, and whether a
    camera ray reaches it (`in_view`: inside the field of view and not occluded)."""

    id: int
    pose: Pose3D
    distance: float  # planar, from the robot body's edge, as in LandmarkObservation
    bearing: float
    in_view: bool

    def to_dict(self) -> dict:
        return {"id": self.id, "pose": self.pose.to_dict(), "distance": self.distance,
                "bearing": self.bearing, "in_view": self.in_view}

    @classmethod
    def from_dict(cls, data: Any, message: str = "truth landmark") -> LandmarkTruth:
        data = _object(message, data, ("id", "pose", "distance", "bearing", "in_view"))
        return cls(int(data["id"]), Pose3D.from_dict(data["pose"], f"{message} pose"),
                   _finite(message, "distance", data["distance"]),
                   _finite(message, "bearing", data["bearing"]), bool(data["in_view"]))


@dataclass(frozen=True)
class Truth:
    """The `truth` payload: GROUND TRUTH from the simulator, for tests and benchmarks only.

    An executor must never read it (it would not exist on a real robot). `robot` is the base pose
    in the world frame; `landmarks` lists every landmark in the world with its true pose.
    """

    t: float
    robot: Pose2D
    landmarks: tuple[LandmarkTruth, ...] = ()
    world: str = ""
    label: str = field(default="ground truth (simulator only; executors must not use)")

    def to_dict(self) -> dict:
        return {"label": self.label, "t": self.t, "world": self.world, "robot": self.robot.to_dict(),
                "landmarks": [m.to_dict() for m in self.landmarks]}

    @classmethod
    def from_dict(cls, data: Any, message: str = "truth") -> Truth:
        data = _object(message, data, tuple(f.name for f in fields(cls)) + ("label",))
        return cls(_finite(message, "t", data["t"]), Pose2D.from_dict(data["robot"], f"{message} robot"),
                   tuple(LandmarkTruth.from_dict(m) for m in data["landmarks"]),
                   str(data.get("world", "")), str(data.get("label", "")))

    def landmark(self, landmark_id: int) -> LandmarkTruth | None:
        return next((m for m in self.landmarks if m.id == landmark_id), None)
