"""Benchmark of the commander lease: how fast the robot stops when its commander is killed -9.

    .venv/bin/python bench/lease_bench.py [--trials 50] [--healthy 10] [--busy 1] [--seed 1]
        [--kinds KIND [KIND ...]]

Starts `python -m cli sim --world empty` at real time (speed 1), then, per kind, `--trials` times:
starts a commander, has it run a task, waits until the robot moves (> 0.2 m/s), waits a random
0-0.8 s more, kills the commander with SIGKILL, and measures the wall time from the kill until a
`state` message arrives that shows the robot at rest (|v| < 0.01 m/s and |wz| < 0.01 rad/s).
Between trials the bench drives the robot back to its start with its own commander. Kinds:
- open loop: `python -m cli run TASK --connect ENDPOINT` runs "forward 3 meters" (the
  robot's own Move);
- closed loop: the same with "forward until you are 0.1 meters from landmark 1 max 5 meters"
  (cmd_vel from executor/closed_loop.py at the state rate);
- daemon, open loop / daemon, closed loop: a fresh `python -m cli daemon --no-voice` per
  trial (the bench's task library, its own state dir, connected to the sim) is told "run far" /
  "run seek" over its `instruct` API; the first daemon is taught both tasks over `instruct`
  ("forward 3 meters", "stop", "save far"; the closed-loop step above, "stop", "save seek").
Then `--healthy` live commanders run "forward 1 meters" to the end, to count spurious stops.
`--busy N` runs N busy-loop processes during the whole bench (a loaded machine must not stop a
healthy commander's move). Prints a table; the goal is p99 <= 0.6 s and 0 outlived, 0 spurious.
"""

from __future__ import annotations

import argparse
import collections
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

from assistant.client import AssistantClient  # noqa: E402
from executor.robot import ZenohRobot  # noqa: E402
from graph.store import TaskLibrary  # noqa: E402
from nlu.dialogue import Dialogue  # noqa: E402
from api import robot as api  # noqa: E402
from api.session import free_endpoint, open_session  # noqa: E402

GOAL_S = 0.6  # kill -9 to rest, wall time
MOVING_MPS = 0.2
REST_MPS = 0.01
REST_RADPS = 0.01
GIVE_UP_S = 10.0  # a trial that has not come to rest by then counts as this long
MOVE_WAIT_S = 60.0  # wall seconds a trial waits for the robot to move before it fails
READY_S = 60.0  # wall seconds a daemon has to say it is ready
TASKS = {"open loop": ["Forward 3 meters", "Stop"],
         "closed loop": ["Forward until you are 0.1 meters from landmark 1 max 5 meters", "Stop"],
         "healthy": ["Forward 1 meters", "Stop"]}
# kind -> (task name, what the daemon is taught over `instruct`)
DAEMON_TASKS = {
    "daemon, open loop": ("far", ("forward 3 meters", "stop", "save far")),
    "daemon, closed loop": ("seek", ("forward until you are 0.1 meters from landmark 1 max 5 "
                                     "meters", "stop", "save seek")),
}
KINDS = ("open loop", "closed loop", *DAEMON_TASKS)


