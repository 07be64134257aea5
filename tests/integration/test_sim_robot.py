"""The robot process over zenoh: Move precision, watchdog, e-stop, walls, bad input, liveliness."""

import json
import math
import signal
import threading
import time

import cv2
import numpy as np
import pytest
from sim_fixtures import UNLEASED, at_rest, speed_mps

from api import robot as api
from api.robot import MoveStatus



@pytest.mark.sim(speed=4)
def test_move_ends_at_its_goal(sim):
    reply = sim.move(dx=1.0)
    assert reply.status is MoveStatus.DONE, reply
    robot = sim.settled_truth().robot
    assert math.hypot(robot.x - 1.0, robot.y) < 0.02
    reply = sim.move(dtheta=math.radians(90), vr=0.8)
    assert reply.ok
    robot = sim.settled_truth().robot
    assert abs(math.degrees(api.wrap_angle(robot.theta - math.pi / 2))) < 1.0
    assert math.hypot(robot.x - 1.0, robot.y) < 0.02  # turned in place


@pytest.mark.sim(speed=2)
def test_cmd_vel_then_silence_stops_the_robot_at_the_brake_deceleration(sim):
    # a stream of commands until the robot cruises; then silence (the watchdog's time in sim
    # seconds is the controller's, tested in tests/unit/test_sim_units.py)
    sim.wait_for(lambda: (sim.cmd_vel(vx=0.4), speed_mps(sim.state) > 0.39)[1], timeout_s=30.0)
    stop = sim.stop_since(sim.state.t)
    assert stop.speed_mps > 0.3, stop  # the robot was moving when the commands stopped
    assert stop.distance_m <= stop.brake_budget_m, stop
    sim.wait_sim_time(0.5)
    assert all(at_rest(s) for s in sim.states_since(stop.rest.t))
    assert "cmd_vel watchdog" in sim.log()


@pytest.mark.sim(speed=3)
def test_estop_during_a_move_stops_it_and_refuses_motion_until_released(sim):
    replies = []
    mover = threading.Thread(target=lambda: replies.append(sim.move(dx=3.0)))
    mover.start()
    sim.wait_for(lambda: speed_mps(sim.state) > 0.3)
    pressed_at = sim.state.t
    sim.estop(True)
    mover.join(30)
    assert replies and replies[0].status is MoveStatus.ESTOPPED, replies
    stop = sim.stop_since(pressed_at)
    assert stop.distance_m <= stop.brake_budget_m, stop
    sim.wait_for(lambda: sim.state.estop and at_rest(sim.state))
    held = sim.settled_truth().robot
    assert sim.move(dx=1.0).status is MoveStatus.ESTOPPED
    for _ in range(20):
        sim.cmd_vel(vx=0.5)
        time.sleep(0.01)
    sim.wait_sim_time(0.5)
    assert math.hypot(sim.truth.robot.x - held.x, sim.truth.robot.y - held.y) < 1e-6
    sim.estop(False)
    sim.wait_for(lambda: not sim.state.estop)
    sim.wait_sim_time(0.3)
    assert speed_mps(sim.state) == 0.0  # releasing restarts nothing
    assert sim.move(dx=0.3).ok


@pytest.mark.sim(world="get_coffee", speed=4)
def test_walls_stop_the_robot(sim):
    # the robot starts in the lab at (-1, 0); the lab's north wall is at y = 2 (0.1 m thick)
    reply = sim.move(dy=3.0)
    assert reply.status is MoveStatus.BLOCKED, reply
    sim.wait_for(lambda: at_rest(sim.state))
    y = sim.settled_truth().robot.y
    assert 1.6 < y <= 2.0 - 0.05 - api.ROBOT_RADIUS_M


BAD_CMD_VEL = [b"{", b"null", b'{"vx": NaN}', b'{"vx": Infinity, "wz": 1}', b'{"vx": -1e999}',
               b'{"vx": 1e300, "vy": 1e300}', b'{"wz": -1e12}', b'{"vx": 0.1, "turbo": true}',
               b'{"vx": "1"}', b"\xff\xfe", b'{"vx": [1]}', b'{"vx": 10.5}']
