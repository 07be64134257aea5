"""Executor benchmark: control-loop rate and jitter, zenoh round trip, stop error.

Starts the sim (`python -m cli sim --world empty`) in its own process on a free loopback port and
drives it over zenoh exactly as `teachbot run` does. Prints one table with median and p95:
- control-loop rate (Hz, sim time) and jitter (ms, sim time): the intervals between successive
  `cmd_vel` commands of a closed-loop action (paced by `state` messages);
- control-loop period in wall time (ms) at the sim's speed;
- command round trip (ms, wall): a zero `move` query and its reply over zenoh;
- closed-loop stop error (cm and deg, ground truth from `truth`, which only the benchmark reads):
  "forward until you are 0.5 meters from landmark 1" and "turn until landmark 1 is ahead", each
  20 times from varied start poses;
- robot lost (ms, wall): from the SIGKILL of a sim mid-run to the run's end with the outcome
  error, over --kills fresh sims (the goal: within 2 s).

Usage: python bench/executor_bench.py [--speed 2] [--runs 20] [--kills 5]
"""

from __future__ import annotations

import argparse
import math
import signal
import statistics
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from sim_fixtures import SimProcess  # noqa: E402

from executor.robot import ZenohRobot  # noqa: E402
from executor.runner import Executor  # noqa: E402
from executor.trace import Outcome  # noqa: E402
from graph.vertices import Condition, DoUntil, Graph, Move, Predicate  # noqa: E402
from api.robot import MoveRequest  # noqa: E402


def p95(values):
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, math.ceil(0.95 * len(ordered)) - 1)]


class Recording:
    """Wraps a robot to timestamp every cmd_vel (sim time of the newest state, and wall time)."""

    def __init__(self, robot):
        self._robot = robot
        self.stamps: list[tuple[float, float]] = []

    def __getattr__(self, name):
        return getattr(self._robot, name)

    def cmd_vel(self, vx, vy, wz):
        self.stamps.append((self._robot.latest().state.t, time.perf_counter()))
        self._robot.cmd_vel(vx, vy, wz)


def one(vertex) -> Graph:
    return Graph((vertex,), 0, "bench")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speed", type=float, default=2.0)
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--kills", type=int, default=5, help="fresh sims killed mid-run")
    args = parser.parse_args()
    rows = []
    sim = SimProcess(world="empty", speed=args.speed)
    try:
        run(sim, args, rows)
    finally:
        sim.close()
    if args.kills > 0:
        rows.append(robot_lost(args.kills))
    width = max(len(r[0]) for r in rows)
    print(f"{'metric':<{width}}  {'median':>9}  {'p95':>9}  {'n':>5}")
    for name, median, high, n in rows:
        print(f"{name:<{width}}  {median:9.3f}  {high:9.3f}  {n:5d}")
    return 0


def run(sim, args, rows) -> None:
    with ZenohRobot(sim.session) as robot:
        # 1. command round trip: zero moves
        trips = []
        for _ in range(200):
            t0 = time.perf_counter()
            robot.move(MoveRequest(), lambda: False)
            trips.append((time.perf_counter() - t0) * 1000)
        rows.append(("move round trip over zenoh (ms, wall)", statistics.median(trips), p95(trips), len(trips)))
        # 2. closed-loop runs: stop error, and the loop's rate/jitter from all of them
        distance_err, facing_err, periods_sim, periods_wall = [], [], [], []
        for i in range(args.runs):
            # a varied start: turned away by 10-48 degrees, then 1.0-1.4 m from landmark 1
            robot.move(MoveRequest(dtheta=math.radians((-1) ** i * (10 + 2 * i))), lambda: False)
            Executor(one(DoUntil(0, Move(dtheta=4 * math.pi, vt=0.2, vr=0.2),
                                 Condition(1, Predicate.FACING))), robot).run()
            facing_err.append(abs(math.degrees(sim.settled_truth().landmark(1).bearing)))
            start_m = 1.0 + 0.1 * (i % 5)
            robot.move(MoveRequest(dx=sim.settled_truth().landmark(1).distance - start_m), lambda: False)
            rec = Recording(robot)
            Executor(one(DoUntil(0, Move(dx=10.0), Condition(1, Predicate.DISTANCE, 0.5))), rec).run()
            distance_err.append(abs(sim.settled_truth().landmark(1).distance - 0.5) * 100)
            stamps = rec.stamps
            periods_sim += [(b[0] - a[0]) * 1000 for a, b in zip(stamps, stamps[1:])]
            periods_wall += [(b[1] - a[1]) * 1000 for a, b in zip(stamps, stamps[1:])]
        median_period = statistics.median(periods_sim)
        jitter = [abs(p - median_period) for p in periods_sim]
        # rate: the p95 column is the rate at the p95 (slowest 5 %) period
        rows.insert(0, ("control-loop rate (Hz, sim time)", 1000 / median_period, 1000 / p95(periods_sim),
                        len(periods_sim)))
        rows.insert(1, ("control-loop jitter |period - median| (ms, sim)", statistics.median(jitter), p95(jitter), len(jitter)))
        rows.insert(2, (f"control-loop period (ms, wall, sim at {args.speed:g}x)", statistics.median(periods_wall), p95(periods_wall), len(periods_wall)))
        rows.append(("stop error: 0.5 m from landmark 1 (cm, truth)", statistics.median(distance_err), p95(distance_err), len(distance_err)))
        rows.append(("stop error: facing landmark 1 (deg, truth)", statistics.median(facing_err), p95(facing_err), len(facing_err)))


def robot_lost(kills: int) -> tuple[str, float, float, int]:
    """Wall ms from killing the sim (SIGKILL) mid-run to the run's end with the outcome error."""
    delays = []
    endless = one(DoUntil(0, Move(dtheta=4 * math.pi, vt=0.2, vr=0.5), Condition(9, Predicate.FACING)))
    for _ in range(kills):
        sim = SimProcess(world="empty", speed=1.0)
        try:
            with ZenohRobot(sim.session) as robot:
                executor = Executor(endless, robot)
                ended = {}
                runner = threading.Thread(target=lambda: (executor.run(), ended.setdefault(
                    "t", time.perf_counter())))
                runner.start()
                sim.wait_for(lambda: abs(sim.state.vel.wz) > 0.1)
                killed = time.perf_counter()
                sim.terminate(signal.SIGKILL)
                runner.join(60)
                if "t" in ended and executor.trace.outcome is Outcome.ERROR:
                    delays.append((ended["t"] - killed) * 1000)
                else:
                    print(f"robot lost: the run ended {executor.trace.outcome}, not error",
                          file=sys.stderr)
        finally:
            sim.close()
    if not delays:
        return ("robot lost: sim killed -> run error (ms, wall)", math.nan, math.nan, 0)
    return ("robot lost: sim killed -> run error (ms, wall)", statistics.median(delays), p95(delays),
            len(delays))


if __name__ == "__main__":
    sys.exit(main())
