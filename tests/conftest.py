"""Shared fixtures: the simulated robot as its own process, driven over zenoh from the test.

`sim_factory` (function scope) starts `python -m cli sim` processes and cleans them all up:

    def test_something(sim_factory):
        robot = sim_factory(world="get_coffee", speed=4)       # waits for the `alive` token
        reply = robot.move(dx=1.0)                              # MoveReply, after the motion
        robot.wait_for(lambda: robot.state is not None)
        truth = robot.truth                                     # ground truth: tests only!

`sim` is the same with defaults (world "empty", speed 1); parametrise it with a marker:
`@pytest.mark.sim(world="follow_sign", speed=4, name="cobot", args=["--width", "640"])`.

Each robot process listens on its own FREE loopback port (never the default 7450, so tests never
meet a user's `teachbot sim` or another engineer's run); `robot.endpoint` is that port as a zenoh
endpoint (pass it to your own code as `--connect ENDPOINT`), `robot.session` is a zenoh session
connected to it. At teardown the process gets SIGTERM (then SIGKILL after 5 s) and the session
is closed. `robot.log()` returns the process's stderr so far (useful in assertion messages).

The test is the robot's commander: the session holds the liveliness token
`commander/<robot.commander>` (`api.robot.commander_key`) from start to close, and `robot.move()`
names it, because the robot refuses a move without a live commander. `robot.move_raw(payload)`
sends the payload as it is (no commander added), for tests of what the robot refuses.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Callable

import shutil

import pytest

from paths import REPO, TESTS

START_TIMEOUT_S = 60.0

_commanders = itertools.count(1)  # one commander id per SimProcess in this test process
UNLEASED = "names no commander"  # in the robot's refusal of a move without a commander


def pytest_configure(config):
    config.addinivalue_line("markers", "sim(world=..., speed=..., name=..., args=[...]): "
                                       "options for the `sim` fixture's robot process")
    config.addinivalue_line("markers", "integration: needs a real part (the sim process, the "
                                       "daemon, the Vosk model, espeak-ng, an audio device); "
                                       "every test under tests/integration/ has it, and "
                                       "`-m 'not integration'` runs the quick unit tests only")


def pytest_collection_modifyitems(config, items):
    integration = TESTS / "integration"
    for item in items:
        if integration in Path(item.fspath).parents:
            item.add_marker(pytest.mark.integration)


class SimProcess:
    """One `python -m sim` process and a zenoh session connected to it, with small helpers."""

    def __init__(self, world: str = "empty", name: str = "cobot", speed: float = 1.0,
                 args: tuple[str, ...] | list[str] = (), start_timeout_s: float = START_TIMEOUT_S,
                 connect: list[str] | None = None):
        from api import robot as api
        from api.session import free_endpoint, open_session

        self.api = api
        self.world, self.name, self.speed = world, name, speed
        self.endpoint = free_endpoint()
        self._stderr = tempfile.NamedTemporaryFile(prefix=f"teachbot-sim-{name}-", suffix=".log",
                                                   delete=False)
        command = [sys.executable, "-m", "cli", "sim", "--world", str(world), "--name", name,
                   "--speed", str(speed), "--listen", self.endpoint, *map(str, args)]
        for endpoint in connect or []:
            command += ["--connect", endpoint]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.process = subprocess.Popen(command, cwd=REPO, stdout=subprocess.DEVNULL,
                                        stderr=self._stderr, env=env)
        self.session = open_session(connect=[self.endpoint], listen=[])
        self.commander = f"tests-{os.getpid()}-{next(_commanders)}"
        self._token = self.session.liveliness().declare_token(api.commander_key(name, self.commander))
        self._lock = threading.Lock()
        self._latest: dict[str, object] = {}
        self.history: dict[str, list] = {"state": [], "landmarks": [], "truth": []}
        self._subscribers = [
            self.session.declare_subscriber(self.key(leaf), self._listener(leaf, parse))
            for leaf, parse in (("state", api.RobotState.from_dict),
                                ("landmarks", api.Landmarks.from_dict), ("truth", api.Truth.from_dict))]
        try:
            self.wait_alive(start_timeout_s)
        except BaseException:
            self.close()
            raise

    # -- plumbing ---------------------------------------------------------------------------
    def key(self, leaf: str) -> str:
        return self.api.robot_key(self.name, leaf)

    def _listener(self, leaf: str, parse) -> Callable:
        def on_sample(sample) -> None:
            message = parse(json.loads(sample.payload.to_bytes()))
            with self._lock:
                self._latest[leaf] = message
                self.history[leaf].append(message)
        return on_sample

    def log(self) -> str:
        """The robot process's stderr so far."""
        return Path(self._stderr.name).read_text(errors="replace")

    def alive_tokens(self) -> list[str]:
        """The robot liveliness tokens present now (one liveliness query)."""
        replies = self.session.liveliness().get(self.key("alive"), timeout=1.0)
        return [str(r.ok.key_expr) for r in replies if r.ok is not None]

    def wait_alive(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"sim exited with {self.process.returncode}:\n{self.log()}")
            if self.alive_tokens():
                # the token is declared after every publisher; wait for the first state too
                if self.wait_for(lambda: self.state is not None and self.landmarks is not None,
                                 timeout_s=max(1.0, deadline - time.monotonic()), raise_=False):
                    return
            time.sleep(0.1)
        raise TimeoutError(f"sim {self.name} did not come alive in {timeout_s} s:\n{self.log()}")

    # -- latest messages --------------------------------------------------------------------
    def _get(self, leaf: str):
        with self._lock:
            return self._latest.get(leaf)

    @property
    def state(self):
        """The latest RobotState (odometry), or None."""
        return self._get("state")

    @property
    def landmarks(self):
        """The latest Landmarks (perception), or None."""
        return self._get("landmarks")

    @property
    def truth(self):
        """The latest Truth (GROUND TRUTH: for test assertions only), or None."""
        return self._get("truth")

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float = 10.0, raise_: bool = True) -> bool:
        """Poll `predicate` (wall-clock timeout) until it is true."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.01)
        if raise_:
            raise TimeoutError(f"condition not met within {timeout_s} s; sim log:\n{self.log()}")
        return False

    def wait_sim_time(self, seconds: float, timeout_s: float | None = None) -> None:
        """Wait until `seconds` of sim time have passed (by the `state` stream)."""
        start = self.state.t
        self.wait_for(lambda: self.state.t >= start + seconds,
                      timeout_s or 10.0 + 3 * seconds / self.speed)

    # -- commands ---------------------------------------------------------------------------
    def move_raw(self, payload: bytes | None, timeout_s: float = 60.0):
        """Send a raw `move` query; returns the decoded MoveReply (or raises on no reply)."""
        kwargs = {"timeout": timeout_s}
        if payload is not None:
            kwargs["payload"] = payload
        for reply in self.session.get(self.key("move"), **kwargs):
            if reply.ok is None:
                raise RuntimeError(f"move error reply: {reply.err.payload.to_bytes()!r}")
            return self.api.MoveReply.from_dict(json.loads(reply.ok.payload.to_bytes()))
        raise TimeoutError(f"no move reply within {timeout_s} s; sim log:\n{self.log()}")

    def move(self, dx: float = 0.0, dy: float = 0.0, dtheta: float = 0.0, vt: float = 0.5,
             vr: float = 0.5, timeout_s: float | None = None):
        """The paper's Move over zenoh, leased to this test's commander token; blocks until the
        robot replies (the motion's end)."""
        request = self.api.MoveRequest(dx, dy, dtheta, vt, vr, commander=self.commander)
        if timeout_s is None:  # sim-time duration at the capped speeds, in wall time, plus margin
            duration = math.hypot(dx, dy) / min(vt, 0.75) + abs(dtheta) / min(vr, 1.0) + 3.0
            timeout_s = 10.0 + 3 * duration / self.speed
        return self.move_raw(self.api.encode(request), timeout_s)

    def cmd_vel(self, vx: float = 0.0, vy: float = 0.0, wz: float = 0.0) -> None:
        self.session.put(self.key("cmd_vel"), self.api.encode(self.api.Twist(vx, vy, wz)))

    def put(self, leaf: str, payload: bytes) -> None:
        self.session.put(self.key(leaf), payload)

    def estop(self, engaged: bool = True) -> None:
        self.session.put(self.key("stop"), self.api.encode(self.api.EStop(engaged)))

    def camera_jpeg(self, timeout_s: float = 5.0) -> bytes:
        for reply in self.session.get(self.key("camera"), timeout=timeout_s):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
        raise TimeoutError("no camera reply")

    # -- ending -----------------------------------------------------------------------------
    def terminate(self, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> int:
        """Send `sig` and wait for the exit status (SIGKILL if it does not exit in time)."""
        if self.process.poll() is None:
            self.process.send_signal(sig)
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return self.process.returncode

    def close(self) -> None:
        self.terminate(signal.SIGTERM, 5.0)
        for entity in (*self._subscribers, self._token):
            try:
                entity.undeclare()
            except Exception:  # noqa: BLE001
                pass
        try:
            self.session.close()
        except Exception:  # noqa: BLE001
            pass
        self._stderr.close()
        Path(self._stderr.name).unlink(missing_ok=True)


@pytest.fixture
def sim_factory():
    """Start robot processes: `sim_factory(world=..., name=..., speed=..., args=[...])`."""
    started: list[SimProcess] = []

    def start(**options) -> SimProcess:
        robot = SimProcess(**options)
        started.append(robot)
        return robot

    yield start
    for robot in reversed(started):
        robot.close()


@pytest.fixture
def sim(request, sim_factory) -> SimProcess:
    """One robot process; options from `@pytest.mark.sim(...)` (default: empty world, speed 1)."""
    marker = request.node.get_closest_marker("sim")
    options = dict(marker.kwargs) if marker else {}
    return sim_factory(**options)


# Tools the suite needs from Debian. `make test` installs them, so a missing one is a failure, not
# a skip: a skipped test would hide a missing part.
def _require(tools: list[str], packages: str) -> None:
    missing = [tool for tool in tools if shutil.which(tool) is None]
    if missing:
        pytest.fail(f"{', '.join(missing)} not installed (Debian {packages}; `make test` installs it)")


@pytest.fixture
def graphviz() -> None:
    _require(["dot"], "package graphviz")


@pytest.fixture
def pulseaudio() -> None:
    _require(["pulseaudio", "pactl", "paplay"], "packages pulseaudio, pulseaudio-utils")
