"""The robot's brake: "stop" means now. A brake cancels the current motion and stops the base at
the brake deceleration, through the zero cmd_vel that follows it, and latches nothing (it is not
the e-stop). Stopping is measured in distance from the speed the robot had when it began to
brake (never in time over zenoh, which depends on the machine's load), or in sim time inside the
controller."""

from __future__ import annotations

import math
import threading

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from executor.robot import ZenohRobot
from api import robot as api
from api.robot import Brake, MessageError, MoveRequest, MoveStatus, Pose2D, Twist
from sim.base import BaseController

DT = 1 / 120  # the sim's physics step
FULL_SPEED_MPS = api.MAX_LINEAR_SPEED_MPS


def _brake_distance_m(speed_mps: float) -> float:
    return speed_mps ** 2 / (2 * api.BRAKE_LINEAR_DECEL_MPS2)


def _soft_distance_m(speed_mps: float) -> float:
    return speed_mps ** 2 / (2 * api.MAX_LINEAR_ACCEL_MPS2)


def _speed(vel: Twist) -> float:
    return math.hypot(vel.vx, vel.vy)


class Stepper:
    """A BaseController stepped as the robot loop does: the commands of a step, then `step()`."""

    def __init__(self, base: BaseController):
        self.base, self.t, self.ended = base, 0.0, []

    def run(self, seconds: float, each=None) -> None:
        """Step for `seconds` of sim time; `each(t)` sends that step's commands first."""
        end = self.t + seconds
        while self.t < end - 1e-12:
            if each is not None:
                each(self.t)
            ended, _ = self.base.step(self.t, DT, lambda pose: 1.0)
            if ended is not None:
                self.ended.append(ended)
            self.t += DT


def _at_full_speed(how: str) -> tuple[Stepper, object]:
    """A base cruising forward at full speed under a move or a cmd_vel stream; the per-step
    commands that keep it going (None for a move)."""
    stepper = Stepper(BaseController(Pose2D()))
    stream = None
    if how == "move":
        stepper.base.start_move(MoveRequest(dx=5.0, vt=FULL_SPEED_MPS, commander="c1"), "query")
    else:
        def stream(t):
            stepper.base.command_velocity(Twist(FULL_SPEED_MPS, 0.0, 0.0), t, "c1")
    stepper.run(1.2, stream)
    assert _speed(stepper.base.vel) == pytest.approx(FULL_SPEED_MPS)
    return stepper, stream


@pytest.mark.parametrize("how", ["move", "cmd_vel"])
def test_a_brake_from_full_speed_stops_within_the_brake_distance_through_a_zero_cmd_vel(how):
    stepper, _ = _at_full_speed(how)
    base = stepper.base
    speed, braked_at = _speed(base.vel), base.x
    cancelled = base.brake()
    halt = lambda t: base.command_velocity(Twist(), t, "c1")  # noqa: E731 - the executor halts
    halt(stepper.t)  # in the brake's own step ...
    stepper.run(1.0, halt)  # ... and in every step after it
    assert base.vel == Twist() and not base.moving
    # one step may pass at full speed before the brake acts on the velocity
    assert base.x - braked_at <= _brake_distance_m(speed) + speed * DT + 1e-9, \
        f"{base.x - braked_at:.4f} m; a soft stop would take {_soft_distance_m(speed):.3f} m"
    assert not base.estop
    if how == "move":
        assert cancelled is not None and cancelled.query == "query"
        assert cancelled.status is MoveStatus.CANCELLED and "brake" in cancelled.error
        assert stepper.ended == []  # answered once, by the brake
    else:
        assert cancelled is None


def test_a_brake_stops_in_sim_time_at_the_brake_deceleration():
    stepper, _ = _at_full_speed("cmd_vel")
    speed = _speed(stepper.base.vel)
    stepper.base.brake()
    stepper.run(speed / api.BRAKE_LINEAR_DECEL_MPS2 + DT,
                lambda t: stepper.base.command_velocity(Twist(), t))
    assert stepper.base.vel == Twist()


@settings(max_examples=200, deadline=None)
@given(vx=st.floats(-10, 10), vy=st.floats(-10, 10), wz=st.floats(-10, 10),
       cruise_steps=st.integers(1, 200), halts=st.lists(st.booleans(), min_size=1, max_size=120))
def test_a_brake_from_any_motion_stops_within_the_brake_distance_and_angle(vx, vy, wz, cruise_steps,
                                                                          halts):
    stepper = Stepper(BaseController(Pose2D()))
    base = stepper.base
    stepper.run(cruise_steps * DT, lambda t: base.command_velocity(Twist(vx, vy, wz), t, "c1"))
    speed, rate = _speed(base.vel), abs(base.vel.wz)
    x, y, theta = base.x, base.y, base.theta_total
    base.brake()
    for halt in halts:  # zero cmd_vels in any steps after the brake do not soften it
        stepper.run(DT, (lambda t: base.command_velocity(Twist(), t, "c1")) if halt else None)
    stepper.run(1.0)
    assert base.vel == Twist()
    assert math.hypot(base.x - x, base.y - y) <= _brake_distance_m(speed) + speed * DT + 1e-9
    assert abs(base.theta_total - theta) <= \
        rate ** 2 / (2 * api.BRAKE_ANGULAR_DECEL_RADPS2) + rate * DT + 1e-9


def test_a_brake_ends_at_the_next_non_zero_command_and_latches_nothing():
    stepper = Stepper(BaseController(Pose2D()))
    base = stepper.base
    base.brake()
    stepper.run(0.1)
    base.command_velocity(Twist(0.3, 0.0, 0.0), stepper.t)
    stepper.run(0.4)
    assert _speed(base.vel) > 0.25  # the cmd_vel is obeyed, at the ordinary acceleration
    base.brake()
    stepper.run(0.1)
    assert base.vel == Twist()
    assert base.start_move(MoveRequest(dx=0.5), "query") is None
    stepper.run(3.0)
    assert [(e.query, e.status) for e in stepper.ended] == [("query", MoveStatus.DONE)]
    assert not base.estop


