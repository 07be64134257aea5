"""The robot process: simulated CoBots served over zenoh (the robot API, `api.robot`).

One robot (`RobotServer`) or several in one world (`WorldServer`: `teachbot sim --robots
cobot1,cobot2`): every robot has its own base, camera, perception, watchdog, leases, e-stop and
zenoh session, and serves its keys under its own name; they share the pybullet scene, so each
robot's body is an obstacle to the others and appears in their camera frames, and landmark ids
are the world's.

A single loop in sim time does everything, so there are no locks and no zenoh callbacks doing
work: each fixed physics step (PHYSICS_RATE_HZ) drains the incoming `brake`, commander
liveliness, `release`, `stop`, `cmd_vel`, `move`, `reset` and `camera` channels (in that order: a
brake is in force before the step's leases and velocity commands are read, a latch after a
release wins their step, and a reset wins its step),
advances the walkers and the bases, publishes
`state` every other step and renders + detects + publishes `landmarks` and `truth` every fourth
(30 Hz; the robots of one world render in turn, robot i at step phase i). A `move` query is kept until its motion ends and answered from this loop, so a long
move never blocks zenoh; clients must give `get()` a timeout longer than the motion (distance /
vt plus a margin).

Leases (`sim.lease`): a move must name a commander, and a move or cmd_vel that names one runs
only while that commander's liveliness token is present; when it goes, the base brakes to rest
within the step and the move is answered "commander_lost". A cmd_vel without a commander runs
under the watchdog alone. A `brake` needs no lease: stopping needs no permission. A bad message
of any kind is rejected, counted and logged; it never ends the loop.

The loop is paced to `speed` x real time; if rendering cannot keep up, sim time simply runs
slower than asked (every timestamp is sim time, so clients do not notice).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass

import cv2
import zenoh

from api import robot as api
from api.errors import WorldError
from api.throttle import Throttle
from api.robot import (Brake, CmdVel, EStop, Landmarks, MessageError, MoveReply, MoveRequest,
                       MoveStatus, Pose2D, Release, ResetReply, ResetRequest, RobotState, Truth,
                       Twist, decode_json, encode, robot_key)
from sim.base import BaseController, MoveEnded
from sim.camera import CameraModel
from sim.lease import Commanders
from sim.perception import LandmarkDetector
from sim.scene import Scene
from sim.world import World, start_poses

PHYSICS_RATE_HZ = 120.0
STATE_EVERY = 2  # physics steps per state message (60 Hz)
CAMERA_EVERY = 4  # physics steps per camera frame (30 Hz)
MAX_LAG_S = 0.25  # wall-clock lag after which pacing re-anchors instead of catching up
JPEG_QUALITY = 90

log = logging.getLogger("teachbot.sim")


@dataclass
class _Counters:
    steps: int = 0
    frames: int = 0
    rejected: int = 0


def _log_bad(kind: str, text: str, count: int) -> None:
    log.warning("%s%s", text, f" (and {count - 1} more like it in the last second)" if count > 1 else "")


class RobotServer:
    """One robot of a world, served over its own zenoh session: its base, camera, perception,
    watchdog, leases and e-stop. `run()` serves it alone in a scene of its own; several share
    one scene (`scene`, each its own body `index` in it) under a `WorldServer`."""

    def __init__(self, session, world: World, name: str = api.DEFAULT_ROBOT, speed: float = 1.0,
                 camera: CameraModel | None = None, gui: bool = False, scene: Scene | None = None,
                 index: int = 0, start: Pose2D | None = None, renderer: str = "auto"):
        if not speed > 0 or not math.isfinite(speed):
            raise api.RobotError(f"--speed must be a positive number, got {speed}")
        self.session = session
        self.world = world
        self.name = name
        self.speed = speed
        self.camera = camera or CameraModel()
        self.dt = 1.0 / PHYSICS_RATE_HZ
        self.scene = scene or Scene(world, self.camera, gui=gui, renderer=renderer)
        self.index = index  # the robot's body in the scene
        self.start = start or world.robot  # where a reset with no pose puts it
        self.base = BaseController(self.start)
        self.detector = LandmarkDetector(self.camera)
        self.commanders = Commanders(name)
        self.counters = _Counters()
        self._stop = threading.Event()
        self._bad = Throttle(_log_bad)  # a flood of bad messages: one log line a second per kind
        self._frame = None
        self._perceive_now = False  # a reset moved the robot: perceive at the end of this step
        self._estop_refusals = 0
        self.key = {leaf: robot_key(name, leaf) for leaf in api.Leaf}
        self._entities: dict[str, object] = {}

    @property
    def t(self) -> float:
        return self.counters.steps * self.dt

    def stop(self) -> None:
        """Ask the loop to end (safe from a signal handler or another thread)."""
        self._stop.set()

    def clearance(self, pose: Pose2D) -> float:
        """How far this robot's body at `pose` is from every obstacle and every other robot."""
        return self.scene.clearance(pose, index=self.index)

    # -- the loop ---------------------------------------------------------------------------
    def run(self) -> None:
        """Serve this robot alone until `stop()`."""
        WorldServer([self], self.speed, self._stop).run()

    def open(self) -> None:
        """Declare the robot's keys; its `alive` token last, once everything else is ready."""
        session, key = self.session, self.key
        liveliness = session.liveliness()
        self._entities = {
            "cmd_vel": session.declare_subscriber(key[api.CMD_VEL]),
            "stop": session.declare_subscriber(key[api.STOP]),
            "release": session.declare_subscriber(key[api.RELEASE]),
            "brake": session.declare_subscriber(key[api.BRAKE]),
            "move": session.declare_queryable(key[api.MOVE]),
            "camera": session.declare_queryable(key[api.CAMERA]),
            "reset": session.declare_queryable(key[api.RESET]),
            "state": session.declare_publisher(key[api.STATE]),
            "landmarks": session.declare_publisher(key[api.LANDMARKS]),
            "truth": session.declare_publisher(key[api.TRUTH]),
            "commanders": liveliness.declare_subscriber(self.commanders.key, history=True),
        }
        self.scene.set_robot(self.base.pose, self.index)
        self._perceive()
        self._entities["alive"] = liveliness.declare_token(key[api.ALIVE])
        log.info("robot %r ready in world %r (speed %gx, camera %dx%d, renderer %s)", self.name,
                 self.world.name, self.speed, self.camera.width, self.camera.height,
                 self.scene.renderer.name)

    def take_inputs(self) -> None:
        """Drain every incoming channel, in the order of the module docstring."""
        t, entity = self.t, self._entities
        self._drain(entity["brake"], api.BRAKE, self._on_brake, t)  # first: a stop renews its lease
        self._drain_commanders(entity["commanders"])
        self._drain(entity["release"], api.RELEASE, self._on_release, t)
        self._drain(entity["stop"], api.STOP, self._on_stop, t)  # after: a latch wins the step
        self._drain(entity["cmd_vel"], api.CMD_VEL, self._on_cmd_vel, t)
        while (query := entity["move"].try_recv()) is not None:
            self._answer(query, api.MOVE, self._on_move)
        while (query := entity["reset"].try_recv()) is not None:
            self._answer(query, api.RESET, self._on_reset)
        while (query := entity["camera"].try_recv()) is not None:
            self._answer(query, api.CAMERA, self._on_camera)
        self._admit()

    def advance(self) -> None:
        """One physics step of the base (after the scene's walkers have moved)."""
        ended, tripped = self.base.step(self.t, self.dt, self.clearance)
        if tripped:
            log.info("cmd_vel watchdog: no command for %.1f s, stopping", api.WATCHDOG_S)
        self._finish(ended)
        self.scene.set_robot(self.base.pose, self.index)  # where the others' clearance sees it
        self.counters.steps += 1

    def publish(self, phase: int = 0) -> None:
        """State every STATE_EVERY steps; a camera frame every CAMERA_EVERY steps, at `phase`
        within them (the robots of one world take turns to render), or at once after a reset."""
        steps = self.counters.steps
        if steps % STATE_EVERY == 0:
            self._entities["state"].put(encode(self._state()))
        if (steps + phase) % CAMERA_EVERY == 0 or self._perceive_now:
            self._perceive_now = False
            self._perceive()

    def close(self) -> None:
        """End the motion, answer what waits, and undeclare the robot's keys."""
        self._bad.close()
        self._finish(self.base.shutdown())
        self._end_waiting(MoveStatus.SHUTDOWN, "the robot process is shutting down")
        entities = self._entities
        for name in ("alive", *[n for n in entities if n != "alive"]):
            try:
                entities[name].undeclare()
            except Exception:  # noqa: BLE001 - best effort during shutdown
                pass
        self._entities = {}
        log.info("robot %r stopped at sim time %.2f s (%d message(s) rejected)", self.name,
                 self.t, self.counters.rejected)

    def _drain(self, subscriber, leaf: str, handle, t: float) -> None:
        """Handle every waiting sample; a sample that raises anything is rejected, not fatal."""
        while (sample := subscriber.try_recv()) is not None:
            try:
                handle(sample.payload.to_bytes(), t)
            except Exception as error:  # noqa: BLE001 - no payload may end the loop
                self._reject(leaf, error, unexpected=True)

    def _answer(self, query, leaf: str, handle) -> None:
        """Handle one query; if that raises anything, answer it as rejected and go on."""
        try:
            handle(query)
        except Exception as error:  # noqa: BLE001 - no payload may end the loop
            self._reject(leaf, error, unexpected=True)
            if leaf == api.MOVE:
                self._finish(MoveEnded(query, MoveStatus.REJECTED, f"move: the robot could not "
                                       f"handle this request ({type(error).__name__})"))
            else:
                try:
                    query.drop()
                except Exception:  # noqa: BLE001
                    pass

    def _perceive(self) -> None:
        pose = self.base.pose
        self.scene.set_robot(pose, self.index)
        self._frame = self.scene.render(pose)
        seen = self.detector.detect(self._frame)
        self.counters.frames += 1
        self._entities["landmarks"].put(encode(Landmarks(self.t, tuple(seen))))
        self._entities["truth"].put(encode(Truth(self.t, pose, tuple(self.scene.landmark_truth(pose)),
                                                 self.world.name)))

    # -- inputs -----------------------------------------------------------------------------
    def _reject(self, leaf: str, error: Exception, unexpected: bool = False) -> None:
        self.counters.rejected += 1
        if unexpected:
            log.debug("%s handler failed", leaf, exc_info=error)
        self._bad(leaf, f"rejected {leaf} message: "
                          f"{f'{type(error).__name__} ' if unexpected else ''}{str(error)[:300]}")

    def _drain_commanders(self, subscriber) -> None:
        while (sample := subscriber.try_recv()) is not None:
            try:
                lost = self.commanders.update(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)
            except Exception as error:  # noqa: BLE001 - no token may end the loop
                self._reject("commander", error, unexpected=True)
                continue
            if lost is None:
                continue
            stopped, ended = self.base.lose_commander(lost)
            if stopped:
                log.warning("commander %r went away at sim time %.2f s: braking to rest", lost, self.t)
            self._finish(ended)

    def _admit(self) -> None:
        """Start the waiting move once its commander is known; refuse it when its wait is over."""
        ready, expired = self.commanders.admit()
        if ready is not None:
            self._start_move(ready.query, ready.request)
        if expired is not None:
            commander = expired.request.commander
            error = MessageError(
                f"move: the commander {commander!r} holds no liveliness token "
                f"{api.commander_key(self.name, commander)} (waited {api.COMMANDER_WAIT_S:g} s); "
                "declare the token before moving")
            self._reject("move", error)
            self._finish(MoveEnded(expired.query, MoveStatus.REJECTED, str(error)))

    def _end_waiting(self, status: MoveStatus, error: str) -> None:
        waiting = self.commanders.drop_waiting()
        if waiting is not None:
            self._finish(MoveEnded(waiting.query, status, error))

    def _on_cmd_vel(self, payload: bytes, t: float) -> None:
        try:
            command = CmdVel.from_dict(decode_json(payload, "cmd_vel"))
        except MessageError as error:
            self._reject("cmd_vel", error)
            return
        if self.base.estop:
            self._bad("estop", "cmd_vel ignored: the e-stop is latched")
            return
        twist, commander = command.twist, command.commander
        if commander is not None and commander not in self.commanders:
            if twist != Twist():
                self._reject("cmd_vel", MessageError(
                    f"cmd_vel: the commander {commander!r} holds no liveliness token "
                    f"{api.commander_key(self.name, commander)}; declare it before commanding"))
                return
            commander = None  # zero velocity is always obeyed: a stop needs no lease
        self._end_waiting(MoveStatus.CANCELLED, "cancelled by a cmd_vel command")
        limited = math.hypot(twist.vx, twist.vy) > api.MAX_LINEAR_SPEED_MPS or \
            abs(twist.wz) > api.MAX_ANGULAR_SPEED_RADPS
        if limited:
            self._bad("cmd_vel-clamp", f"cmd_vel {twist.to_dict()} clamped to the robot's "
                              f"limits ({api.MAX_LINEAR_SPEED_MPS} m/s, {api.MAX_ANGULAR_SPEED_RADPS} rad/s)")
        self._finish(self.base.command_velocity(twist, t, commander))

    def _on_stop(self, payload: bytes, t: float) -> None:
        """Latch the e-stop (`stop` only latches: `{"estop": false}` is refused and logged)."""
        try:
            EStop.from_dict(decode_json(payload, "stop"))
        except MessageError as error:
            self._reject("stop", error)
            return
        if not self.base.estop:
            log.warning("e-stop LATCHED at sim time %.2f s", t)
        self._finish(self.base.set_estop(True))
        self._end_waiting(MoveStatus.ESTOPPED, "stopped by the e-stop")

    def _on_release(self, payload: bytes, t: float) -> None:
        """Release the e-stop; the robot stays at rest until the next cmd_vel or move."""
        try:
            Release.from_dict(decode_json(payload, "release"))
        except MessageError as error:
            self._reject("release", error)
            return
        if self.base.estop:
            log.warning("e-stop released at sim time %.2f s", t)
        self._finish(self.base.set_estop(False))

    def _on_brake(self, payload: bytes, t: float) -> None:
        try:
            Brake.from_dict(decode_json(payload, "brake"))
        except MessageError as error:
            self._reject("brake", error)
            return
        if not self.base.braking:
            log.info("brake at sim time %.2f s", t)
        self._end_waiting(MoveStatus.CANCELLED, "cancelled by a brake command")
        self._finish(self.base.brake())

    def _on_move(self, query) -> None:
        try:
            if query.payload is None:
                raise MessageError("move: the query has no payload; send a JSON object "
                                   f"with keys {', '.join(MoveRequest.KEYS)}")
            request = MoveRequest.from_dict(decode_json(query.payload.to_bytes(), "move"))
        except MessageError as error:
            self._reject("move", error)
            self._finish(MoveEnded(query, MoveStatus.REJECTED, str(error)))
            return
        if request.commander is None:
            error = MessageError(
                "move: the request names no commander, and a move must not outlive its sender; "
                f"declare a liveliness token {api.robot_key(self.name, api.COMMANDER)}/<id> "
                "(api.robot.commander_key) and name <id> in the request's 'commander'")
            self._reject("move", error)
            self._finish(MoveEnded(query, MoveStatus.REJECTED, str(error)))
            return
        if request.vt > api.MAX_LINEAR_SPEED_MPS or request.vr > api.MAX_ANGULAR_SPEED_RADPS:
            self._bad("move-clamp", f"move speeds vt={request.vt} vr={request.vr} clamped to "
                              "the robot's limits")
        if request.commander not in self.commanders:
            replaced = self.commanders.wait_for(query, request)
            if replaced is not None:
                self._finish(MoveEnded(replaced.query, MoveStatus.CANCELLED, "cancelled by a newer move"))
            return
        self._end_waiting(MoveStatus.CANCELLED, "cancelled by a newer move")
        self._start_move(query, request)

    def _start_move(self, query, request: MoveRequest) -> None:
        log.info("move %s", request.to_dict())
        self._finish(self.base.start_move(request, query))

    def _state(self) -> RobotState:
        return RobotState(self.t, self.base.pose, self.base.vel, self.base.estop, self.base.moving)

    def _on_reset(self, query) -> None:
        with query:
            try:
                payload = b"{}" if query.payload is None else query.payload.to_bytes()
                request = ResetRequest.from_dict(decode_json(payload, "reset"))
                pose = self.start if request.pose is None else request.pose
                # the pose must be free in the world at its start; in a world shared with other
                # robots the walkers go on (their world is not reset under them)
                alone = self.scene.robot_count == 1
                walkers = self.scene.reset_movers() if alone else None
                if self.clearance(pose) < 0:
                    if alone:
                        self.scene.place_movers(walkers)
                    raise MessageError(f"reset: the robot's body at x={pose.x:g} m, y={pose.y:g} m "
                                       "would overlap a wall, a landmark's board, a person or "
                                       "another robot; "
                                       "choose a free pose (or send {} for the world's start)")
            except MessageError as error:
                self._reject("reset", error)
                query.reply(self.key[api.RESET], encode(ResetReply(self._state(), str(error))))
                return
            log.info("reset to x=%.3f y=%.3f theta=%.3f at sim time %.2f s", pose.x, pose.y,
                     pose.theta, self.t)
            self._end_waiting(MoveStatus.CANCELLED, "cancelled by a reset")
            self._finish(self.base.reset(pose))
            self.scene.set_robot(self.base.pose, self.index)
            self._perceive_now = True
            query.reply(self.key[api.RESET], encode(ResetReply(self._state())))

    def _on_camera(self, query) -> None:
        with query:
            if self._frame is None:
                query.reply_err(b"no camera frame yet")
                return
            ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(self._frame, cv2.COLOR_RGB2BGR),
                                    (cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY))
            query.reply(self.key[api.CAMERA], jpeg.tobytes(), encoding="image/jpeg")

    def _finish(self, ended: MoveEnded | None) -> None:
        """Answer a move's pending query with how it ended, then release the query."""
        if ended is None:
            return
        reply = MoveReply(ended.status, self.base.pose, self.t, ended.error)
        if ended.status is not MoveStatus.DONE:
            log.info("move ended: %s (%s)", ended.status, ended.error)
        query = ended.query
        try:
            query.reply(self.key[api.MOVE], encode(reply))
        except Exception as error:  # noqa: BLE001 - the querier may have gone; keep running
            log.warning("could not reply to a move query: %s", error)
        finally:
            try:
                query.drop()
            except Exception:  # noqa: BLE001
                pass


