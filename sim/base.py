"""The holonomic base's own controller: limits, the cmd_vel watchdog, the e-stop and Move (§3.4).

The paper's Move(dx, dy, dtheta, vt, vr) is executed by the CoBot's own motion controller; this
is ours. It is plain arithmetic (no pybullet, no zenoh): the robot process calls `step()` at the
fixed physics rate with a `clearance` function from the scene, and gets back the move that
ended in that step, if any. All times are sim seconds.

Every commanded velocity passes the same limiter: speed caps (|v| <= MAX_LINEAR_SPEED_MPS,
|wz| <= MAX_ANGULAR_SPEED_RADPS), then acceleration caps; watchdog and e-stop stops use the
stronger brake deceleration, and so do `brake()` and the stop when the commander of the current
motion goes away (`lose_commander`). A brake holds through zero velocity commands and ends at
the next motion commanded in a later step (commands between two `step()` calls are one step's).
`reset()` cancels the motion as `brake()` does and puts the base elsewhere, at rest.
A step that would push the body into an obstacle is not taken: the base stops there
(translation is zeroed, rotation of the round body is still allowed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from api import robot as api
from api.robot import MoveRequest, MoveStatus, Pose2D, Twist, wrap_angle

POSITION_TOLERANCE_M = 0.002  # a move is done when this close to its goal ...
ANGLE_TOLERANCE_RAD = math.radians(0.1)  # ... and this close to its goal heading
FINAL_GAIN_PER_S = 4.0  # proportional gain of the final approach


@dataclass(frozen=True)
class Limits:
    max_speed: float = api.MAX_LINEAR_SPEED_MPS
    max_rate: float = api.MAX_ANGULAR_SPEED_RADPS
    accel: float = api.MAX_LINEAR_ACCEL_MPS2
    angular_accel: float = api.MAX_ANGULAR_ACCEL_RADPS2
    brake: float = api.BRAKE_LINEAR_DECEL_MPS2
    angular_brake: float = api.BRAKE_ANGULAR_DECEL_RADPS2
    watchdog_s: float = api.WATCHDOG_S


@dataclass
class _Goal:
    query: object  # the pending zenoh query (or any token the caller wants back)
    x: float
    y: float
    theta_total: float  # unwrapped goal heading
    vt: float
    vr: float
    commander: str | None  # whose lease the move runs on (None: no lease)


@dataclass(frozen=True)
class MoveEnded:
    """A move that ended in this step, with how it ended."""

    query: object
    status: MoveStatus
    error: str | None = None


def clamp_twist(twist: Twist, max_speed: float, max_rate: float) -> Twist:
    """Cap a twist's planar speed and turn rate, keeping its direction."""
    speed = math.hypot(twist.vx, twist.vy)
    scale = min(1.0, max_speed / speed) if speed > 0 else 1.0
    return Twist(twist.vx * scale, twist.vy * scale, max(-max_rate, min(max_rate, twist.wz)))