@pytest.mark.parametrize("latched", [False, True])
def test_a_brake_leaves_the_estop_as_it_was(latched):
    stepper = Stepper(BaseController(Pose2D()))
    base = stepper.base
    base.set_estop(latched)
    base.brake()
    stepper.run(0.5)
    assert base.estop is latched
    base.set_estop(False)
    assert base.start_move(MoveRequest(dx=0.5), "query") is None and base.moving


def test_a_command_drained_in_the_brakes_own_step_does_not_end_it():
    # Samples on two keys have no order within one step: the brake wins its step.
    stepper, _ = _at_full_speed("cmd_vel")
    base = stepper.base
    speed, braked_at = _speed(base.vel), base.x
    base.brake()
    assert base.command_velocity(Twist(FULL_SPEED_MPS, 0.0, 0.0), stepper.t, "c1") is None
    refused = base.start_move(MoveRequest(dx=1.0), "late move")
    assert refused is not None and refused.status is MoveStatus.CANCELLED
    assert "brake" in refused.error
    stepper.run(0.5)
    assert base.vel == Twist() and not base.moving
    assert base.x - braked_at <= _brake_distance_m(speed) + speed * DT + 1e-9


@pytest.mark.parametrize("payload", [b"{}", b'{"brake": true}', b' { "brake" : true } '])
def test_a_brake_payload_is_empty_or_true(payload):
    assert Brake.from_dict(api.decode_json(payload, "brake")) == Brake()
    assert api.decode_json(api.encode(Brake()), "brake") == {"brake": True}


@pytest.mark.parametrize("payload, needle", [
    (b'{"brake": false}', "'brake' must be true"), (b'{"brake": 1}', "'brake' must be true"),
    (b'{"brake": "yes"}', "'brake' must be true"), (b'{"estop": true}', "unknown key"),
    (b"[]", "JSON object"), (b"null", "JSON object"),
    (b'{"brake": true, "brake": true}', "duplicate key"),
    (b"{", "not JSON"), (b"\xff", "not JSON")])
def test_a_malformed_brake_payload_is_refused(payload, needle):
    with pytest.raises(MessageError, match=needle):
        Brake.from_dict(api.decode_json(payload, "brake"))


# -- over zenoh: a real robot process ----------------------------------------------------------
def _distance_m(a: Pose2D, b: Pose2D) -> float:
    return math.hypot(a.x - b.x, a.y - b.y)


@pytest.mark.integration
@pytest.mark.sim(speed=1)
def test_a_brake_mid_move_stops_within_centimetres_cancels_it_and_leaves_the_estop(sim):
    speed = 0.5
    with ZenohRobot(sim.session) as robot:
        start = sim.state.pose
        replies = []
        mover = threading.Thread(target=lambda: replies.append(
            robot.move(MoveRequest(dx=20.0, vt=speed), lambda: False)))
        mover.start()
        sim.wait_for(lambda: _distance_m(sim.state.pose, start) >= 0.5, timeout_s=30.0)
        sent = sim.state  # the newest odometry when the brake goes out
        robot.brake()
        robot.halt()  # the executor halts right after a stop
        mover.join(30)
        sim.wait_for(lambda: _speed(sim.state.vel) == 0.0 and not sim.state.moving)
        sim.wait_sim_time(0.2)
        rest = sim.state
        assert not rest.estop  # false stays false
        robot.estop(True)
        sim.wait_for(lambda: sim.state.estop)
        robot.brake()
        sim.wait_sim_time(0.5)
        still_latched = sim.state.estop  # true stays true
        robot.estop(False)
        sim.wait_for(lambda: not sim.state.estop)
        after = robot.move(MoveRequest(dx=0.3), lambda: False)  # the brake latched nothing
    assert replies and replies[0].status is MoveStatus.CANCELLED, replies
    assert "brake" in replies[0].error, replies[0]
    assert still_latched and after.ok, after
    assert not any(s.estop for s in sim.states_since(sent.t) if s.t <= rest.t)
    stop = sim.stop_since(sent.t)  # where braking began, however late the brake arrived
    assert stop.speed_mps == pytest.approx(speed, abs=1e-3), stop
    assert stop.distance_m <= stop.brake_budget_m, stop
    assert stop.brake_budget_m < _soft_distance_m(speed), "no better than a soft stop"


@pytest.mark.integration
def test_a_brake_stops_the_robot_even_when_no_velocity_message_gets_through(sim):
    """A brake renews the commander's lease, so the robot also brakes for its lost commander:
    here the brake and halt messages are lost on the way, and the robot still stops."""
    with ZenohRobot(sim.session) as robot:
        start = sim.state.pose
        replies = []
        mover = threading.Thread(target=lambda: replies.append(
            robot.move(MoveRequest(dx=20.0, vt=0.5), lambda: False)))
        mover.start()
        sim.wait_for(lambda: _distance_m(sim.state.pose, start) >= 0.3, timeout_s=30.0)

        class Lost:  # a publisher whose messages never arrive
            def put(self, payload):
                pass

        robot._brake_pub = robot._cmd_pub = Lost()
        braked_at = sim.state.t
        robot.brake()
        robot.halt()
        mover.join(30)
        stop = sim.stop_since(braked_at)
    assert replies and replies[0].status is MoveStatus.COMMANDER_LOST, replies
    assert stop.distance_m <= stop.brake_budget_m, stop
