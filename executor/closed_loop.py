"""Closed-loop actions (DoUntil, §3.4; Algorithm 3 lines 7-11): drive `cmd_vel` until a
condition holds.

The paper re-runs the action until the sense condition is true; we run it as a velocity
controller paced by the robot's `state` messages (sim time), reading `landmarks` only, and we
never go past the action's bound (its dx/dy/dtheta, measured by odometry): reaching the bound
is a real stop, reported as `bound reached`, and the run goes on with the next vertex.

The controllers (one per predicate; a negated condition uses the plain "move until it holds"):
- distance: drive along the action's direction until distance <= value, at the speed from
  which braking at `GOAL_DECEL_MPS2` stops at the goal (sqrt(2 a d)), between `MIN_SPEED_MPS`
  and vt. The newest detection is corrected for its age (the robot moved since the frame was
  taken); when the landmark is out of sight after having been seen, the distance is
  dead-reckoned by odometry.
- angle: turn in the action's direction until | |bearing| - value | <= `ANGLE_STOP_RAD`, slowing
  as the bearing nears ±value in the turn direction (the landmark enters from the side we turn
  to, so turning right it stops with the landmark `value` to the right).
- facing: turn in the action's direction (the search direction) until the landmark is seen, then
  towards it until |bearing| <= `FACING_STOP_RAD`, slowing near it.
- visible: move as the action says until the landmark is in the newest frame.

Blocked: the paper's DoUntil ends when its condition holds or at its bound, but a robot pressed
against a wall (or another robot) reaches neither and would push on for ever; when a
translation commanded for `STALL_S` of sim time makes less than `STALL_PROGRESS_M` of progress,
the action ends as blocked (our addition), which fails the run as a blocked open-loop move does.

Braking: near the bound the speed follows sqrt(2 a d) with `BOUND_DECEL_MPS2`, so the robot stops
at the bound, not after it. Exception (`carry`): when the next action may be closed-loop again
(Figure 4's loop), the action ends at its bound without braking and hands its velocity on; the
runner halts the robot if the run then goes elsewhere (it may then coast up to v^2/2a past it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Callable

from executor.perception import holds
from executor.robot import Robot, Tick
from graph.vertices import Condition, Move, Predicate
from api.robot import RobotState, wrap_angle

# The approach profile to a distance goal: v = sqrt(2 a d), a below the robot's 1.0 m/s^2.
GOAL_DECEL_MPS2 = 0.5
BOUND_DECEL_MPS2 = 0.8  # braking profile towards the bound
TURN_DECEL_RADPS2 = 1.0  # turn-rate profile towards an angle or facing goal (robot limit 2.0)
MIN_SPEED_MPS = 0.04  # slowest approach speed, so the goal is always reached
MIN_TURN_RADPS = 0.06  # slowest turn rate near the goal
ANGLE_STOP_RAD = math.radians(0.75)  # angle controller stops when this close to the value
FACING_STOP_RAD = math.radians(0.75)  # facing controller stops when |bearing| is this small
BOUND_EPS = 1e-3  # m or rad: counts the bound as reached within this much
STALL_S = 1.5  # sim s of commanded driving without progress after which the action is blocked
STALL_PROGRESS_M = 0.01  # less progress than this (m) within STALL_S counts as none
STALL_GAP_S = 0.25  # a longer gap between two ticks (a starved commander) restarts the watch


class LoopStatus(StrEnum):
    HELD = "condition held"
    BOUND = "bound reached"
    INTERRUPTED = "interrupted"
    BLOCKED = "blocked"


@dataclass(frozen=True)
class LoopResult:
    status: LoopStatus
    travelled_m: float  # odometry path length along the action (m)
    turned_rad: float  # accumulated rotation, signed (rad)
    ticks: int
    t_end: float  # sim s
    detail: str = ""


@dataclass
class Progress:
    """Odometry since the start of the action: distance from the start, accumulated rotation."""

    start: RobotState
    travelled_m: float = 0.0
    turned_rad: float = 0.0
    _last_theta: float = 0.0

    def __post_init__(self) -> None:
        self._last_theta = self.start.pose.theta

    def update(self, state: RobotState) -> None:
        self.travelled_m = math.hypot(state.pose.x - self.start.pose.x,
                                      state.pose.y - self.start.pose.y)
        self.turned_rad += wrap_angle(state.pose.theta - self._last_theta)
        self._last_theta = state.pose.theta


class Stall:
    """Watches a commanded translation for progress: True from `update` once the robot has been
    told to drive for STALL_S of sim time and has not moved STALL_PROGRESS_M in that time."""

    def __init__(self) -> None:
        self._since: tuple[float, float, float] | None = None  # (sim t, x, y) the watch began
        self._last_t: float | None = None

    def update(self, state: RobotState, commanded_mps: float) -> bool:
        t, x, y = state.t, state.pose.x, state.pose.y
        gap = self._last_t is not None and t - self._last_t > STALL_GAP_S
        self._last_t = t
        if commanded_mps < MIN_SPEED_MPS / 2 or state.estop or gap:
            self._since = None
            return False
        if self._since is None or math.hypot(x - self._since[1], y - self._since[2]) >= STALL_PROGRESS_M:
            self._since = (t, x, y)
            return False
        return t - self._since[0] >= STALL_S


def _profile(decel: float, to_go: float) -> float:
    """The speed from which braking at `decel` stops exactly `to_go` ahead: sqrt(2 a d)."""
    return math.sqrt(2.0 * decel * max(0.0, to_go))


def _sign(value: float, default: float = 1.0) -> float:
    return math.copysign(1.0, value) if value else default


class Controller:
    """Base: the plain "move as the action says until the condition holds" (visible, negated)."""

    def __init__(self, action: Move, until: Condition):
        self.action = action
        self.until = until
        length = math.hypot(action.dx, action.dy)
        self.direction = (action.dx / length, action.dy / length) if length else (0.0, 0.0)
        self.turn_sign = _sign(action.dtheta)

    def satisfied(self, tick: Tick) -> bool:
        until = self.until
        if until.predicate == Predicate.VISIBLE:
            # Seen in the newest frame (stop at once); negated: absent from the whole window.
            seen_now = tick.perception.seen_now(until.landmark) is not None
            return (tick.perception.recent(until.landmark) is None) if until.negate else seen_now
        return holds(until, tick.perception)

    def command(self, tick: Tick, progress: Progress) -> tuple[float, float, float]:
        a = self.action
        wz = self.turn_sign * a.vr if a.dtheta else 0.0
        return self.direction[0] * a.vt, self.direction[1] * a.vt, wz


class DistanceController(Controller):
    def __init__(self, action: Move, until: Condition):
        super().__init__(action, until)
        self._fix: tuple[float, float] | None = None  # (distance at the frame, travelled then)
        self._last_frame_t = -math.inf

    def _distance(self, tick: Tick, progress: Progress) -> float | None:
        frame = tick.perception.latest
        seen = frame.get(self.until.landmark) if frame else None
        if seen is not None and frame.t > self._last_frame_t:
            self._last_frame_t = frame.t
            age_s = max(0.0, tick.state.t - frame.t)
            speed = math.hypot(tick.state.vel.vx, tick.state.vel.vy)
            self._fix = (seen.distance - speed * age_s, progress.travelled_m)
        if self._fix is None:
            return None
        distance, travelled_then = self._fix
        return distance - (progress.travelled_m - travelled_then)

    def satisfied(self, tick: Tick) -> bool:  # decided in command(), which has the progress
        return False

    def command(self, tick: Tick, progress: Progress):
        distance = self._distance(tick, progress)
        if distance is None:  # not seen yet: search along the action at full speed
            return super().command(tick, progress)
        to_go = distance - float(self.until.value)
        if to_go <= 0.0:
            return None
        speed = min(self.action.vt, max(MIN_SPEED_MPS, _profile(GOAL_DECEL_MPS2, to_go)))
        return self.direction[0] * speed, self.direction[1] * speed, 0.0


class AngleController(Controller):
    def _to_go(self, bearing: float) -> float:
        value = abs(float(self.until.value))
        # Turning by phi >= 0 in direction s moves a fixed landmark's bearing to b - s*phi.
        options = [self.turn_sign * (bearing - target) for target in (value, -value)]
        ahead = [phi for phi in options if phi >= -ANGLE_STOP_RAD]
        return min(ahead) if ahead else math.inf

    def satisfied(self, tick: Tick) -> bool:
        seen = tick.perception.seen_now(self.until.landmark)
        return seen is not None and \
            abs(abs(seen.bearing) - abs(float(self.until.value))) <= ANGLE_STOP_RAD

    def command(self, tick: Tick, progress: Progress):
        frame = tick.perception.latest
        seen = frame.get(self.until.landmark) if frame else None
        rate = self.action.vr
        if seen is not None:
            bearing = seen.bearing - tick.state.vel.wz * max(0.0, tick.state.t - frame.t)
            to_go = self._to_go(bearing)
            if to_go <= ANGLE_STOP_RAD:
                return None
            if math.isfinite(to_go):
                rate = min(self.action.vr, max(MIN_TURN_RADPS, _profile(TURN_DECEL_RADPS2, to_go)))
        return 0.0, 0.0, self.turn_sign * rate


class FacingController(Controller):
    def satisfied(self, tick: Tick) -> bool:
        seen = tick.perception.seen_now(self.until.landmark)
        return seen is not None and abs(seen.bearing) <= FACING_STOP_RAD

    def command(self, tick: Tick, progress: Progress):
        frame = tick.perception.latest
        seen = frame.get(self.until.landmark) if frame else None
        if seen is None:
            return 0.0, 0.0, self.turn_sign * self.action.vr  # search in the action's direction
        bearing = seen.bearing - tick.state.vel.wz * max(0.0, tick.state.t - frame.t)
        if abs(bearing) <= FACING_STOP_RAD:
            return None
        rate = min(self.action.vr, max(MIN_TURN_RADPS, _profile(TURN_DECEL_RADPS2, abs(bearing))))
        return 0.0, 0.0, math.copysign(rate, bearing)


def controller_for(action: Move, until: Condition) -> Controller:
    if until.negate:
        return Controller(action, until)
    if until.predicate == Predicate.DISTANCE and (action.dx or action.dy):
        return DistanceController(action, until)
    if until.predicate == Predicate.ANGLE and action.dtheta:
        return AngleController(action, until)
    if until.predicate == Predicate.FACING:
        return FacingController(action, until)
    return Controller(action, until)


def bound_reached(action: Move, progress: Progress) -> bool:
    """True once odometry shows the action's whole displacement done (it is the bound)."""
    length = math.hypot(action.dx, action.dy)
    translation_done = progress.travelled_m >= length - BOUND_EPS
    rotation_done = abs(progress.turned_rad) >= abs(action.dtheta) - BOUND_EPS
    if not (action.dx or action.dy or action.dtheta):
        return False  # "wait until ...": no motion to bound; the run budget bounds the wait
    return translation_done and rotation_done


