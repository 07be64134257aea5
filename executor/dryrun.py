"""A dry run ("try get coffee", `teachbot run TASK --dry-run`): the task run in a private copy of
the world, faster than real time, and what would happen said in words. The real robot does not
move.

The private robot (`PrivateRobot`) is the sim's own parts in this process: the world's pybullet
scene in a DIRECT client of its own (sim/scene.py), the base controller (sim/base.py) and its
obstacle check, stepped at the sim's physics rate whenever the executor waits for the next
state, so sim time runs as fast as the machine computes it. It is a `Robot` (executor/robot.py)
with no zenoh at all, and the executor (executor/runner.py) runs on it unchanged, so the trace
has the format of a real run's (executor/trace.py).

Perception: `"camera"` renders every frame and detects the ArUco markers exactly as the sim
process does (slow: a rendered frame costs tens of milliseconds); `"geometry"` (the default)
sees a landmark when its marker faces the camera inside the field of view, nothing stands in
between, and it is within GEOMETRY_RANGE_M, which is where the detector sees the markers
reliably, and reads the distance and bearing from the scene itself.

The summary says the path (each action as it would be done: how far, how much turned, what
would be said, which way each check would go) and where the robot would end; the warnings say
what would go wrong: a move that would hit an obstacle, a closed-loop action whose condition is
never met before its bound, a run that would not end within the budget (a loop that never
ends), and any other error.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field, replace
from typing import Callable

from api.robot import (LandmarkObservation, Landmarks, MoveReply, MoveRequest, MoveStatus, Pose2D,
                       Pose3D, RobotState, Twist, wrap_angle)
from executor.perception import Perception, snapshot
from executor.robot import Tick, move_timeout_s
from executor.runner import Budget, Executor
from executor.trace import Outcome, StepStatus, Trace
from graph.codec import decode_condition
from graph.describe import (condition_goal, condition_state, degrees, describe, meters, number,
                            quantity, sentence)
from graph.vertices import Graph
from sim.base import BaseController, MoveEnded
from sim.camera import CameraModel
from sim.perception import LandmarkDetector
from sim.scene import Scene
from sim.server import CAMERA_EVERY, PHYSICS_RATE_HZ, STATE_EVERY
from sim.world import World, load_world, world_names

GEOMETRY_RANGE_M = 4.0  # landmarks farther than this are not seen by "geometry" perception
PERCEPTIONS = ("geometry", "camera")
MAX_SAID_ACTIONS = 12  # the summary says at most this many actions of the path
NAME = "dry run"
DEFAULT_WORLD = "empty"  # a dry run's world when none is named and the robot names none


class PrivateRobot:
    """A robot in a private pybullet world, stepped by the executor's waiting (see the module
    docstring). Use as a context manager, or call `close()`."""

    def __init__(self, world: World, pose: Pose2D | None = None, *,
                 perception: str = "geometry", camera: CameraModel | None = None,
                 name: str = NAME):
        if perception not in PERCEPTIONS:
            raise ValueError(f"perception must be one of {', '.join(PERCEPTIONS)}, not "
                             f"{perception!r}")
        self.name = name
        self.world = world
        self.camera = camera or CameraModel()
        self.scene = Scene(world, self.camera)
        self.base = BaseController(pose or world.robot)
        self.detector = LandmarkDetector(self.camera) if perception == "camera" else None
        self.dt = 1.0 / PHYSICS_RATE_HZ
        self.steps = 0
        self.blocked: list[tuple[float, Pose2D]] = []  # (sim s, pose) each time it hit something
        self.on_step: Callable[[], None] | None = None  # called before every physics step
        self._perception = Perception()
        self._ended: MoveEnded | None = None
        self._was_blocked = False
        self._state = self._read_state()
        self._perceive()

    @property
    def t(self) -> float:
        return self.steps * self.dt

    def close(self) -> None:
        self.scene.close()

    def __enter__(self) -> "PrivateRobot":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the world's loop, one physics step at a time --------------------------------------------
    def _read_state(self) -> RobotState:
        return RobotState(self.t, self.base.pose, self.base.vel, self.base.estop, self.base.moving)

    def _step(self) -> None:
        if self.on_step is not None:
            self.on_step()
        self.scene.step_movers(self.dt)
        ended, _ = self.base.step(self.t, self.dt, self.scene.clearance)
        if ended is not None:
            self._ended = ended
        if self.base.blocked and not self._was_blocked:
            self.blocked.append((self.t, self.base.pose))
        self._was_blocked = self.base.blocked
        self.steps += 1
        if self.steps % STATE_EVERY == 0:
            self._state = self._read_state()
        if self.steps % CAMERA_EVERY == 0:
            self._perceive()

    def _perceive(self) -> None:
        pose = self.base.pose
        self.scene.set_robot(pose)
        if self.detector is not None:
            seen = tuple(self.detector.detect(self.scene.render(pose)))
        else:
            seen = tuple(LandmarkObservation(truth.id, truth.distance, truth.bearing,
                                             _base_frame(truth.pose, pose))
                         for truth in self.scene.landmark_truth(pose)
                         if truth.in_view and truth.distance <= GEOMETRY_RANGE_M)
        self._perception.add(Landmarks(self.t, seen))

    # -- the Robot protocol ----------------------------------------------------------------------
    def tick(self, after_t: float, interrupted: Callable[[], bool]) -> Tick | None:
        while self._state.t <= after_t:
            if interrupted():
                return None
            self._step()
        return self.latest()

    def latest(self) -> Tick:
        return Tick(self._state, snapshot(self._perception))

    def wait_frames(self, after_t: float, count: int, interrupted: Callable[[], bool],
                    max_wait_s: float = 0.5, window: int | None = None) -> Perception | None:
        while True:
            if interrupted():
                return None
            frames = list(self._perception.frames)
            fresh = [f for f in frames if f.t > after_t]
            if len(fresh) >= count or self._state.t - after_t > max_wait_s:
                chosen = fresh[-count:] if window is None else frames[-window:]
                return Perception(count if window is None else window, type(
                    self._perception.frames)(chosen))
            self._step()

    def cmd_vel(self, vx: float, vy: float, wz: float) -> None:
        self._end(self.base.command_velocity(Twist(float(vx), float(vy), float(wz)), self.t))

    def halt(self) -> None:
        self.cmd_vel(0.0, 0.0, 0.0)

    def wake(self) -> None:
        pass  # the executor's own thread steps this world: nobody waits elsewhere

    def move(self, request: MoveRequest, interrupted: Callable[[], bool]) -> MoveReply:
        token = object()
        self._ended = None
        started = self.base.start_move(request, token)
        if started is not None and started.query is token:  # refused (the e-stop)
            return MoveReply(started.status, self.base.pose, self.t, started.error)
        deadline = self.t + move_timeout_s(request)  # sim s here: a move that never ends
        while True:
            if self._ended is not None and self._ended.query is token:
                ended, self._ended = self._ended, None
                self._state = self._read_state()
                return MoveReply(ended.status, self.base.pose, self.t, ended.error)
            if interrupted() or self.t > deadline:
                self._end(self.base.brake())
                return MoveReply(MoveStatus.CANCELLED, self.base.pose, self.t, "cancelled")
            self._step()

    def _end(self, ended: MoveEnded | None) -> None:
        if ended is not None:
            self._ended = ended


def world_for(given: World | str | None, named_by_robot: str | None = None) -> World:
    """The world a dry run uses: the one given (a World, a shipped world's name or a file),
    else the shipped world the robot's sim says it is in, else DEFAULT_WORLD."""
    if isinstance(given, World):
        return given
    if given:
        return load_world(given)
    if named_by_robot and named_by_robot in world_names():
        return load_world(named_by_robot)
    return load_world(DEFAULT_WORLD)


def _base_frame(marker: Pose3D, robot: Pose2D) -> Pose3D:
    """A marker's world position in the robot's base frame (orientation left as identity)."""
    c, s = math.cos(robot.theta), math.sin(robot.theta)
    dx, dy = marker.x - robot.x, marker.y - robot.y
    return Pose3D(c * dx + s * dy, -s * dx + c * dy, marker.z)


@dataclass
class DryRunResult:
    trace: Trace  # the run's trace, in the format of a real run's
    summary: str  # what would happen, to be spoken
    warnings: list[str] = field(default_factory=list)  # what would go wrong, one sentence each
    sim_seconds: float = 0.0  # sim time the run took
    wall_seconds: float = 0.0  # wall time the dry run took (world built and run)

    @property
    def speed(self) -> float:
        """Sim seconds per wall second."""
        return self.sim_seconds / self.wall_seconds if self.wall_seconds > 0 else math.inf

    def to_dict(self) -> dict:
        return {"summary": self.summary, "warnings": list(self.warnings),
                "sim_seconds": round(self.sim_seconds, 3),
                "wall_seconds": round(self.wall_seconds, 3), "trace": self.trace.to_dict()}


def dry_run(graph: Graph, *, world: World | str, pose: Pose2D | None = None,
            budget: Budget = Budget(), library=None, perception: str = "geometry",
            name: str | None = None, cancel: Callable[[], bool] | None = None) -> DryRunResult:
    """Run `graph` in a private copy of `world` (a World, or a shipped world's name or a file)
    from `pose` (default: the world's start) and say what would happen. `library` offers the
    saved tasks (as graph/describe.py's `load`) so that steps are named as the description
    names them. `cancel`: asked before every physics step; once it is true the run ends
    `stopped` (a user's stop)."""
    started = time.monotonic()
    if isinstance(world, str):
        world = load_world(world)
    task = name or graph.name or "the task"
    with PrivateRobot(world, pose, perception=perception) as robot:
        overlaps = robot.scene.clearance(robot.base.pose) < 0
        executor = Executor(graph, robot, None, budget=budget)
        if cancel is not None:
            robot.on_step = lambda: executor.stop("the dry run was stopped") if cancel() else None
        trace = executor.run()
        blocked = list(robot.blocked)
    trace.robot = NAME
    unfinished = executor.current if trace.outcome in (Outcome.ERROR, Outcome.BUDGET) else None
    steps = describe(graph, load=library).steps
    summary = _summary(task, trace, pose or world.robot, bool(blocked) and unfinished is not None)
    warnings = _warnings(trace, steps, blocked, budget, overlaps, unfinished)
    return DryRunResult(trace, summary, warnings, trace.sim_time_s, time.monotonic() - started)


# --- the words -----------------------------------------------------------------------------

def _summary(task: str, trace: Trace, start: Pose2D, hit: bool) -> str:
    """`hit`: the run ended on a move that hit an obstacle (a move with no record)."""
    actions = []
    before = {"x": start.x, "y": start.y, "theta": start.theta}
    for record in trace.steps:
        phrase = _done(record, before)
        before = record.pose
        if phrase:
            actions.append(phrase)
    if hit and trace.final_pose is not None:
        distance = math.hypot(trace.final_pose["x"] - before["x"],
                              trace.final_pose["y"] - before["y"])
        actions.append(f"go {meters(round(distance, 1))} and hit an obstacle")
    head = f"If I did {task} now,"
    if not actions:
        path = f"{head} I would do nothing."
    else:
        said = actions[:MAX_SAID_ACTIONS]
        more = len(actions) - len(said)
        listed = ", ".join(said[:-1]) + (", and " if len(said) > 1 else "") + said[-1] \
            if more == 0 else ", ".join(said) + f", and {more} more step{'s' * (more != 1)}"
        path = f"{head} I would {listed}."
    end = trace.final_pose
    where = (f" I would end at x {number(round(end['x'], 1))}, y {number(round(end['y'], 1))} "
             f"meters, heading {quantity(round(math.degrees(end['theta'])), 'degree')}, after "
             f"{number(round(trace.sim_time_s))} seconds.") if end else ""
    return path + where + _ending(trace, hit)


def _ending(trace: Trace, hit: bool) -> str:
    if hit:
        return " There I would stop, in front of the obstacle."
    if trace.outcome is Outcome.COMPLETED:
        return " Then the task would be finished."
    if trace.outcome is Outcome.SHUTDOWN:
        return " There I would shut down."
    if trace.outcome is Outcome.BUDGET:
        return f" There I would stop: the {trace.reason}."
    if trace.outcome is Outcome.STOPPED:
        return " There the dry run was stopped."
    return " There the run would end with an error."


def _done(record, start: dict) -> str:
    """What one executed vertex did, in words ("go forward 3.2 meters", "say hello", "find
    that Landmark 3 is seen"); "" for a jump or a shutdown."""
    action = record.action or {}
    if record.result is StepStatus.SAID:
        return f"say {action.get('text', '')}"
    if record.condition is not None and record.result in (StepStatus.TRUE, StepStatus.FALSE):
        condition = decode_condition(record.condition, "condition")
        if record.result is StepStatus.FALSE:
            condition = replace(condition, negate=not condition.negate)
        return f"find that {condition_state(condition)}"
    if record.type in ("Do", "DoUntil") and action.get("primitive") == "move":
        return _motion(record, start)
    return ""


def _motion(record, start: dict) -> str:
    end = record.pose
    dx, dy = end["x"] - start["x"], end["y"] - start["y"]
    c, s = math.cos(start["theta"]), math.sin(start["theta"])
    forward, left = c * dx + s * dy, -s * dx + c * dy
    turned = wrap_angle(end["theta"] - start["theta"])
    asked = (record.action or {}).get("dtheta") or 0.0
    if asked * turned < 0 and abs(asked) > math.pi / 2:  # the turn went past half a turn
        turned += math.copysign(2 * math.pi, asked)
    parts = []
    if math.hypot(forward, left) >= 0.05:
        if abs(left) < 0.05 * max(abs(forward), 0.01):
            parts.append(f"go {'forward' if forward > 0 else 'backward'} "
                         f"{meters(round(forward, 1))}")
        else:
            parts.append(f"move {meters(round(math.hypot(forward, left), 1))}")
    if abs(turned) >= math.radians(1):
        parts.append(f"turn {'left' if turned > 0 else 'right'} "
                     f"{degrees(math.radians(round(math.degrees(turned))))}")
    text = " and ".join(parts) or "stay where I am"
    until = decode_condition(record.until, "until") if record.until else None
    if until is not None and record.result is StepStatus.HELD:
        text += f" until {condition_goal(until)}"
    elif until is not None and record.result is StepStatus.BOUND:
        text += f" to the end of the move, never finding that {condition_state(until)}"
    return text


def _warnings(trace: Trace, steps, blocked, budget: Budget, overlaps: bool,
              unfinished: int | None) -> list[str]:
    by_vertex = {step.vertex: step for step in steps}

    def named(vertex: int) -> str:
        step = by_vertex.get(vertex)
        return f"step {step.number} ({step.text})" if step else "a step"

    warnings = []
    if overlaps:
        warnings.append("The robot's pose overlaps a wall or an obstacle of the world.")
    for t, where in blocked:
        record = next((r for r in trace.steps if r.t_start <= t <= r.t_end), None)
        vertex = record.vertex if record is not None else unfinished
        what = named(vertex) if vertex is not None else "a move"
        warnings.append(sentence(f"{what} would hit an obstacle at x {number(round(where.x, 2))}, "
                                 f"y {number(round(where.y, 2))} meters"))
    for vertex in dict.fromkeys(r.vertex for r in trace.steps if r.result is StepStatus.BOUND):
        warnings.append(sentence(f"{named(vertex)} would never find its condition met: it "
                                 "would stop at the end of its move"))
    if trace.outcome is Outcome.BUDGET:
        counts = Counter(r.vertex for r in trace.steps if r.condition is not None)
        loop = " " + sentence(f"{named(counts.most_common(1)[0][0])} would be checked "
                              f"{counts.most_common(1)[0][1]} times: a loop that never ends"
                              )[:-1] + "?" if counts else ""
        warnings.append(f"The run would not end within the budget ({budget.max_steps} steps, "
                        f"{number(budget.max_sim_time_s)} seconds).{loop}")
    elif trace.outcome is Outcome.ERROR and not blocked:
        warnings.append(f"The run would end with an error: {trace.reason}.")
    # pressed against a wall, the base is blocked again at each push: one warning per place
    return list(dict.fromkeys(warnings))