class BaseController:
    """State and control of the base: pose (odometry = truth here), velocity, mode."""

    def __init__(self, start: Pose2D, limits: Limits = Limits()):
        self.limits = limits
        self.x, self.y, self.theta_total = start.x, start.y, start.theta
        self.vel = Twist()  # base frame
        self.estop = False
        self.blocked = False
        self._cmd: Twist | None = None
        self._cmd_t = -math.inf
        self._cmd_commander: str | None = None
        self._goal: _Goal | None = None
        self._watchdog_tripped = False
        self._braking = False  # a brake holds until the next non-zero cmd_vel or move
        self._braked_this_step = False

    # -- queries ----------------------------------------------------------------------------
    @property
    def pose(self) -> Pose2D:
        return Pose2D(self.x, self.y, wrap_angle(self.theta_total))

    @property
    def moving(self) -> bool:
        return self._goal is not None

    @property
    def braking(self) -> bool:
        """A brake is in force: the base brakes to (or stays at) rest until motion is commanded."""
        return self._braking

    @property
    def commander(self) -> str | None:
        """The commander whose lease the current move or velocity runs on, if any."""
        if self._goal is not None:
            return self._goal.commander
        return self._cmd_commander if self._cmd is not None else None

    # -- commands (each returns the move it cancelled, if any) --------------------------------
    def command_velocity(self, twist: Twist, t: float, commander: str | None = None) -> MoveEnded | None:
        """A cmd_vel message (already validated as finite): clamped, feeds the watchdog, and runs
        on `commander`'s lease. Under a brake, zero velocity (or any in the brake's step) is
        ignored, so the brake goes on."""
        if self.estop:
            return None
        if self._braking:
            if twist == Twist() or self._braked_this_step:
                return None
            self._braking = False
        cancelled = self._cancel(MoveStatus.CANCELLED, "cancelled by a cmd_vel command")
        self._cmd = clamp_twist(twist, self.limits.max_speed, self.limits.max_rate)
        self._cmd_t = t
        self._cmd_commander = commander
        self._watchdog_tripped = False
        return cancelled

    def start_move(self, request: MoveRequest, query: object) -> MoveEnded | None:
        """Begin a relative motion from the current pose; returns a refused or cancelled move."""
        if self.estop:
            return MoveEnded(query, MoveStatus.ESTOPPED, "the e-stop is latched; release it first")
        if self._braked_this_step:
            return MoveEnded(query, MoveStatus.CANCELLED, "cancelled by a brake command")
        self._braking = False
        cancelled = self._cancel(MoveStatus.CANCELLED, "cancelled by a newer move")
        c, s = math.cos(self.theta_total), math.sin(self.theta_total)
        self._goal = _Goal(query, self.x + c * request.dx - s * request.dy,
                           self.y + s * request.dx + c * request.dy, self.theta_total + request.dtheta,
                           min(request.vt, self.limits.max_speed), min(request.vr, self.limits.max_rate),
                           request.commander)
        self._cmd = None
        return cancelled

    def lose_commander(self, commander: str) -> tuple[bool, MoveEnded | None]:
        """The commander went away: if it holds the current motion, brake to rest. Returns
        (whether a motion was stopped, the move that ended)."""
        if self._goal is not None and self._goal.commander == commander:
            return True, self._cancel(MoveStatus.COMMANDER_LOST, f"the commander {commander!r} went "
                                      "away (its liveliness token disappeared); braked to rest")
        if self._cmd is not None and self._cmd_commander == commander:
            self._cmd = None
            return True, None
        return False, None

    def brake(self) -> MoveEnded | None:
        """Stop now: cancel the move, drop the velocity command and brake to rest at the brake
        deceleration, until the next non-zero cmd_vel or move. The e-stop is left as it is."""
        self._cmd = None
        self._cmd_commander = None
        self._braking = self._braked_this_step = True
        return self._cancel(MoveStatus.CANCELLED, "cancelled by a brake command")

    def reset(self, pose: Pose2D) -> MoveEnded | None:
        """Put the base at `pose`, at rest: the move is cancelled and the velocity command and
        any brake dropped, as a stop would; the e-stop is left as it is."""
        self._cmd = None
        self._cmd_commander = None
        self._braking = self._watchdog_tripped = self.blocked = False
        self.vel = Twist()
        self.x, self.y, self.theta_total = pose.x, pose.y, pose.theta
        return self._cancel(MoveStatus.CANCELLED, "cancelled by a reset")

    def set_estop(self, engaged: bool) -> MoveEnded | None:
        self.estop = engaged
        if engaged:
            self._cmd = None
            return self._cancel(MoveStatus.ESTOPPED, "stopped by the e-stop")
        return None

    def shutdown(self) -> MoveEnded | None:
        return self._cancel(MoveStatus.SHUTDOWN, "the robot process is shutting down")

    def _cancel(self, status: MoveStatus, error: str) -> MoveEnded | None:
        goal, self._goal = self._goal, None
        return MoveEnded(goal.query, status, error) if goal else None

    # -- the control step -------------------------------------------------------------------
    def step(self, t: float, dt: float, clearance: Callable[[Pose2D], float]) -> tuple[MoveEnded | None, bool]:
        """Advance one fixed step. Returns (the move that ended, whether the watchdog tripped now)."""
        tripped_now = False
        braking = self.estop or self._braking
        self._braked_this_step = False
        if self._goal is not None:
            target = self._move_velocity(self._goal)
            if target is None:
                ended = self._cancel(MoveStatus.DONE, None)
                self.vel = Twist()
                return ended, False
        elif self._cmd is not None and t - self._cmd_t <= self.limits.watchdog_s:
            target = self._cmd
        else:
            if self._cmd is not None and not self._watchdog_tripped:
                self._watchdog_tripped = tripped_now = True
            self._cmd = None
            target = Twist()
            braking = True
        self.vel = self._limit(target, dt, braking)
        ended = self._integrate(dt, clearance)
        return ended, tripped_now

    def _move_velocity(self, goal: _Goal) -> Twist | None:
        """The velocity that brings the base to the goal along a trapezoidal profile, or None
        when the goal is reached."""
        ex, ey = goal.x - self.x, goal.y - self.y
        distance = math.hypot(ex, ey)
        angle = goal.theta_total - self.theta_total
        if distance < POSITION_TOLERANCE_M and abs(angle) < ANGLE_TOLERANCE_RAD:
            return None
        speed = min(goal.vt, math.sqrt(2 * self.limits.accel * distance * 0.8),
                    FINAL_GAIN_PER_S * distance)
        rate = min(goal.vr, math.sqrt(2 * self.limits.angular_accel * abs(angle) * 0.8),
                   FINAL_GAIN_PER_S * abs(angle))
        wx, wy = (ex / distance * speed, ey / distance * speed) if distance > 0 else (0.0, 0.0)
        c, s = math.cos(self.theta_total), math.sin(self.theta_total)
        return Twist(c * wx + s * wy, -s * wx + c * wy, math.copysign(rate, angle))

    def _limit(self, target: Twist, dt: float, braking: bool) -> Twist:
        limits = self.limits
        target = clamp_twist(target, limits.max_speed, limits.max_rate)
        accel = limits.brake if braking else limits.accel
        angular = limits.angular_brake if braking else limits.angular_accel
        dvx, dvy = target.vx - self.vel.vx, target.vy - self.vel.vy
        change = math.hypot(dvx, dvy)
        if change > accel * dt:
            dvx, dvy = dvx * accel * dt / change, dvy * accel * dt / change
        dwz = max(-angular * dt, min(angular * dt, target.wz - self.vel.wz))
        return Twist(self.vel.vx + dvx, self.vel.vy + dvy, self.vel.wz + dwz)

    def _integrate(self, dt: float, clearance: Callable[[Pose2D], float]) -> MoveEnded | None:
        mid = self.theta_total + self.vel.wz * dt / 2
        c, s = math.cos(mid), math.sin(mid)
        nx = self.x + (c * self.vel.vx - s * self.vel.vy) * dt
        ny = self.y + (s * self.vel.vx + c * self.vel.vy) * dt
        ntheta = self.theta_total + self.vel.wz * dt
        self.blocked = False
        if (nx, ny) != (self.x, self.y):
            there = clearance(Pose2D(nx, ny, ntheta))
            if there < 0 and there < clearance(Pose2D(self.x, self.y, ntheta)):  # the step would push into an obstacle: do not take it
                self.blocked = True
                nx, ny = self.x, self.y
                self.vel = Twist(0.0, 0.0, self.vel.wz)
        self.x, self.y, self.theta_total = nx, ny, ntheta
        if self.blocked and self._goal is not None:
            return self._cancel(MoveStatus.BLOCKED, "blocked by an obstacle; stopped in front of it")
        return None
