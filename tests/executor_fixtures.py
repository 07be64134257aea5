"""Test helpers for the executor: a scripted kinematic robot double for narrow unit tests.

The double integrates commanded velocities exactly at 60 Hz of sim time each time the executor
waits for a tick, and "sees" landmarks placed at world points inside a 75° field of view,
without noise. It proves the stepper's logic only; the sim tests prove it on the real robot API.
"""

from __future__ import annotations

import math
from collections import deque

from executor.perception import Frame, Perception
from executor.robot import RobotLostError, Tick
from sim.api import (ROBOT_RADIUS_M, LandmarkObservation, MoveReply, MoveStatus, Pose2D, Pose3D,
                     RobotState, Twist, wrap_angle)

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

    def wait_frames(self, after_t, count, interrupted, max_wait_s=0.5):
        while True:
            if interrupted():
                return None
            fresh = [f for f in self.perception.frames if f.t > after_t]
            if len(fresh) >= count or self.t - after_t > max_wait_s:
                return Perception(count, deque(fresh[-count:]))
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
        from executor.speech import Utterance

        self.sentences.append(text)
        return Utterance(text)


# -- the real sim, in its own process ------------------------------------------------------------
import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


class TruthWatcher:
    """Test-only subscriber to the sim's ground truth (`truth`); the executor never reads it."""

    def __init__(self, session, robot: str = "cobot"):
        from sim import api

        self.samples: list = []
        self._lock = threading.Lock()
        self._api = api
        self._sub = session.declare_subscriber(api.robot_key(robot, api.TRUTH), self._on)

    def _on(self, sample):
        truth = self._api.Truth.from_dict(json.loads(sample.payload.to_bytes()))
        with self._lock:
            self.samples.append(truth)

    def latest(self, timeout_s: float = 5.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if self.samples:
                    return self.samples[-1]
            time.sleep(0.01)
        raise AssertionError("no ground truth from the sim")

    def since(self, t: float) -> list:
        with self._lock:
            return [s for s in self.samples if s.t >= t]

    def settled(self, timeout_s: float = 5.0):
        """The newest truth once the robot pose stops changing (two samples 0.2 sim s apart)."""
        deadline = time.monotonic() + timeout_s
        previous = self.latest()
        while time.monotonic() < deadline:
            time.sleep(0.1)
            now = self.latest()
            if now.t - previous.t >= 0.2:
                if (abs(now.robot.x - previous.robot.x) < 1e-4 and abs(now.robot.y - previous.robot.y) < 1e-4
                        and abs(now.robot.theta - previous.robot.theta) < 1e-4):
                    return now
                previous = now
        return self.latest()

    def close(self):
        self._sub.undeclare()


class SimProcess:
    """`python -m sim --world WORLD --speed N` in its own process on a free loopback port.

    Waits for the robot's `alive` token; `kill()` SIGKILLs it (the "sim dies mid-run" test);
    `close()` stops it (SIGINT, then SIGKILL) and always reaps it.
    """

    def __init__(self, world: str, speed: float = 1.0, extra: tuple[str, ...] = ()):
        from sim.fabric import free_endpoint

        self.endpoint = free_endpoint()
        self.world = world
        self.log = Path(os.environ.get("TMPDIR", "/tmp")) / f"teachbot-sim-{os.getpid()}-{id(self)}.log"
        self._log = open(self.log, "w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "sim", "--world", world, "--speed", str(speed),
             "--listen", self.endpoint, *extra],
            cwd=REPO, stdout=self._log, stderr=subprocess.STDOUT)

    def wait_alive(self, session, timeout_s: float = 60.0) -> None:
        from sim import api

        deadline = time.monotonic() + timeout_s
        key = api.robot_key("cobot", api.ALIVE)
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise AssertionError(f"sim exited with {self.proc.returncode}: {self.log.read_text()[-2000:]}")
            if list(session.liveliness().get(key, timeout=1.0)):
                return
            time.sleep(0.1)
        raise AssertionError(f"sim not alive after {timeout_s} s: {self.log.read_text()[-2000:]}")

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait(10)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self._log.close()
        with contextlib.suppress(OSError):
            self.log.unlink()


@contextlib.contextmanager
def running_sim(world: str, speed: float = 1.0):
    """A sim process plus a test zenoh session connected to it: yields (sim, session)."""
    from sim.fabric import open_session

    sim = SimProcess(world, speed)
    try:
        session = open_session(connect=[sim.endpoint], listen=[])
        try:
            sim.wait_alive(session)
            yield sim, session
        finally:
            session.close()
    finally:
        sim.close()
