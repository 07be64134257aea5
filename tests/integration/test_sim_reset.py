"""The robot's reset: a task runs twice from the same start. A reset cancels the move in progress,
puts the robot at the world's start pose (or a free pose it is given) at rest, and puts the
world's walkers back at their starts; it latches nothing."""

from __future__ import annotations

import math
import threading

import pytest

from api import robot as api
from api.robot import MoveStatus, Pose2D, RobotError
from executor.robot import reset_robot
from sim.world import load_world


def _at(pose: Pose2D, expected: Pose2D, tolerance_m: float = 1e-6) -> bool:
    return math.hypot(pose.x - expected.x, pose.y - expected.y) <= tolerance_m and \
        abs(api.wrap_angle(pose.theta - expected.theta)) <= tolerance_m


def _at_rest(state) -> bool:
    return state.vel == api.Twist() and not state.moving


@pytest.mark.sim(world="get_coffee", speed=3)
def test_a_reset_puts_the_robot_back_at_the_start_and_the_same_move_ends_in_the_same_place(sim):
    start = load_world("get_coffee").robot
    first = sim.move(dx=1.0)
    assert first.ok, first
    assert _at(reset_robot(sim.session, sim.name), start)
    sim.wait_for(lambda: _at(sim.truth.robot, start) and _at(sim.state.pose, start))
    second = sim.move(dx=1.0)
    assert second.ok, second
    assert math.dist((first.pose.x, first.pose.y), (second.pose.x, second.pose.y)) < 0.005


@pytest.mark.sim(speed=2)
def test_a_reset_mid_move_cancels_it_and_leaves_the_robot_at_rest(sim):
    replies = []
    mover = threading.Thread(target=lambda: replies.append(sim.move(dx=3.0)))
    mover.start()
    sim.wait_for(lambda: sim.state.pose.x > 0.3, timeout_s=30.0)
    pose = reset_robot(sim.session, sim.name)
    mover.join(30)
    assert replies and replies[0].status is MoveStatus.CANCELLED and "reset" in replies[0].error
    assert _at(pose, Pose2D())
    after = sim.state.t
    sim.wait_sim_time(0.5)
    later = [s for s in sim.history["state"] if s.t > after]
    assert later and all(_at_rest(s) and _at(s.pose, Pose2D()) for s in later), later[-1]
    assert not sim.state.estop


@pytest.mark.sim(world="get_coffee", speed=2)
def test_a_reset_to_a_given_pose_puts_the_robot_there_and_one_inside_a_wall_is_refused(sim):
    place = load_world("get_coffee").places["counter"]
    assert _at(reset_robot(sim.session, sim.name, pose=place), place)
    sim.wait_for(lambda: _at(sim.truth.robot, place))
    with pytest.raises(RobotError, match="would overlap a wall"):
        reset_robot(sim.session, sim.name, pose=Pose2D(-1.0, 2.0, 0.0))  # the lab's north wall
    assert _at(sim.state.pose, place)
    assert sim.move(dx=0.2).ok  # a refused reset leaves the robot obedient


def _truth_after(sim, t: float):
    """The first ground truth taken after sim time t."""
    sim.wait_for(lambda: sim.truth.t > t)
    return next(s for s in sim.truth_since(t) if s.t > t)


@pytest.mark.sim(world="follow_sign", speed=4)
def test_a_reset_puts_the_walkers_back_at_their_starts(sim):
    first = sim.reset()
    start = _truth_after(sim, first.state.t).landmark(1)
    sim.wait_sim_time(10.0)
    walked = sim.truth.landmark(1).pose
    assert math.dist((walked.x, walked.y), (start.pose.x, start.pose.y)) > 1.0  # the sign walked on
    second = sim.reset()
    assert second.ok and second.state.t > first.state.t + 10.0
    again = _truth_after(sim, second.state.t).landmark(1)
    assert again == start


def test_no_robot_answering_a_reset_is_an_error_that_says_what_to_check(sim):
    with pytest.raises(RobotError, match="did not answer a reset.*teachbot sim"):
        reset_robot(sim.session, "nobody", timeout_s=1.0)
