"""The shipped worlds do what the paper's tasks need (§5.1 Figure 4, §5.2 Figure 5)."""

import math
import time

import pytest

from sim.world import load_world


@pytest.mark.sim(world="follow_sign", speed=4)
def test_follow_sign_the_sign_moves(sim):
    reset_t = sim.reset().state.t  # the world at its start, whenever the test began to look
    sim.wait_for(lambda: sim.truth.t > reset_t)
    start = next(s for s in sim.truth_since(reset_t) if s.t > reset_t).landmark(1)
    assert start.in_view and 0.55 < start.distance < 0.65  # 0.6 m ahead, on the person's back
    assert sim.landmarks.get(1) is not None
    sim.wait_sim_time(10.0)
    later = sim.truth.landmark(1)
    walked = math.hypot(later.pose.x - start.pose.x, later.pose.y - start.pose.y)
    assert walked > 1.5  # 0.3 m/s after a 3 s start delay, with a pause


@pytest.mark.parametrize("world", ["get_coffee", "get_coffee_closed"])
def test_get_coffee_landmarks_sit_where_the_world_file_says(sim_factory, world):
    sim = sim_factory(world=world, speed=2)
    expected = load_world(world)
    truth = sim.truth
    assert sorted(m.id for m in truth.landmarks) == expected.landmark_ids()
    for landmark in expected.landmarks:
        true = truth.landmark(landmark.id).pose
        assert math.dist((true.x, true.y, true.z), (landmark.x, landmark.y, landmark.z)) < 1e-6
        assert abs(2 * math.atan2(true.qz, true.qw) - landmark.facing) % (2 * math.pi) < 1e-6 or \
            abs(abs(2 * math.atan2(true.qz, true.qw) - landmark.facing) - 2 * math.pi) < 1e-6


def _drive(sim, until, vx=lambda m: 0.0, wz=lambda m: 0.0, timeout_s=60.0):
    """A minimal closed loop on perception only (the executor's job; here to check the world).
    It slows down near its goal, so a late reaction (a loaded machine) costs little."""
    deadline = time.monotonic() + timeout_s
    while not until(sim.landmarks):
        assert time.monotonic() < deadline, sim.log()
        sim.cmd_vel(vx=vx(sim.landmarks), wz=wz(sim.landmarks))
        time.sleep(0.01)
    sim.cmd_vel()
    sim.settled_truth()


@pytest.mark.parametrize("world, cafe_open", [("get_coffee", True), ("get_coffee_closed", False)])
def test_figure_5_steps_work_physically(sim_factory, world, cafe_open):
    sim = sim_factory(world=world, speed=4)
    # (1) forward until 0.1 m from landmark 1 max 5 m: out of the lab's door, across the corridor
    start = sim.truth.robot
    approach = lambda m: 0.3 if m.get(1) is None else max(0.03, min(0.3, 0.8 * (m.get(1).distance - 0.1)))  # noqa: E731
    _drive(sim, lambda m: m.get(1) is not None and m.get(1).distance <= 0.1, vx=approach)
    assert math.hypot(sim.truth.robot.x - start.x, sim.truth.robot.y - start.y) < 5.0
    assert abs(sim.truth.landmark(1).distance - 0.1) < 0.03
    # (2) turn right until |bearing of landmark 2| = 30 deg: now heading down the corridor
    right = lambda m: -0.2 if m.get(2) is None else -max(0.02, min(0.2, 0.8 * (abs(m.get(2).bearing) - math.radians(30))))  # noqa: E731
    _drive(sim, lambda m: m.get(2) is not None and abs(m.get(2).bearing) <= math.radians(30), wz=right)
    assert abs(math.degrees(sim.truth.robot.theta) + 90) < 3
    # (3) forward 5 m, (4) turn left: open loop
    assert sim.move(dx=5.0, vt=0.5, vr=0.5).ok
    assert sim.move(dtheta=math.pi / 2, vt=0.2, vr=0.2).ok
    counter = load_world(world).places["counter"]
    robot = sim.settled_truth().robot
    assert math.hypot(robot.x - counter.x, robot.y - counter.y) < 0.3, robot
    assert abs(math.degrees(robot.theta - counter.theta)) < 5
    # (5) landmark 3 is visible exactly when the cafe is open
    recent = sim.history["landmarks"][-8:]
    assert all((frame.get(3) is not None) == cafe_open for frame in recent)
