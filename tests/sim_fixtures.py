"""The simulated robot as its own process, driven over zenoh from a test (tests/conftest.py's
`sim` and `sim_factory` fixtures start them).

Each robot process listens on its own FREE loopback port (never the default 7450, so tests never
meet a user's `teachbot sim` or another engineer's run); `sim.endpoint` is that port as a zenoh
endpoint (pass it to your own code as `--connect ENDPOINT`), `sim.session` is a zenoh session
connected to it. Every `state`, `landmarks` and `truth` message is kept in `sim.history`.

The test is the robot's commander: the session holds the liveliness token
`commander/<sim.commander>` (`api.robot.commander_key`) from start to close, and `sim.move()`
names it, because the robot refuses a move without a live commander. `sim.move_raw(payload)`
sends the payload as it is (no commander added), for tests of what the robot refuses.

Stops are checked as physics, never as times: `sim.stop_since(t)` finds where the robot began to
slow down and where it came to rest, and `Stop.brake_budget_m` is the distance the brake
deceleration allows from the speed it had there, however late the stop came.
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
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from paths import REPO

from api import robot as api
from api.session import free_endpoint, open_session

START_TIMEOUT_S = 60.0
PHYSICS_STEP_S = 1 / 120  # the sim's fixed step (sim.server.PHYSICS_RATE_HZ)
UNLEASED = "names no commander"  # in the robot's refusal of a move without a commander

_commanders = itertools.count(1)  # one commander id per SimProcess in this test process


def speed_mps(state: api.RobotState) -> float:
    return math.hypot(state.vel.vx, state.vel.vy)


def at_rest(state: api.RobotState) -> bool:
    return state.vel == api.Twist()


@dataclass(frozen=True)
class Stop:
    """How the robot came to rest: `onset` is the last state before its speed first fell,
    `slower` the state after it, `rest` the first state at rest after that."""

    onset: api.RobotState
    slower: api.RobotState
    rest: api.RobotState

    @property
    def speed_mps(self) -> float:
        """The speed at the stop: what the robot was doing when it began to slow down."""
        return speed_mps(self.onset)

    @property
    def distance_m(self) -> float:
        """How far the robot went from the onset to rest."""
        return math.hypot(self.rest.pose.x - self.onset.pose.x, self.rest.pose.y - self.onset.pose.y)

    @property
    def brake_budget_m(self) -> float:
        """The most a brake allows from the onset: full speed until the next state (the brake
        acts in some step in between), then v^2 / (2 BRAKE_LINEAR_DECEL_MPS2), plus one step."""
        v = self.speed_mps
        return (v * (self.slower.t - self.onset.t) + v * v / (2 * api.BRAKE_LINEAR_DECEL_MPS2)
                + v * PHYSICS_STEP_S + 1e-6)

    def __str__(self) -> str:
        return (f"{self.distance_m:.4f} m from {self.speed_mps:.3f} m/s at sim time "
                f"{self.onset.t:.3f} s to rest at {self.rest.t:.3f} s; the brake allows "
                f"{self.brake_budget_m:.4f} m")


PORT_ATTEMPTS = 3  # a child told a free port may find it taken by then (the machine is shared)


def port_taken(error: BaseException | str) -> bool:
    """Did a child exit because the port it was told to listen on was taken meanwhile? (`error`:
    the exception that says so, or the child's log.)"""
    return "address already in use" in str(error).lower()


class SimProcess:
    """One `python -m cli sim` process and a zenoh session connected to it, with small helpers."""

    def __init__(self, world: str = "empty", name: str = "cobot", speed: float = 1.0,
                 args: tuple[str, ...] | list[str] = (), start_timeout_s: float = START_TIMEOUT_S,
                 connect: list[str] | None = None, endpoint: str | None = None,
                 open_session: Callable = open_session):
        """`endpoint`: where the sim listens (default a free loopback tcp port); `open_session`:
        how the test's own session to it is opened (a secure test passes one with credentials)."""
        self.api = api
        self.world, self.name, self.speed = world, name, speed
        for attempt in range(PORT_ATTEMPTS):
            self.endpoint = endpoint or free_endpoint()
            try:
                self._launch(args, connect, start_timeout_s, open_session)
                return
            except RuntimeError as error:  # another process took the free port before the sim
                if endpoint or attempt == PORT_ATTEMPTS - 1 or not port_taken(error):
                    raise

    def _launch(self, args, connect, start_timeout_s: float, open_session: Callable) -> None:
        name = self.name
        self._stderr = tempfile.NamedTemporaryFile(prefix=f"teachbot-sim-{name}-", suffix=".log",
                                                   delete=False)
        command = [sys.executable, "-m", "cli", "sim", "--world", str(self.world), "--name", name,
                   "--speed", str(self.speed), "--listen", self.endpoint, *map(str, args)]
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
            for leaf, parse in ((api.STATE, api.RobotState.from_dict),
                                (api.LANDMARKS, api.Landmarks.from_dict),
                                (api.TRUTH, api.Truth.from_dict))]
        try:
            self.wait_alive(start_timeout_s)
        except BaseException:
            self.close()
            raise

    # -- plumbing ---------------------------------------------------------------------------
    def key(self, leaf: str) -> str:
        return api.robot_key(self.name, leaf)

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
        replies = self.session.liveliness().get(self.key(api.ALIVE), timeout=1.0)
        return [str(r.ok.key_expr) for r in replies if r.ok is not None]

    def wait_alive(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"sim exited with {self.process.returncode}:\n{self.log()}")
            if self.alive_tokens():
                # the token is declared after every publisher; wait for the first of each too
                if self.wait_for(lambda: self.state is not None and self.landmarks is not None
                                 and self.truth is not None,
                                 timeout_s=max(1.0, deadline - time.monotonic()), raise_=False):
                    return
            time.sleep(0.1)
        raise TimeoutError(f"sim {self.name} did not come alive in {timeout_s} s:\n{self.log()}")

    # -- the messages received --------------------------------------------------------------
    def _get(self, leaf: str):
        with self._lock:
            return self._latest.get(leaf)

    @property
    def state(self):
        """The latest RobotState (odometry), or None."""
        return self._get(api.STATE)

    @property
    def landmarks(self):
        """The latest Landmarks (perception), or None."""
        return self._get(api.LANDMARKS)

    @property
    def truth(self):
        """The latest Truth (GROUND TRUTH: for test assertions only), or None."""
        return self._get(api.TRUTH)

    def states_since(self, t: float) -> list:
        """Every state message from sim time t on."""
        with self._lock:
            return [s for s in self.history[api.STATE] if s.t >= t]

    def truth_since(self, t: float) -> list:
        """Every ground-truth message from sim time t on."""
        with self._lock:
            return [s for s in self.history[api.TRUTH] if s.t >= t]

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float = 10.0, raise_: bool = True) -> bool:
        """Poll `predicate` until it is true; the wall-clock timeout only catches a hung robot."""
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

    def settled_truth(self, timeout_s: float = 10.0):
        """The newest ground truth once the robot has stopped (pose unchanged over 0.2 s sim)."""
        deadline = time.monotonic() + timeout_s
        previous = self.truth
        while time.monotonic() < deadline:
            time.sleep(0.05)
            now = self.truth
            if now.t - previous.t >= 0.2:
                if math.dist((now.robot.x, now.robot.y), (previous.robot.x, previous.robot.y)) < 1e-4 \
                        and abs(api.wrap_angle(now.robot.theta - previous.robot.theta)) < 1e-4:
                    return now
                previous = now
        raise AssertionError(f"the robot did not come to rest; sim log:\n{self.log()}")

    def stop_since(self, t: float, timeout_s: float = 30.0) -> Stop:
        """The robot's first stop after sim time t, once it is at rest (see `Stop`)."""
        def found() -> Stop | None:
            states = self.states_since(t)
            onset = next((i for i in range(len(states) - 1)
                          if speed_mps(states[i + 1]) < speed_mps(states[i]) - 1e-9), None)
            if onset is None:
                return None
            rest = next((s for s in states[onset + 1:] if at_rest(s)), None)
            return None if rest is None else Stop(states[onset], states[onset + 1], rest)

        self.wait_for(lambda: found() is not None, timeout_s)
        return found()

    # -- commands ---------------------------------------------------------------------------
    def _ask(self, leaf: str, payload: bytes | None, timeout_s: float, decode):
        """One query on `leaf` with the payload as it is; its reply decoded by `decode`."""
        kwargs = {"timeout": timeout_s}
        if payload is not None:
            kwargs["payload"] = payload
        for reply in self.session.get(self.key(leaf), **kwargs):
            if reply.ok is None:
                raise RuntimeError(f"{leaf} error reply: {reply.err.payload.to_bytes()!r}")
            return decode(json.loads(reply.ok.payload.to_bytes()))
        raise TimeoutError(f"no {leaf} reply within {timeout_s} s; sim log:\n{self.log()}")

    def move_raw(self, payload: bytes | None, timeout_s: float = 60.0):
        """Send a raw `move` query; returns the decoded MoveReply (or raises on no reply)."""
        return self._ask(api.MOVE, payload, timeout_s, api.MoveReply.from_dict)

    def move(self, dx: float = 0.0, dy: float = 0.0, dtheta: float = 0.0, vt: float = 0.5,
             vr: float = 0.5, timeout_s: float | None = None):
        """The paper's Move over zenoh, leased to this test's commander token; blocks until the
        robot replies (the motion's end)."""
        request = api.MoveRequest(dx, dy, dtheta, vt, vr, commander=self.commander)
        if timeout_s is None:  # sim-time duration at the capped speeds, in wall time, plus margin
            duration = (math.hypot(dx, dy) / min(vt, api.MAX_LINEAR_SPEED_MPS)
                        + abs(dtheta) / min(vr, api.MAX_ANGULAR_SPEED_RADPS) + 3.0)
            timeout_s = 10.0 + 3 * duration / self.speed
        return self.move_raw(api.encode(request), timeout_s)

    def reset(self, pose=None, timeout_s: float = 10.0):
        """Send a `reset` query (None: to the world's start); returns the decoded ResetReply."""
        return self.reset_raw(api.encode(api.ResetRequest(pose)), timeout_s)

    def reset_raw(self, payload: bytes | None, timeout_s: float = 10.0):
        """Send a raw `reset` query; returns the decoded ResetReply (or raises on no reply)."""
        return self._ask(api.RESET, payload, timeout_s, api.ResetReply.from_dict)

    def cmd_vel(self, vx: float = 0.0, vy: float = 0.0, wz: float = 0.0) -> None:
        self.session.put(self.key(api.CMD_VEL), api.encode(api.Twist(vx, vy, wz)))

    def put(self, leaf: str, payload: bytes) -> None:
        """Publish a payload as it is. Blocking congestion control: zenoh drops a put whose
        queue is full by default, and a test of what the robot does with a payload needs it
        delivered, however loaded the machine."""
        import zenoh

        self.session.put(self.key(leaf), payload, congestion_control=zenoh.CongestionControl.BLOCK)

    def estop(self, engaged: bool = True) -> None:
        """Latch the e-stop on `stop`, or release it on `release`."""
        leaf, message = api.estop_message(engaged)
        self.session.put(self.key(leaf), api.encode(message))

    def camera_jpeg(self, timeout_s: float = 5.0) -> bytes:
        for reply in self.session.get(self.key(api.CAMERA), timeout=timeout_s):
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
        """Stop the process (SIGTERM, then SIGKILL after 5 s) and close the session."""
        self.terminate(signal.SIGTERM, 5.0)
        for entity in (*self._subscribers, self._token):
            try:
                entity.undeclare()
            except Exception:  # noqa: BLE001 - the session may already be closed
                pass
        try:
            self.session.close()
        except Exception:  # noqa: BLE001
            pass
        self._stderr.close()
        Path(self._stderr.name).unlink(missing_ok=True)
