"""Test helpers for the daemon: `teachbot daemon` and `teachbot remote` as real processes.

`DaemonProcess` starts the daemon on its own free loopback port, connected to a sim process's
endpoint (tests/conftest.py's `sim_factory`), with its own task library, autosave dir and WAV
dir; `session()` is a zenoh session of the test's connected to it, and `connected(daemon)` that
session with a client and the daemon's events. `remote(...)` runs one `teachbot remote`
process. Every process is stopped at `close()` by its pid; the `daemons` fixture (import it)
starts them and closes them after the test, and the `talk` fixture (import it with `daemons`)
starts a sim, a daemon connected to it and the test's connection to the daemon in one call.

For the in-process unit tests: `open_assistant` (an Assistant whose events are collected),
`write_autosave` (a lesson as the daemon autosaves it), `ScriptedRobot` (the Robot protocol with
an e-stop and a brake, at a real-time pace) and `GatedSpeaker` (a speaker whose sentences can be
held or made to fail).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import NamedTuple

import pytest

from paths import REPO
from sim_fixtures import PORT_ATTEMPTS, port_taken


def teachbot(*args: str) -> list[str]:
    """The command line of `teachbot ARGS...` in this interpreter (`python -m cli`)."""
    return [sys.executable, "-m", "cli", *map(str, args)]


class DaemonProcess:
    def __init__(self, root: Path, robot_endpoint: str | None = None, extra: tuple = (),
                 name: str = "teachbot", env: dict | None = None, stdin=None,
                 speaker: bool = False):
        from api.session import free_endpoint

        self.root = Path(root)
        self.tasks, self.state, self.say_to = self.root / "tasks", self.root / "state", self.root / "say"
        self.name = name
        self.endpoint = free_endpoint()
        self.robot_endpoint = robot_endpoint
        self.extra = tuple(extra)
        self.env = dict(env or os.environ, PYTHONUNBUFFERED="1")
        self.stdin = stdin
        self.speaker = speaker
        self.logs: list[Path] = []
        self.process = None
        for attempt in range(PORT_ATTEMPTS):
            try:
                self.start()
                return
            except RuntimeError as error:  # another process took the free port before the daemon
                if attempt == PORT_ATTEMPTS - 1 or not port_taken(error):
                    raise
                self.logs.clear()  # the failed attempt's log is gone with it
                self.endpoint = free_endpoint()

    def start(self) -> None:
        args = ["daemon", "--name", self.name, "--tasks", self.tasks, "--state", self.state,
                *(() if self.speaker else ("--no-speaker",)), "--say-to", self.say_to,
                "--listen", self.endpoint, *self.extra]
        if self.robot_endpoint:
            args += ["--connect", self.robot_endpoint]
        log = Path(tempfile.mkstemp(prefix="teachbot-daemon-", suffix=".log")[1])
        self.logs.append(log)
        self._log = open(log, "wb")
        self.process = subprocess.Popen(teachbot(*args), cwd=REPO, stdout=self._log,
                                        stderr=subprocess.STDOUT, env=self.env,
                                        stdin=subprocess.PIPE if self.stdin else subprocess.DEVNULL)
        try:
            self.wait_ready()
        except BaseException:  # a daemon that never got ready is not left running
            self.close()
            raise

    def log(self) -> str:
        return "".join(p.read_text(errors="replace") for p in self.logs)

    def wait_ready(self, timeout_s: float = 120.0) -> None:
        deadline = time.monotonic() + timeout_s
        while "ready:" not in self.logs[-1].read_text(errors="replace"):
            if self.process.poll() is not None:
                raise RuntimeError(f"daemon exited with {self.process.returncode}:\n{self.log()}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"daemon not ready in {timeout_s} s:\n{self.log()}")
            time.sleep(0.05)

    def wait_log(self, text: str, timeout_s: float = 30.0, count: int = 1) -> None:
        deadline = time.monotonic() + timeout_s
        while self.log().count(text) < count:
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise TimeoutError(f"{text!r} not in the daemon log:\n{self.log()}")
            time.sleep(0.05)

    def kill(self) -> None:
        """SIGKILL: no clean-up at all (the crash test)."""
        self.process.kill()
        self.process.wait(10)
        self._log.close()

    def close(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(15)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(10)
        self._log.close()
        for log in self.logs:
            log.unlink(missing_ok=True)

    def session(self):
        from api.session import open_session

        return open_session(connect=[self.endpoint], listen=[])

    def remote(self, *args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess:
        return subprocess.run(teachbot("remote", "--assistant", self.name, "--connect",
                                       self.endpoint, *args),
                              cwd=REPO, capture_output=True, text=True, timeout=timeout_s)

    def follower(self, *args: str) -> subprocess.Popen:
        """`teachbot remote --events ...` as its own process (stdout: one JSON line per event)."""
        return subprocess.Popen(teachbot("remote", "--assistant", self.name, "--connect",
                                         self.endpoint, "--events", *args),
                                cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.fixture
def daemons(tmp_path):
    """Starts daemons: `daemons(robot_endpoint, sub="d", **DaemonProcess keywords)`, each in
    its own folder below tmp_path; all are closed after the test, the last started first."""
    started: list[DaemonProcess] = []

    def start(robot_endpoint=None, sub="d", **kw) -> DaemonProcess:
        daemon = DaemonProcess(tmp_path / sub, robot_endpoint, **kw)
        started.append(daemon)
        return daemon

    yield start
    for daemon in reversed(started):
        daemon.close()


class Events:
    """Collects the daemon's events in the test process (a zenoh subscriber)."""

    def __init__(self, session, name: str = "teachbot"):
        from assistant.client import AssistantClient

        self.items: list = []
        self._lock = threading.Lock()
        self._sub = AssistantClient(session, name).follow(self._on)

    def _on(self, event) -> None:
        with self._lock:
            self.items.append(event)

    def of(self, kind: str) -> list:
        with self._lock:
            return [e for e in self.items if str(e.kind) == kind]

    def wait(self, kind: str, timeout_s: float = 60.0, count: int = 1):
        deadline = time.monotonic() + timeout_s
        while len(self.of(kind)) < count:
            if time.monotonic() > deadline:
                raise TimeoutError(f"no {kind!r} event in {timeout_s} s; got "
                                   f"{[str(e.kind) for e in self.items]}")
            time.sleep(0.02)
        return self.of(kind)[count - 1]

    def wait_for(self, kind: str, matches, timeout_s: float = 60.0):
        """The first event of `kind` for which `matches(event)` holds, waited for (an event may
        come a moment after the reply to the query that caused it)."""
        deadline = time.monotonic() + timeout_s
        while not (found := [e for e in self.of(kind) if matches(e)]):
            if time.monotonic() > deadline:
                raise TimeoutError(f"no matching {kind!r} event in {timeout_s} s; got "
                                   f"{[e.to_dict() for e in self.of(kind)]}")
            time.sleep(0.02)
        return found[0]

    def close(self) -> None:
        self._sub.undeclare()


