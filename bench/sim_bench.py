"""Benchmark of the simulated robot: real-time factor, perception rate, robots at 30 Hz.

    .venv/bin/python bench/sim_bench.py [--seconds 6] [--max-robots 3] [--stops 10]

Prints a table. Measures:
- perception rate: TinyRenderer frame + ArUco detection + solvePnP, frames per second in this
  process pinned to one core, over four views (the get_coffee lab looking at the door, the
  corridor wall filling the view, the empty world with landmark 1 2 m ahead, and landmark 1 1 m
  ahead, where its area-integrated panel costs most);
- sim real-time factor: a `python -m cli sim` process asked for --speed 100 (as fast as it can),
  camera and detector running at 30 Hz of sim time: sim seconds per wall second;
- robots at 30 Hz perception: K robot processes at --speed 1 side by side; the largest K for
  which every robot keeps a real-time factor >= 0.95 (so its perception keeps 30 Hz of wall time).
- stops over zenoh (--stops trials each, speed 1, empty world): the robot cruising at 0.5 m/s
  under a cmd_vel stream is stopped by the stream's silence (watchdog), a `brake`, the e-stop or
  its commander's token withdrawn; from the newest `state` the bench had when it stopped the
  stream or sent the stop, the sim seconds and the centimetres to rest. These depend on the load
  (zenoh delivery, scheduling), so they are measured here, not asserted in tests; the goals: the
  watchdog at rest within WATCHDOG_S + 0.1 s, the others within a soft stop's 12.5 cm.
The machine is shared (2 cores), so numbers vary with what else runs.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from api import robot as api  # noqa: E402
from api.session import free_endpoint, open_session  # noqa: E402

SIZES = ((320, 240), (640, 480))


def perception_rate(width: int, height: int, frames: int = 60) -> dict[str, float]:
    from api.robot import Pose2D
    from sim.camera import CameraModel
    from sim.perception import LandmarkDetector
    from sim.scene import Scene
    from sim.world import load_world

    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    camera = CameraModel(width, height)
    detector = LandmarkDetector(camera)
    views = {"lab door": ("get_coffee", Pose2D(-1.0, 0.0, 0.0)),
             "wall fills view": ("get_coffee", Pose2D(2.15, 0.0, 0.0)),
             "empty world": ("empty", Pose2D(0.0, 0.0, 0.0)),
             # the sign close up: its panel is area-integrated with the most samples (sim.camera)
             "sign at 1 m": ("empty", Pose2D(1.0, 0.0, 0.0))}
    rates = {}
    for label, (world, pose) in views.items():
        scene = Scene(load_world(world), camera)
        detector.detect(scene.render(pose))
        start = time.perf_counter()
        for _ in range(frames):
            detector.detect(scene.render(pose))
        rates[label] = frames / (time.perf_counter() - start)
        scene.close()
    return rates


class _Robot:
    def __init__(self, name: str, speed: float, width: int, height: int, world: str = "get_coffee"):
        self.name = name
        self.endpoint = free_endpoint()
        self.process = subprocess.Popen(
            [sys.executable, "-m", "cli", "sim", "--world", world, "--name", name, "--speed", str(speed),
             "--width", str(width), "--height", str(height), "--listen", self.endpoint,
             "--log-level", "warning"], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.session = open_session(connect=[self.endpoint], listen=[])
        self.samples: list[tuple[float, float]] = []  # (wall, sim)
        self.frames: list[float] = []
        self.session.declare_subscriber(api.robot_key(name, api.STATE), lambda s: self.samples.append(
            (time.monotonic(), json.loads(s.payload.to_bytes())["t"])))
        self.session.declare_subscriber(api.robot_key(name, api.LANDMARKS),
                                        lambda s: self.frames.append(time.monotonic()))

    def wait_ready(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while not self.samples:
            if time.monotonic() > deadline or self.process.poll() is not None:
                raise RuntimeError(f"robot {self.name} did not start")
            time.sleep(0.05)

    def rtf(self, since: float) -> float:
        window = [s for s in self.samples if s[0] >= since]
        return (window[-1][1] - window[0][1]) / (window[-1][0] - window[0][0])

    def frame_rate(self, since: float) -> float:
        window = [t for t in self.frames if t >= since]
        return (len(window) - 1) / (window[-1] - window[0])

    def close(self) -> None:
        self.process.terminate()
        self.process.wait(10)
        self.session.close()


def run_robots(count: int, speed: float, width: int, height: int, seconds: float) -> list[tuple[float, float]]:
    robots = [_Robot(f"bench{i}", speed, width, height) for i in range(count)]
    try:
        for robot in robots:
            robot.wait_ready()
        time.sleep(1.0)
        since = time.monotonic()
        time.sleep(seconds)
        return [(robot.rtf(since), robot.frame_rate(since)) for robot in robots]
    finally:
        for robot in robots:
            robot.close()


STOP_KINDS = ("watchdog", "brake", "e-stop", "commander lost")
CRUISE_MPS = 0.5


def stop_trials(trials: int) -> list[tuple[str, list[float], list[float]]]:
    """Per kind of stop: the sim seconds and the centimetres from the stop's sending to rest."""
    sys.path.insert(0, str(REPO / "tests"))
    from sim_fixtures import SimProcess, at_rest

    results = {kind: ([], []) for kind in STOP_KINDS}
    sim = SimProcess(world="empty", speed=1.0)
    try:
        for trial in range(trials):
            for kind in STOP_KINDS:
                sim.reset()
                commander = f"bench-{trial}-{kind.replace(' ', '-')}"
                token = sim.session.liveliness().declare_token(api.commander_key(sim.name, commander))
                command = api.encode(api.CmdVel(CRUISE_MPS, commander=commander))
                sim.wait_for(lambda: (sim.put(api.CMD_VEL, command),  # noqa: B023
                                      math.hypot(sim.state.vel.vx, sim.state.vel.vy) >= CRUISE_MPS)[1],
                             timeout_s=30.0)
                sent = sim.state
                if kind == "brake":
                    sim.put(api.BRAKE, api.encode(api.Brake()))
                elif kind == "e-stop":
                    sim.estop(True)
                elif kind == "commander lost":
                    token.undeclare()
                sim.wait_for(lambda: at_rest(sim.state) and sim.state.t > sent.t, timeout_s=30.0)  # noqa: B023
                rest = next(s for s in sim.states_since(sent.t) if at_rest(s))
                seconds, centimetres = results[kind]
                seconds.append(rest.t - sent.t)
                centimetres.append(100 * math.hypot(rest.pose.x - sent.pose.x, rest.pose.y - sent.pose.y))
                if kind == "e-stop":
                    sim.estop(False)
                    sim.wait_for(lambda: not sim.state.estop)
                if kind != "commander lost":
                    token.undeclare()
    finally:
        sim.close()
    return [(kind, *results[kind]) for kind in STOP_KINDS]