BAD_MOVE = [b"{", b'{"dx": NaN}', b'{"dx": Infinity}', b'{"dx": 1e12}', b'{"dtheta": -1e9}',
            b'{"dx": 1, "warp": 9}', b'[]', b'"go"', None, b'{"dx": 0.5, "vt": 1e6}',
            b'{"dx": 0.5, "commander": "no/such"}']


@pytest.mark.sim(speed=2)
def test_bad_input_is_rejected_or_clamped_and_the_robot_survives(sim):
    for payload in BAD_CMD_VEL:
        sim.put("cmd_vel", payload)
    for payload in BAD_MOVE:  # each refused for what is wrong with it, not for want of a lease
        reply = sim.move_raw(payload, timeout_s=5.0)
        assert reply.status is MoveStatus.REJECTED and reply.error, (payload, reply)
        assert UNLEASED not in reply.error, (payload, reply)
    request = {"dx": 0.5, "vt": 9.5, "vr": 9.5, "commander": sim.commander}
    clamped = sim.move_raw(json.dumps(request).encode(), timeout_s=20.0)
    assert clamped.ok, clamped
    for _ in range(30):  # inside the wire's range, above the robot's limits: clamped to them
        sim.put("cmd_vel", b'{"vx": 9.9, "vy": -9.9, "wz": 9.9}')
        time.sleep(0.02)
    sim.wait_sim_time(1.0)
    assert sim.process.poll() is None
    top_speed = max(speed_mps(s) for s in sim.history["state"])
    top_rate = max(abs(s.vel.wz) for s in sim.history["state"])
    assert 0.5 < top_speed <= api.MAX_LINEAR_SPEED_MPS + 1e-9
    assert top_rate <= api.MAX_ANGULAR_SPEED_RADPS + 1e-9
    # the truth agrees: no position step faster than the limit
    truths = sim.history["truth"]
    for a, b in zip(truths, truths[1:]):
        if b.t > a.t:
            assert math.hypot(b.robot.x - a.robot.x, b.robot.y - a.robot.y) / (b.t - a.t) \
                <= api.MAX_LINEAR_SPEED_MPS * 1.01
    log = sim.log()
    assert "rejected cmd_vel" in log and "rejected move" in log and "clamped" in log


def test_camera_returns_a_jpeg_frame(sim):
    jpeg = sim.camera_jpeg()
    assert jpeg[:2] == b"\xff\xd8"
    image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (240, 320, 3)


def test_killing_the_process_removes_its_alive_token(sim):
    events = []
    subscriber = sim.session.liveliness().declare_subscriber(
        sim.key("alive"), lambda sample: events.append(str(sample.kind)), history=True)
    sim.wait_for(lambda: events == ["SampleKind.PUT"])
    sim.process.send_signal(signal.SIGKILL)
    sim.wait_for(lambda: "SampleKind.DELETE" in events, timeout_s=15.0)
    assert sim.alive_tokens() == []
    subscriber.undeclare()


def test_sigterm_and_sigint_shut_down_cleanly(sim_factory):
    first = sim_factory()
    second = sim_factory(name="cobot2")
    assert first.terminate(signal.SIGTERM) == 0
    assert second.terminate(signal.SIGINT) == 0
    assert "stopped at sim time" in first.log() and "stopped at sim time" in second.log()


def test_a_second_robot_runs_beside_the_first(sim_factory):
    first = sim_factory(speed=3)
    second = sim_factory(name="cobot2", speed=3, connect=[first.endpoint])
    # the first robot's session sees the second robot through the first's endpoint
    seen = []
    subscriber = first.session.declare_subscriber(api.robot_key("cobot2", api.STATE),
                                                  lambda sample: seen.append(sample))
    first.wait_for(lambda: len(seen) > 3)
    assert second.move(dx=0.5).ok
    assert abs(second.settled_truth().robot.x - 0.5) < 0.02
    assert first.settled_truth().robot.x == 0.0
    subscriber.undeclare()