class WorldServer:
    """The robots of one world in one loop: each physics step, every robot takes its inputs,
    the walkers move, every base advances (each robot's body an obstacle to the others), then
    every robot publishes; paced to `speed` x real time as the module docstring says."""

    def __init__(self, robots: list[RobotServer], speed: float = 1.0,
                 stop: threading.Event | None = None):
        if not robots or len({r.scene for r in robots}) != 1:
            raise api.RobotError("a world server needs one or more robots of one scene")
        self.robots, self.speed = robots, speed
        self.scene = robots[0].scene
        self.dt = robots[0].dt
        self._stop = stop or threading.Event()

    @classmethod
    def of(cls, world: World, sessions: list[tuple[str, object]], speed: float = 1.0,
           camera: CameraModel | None = None, gui: bool = False,
           renderer: str = "auto") -> "WorldServer":
        """The robots named in `sessions` (name, its own open zenoh session), in one scene of
        `world`, each starting where `sim.world.start_poses` puts it; refuses a start pose in a
        wall, a board, a person or another robot."""
        names = [name for name, _ in sessions]
        if len(set(names)) != len(names):
            raise api.RobotError(f"robot names must differ, got {', '.join(names)}")
        camera = camera or CameraModel()
        starts = start_poses(world, names)
        scene = Scene(world, camera, gui=gui, robots=starts, renderer=renderer)
        for index, (name, pose) in enumerate(zip(names, starts)):
            if scene.clearance(pose, index=index) < 0:
                scene.close()
                raise WorldError(f"{world.source}: the robot {name} would start at x={pose.x:g} "
                                 f"m, y={pose.y:g} m, in a wall, a board, a person or another "
                                 f"robot: give it a start, a place named {name!r} in the world")
        robots = [RobotServer(session, world, name, speed, camera, scene=scene, index=index,
                              start=pose)
                  for index, ((name, session), pose) in enumerate(zip(sessions, starts))]
        return cls(robots, speed)

    def stop(self) -> None:
        """Ask the loop to end (safe from a signal handler or another thread)."""
        self._stop.set()

    @property
    def t(self) -> float:
        return self.robots[0].t

    def run(self) -> None:
        robots = self.robots
        opened = []
        wall_ref, t_ref = time.monotonic(), 0.0
        try:
            for robot in robots:
                robot.open()
                opened.append(robot)
            while not self._stop.is_set():
                for robot in robots:
                    robot.take_inputs()
                self.scene.step_movers(self.dt)
                for robot in robots:
                    robot.advance()
                for index, robot in enumerate(robots):
                    robot.publish(phase=index)
                target = wall_ref + (self.t - t_ref) / self.speed
                now = time.monotonic()
                if target > now:
                    time.sleep(target - now)
                elif now - target > MAX_LAG_S:
                    wall_ref, t_ref = now, self.t
        finally:
            for robot in opened:
                robot.close()
            self.scene.close()