def _p95(values: list[float]) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, math.ceil(0.95 * len(ordered)) - 1)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=6.0, help="measuring window per trial")
    parser.add_argument("--max-robots", type=int, default=3)
    parser.add_argument("--stops", type=int, default=10, help="trials per kind of stop (0: none)")
    args = parser.parse_args()
    if args.stops > 0:
        print("| stop at 0.5 m/s | n | sim s to rest: median / p95 / max | cm to rest: median / p95 / max |")
        print("|---|---|---|---|")
        for kind, seconds, centimetres in stop_trials(args.stops):
            print(f"| {kind} | {len(seconds)} | {statistics.median(seconds):.3f} / {_p95(seconds):.3f} / "
                  f"{max(seconds):.3f} | {statistics.median(centimetres):.1f} / {_p95(centimetres):.1f} / "
                  f"{max(centimetres):.1f} |")
        print()
    rows = []
    for width, height in SIZES:
        rates = perception_rate(width, height)
        fast = run_robots(1, 100.0, width, height, args.seconds)[0]
        robots_ok = 0
        trials = []
        for count in range(1, args.max_robots + 1):
            results = run_robots(count, 1.0, width, height, args.seconds)
            trials.append((count, min(r for r, _ in results), min(f for _, f in results)))
            if all(r >= 0.95 for r, _ in results):
                robots_ok = count
            else:
                break
        rows.append((f"{width}x{height}", rates, fast, robots_ok, trials))
    print("| camera | perception fps, 1 core (lab door / wall fills view / empty, sign 2 m / sign 1 m) | sim RTF flat out "
          "(get_coffee, camera 30 Hz) | robots at 30 Hz (speed 1, get_coffee) | trials: K robots -> min RTF, min fps |")
    print("|---|---|---|---|---|")
    for size, rates, fast, robots_ok, trials in rows:
        rate_text = " / ".join(f"{v:.0f}" for v in rates.values())
        trial_text = "; ".join(f"{k}: {r:.2f}x, {f:.0f} Hz" for k, r, f in trials)
        print(f"| {size} | {rate_text} | {fast[0]:.2f}x ({fast[1]:.0f} frames/s) | {robots_ok} | {trial_text} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
