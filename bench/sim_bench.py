"""Benchmark of the simulated robot: perception per renderer, real-time factor, robots at 30 Hz.

    .venv/bin/python bench/sim_bench.py [--seconds 6] [--max-robots 3] [--stops 10]
                                        [--frames 40] [--runs 5] [--no-egl] [--perception-only]
                                        [--renderer auto|raster|tiny]

Prints tables. Measures:
- perception, per camera size (320x240, 640x480), view and renderer: frames per second of the
  render, of the detection (ArUco + corner refinement + solvePnP) and of the whole perception
  step (both), in this process pinned to one core, from the process's CPU time (all its threads:
  what the core gives when no one else uses it; on a loaded machine a wall-clock rate measures
  the load), each the fastest of --runs runs of --frames frames, and that run's wall-clock rate. The
  views: the get_coffee lab looking at the door, the corridor wall filling the view (its sign
  0.35 m from the lens), the empty world with landmark 1 2 m ahead and 1 m ahead (where
  TinyRenderer's area-integrated panel costs most), and follow_sign's start (a person, their sign
  0.6 m ahead). Renderers: `tiny` (pybullet's TinyRenderer, the reference), `raster`
  (sim/render_raster.py; also with the markers found in the frame shrunk to half size and their
  corners refined at full size, LandmarkDetector(downscale=2)), and pybullet's EGL plugin on Mesa's software driver (each view in its
  own process; what the detector finds in its frames). For each landmark seen: its distance
  against TinyRenderer's and the ground truth's, its bearing against TinyRenderer's. And
  follow_sign's walker for a minute, the robot turning to face them: of the frames with the
  sign in view, how many it is found in with each renderer, within 3 m and beyond;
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
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from api import robot as api  # noqa: E402
from api.session import free_endpoint, open_session  # noqa: E402

SIZES = ((320, 240), (640, 480))


PERCEPTION_VIEWS = {  # label: (world, robot pose x, y, theta)
    "lab door": ("get_coffee", (-1.0, 0.0, 0.0)),
    "wall fills view": ("get_coffee", (2.15, 0.0, 0.0)),
    "empty, sign 2 m": ("empty", (0.0, 0.0, 0.0)),
    # the sign close up: TinyRenderer's area integration of its panel costs most here (sim.camera)
    "sign at 1 m": ("empty", (1.0, 0.0, 0.0)),
    "person's sign": ("follow_sign", None),  # the world's start: a person 0.6 m ahead
}


HALF_SIZE_DETECTION = "raster, markers found at 1/2 size"


def _pin_one_core() -> int:
    core = sorted(os.sched_getaffinity(0))[0]
    os.sched_setaffinity(0, {core})
    return core


def perception_rows(width: int, height: int, frames: int, runs: int) -> list[dict]:
    """Per view and renderer: frames/s of render, detect and the whole step (render + detect) in
    this process pinned to one core, each the best of `runs` runs of `frames` frames (the mean
    frame time of the fastest run: the machine is shared), and what the detector saw."""
    from api.robot import Pose2D
    from sim.camera import CameraModel
    from sim.perception import LandmarkDetector
    from sim.render_choice import RASTER, TINY, open_renderer
    from sim.scene import LIGHT, Scene
    from sim.world import load_world

    _pin_one_core()
    camera = CameraModel(width, height)
    full = LandmarkDetector(camera)
    half = LandmarkDetector(camera, downscale=2)  # found at half size, corners refined at full
    rows = []
    for label, (world, where) in PERCEPTION_VIEWS.items():
        scene = Scene(load_world(world), camera)
        pose = Pose2D(*where) if where else scene.world.robot
        scene.set_robot(pose)
        truth = {t.id: t for t in scene.landmark_truth(pose)}
        for name, detector, label_as in ((TINY, full, TINY), (RASTER, full, RASTER),
                                         (RASTER, half, HALF_SIZE_DETECTION)):
            renderer = open_renderer(name, scene, LIGHT)
            seen = detector.detect(renderer.render(pose))  # also the warm-up
            best = None
            for _ in range(runs):
                render_s = detect_s = 0.0  # CPU seconds of this process (every thread, one core)
                wall_start = time.perf_counter()
                for _ in range(frames):
                    start = time.process_time()
                    frame = renderer.render(pose)
                    middle = time.process_time()
                    detector.detect(frame)
                    render_s += middle - start
                    detect_s += time.process_time() - middle
                wall_s = time.perf_counter() - wall_start
                if best is None or render_s + detect_s < best[0] + best[1]:
                    best = (render_s, detect_s, wall_s)
            rows.append({"view": label, "renderer": label_as, "size": f"{width}x{height}",
                         "render_fps": frames / best[0], "detect_fps": frames / best[1],
                         "step_fps": frames / (best[0] + best[1]), "wall_fps": frames / best[2],
                         "seen": {m.id: m for m in seen}, "truth": truth})
        scene.close()
    return rows


def walker_detection(width: int, height: int, seconds: float = 60.0, every_s: float = 1 / 3) -> list[str]:
    """follow_sign's walker for `seconds` of sim time, the robot at its start turning to face
    them: of the frames with the sign in view (ground truth), how many each renderer's frame
    shows it in, within 3 m and beyond (where a 0.2 m marker is small at 320x240)."""
    from api.robot import Pose2D
    from sim.camera import CameraModel
    from sim.perception import LandmarkDetector
    from sim.render_choice import RASTER, TINY, open_renderer
    from sim.scene import LIGHT, Scene
    from sim.world import load_world

    scene = Scene(load_world("follow_sign"), CameraModel(width, height), renderer=TINY)
    renderers = {name: open_renderer(name, scene, LIGHT) for name in (TINY, RASTER)}
    detector = LandmarkDetector(scene.camera)
    start, dt = scene.world.robot, 1 / 30
    counts = {(near, name): 0 for near in (True, False) for name in (None, TINY, RASTER)}
    for step in range(int(seconds / dt)):
        scene.step_movers(dt)
        if step % round(every_s / dt):
            continue
        walker = scene.movers[0][0]
        pose = Pose2D(start.x, start.y, math.atan2(walker.y - start.y, walker.x - start.x))
        truth = next(t for t in scene.landmark_truth(pose) if t.id == walker.mover.sign_id)
        if not truth.in_view:
            continue
        near = truth.distance < 3.0
        counts[(near, None)] += 1
        for name, renderer in renderers.items():
            counts[(near, name)] += any(o.id == truth.id for o in detector.detect(renderer.render(pose)))
    scene.close()
    return [f"| {width}x{height} | {label} | {counts[(near, None)]} | {counts[(near, TINY)]} | "
            f"{counts[(near, RASTER)]} |" for near, label in ((True, "within 3 m"), (False, "beyond 3 m"))]


def egl_probe(width: int, height: int, frames: int, runs: int) -> list[dict]:
    """pybullet's EGL renderer plugin (Mesa's software driver here) on the same views, each in a
    fresh process (a second pybullet client with the plugin crashes): frames/s of render, and
    what the detector sees in its frames."""
    rows = []
    for label in PERCEPTION_VIEWS:
        # a probe that crashes while its scene is built leaves the marker textures' folder: in here
        with tempfile.TemporaryDirectory(prefix="teachbot-egl-") as scratch:
            result = subprocess.run([sys.executable, __file__, "--egl-view", label, "--size",
                                     f"{width}x{height}", "--frames", str(frames), "--runs", str(runs)],
                                    cwd=REPO, capture_output=True, text=True, timeout=600,
                                    env={**os.environ, "TMPDIR": scratch})
        lines = [line for line in result.stdout.splitlines() if line.startswith("{")]
        if result.returncode != 0 or not lines:
            rows.append({"view": label, "renderer": "egl", "size": f"{width}x{height}", "error":
                         f"exit {result.returncode}"})
            continue
        rows.append(json.loads(lines[-1]))
    return rows


def _egl_view(label: str, width: int, height: int, frames: int, runs: int) -> None:
    """One view with the EGL plugin loaded before the scene is built (it draws only the bodies
    created after it is loaded); prints one JSON line."""
    import pkgutil

    import numpy as np
    import pybullet as pb

    from api.robot import Pose2D
    from sim.camera import CameraModel
    from sim.perception import LandmarkDetector
    from sim.scene import LIGHT, Scene
    from sim.world import load_world

    _pin_one_core()
    connect = pb.connect
    plugin = pkgutil.get_loader("eglRenderer")

    def connect_with_egl(*args, **kwargs):
        client = connect(*args, **kwargs)
        pb.loadPlugin(plugin.get_filename(), "_eglRendererPlugin", physicsClientId=client)
        return client

    pb.connect = connect_with_egl
    world, where = PERCEPTION_VIEWS[label]
    camera = CameraModel(width, height)
    scene = Scene(load_world(world), camera)
    pose = Pose2D(*where) if where else scene.world.robot
    scene.set_robot(pose)
    view = camera.view_matrix(pb, pose.x, pose.y, pose.theta)

    def render():
        _, _, rgba, _, _ = pb.getCameraImage(width, height, view, camera.projection_matrix(), shadow=0,
                                             renderer=pb.ER_BULLET_HARDWARE_OPENGL,
                                             flags=pb.ER_NO_SEGMENTATION_MASK, physicsClientId=scene.client,
                                             **LIGHT)
        return np.array(np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3])

    frame = render()
    best = min(sum(_cpu_seconds(render) for _ in range(frames)) for _ in range(runs))
    seen = LandmarkDetector(camera).detect(frame)
    print(json.dumps({"view": label, "renderer": "egl", "size": f"{width}x{height}",
                      "render_fps": frames / best, "seen_ids": [m.id for m in seen]}), flush=True)
    os._exit(0)  # the plugin's teardown may crash: the answer is out


def _cpu_seconds(function) -> float:
    """The CPU time of this process (all its threads, on its one core) that `function()` takes."""
    start = time.process_time()
    function()
    return time.process_time() - start


def perception_table(sizes, frames: int, runs: int, egl: bool) -> list[str]:
    rows = []
    for width, height in sizes:
        rows += perception_rows(width, height, frames, runs)
        if egl:
            rows += egl_probe(width, height, frames, runs)
    tiny = {(r["view"], r["size"]): r for r in rows if r["renderer"] == "tiny"}
    lines = ["| camera | view | renderer | render fps | detect fps | perception step fps | step fps, wall clock | "
             "landmarks seen | distance vs TinyRenderer | bearing vs TinyRenderer | distance vs truth |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        if "error" in row:
            lines.append(f"| {row['size']} | {row['view']} | {row['renderer']} | failed ({row['error']}) "
                         "| | | | | | | |")
            continue
        if row["renderer"] == "egl":
            ids = ", ".join(map(str, row["seen_ids"])) or "none"
            lines.append(f"| {row['size']} | {row['view']} | egl (Mesa llvmpipe) | {row['render_fps']:.0f} | | | | "
                         f"{ids} | | | |")
            continue
        reference = tiny[(row["view"], row["size"])]
        seen, truth = row["seen"], row["truth"]
        ids = ", ".join(map(str, sorted(seen))) or "none"
        both = [i for i in seen if i in reference["seen"]]
        distance = "; ".join(f"{100 * (seen[i].distance / reference['seen'][i].distance - 1):+.2f} %" for i in both)
        bearing = "; ".join(f"{math.degrees(seen[i].bearing - reference['seen'][i].bearing):+.3f} deg"
                            for i in both)
        versus_truth = "; ".join(f"{100 * (seen[i].distance / truth[i].distance - 1):+.2f} %" for i in seen)
        if row["renderer"] == "tiny":
            distance = bearing = "(reference)"
        lines.append(f"| {row['size']} | {row['view']} | {row['renderer']} | {row['render_fps']:.0f} | "
                     f"{row['detect_fps']:.0f} | {row['step_fps']:.0f} | {row['wall_fps']:.0f} | {ids} | {distance} | "
                     f"{bearing} | "
                     f"{versus_truth} |")
    return lines


class _Robot:
    def __init__(self, name: str, speed: float, width: int, height: int, world: str = "get_coffee",
                 renderer: str | None = None):
        self.name = name
        self.endpoint = free_endpoint()
        self.process = subprocess.Popen(
            [sys.executable, "-m", "cli", "sim", "--world", world, "--name", name, "--speed", str(speed),
             "--width", str(width), "--height", str(height), "--listen", self.endpoint,
             "--log-level", "warning", *(("--renderer", renderer) if renderer else ())],
            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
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


def run_robots(count: int, speed: float, width: int, height: int, seconds: float,
               renderer: str | None = None) -> list[tuple[float, float]]:
    robots = [_Robot(f"bench{i}", speed, width, height, renderer=renderer) for i in range(count)]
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
    parser.add_argument("--frames", type=int, default=40, help="frames per perception run (default: 40)")
    parser.add_argument("--runs", type=int, default=5,
                        help="perception runs per view and renderer; the fastest is reported (default: 5)")
    parser.add_argument("--no-egl", action="store_true", help="skip the EGL plugin's rows")
    parser.add_argument("--perception-only", action="store_true",
                        help="only the perception table (no robot processes, no stops)")
    parser.add_argument("--renderer", default=None,
                        help="--renderer for the robot processes (default: the sim's own default)")
    parser.add_argument("--egl-view", help=argparse.SUPPRESS)  # one EGL probe, in its own process
    parser.add_argument("--size", default="320x240", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.egl_view:
        width, height = map(int, args.size.split("x"))
        _egl_view(args.egl_view, width, height, args.frames, args.runs)
        return 0
    print(f"Perception on one core, per view and renderer: frames/s from the CPU time of the fastest of "
          f"{args.runs} runs of {args.frames} frames (what the core gives when it is ours alone), and the "
          "same run's wall-clock rate; poses of the landmarks seen, against TinyRenderer's and the ground "
          "truth.")
    print()
    for line in perception_table(SIZES, args.frames, args.runs, egl=not args.no_egl):
        print(line)
    print()
    print("| camera | follow_sign's walker, the sign | frames in view | seen in TinyRenderer's | seen in raster's |")
    print("|---|---|---|---|---|")
    for width, height in SIZES:
        for line in walker_detection(width, height):
            print(line)
    print()
    if args.perception_only:
        return 0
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
        fast = run_robots(1, 100.0, width, height, args.seconds, args.renderer)[0]
        robots_ok = 0
        trials = []
        for count in range(1, args.max_robots + 1):
            results = run_robots(count, 1.0, width, height, args.seconds, args.renderer)
            trials.append((count, min(r for r, _ in results), min(f for _, f in results)))
            if all(r >= 0.95 for r, _ in results):
                robots_ok = count
            else:
                break
        rows.append((f"{width}x{height}", fast, robots_ok, trials))
    print("| camera | sim RTF flat out (get_coffee, camera 30 Hz) | robots at 30 Hz (speed 1, get_coffee) | "
          "trials: K robots -> min RTF, min fps |")
    print("|---|---|---|---|")
    for size, fast, robots_ok, trials in rows:
        trial_text = "; ".join(f"{k}: {r:.2f}x, {f:.0f} Hz" for k, r, f in trials)
        print(f"| {size} | {fast[0]:.2f}x ({fast[1]:.0f} frames/s) | {robots_ok} | {trial_text} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
