"""Benchmark of the commander lease: how fast the robot stops when its commander is killed -9.

    .venv/bin/python bench/lease_bench.py [--trials 50] [--healthy 10] [--busy 1] [--seed 1]

Starts `python -m sim --world empty` at real time (speed 1), then, per kind, `--trials` times:
starts a commander `python -m executor run TASK --connect ENDPOINT`, waits until the robot moves
(> 0.2 m/s), waits a random 0-0.8 s more, kills the commander with SIGKILL, and measures the
wall time from the kill until a `state` message arrives that shows the robot at rest
(|v| < 0.01 m/s and |wz| < 0.01 rad/s). Between trials the bench drives the robot back to its
start with its own commander. Kinds:
- open loop: "forward 3 meters" (the robot's own Move);
- closed loop: "forward until you are 0.1 meters from landmark 1 max 5 meters" (cmd_vel from
  executor/closed_loop.py at the state rate).
Then `--healthy` live commanders run "forward 1 meters" to the end, to count spurious stops.
`--busy N` runs N busy-loop processes during the whole bench (a loaded machine must not stop a
healthy commander's move). Prints a table; the goal is p99 <= 0.6 s and 0 outlived, 0 spurious.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from executor.robot import ZenohRobot  # noqa: E402
from graph.store import TaskLibrary  # noqa: E402
from nlu.dialogue import Dialogue  # noqa: E402
from sim import api  # noqa: E402
from sim.fabric import free_endpoint, open_session  # noqa: E402

GOAL_S = 0.6  # kill -9 to rest, wall time
MOVING_MPS = 0.2
REST_MPS = 0.01
REST_RADPS = 0.01
GIVE_UP_S = 10.0  # a trial that has not come to rest by then counts as this long
TASKS = {"open loop": ["Forward 3 meters", "Stop"],
         "closed loop": ["Forward until you are 0.1 meters from landmark 1 max 5 meters", "Stop"],
         "healthy": ["Forward 1 meters", "Stop"]}


class States:
    """The robot's `state` stream, with the wall time each message arrived."""

    def __init__(self, session, robot: str):
        self._cv = threading.Condition()
        self.latest: tuple[float, api.RobotState] | None = None
        self._subscriber = session.declare_subscriber(api.robot_key(robot, api.STATE), self._on_state)

    def _on_state(self, sample) -> None:
        state = api.RobotState.from_dict(api.decode_json(sample.payload.to_bytes(), "state"))
        with self._cv:
            self.latest = (time.monotonic(), state)
            self._cv.notify_all()

    def wait(self, predicate, after: float, timeout_s: float) -> float | None:
        """The arrival time of the first state after wall time `after` for which predicate holds."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while True:
                if self.latest is not None and self.latest[0] > after and predicate(self.latest[1]):
                    return self.latest[0]
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cv.wait(left)

    def close(self) -> None:
        self._subscriber.undeclare()


def speed(state: api.RobotState) -> float:
    return math.hypot(state.vel.vx, state.vel.vy)


def at_rest(state: api.RobotState) -> bool:
    return speed(state) < REST_MPS and abs(state.vel.wz) < REST_RADPS


def teach(library: TaskLibrary) -> None:
    for name, lines in TASKS.items():
        dialogue = Dialogue()
        for line in lines:
            dialogue.hear(line)
        library.save(f"bench {name}", dialogue.graph)


def commander(library: TaskLibrary, kind: str, endpoint: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "executor", "run", f"bench {kind}",
                             "--tasks", str(library.root), "--connect", endpoint, "--no-speaker",
                             "--quiet"], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def go_home(robot: ZenohRobot, states: States) -> bool:
    """Drive back to the odometry origin, heading 0 (True when the move is done)."""
    states.wait(at_rest, time.monotonic() - 1.0, GIVE_UP_S)
    pose = robot.latest().state.pose
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    request = api.MoveRequest(dx=-(c * pose.x + s * pose.y), dy=-(-s * pose.x + c * pose.y),
                              dtheta=-pose.theta, vt=0.75, vr=1.0)
    return robot.move(request, lambda: False).ok


def kill_trials(kind: str, trials: int, library: TaskLibrary, endpoint: str, robot: ZenohRobot,
                states: States, rng: random.Random, spurious: list[str]) -> list[float]:
    latencies = []
    for trial in range(trials):
        process = commander(library, kind, endpoint)
        try:
            moving = states.wait(lambda s: speed(s) > MOVING_MPS, time.monotonic(), 60.0)
            if moving is None:
                raise RuntimeError(f"{kind} trial {trial}: the robot never moved; commander said:\n"
                                   f"{process.communicate(timeout=5)[1].decode(errors='replace')}")
            time.sleep(rng.uniform(0.0, 0.8))
            killed = time.monotonic()
            process.send_signal(signal.SIGKILL)
            rest = states.wait(at_rest, killed, GIVE_UP_S)
            latencies.append(GIVE_UP_S if rest is None else rest - killed)
        finally:
            process.kill()
            process.wait()
        if not go_home(robot, states):
            spurious.append(f"{kind} trial {trial}: the bench's move home did not complete")
    return latencies


def healthy_trials(trials: int, library: TaskLibrary, endpoint: str, robot: ZenohRobot,
                   states: States, spurious: list[str]) -> int:
    completed = 0
    for trial in range(trials):
        process = commander(library, "healthy", endpoint)
        _, err = process.communicate(timeout=120)
        if process.returncode == 0:
            completed += 1
        else:
            spurious.append(f"healthy trial {trial}: exit {process.returncode}: {err.decode()[-300:]}")
        if not go_home(robot, states):
            spurious.append(f"healthy trial {trial}: the bench's move home did not complete")
    return completed


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, math.ceil(q * len(ordered)) - 1)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=50, help="kills per kind (default: 50)")
    parser.add_argument("--healthy", type=int, default=10,
                        help="live commanders that must complete their move (default: 10)")
    parser.add_argument("--busy", type=int, default=1,
                        help="busy-loop processes running during the bench (default: 1)")
    parser.add_argument("--kinds", default="open loop,closed loop",
                        help="comma-separated kinds to kill (default: open loop,closed loop)")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    rng = random.Random(args.seed)
    endpoint = free_endpoint()
    workdir = tempfile.TemporaryDirectory(prefix="teachbot-lease-bench-")
    library = TaskLibrary(Path(workdir.name) / "tasks")
    teach(library)
    log = open(Path(workdir.name) / "sim.log", "w+b")
    sim = subprocess.Popen([sys.executable, "-m", "sim", "--world", "empty", "--listen", endpoint,
                            "--log-level", "warning"], cwd=REPO, stdout=subprocess.DEVNULL, stderr=log)
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.busy)]
    session = open_session(connect=[endpoint], listen=[])
    states = States(session, api.DEFAULT_ROBOT)
    rows, spurious = [], []
    try:
        with ZenohRobot(session, ready_timeout_s=60.0) as robot:
            for kind in [k.strip() for k in args.kinds.split(",") if k.strip()]:
                latencies = kill_trials(kind, args.trials, library, endpoint, robot, states, rng, spurious)
                rows.append((kind, len(latencies), statistics.median(latencies),
                             percentile(latencies, 0.99), max(latencies),
                             sum(latency > GOAL_S for latency in latencies)))
            completed = healthy_trials(args.healthy, library, endpoint, robot, states, spurious)
    finally:
        states.close()
        session.close()
        for process in busy:
            process.kill()
            process.wait()
        sim.send_signal(signal.SIGTERM)
        try:
            sim.wait(10)
        except subprocess.TimeoutExpired:
            sim.kill()
            sim.wait()
        log.seek(0)
        sim_log = log.read().decode(errors="replace")
        log.close()
        workdir.cleanup()
    print(f"commander killed -9 mid-motion -> robot at rest (|v| < {REST_MPS} m/s, |wz| < "
          f"{REST_RADPS} rad/s in its state), wall seconds; sim speed 1, {args.busy} busy "
          f"process(es), {os.cpu_count()} cores")
    print(f"| {'kind':<12} | trials |  p50 s |  p99 s |  max s | outlived (> {GOAL_S} s) |")
    print(f"|{'-' * 14}|--------|--------|--------|--------|{'-' * 20}|")
    for kind, trials, p50, p99, worst, outlived in rows:
        print(f"| {kind:<12} | {trials:>6} | {p50:6.3f} | {p99:6.3f} | {worst:6.3f} | {outlived:>18} |")
    print(f"healthy commanders: {completed} of {args.healthy} completed their move; "
          f"spurious stops: {len(spurious)}")
    for line in spurious:
        print(f"  {line}")
    if "Traceback" in sim_log:
        print(sim_log[-2000:])
    return 0 if all(row[5] == 0 for row in rows) and not spurious else 1


if __name__ == "__main__":
    sys.exit(main())