@contextmanager
def connected(daemon: DaemonProcess, timeout_s: float = 60.0):
    """A zenoh session of the test's to `daemon`: yields an AssistantClient (queries time out
    after timeout_s) once the daemon is alive, and its Events, followed from then on. The
    session and the subscriber are closed at the end."""
    from assistant.client import AssistantClient

    session = daemon.session()
    try:
        client = AssistantClient(session, daemon.name, timeout_s=timeout_s)
        client.wait_alive()
        events = Events(session, daemon.name)
        try:
            yield client, events
        finally:
            events.close()
    finally:
        session.close()


class Talk(NamedTuple):
    """A daemon, the sim it drives (None: none), and the test's client and events on it."""

    sim: object | None
    daemon: DaemonProcess
    client: object  # assistant.client.AssistantClient
    events: Events


@pytest.fixture
def talk(sim_factory, daemons):
    """`sim, daemon, client, events = talk(world="empty", speed=1, timeout_s=60, **daemons
    keywords)`: a sim process (none when world is None), a daemon connected to it, and the
    test's connection to the daemon (`connected`). The connections close first after the test,
    then the daemons, then the sims."""
    with ExitStack() as stack:
        def start(world: str | None = "empty", speed: float = 1, timeout_s: float = 60.0,
                  **kw) -> Talk:
            sim = sim_factory(world=world, speed=speed) if world is not None else None
            daemon = daemons(sim.endpoint if sim is not None else None, **kw)
            client, events = stack.enter_context(connected(daemon, timeout_s))
            return Talk(sim, daemon, client, events)

        yield start