def _within_bound(velocity, action: Move, progress: Progress) -> tuple[float, float, float]:
    """Slow down near the bound as near a goal, so stopping there does not overshoot it."""
    vx, vy, wz = velocity
    speed = math.hypot(vx, vy)
    if speed > 0:
        left_m = math.hypot(action.dx, action.dy) - progress.travelled_m
        cap = max(MIN_SPEED_MPS, _profile(BOUND_DECEL_MPS2, left_m))
        if speed > cap:
            vx, vy = vx * cap / speed, vy * cap / speed
    if wz and action.dtheta:
        left_rad = abs(action.dtheta) - abs(progress.turned_rad)
        cap_radps = max(MIN_TURN_RADPS, _profile(TURN_DECEL_RADPS2, left_rad))
        wz = math.copysign(min(abs(wz), cap_radps), wz)
    return vx, vy, wz


def run_until(robot: Robot, action: Move, until: Condition, interrupted: Callable[[], bool],
              carry: bool = False) -> LoopResult:
    """Run one DoUntil on `robot`.

    carry=False: brake so as to stop at the bound, and leave zero velocity commanded on every
    way out. carry=True (the run may go straight on with another closed-loop action): the bound
    ends the action without braking and the last velocity is left for the next action to take
    over (the runner halts the robot if nothing does); an interruption still halts at once.
    """
    controller = controller_for(action, until)
    tick = robot.latest()
    progress = Progress(tick.state)
    stall = Stall()
    ticks = 0

    def ended(status: LoopStatus) -> LoopResult:
        return LoopResult(status, progress.travelled_m, progress.turned_rad, ticks, tick.state.t)

    try:
        while True:
            if controller.satisfied(tick):
                return ended(LoopStatus.HELD)
            velocity = controller.command(tick, progress)
            if velocity is None:
                return ended(LoopStatus.HELD)
            if bound_reached(action, progress):
                return ended(LoopStatus.BOUND)
            velocity = velocity if carry else _within_bound(velocity, action, progress)
            if stall.update(tick.state, math.hypot(velocity[0], velocity[1])):
                carry = False
                return ended(LoopStatus.BLOCKED)
            robot.cmd_vel(*velocity)
            ticks += 1
            nxt = robot.tick(tick.state.t, interrupted)
            if nxt is None:
                carry = False
                return ended(LoopStatus.INTERRUPTED)
            tick = nxt
            progress.update(tick.state)
    except BaseException:
        carry = False
        raise
    finally:
        if not carry:
            robot.halt()