class States:
    """The robot's `state` stream, with the wall time each message arrived (the last
    HISTORY of them)."""

    HISTORY = 4096  # a few minutes at the state rate: more than any trial's window

    def __init__(self, session, robot: str):
        self._cv = threading.Condition()
        self._history: collections.deque[tuple[float, api.RobotState]] = \
            collections.deque(maxlen=self.HISTORY)
        self._subscriber = session.declare_subscriber(api.robot_key(robot, api.STATE),
                                                      self._on_state)

    def _on_state(self, sample) -> None:
        state = api.RobotState.from_dict(api.decode_json(sample.payload.to_bytes(), "state"))
        with self._cv:
            self._history.append((time.monotonic(), state))
            self._cv.notify_all()

    def wait(self, predicate, after: float, timeout_s: float) -> float | None:
        """The arrival time of the first state after wall time `after` for which predicate holds."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while True:
                for wall, state in [entry for entry in self._history if entry[0] > after]:
                    if predicate(state):
                        return wall
                    after = wall
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cv.wait(left)

    def window(self, start: float, end: float) -> tuple[float, float]:
        """(sim seconds, longest wall gap between two state messages in seconds) from the last
        state before wall time `start` to the first at or after `end`."""
        with self._cv:
            history = list(self._history)
        before = [entry for entry in history if entry[0] < start][-1:]
        inside = [entry for entry in history if start <= entry[0] <= end]
        after = [entry for entry in history if entry[0] > end][:1]
        span = before + inside + after
        if len(span) < 2:
            return float("nan"), float("nan")
        gap = max(b[0] - a[0] for a, b in zip(span, span[1:]))
        return span[-1][1].t - span[0][1].t, gap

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


class RunCommander:
    """`teachbot run TASK` as a process: it starts the task as soon as it is up."""

    def __init__(self, library: TaskLibrary, kind: str, endpoint: str):
        self.process = subprocess.Popen(
            [sys.executable, "-m", "cli", "run", f"bench {kind}", "--tasks",
             str(library.root), "--connect", endpoint, "--no-speaker", "--quiet"],
            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)

    def start(self) -> None:
        """Nothing to do: the process runs its task from the start."""

    def kill(self) -> None:
        self.process.send_signal(signal.SIGKILL)

    def said(self) -> str:
        """What the process wrote to stderr (once it has ended)."""
        try:
            return self.process.communicate(timeout=5)[1].decode(errors="replace")
        except subprocess.TimeoutExpired:
            return "(still running)"

    def close(self) -> None:
        self.process.kill()
        self.process.wait()
        if self.process.stderr is not None:
            self.process.stderr.close()


class DaemonCommander:
    """`teachbot daemon --no-voice` as a process, with a client session of the bench's: `start()`
    waits until it is ready, teaches it the bench's tasks if the library lacks them, and says
    "run TASK" over `instruct`."""

    def __init__(self, workdir: Path, library: TaskLibrary, kind: str, robot_endpoint: str,
                 serial: int):
        self.library = library
        self.task, self.lesson = DAEMON_TASKS[kind]
        self.endpoint = free_endpoint()
        self.log_path = workdir / f"daemon-{serial:03d}.log"
        self.session = None
        with open(self.log_path, "wb") as log:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "cli", "daemon", "--no-voice", "--no-speaker",
                 "--tasks", str(library.root), "--state", str(workdir / "state"),
                 "--connect", robot_endpoint, "--listen", self.endpoint],
                cwd=REPO, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                env=dict(os.environ, PYTHONUNBUFFERED="1"))

    def start(self) -> None:
        deadline = time.monotonic() + READY_S
        while "ready:" not in self.log():
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the daemon was not ready in {READY_S:g} s (exit "
                                   f"{self.process.poll()}); it said:\n{self.said()}")
            time.sleep(0.05)
        self.session = open_session(connect=[self.endpoint], listen=[])
        client = AssistantClient(self.session, timeout_s=30.0)
        client.wait_alive(READY_S)
        for task, lesson in DAEMON_TASKS.values():
            if not self.library.exists(task):
                replies = [client.instruct(line).reply for line in lesson]
                if not self.library.exists(task):
                    raise RuntimeError(f"teaching {task!r} over instruct saved nothing; the "
                                       f"daemon replied {replies}")
        reply = client.instruct(f"run {self.task}").reply
        if reply != f"Running {self.task}.":
            raise RuntimeError(f"the daemon answered {reply!r} to 'run {self.task}'")

    def kill(self) -> None:
        self.process.send_signal(signal.SIGKILL)

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def said(self) -> str:
        return self.log()[-2000:]

    def close(self) -> None:
        self.process.kill()
        self.process.wait()
        if self.session is not None:
            self.session.close()
            self.session = None


def go_home(robot: ZenohRobot, states: States) -> bool:
    """Drive back to the odometry origin, heading 0 (True when the move is done)."""
    states.wait(at_rest, time.monotonic() - 1.0, GIVE_UP_S)
    pose = robot.latest().state.pose
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    request = api.MoveRequest(dx=-(c * pose.x + s * pose.y), dy=-(-s * pose.x + c * pose.y),
                              dtheta=-pose.theta, vt=0.75, vr=1.0)
    return robot.move(request, lambda: False).ok


def kill_trials(kind: str, trials: int, spawn, robot: ZenohRobot, states: States,
                rng: random.Random, spurious: list[str], slow: list[str]) -> list[float]:
    """`trials` kills of the commanders `spawn(trial)` starts; the kill -> rest wall times.
    Each trial over GOAL_S adds a line to `slow` with the sim time it took and the longest gap
    in the state stream (a sim starved of CPU publishes nothing and its clock stands still)."""
    latencies = []
    for trial in range(trials):
        started = time.monotonic()
        process = spawn(trial)
        try:
            process.start()
            moving = states.wait(lambda s: speed(s) > MOVING_MPS, started, MOVE_WAIT_S)
            if moving is None:
                raise RuntimeError(f"{kind} trial {trial}: the robot never moved; commander said:\n"
                                   f"{process.said()}")
            time.sleep(rng.uniform(0.0, 0.8))
            killed = time.monotonic()
            process.kill()
            rest = states.wait(at_rest, killed, GIVE_UP_S)
            latencies.append(GIVE_UP_S if rest is None else rest - killed)
        finally:
            process.close()
        sim_s, gap_s = states.window(killed, killed + latencies[-1])
        line = (f"{kind} trial {trial}: at rest {latencies[-1]:.3f} wall s after the kill, "
                f"{sim_s:.3f} sim s; longest gap between state messages {gap_s:.3f} s")
        print(line, file=sys.stderr, flush=True)
        if latencies[-1] > GOAL_S:
            slow.append(line)
        if not go_home(robot, states):
            spurious.append(f"{kind} trial {trial}: the bench's move home did not complete")
    return latencies


def healthy_trials(trials: int, library: TaskLibrary, endpoint: str, robot: ZenohRobot,
                   states: States, spurious: list[str]) -> int:
    completed = 0
    for trial in range(trials):
        process = RunCommander(library, "healthy", endpoint).process
        try:
            _, err = process.communicate(timeout=120)
        finally:
            process.kill()
            process.wait()
            process.stderr.close()
        if process.returncode == 0:
            completed += 1
        else:
            spurious.append(f"healthy trial {trial}: exit {process.returncode}: "
                            f"{err.decode()[-300:]}")
        if not go_home(robot, states):
            spurious.append(f"healthy trial {trial}: the bench's move home did not complete")
    return completed


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, math.ceil(q * len(ordered)) - 1)]


def spawner(kind: str, workdir: Path, library: TaskLibrary, endpoint: str):
    """How each trial of `kind` starts its commander: trial number -> commander."""
    if kind in DAEMON_TASKS:
        return lambda trial: DaemonCommander(workdir, library, kind, endpoint, trial)
    return lambda trial: RunCommander(library, kind, endpoint)


def tracebacks(path: Path) -> str:
    text = path.read_text(errors="replace") if path.exists() else ""
    return text[text.index("Traceback"):][-2000:] if "Traceback" in text else ""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=50, help="kills per kind (default: 50)")
    parser.add_argument("--healthy", type=int, default=10,
                        help="live commanders that must complete their move (default: 10)")
    parser.add_argument("--busy", type=int, default=1,
                        help="busy-loop processes running during the bench (default: 1)")
    parser.add_argument("--kinds", nargs="+", choices=KINDS, default=list(KINDS), metavar="KIND",
                        help=f"the kinds to kill, each one argument (default: all of "
                             f"{', '.join(repr(k) for k in KINDS)})")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    if args.trials < 1 or args.healthy < 0 or args.busy < 0:
        parser.error("--trials must be at least 1, --healthy and --busy at least 0")
    rng = random.Random(args.seed)
    endpoint = free_endpoint()
    workdir = tempfile.TemporaryDirectory(prefix="teachbot-lease-bench-")
    root = Path(workdir.name)
    library = TaskLibrary(root / "tasks")
    teach(library)
    log = open(root / "sim.log", "w+b")
    sim = subprocess.Popen([sys.executable, "-m", "cli", "sim", "--world", "empty", "--listen", endpoint,
                            "--log-level", "warning"], cwd=REPO, stdout=subprocess.DEVNULL,
                           stderr=log)
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.busy)]
    session = states = None
    rows, spurious, slow, completed, daemon_errors = [], [], [], 0, []
    try:
        session = open_session(connect=[endpoint], listen=[])
        states = States(session, api.DEFAULT_ROBOT)
        # The bench's own commander only drives home: a sim stalled by load is waited for.
        with ZenohRobot(session, state_timeout_s=GIVE_UP_S, ready_timeout_s=60.0) as robot:
            for kind in args.kinds:
                latencies = kill_trials(kind, args.trials, spawner(kind, root, library, endpoint),
                                        robot, states, rng, spurious, slow)
                rows.append((kind, len(latencies), statistics.median(latencies),
                             percentile(latencies, 0.99), max(latencies),
                             sum(latency > GOAL_S for latency in latencies)))
            completed = healthy_trials(args.healthy, library, endpoint, robot, states, spurious)
        daemon_errors = [text for path in sorted(root.glob("daemon-*.log"))
                         if (text := tracebacks(path))]
    except BaseException:
        print(f"the sim said:\n{(root / 'sim.log').read_text(errors='replace')[-2000:]}",
              file=sys.stderr)
        raise
    finally:
        if states is not None:
            states.close()
        if session is not None:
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
        log.close()
        sim_log = tracebacks(root / "sim.log")
        workdir.cleanup()
    print(f"commander (teachbot run, or the daemon) killed -9 mid-motion -> robot at rest "
          f"(|v| < {REST_MPS} m/s, |wz| < {REST_RADPS} rad/s in its state), wall seconds; "
          f"sim speed 1, {args.busy} busy process(es), {os.cpu_count()} cores")
    print(f"| {'kind':<19} | trials |  p50 s |  p99 s |  max s | outlived (> {GOAL_S} s) |")
    print(f"|{'-' * 21}|--------|--------|--------|--------|{'-' * 20}|")
    for kind, trials, p50, p99, worst, outlived in rows:
        print(f"| {kind:<19} | {trials:>6} | {p50:6.3f} | {p99:6.3f} | {worst:6.3f} "
              f"| {outlived:>18} |")
    for line in slow:
        print(f"  outlived: {line}")
    print(f"healthy commanders: {completed} of {args.healthy} completed their move; "
          f"spurious stops: {len(spurious)}")
    for line in spurious:
        print(f"  {line}")
    for text in (sim_log, *daemon_errors):
        if text:
            print(text)
    return 0 if all(row[5] == 0 for row in rows) and not spurious and not sim_log \
        and not daemon_errors else 1


if __name__ == "__main__":
    sys.exit(main())