def json_lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.startswith("{")]


# -- in-process doubles for the daemon's unit tests ------------------------------------------------

def open_assistant(library, state_dir: Path, **kw):
    """An open Assistant (Assistant's keywords) autosaving lesson "unit" in state_dir, and the
    list its events are appended to."""
    from assistant.conversation import Assistant
    from assistant.lesson import Lesson

    events: list = []
    a = Assistant(library, lesson=Lesson.for_assistant("unit", state_dir),
                  listeners=[events.append], **kw).open()
    return a, events


def write_autosave(state_dir: Path, *texts: str) -> Path:
    """Lesson "unit" autosaved in state_dir as the daemon writes it, one action step per text
    (none is checked here); its path."""
    path = Path(state_dir) / "lessons" / "unit.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({"format": "teachbot-lesson", "version": 1, "steps": [
        {"text": text, "kind": "action", "reply": ""} for text in texts]}))
    return path


class ScriptedRobot:
    """A robot double for the daemon's unit tests: the executor's Robot protocol plus the e-stop
    and a brake, at a real-time pace (each 1/60 s control tick waits up to `pace_s` wall seconds,
    and wakes at once on `wake()`), so a run lasts long enough to be stopped from another thread.

    `hold()` makes `latest()` block until `release()` (a robot slow to answer); `lose()` makes
    every call raise RobotLostError; `calls` records halt / brake / estop / move, in order.
    `brake_ends_move_as`: a status (e.g. COMMANDER_LOST) the move answers once a brake comes,
    as the real robot does when the brake's lease renewal reaches it before the brake itself;
    until then the move goes on as a real robot's does, whatever `interrupted()` says.
    """

    name = "scripted"

    def __init__(self, pace_s: float = 0.002, rate_hz: float = 60.0):
        from executor.perception import Perception
        from api.robot import Twist

        self.pace_s = pace_s
        self.dt = 1.0 / rate_hz
        self.t = 0.0
        self.x = self.y = self.theta = 0.0
        self.vel = Twist()
        self.latched = False
        self.lost = False
        self.calls: list[str] = []
        self.brake_ends_move_as = None  # api.robot.MoveStatus, or None: a brake cancels the move
        self._braked = False
        self.perception = Perception()
        self._cv = threading.Condition()
        self._open = threading.Event()
        self._open.set()
        self.held = threading.Event()  # set while a latest() call waits in hold()
        self._frame()

    # -- scripting ------------------------------------------------------------------------------
    def hold(self) -> None:
        self._open.clear()

    def release(self) -> None:
        self._open.set()

    def lose(self) -> None:
        with self._cv:
            self.lost = True
            self._cv.notify_all()

    def _frame(self) -> None:
        from api.robot import Landmarks

        self.perception.add(Landmarks(self.t, ()))

    def _check(self) -> None:
        from api.errors import RobotLostError

        if self.lost:
            raise RobotLostError("robot 'scripted' went away (its liveliness token disappeared)")

    def _advance(self) -> None:
        import math

        from api.robot import Twist

        if self.latched:
            self.vel = Twist()
        c, s = math.cos(self.theta), math.sin(self.theta)
        self.x += (c * self.vel.vx - s * self.vel.vy) * self.dt
        self.y += (s * self.vel.vx + c * self.vel.vy) * self.dt
        self.theta += self.vel.wz * self.dt
        self.t += self.dt
        self._frame()

    def _pace(self, interrupted) -> bool:
        """One paced tick; False when `interrupted()` turned true first."""
        with self._cv:
            self._check()
            if interrupted():
                return False
            self._cv.wait(self.pace_s)
            self._check()
            if interrupted():
                return False
            self._advance()
            return True

    # -- Robot protocol -------------------------------------------------------------------------
    def latest(self):
        from executor.perception import Perception
        from executor.robot import Tick
        from api.robot import Pose2D, RobotState

        if not self._open.is_set():
            self.held.set()
            self._open.wait()
            self.held.clear()
        with self._cv:
            self._check()
            state = RobotState(self.t, Pose2D(self.x, self.y, self.theta), self.vel, self.latched,
                               False)
            return Tick(state, Perception(self.perception.window, deque(self.perception.frames)))

    def tick(self, after_t, interrupted):
        while self.t <= after_t:
            if not self._pace(interrupted):
                return None
        return self.latest()

    def wait_frames(self, after_t, count, interrupted, max_wait_s=0.5, window=None):
        from executor.perception import Perception

        while True:
            fresh = [f for f in self.perception.frames if f.t > after_t]
            if len(fresh) >= count or self.t - after_t > max_wait_s:
                frames = fresh[-count:] if window is None else \
                    list(self.perception.frames)[-window:]
                return Perception(count if window is None else window, deque(frames))
            if not self._pace(interrupted):
                return None

    def cmd_vel(self, vx, vy, wz):
        from api.robot import Twist

        with self._cv:
            self._check()
            if not self.latched:
                self.vel = Twist(vx, vy, wz)

    def halt(self):
        from api.robot import Twist

        with self._cv:
            self.calls.append("halt")
            self._check()
            self.vel = Twist()

    def brake(self):
        from api.robot import Twist

        with self._cv:
            self.calls.append("brake")
            self._check()
            self.vel = Twist()
            self._braked = True
            self._cv.notify_all()

    def estop(self, latched: bool = True):
        from api.robot import Twist

        with self._cv:
            self.calls.append(f"estop {latched}")
            self._check()
            self.latched = latched
            if latched:
                self.vel = Twist()
            self._cv.notify_all()

    def wake(self):
        with self._cv:
            self._cv.notify_all()

    def move(self, request, interrupted):
        import math

        from api.robot import MoveReply, MoveStatus, Pose2D, Twist

        self.calls.append("move")
        self._braked = False
        if self.brake_ends_move_as is not None:
            return self._move_until_braked(request)
        length = math.hypot(request.dx, request.dy)
        duration = max(length / request.vt if length else 0.0,
                       abs(request.dtheta) / request.vr if request.dtheta else 0.0)
        steps = max(1, math.ceil(duration / self.dt))
        for _ in range(steps):
            if self.latched:
                return MoveReply(MoveStatus.ESTOPPED, Pose2D(self.x, self.y, self.theta), self.t,
                                 "the e-stop is latched")
            with self._cv:
                self.vel = Twist(request.dx / (steps * self.dt), request.dy / (steps * self.dt),
                                 request.dtheta / (steps * self.dt))
            if not self._pace(interrupted):
                self.halt()
                return MoveReply(MoveStatus.CANCELLED, Pose2D(self.x, self.y, self.theta), self.t,
                                 "cancelled by a cmd_vel command")
        with self._cv:
            self.vel = Twist()
        return MoveReply(MoveStatus.DONE, Pose2D(self.x, self.y, self.theta), self.t)


    def _move_until_braked(self, request):
        from api.robot import MoveReply, Pose2D, Twist

        with self._cv:
            self.vel = Twist(request.vt, 0.0, 0.0)
        while not self._braked:
            self._pace(lambda: self._braked)
        return MoveReply(self.brake_ends_move_as, Pose2D(self.x, self.y, self.theta), self.t,
                         "the move ended when the brake came")


class GatedSpeaker:
    """A speaker double: records each sentence; while `gate` is clear, `say()` blocks (a long
    sentence being spoken). `fail_on(text)` makes sentences containing `text` raise `error`."""

    def __init__(self):
        self.sentences: list[str] = []
        self.gate = threading.Event()
        self.gate.set()
        self.speaking = threading.Event()
        self.failures: dict[str, BaseException] = {}
        self._lock = threading.Lock()

    def fail_on(self, text: str, error: BaseException) -> None:
        self.failures[text] = error

    def say(self, text):
        from executor.speech import Spoken

        for needle, error in self.failures.items():
            if needle in text:
                raise error
        self.speaking.set()
        try:
            self.gate.wait()
        finally:
            self.speaking.clear()
        with self._lock:
            self.sentences.append(text)
        return Spoken(text)

    def wait_for(self, text: str, timeout_s: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if any(text in s for s in self.sentences):
                    return True
            time.sleep(0.01)
        return False
