"""Test helpers for the executor: a scripted kinematic robot double for narrow unit tests.

The double integrates commanded velocities exactly at 60 Hz of sim time each time the executor
waits for a tick, and "sees" landmarks placed at world points inside a 75° field of view,
without noise. It proves the stepper's logic only; the sim tests prove it on the real robot API.
"""

from __future__ import annotations

import math
from collections import deque

from api.errors import RobotLostError
from api.robot import (ROBOT_RADIUS_M, LandmarkObservation, MoveReply, MoveStatus, Pose2D, Pose3D,
                       RobotState, Twist, wrap_angle)
from executor.perception import Frame, Perception
from executor.robot import Tick

HALF_FOV_RAD = math.radians(37.5)


class KinematicRobot:
    name = "double"

    def __init__(self, landmarks: dict[int, tuple[float, float]] | None = None,
                 pose: tuple[float, float, float] = (0.0, 0.0, 0.0), rate_hz: float = 60.0,
                 max_range_m: float = 4.0):
        self.landmarks = dict(landmarks or {})
        self.x, self.y, self.theta = pose
        self.t = 0.0
        self.dt = 1.0 / rate_hz
        self.vel = Twist()
        self.estop = False
        self.max_range_m = max_range_m
        self.perception = Perception()
        self.commands: list[Twist] = []
        self.moves: list = []
        self.lost_at: float | None = None  # sim s at which the robot "disappears"
        self.estop_at: float | None = None  # sim s at which the e-stop latches
        self.on_tick = None  # callable(robot) run every tick (tests script the world with it)
        self._ticks = 0
        self._frame()

    # -- world --------------------------------------------------------------------------------
    def observe(self, landmark_id: int) -> LandmarkObservation | None:
        lx, ly = self.landmarks[landmark_id]
        dx, dy = lx - self.x, ly - self.y
        bx = math.cos(self.theta) * dx + math.sin(self.theta) * dy
        by = -math.sin(self.theta) * dx + math.cos(self.theta) * dy
        bearing = math.atan2(by, bx)
        centre = math.hypot(bx, by)
        if abs(bearing) > HALF_FOV_RAD or centre > self.max_range_m:
            return None
        return LandmarkObservation(landmark_id, centre - ROBOT_RADIUS_M, bearing, Pose3D(bx, by, 0.8))

    def _frame(self) -> None:
        seen = tuple(o for o in (self.observe(i) for i in sorted(self.landmarks)) if o is not None)
        self.perception.add(Frame(self.t, seen))

    def _advance(self) -> None:
        if self.lost_at is not None and self.t >= self.lost_at:
            raise RobotLostError("robot 'double' went away (its liveliness token disappeared)")
        if self.estop_at is not None and self.t >= self.estop_at:
            self.estop, self.vel = True, Twist()
        c, s = math.cos(self.theta), math.sin(self.theta)
        self.x += (c * self.vel.vx - s * self.vel.vy) * self.dt
        self.y += (s * self.vel.vx + c * self.vel.vy) * self.dt
        self.theta = wrap_angle(self.theta + self.vel.wz * self.dt)
        self.t += self.dt
        self._ticks += 1
        if self._ticks % 2 == 0:
            self._frame()
        if self.on_tick:
            self.on_tick(self)

    def state(self) -> RobotState:
        return RobotState(self.t, Pose2D(self.x, self.y, self.theta), self.vel, self.estop)

    # -- Robot protocol -----------------------------------------------------------------------
    def tick(self, after_t, interrupted):
        if interrupted():
            return None
        self._advance()
        return self.latest()

    def latest(self) -> Tick:
        if self.lost_at is not None and self.t >= self.lost_at:
            raise RobotLostError("robot 'double' went away (its liveliness token disappeared)")
        return Tick(self.state(), Perception(self.perception.window, deque(self.perception.frames)))

    def wait_frames(self, after_t, count, interrupted, max_wait_s=0.5, window=None):
        while True:
            if interrupted():
                return None
            fresh = [f for f in self.perception.frames if f.t > after_t]
            if len(fresh) >= count or self.t - after_t > max_wait_s:
                if window is None:
                    return Perception(count, deque(fresh[-count:]))
                return Perception(window, deque(list(self.perception.frames)[-window:]))
            self._advance()

    def cmd_vel(self, vx, vy, wz):
        if not self.estop:
            self.vel = Twist(vx, vy, wz)
        self.commands.append(Twist(vx, vy, wz))

    def halt(self):
        self.cmd_vel(0.0, 0.0, 0.0)

    def wake(self):
        pass

    def move(self, request, interrupted):
        """Moves at the request's speeds by integrating the motion, tick by tick."""
        self.moves.append(request)
        if self.estop:
            return MoveReply(MoveStatus.ESTOPPED, Pose2D(self.x, self.y, self.theta), self.t, "e-stop latched")
        length = math.hypot(request.dx, request.dy)
        steps = max(1, math.ceil(max(length / request.vt if length else 0.0,
                                     abs(request.dtheta) / request.vr if request.dtheta else 0.0) / self.dt))
        for _ in range(steps):
            if interrupted():
                self.vel = Twist()
                return MoveReply(MoveStatus.CANCELLED, Pose2D(self.x, self.y, self.theta), self.t, "cancelled")
            if self.estop:
                return MoveReply(MoveStatus.ESTOPPED, Pose2D(self.x, self.y, self.theta), self.t, "e-stop")
            self.vel = Twist(request.dx / (steps * self.dt), request.dy / (steps * self.dt),
                             request.dtheta / (steps * self.dt))
            self._advance()
        self.vel = Twist()
        return MoveReply(MoveStatus.DONE, Pose2D(self.x, self.y, self.theta), self.t)

    @property
    def at_rest(self) -> bool:
        return self.vel == Twist() and self.commands[-1] == Twist()


class RecordingSpeaker:
    """Remembers every sentence (what the robot would say aloud)."""

    def __init__(self):
        self.sentences: list[str] = []

    def say(self, text):
        from executor.speech import Spoken

        self.sentences.append(text)
        return Spoken(text)
