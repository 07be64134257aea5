"""The daemon's runs on two robots at once, with scripted robot doubles (tests/daemon_fixtures.py
`ScriptedRobot`): a second robot runs beside the first, a busy robot refuses a second run, one
"stop" stops both, a robot lost ends only its own run, and the e-stop latches every robot that
runs. The same through real sims: tests/integration/test_daemon_two_runs.py."""

from __future__ import annotations

import time

import pytest
from daemon_fixtures import ScriptedRobot, open_assistant

from api.events import EventKind
from assistant.robot_link import RobotLink
from graph.store import TaskLibrary
from graph.vertices import Do, Graph, Move

WAIT_S = 30.0


@pytest.fixture
def two(tmp_path):
    """An assistant whose default robot is `cobot` and that knows `cobot2`, both doubles."""
    library = TaskLibrary(tmp_path / "tasks")
    library.save("far", Graph((Do(0, Move(dx=50.0, vt=0.5, vr=0.5), (None,)),), 0, "far"))
    first, second = ScriptedRobot(), ScriptedRobot()
    a, events = open_assistant(library, tmp_path / "state", robot_name="cobot", robot=first)
    a.runs.links["cobot2"] = RobotLink(None, "cobot2", second)
    a.robot_names.names = lambda: ("cobot", "cobot2")
    try:
        yield a, events, first, second
    finally:
        a.close()


def moving(*robots) -> None:
    deadline = time.monotonic() + WAIT_S
    starts = [robot.t for robot in robots]
    while any(robot.t < start + 0.1 for robot, start in zip(robots, starts)):
        assert time.monotonic() < deadline
        time.sleep(0.001)


def outcomes(events) -> dict:
    return {e.robot: e for e in events if e.kind is EventKind.OUTCOME}


def test_two_robots_run_at_once_and_one_stop_stops_both(two):
    a, events, first, second = two
    assert a.hear("run far").reply == "Running far."
    assert a.hear("run far on cobot 2").reply == "Running far on cobot2."
    moving(first, second)
    assert str(a.state) == "running"
    assert a.graph()["robot"] == "cobot2"  # the run started last
    assert a.hear("run far on cobot 2").reply == "I am running far on cobot2. Say stop to stop me."
    assert a.hear("run far").reply == "I am running far. Say stop to stop me."
    assert a.hear("forward 1 meter").reply == "I am running far. Say stop to stop me."
    assert a.hear("stop").reply == "Stopping far on cobot and far on cobot2."
    assert a.wait_idle(WAIT_S)
    ended = outcomes(events)
    assert set(ended) == {"cobot", "cobot2"}
    assert all(e.outcome == "stopped" for e in ended.values()), ended
    assert "brake" in first.calls and "brake" in second.calls
    steps = {e.robot for e in events if e.kind is EventKind.STEP}
    started = [e.robot for e in events if e.kind is EventKind.STATE and e.graph is not None]
    assert started == ["cobot", "cobot2"] and steps <= {"cobot", "cobot2"}


def test_a_robot_lost_ends_only_its_own_run(two):
    a, events, first, second = two
    assert a.hear("run far").reply == "Running far."
    assert a.hear("run far on cobot 2").reply == "Running far on cobot2."
    moving(first, second)
    second.lose()
    deadline = time.monotonic() + WAIT_S
    while "cobot2" not in outcomes(events):
        assert time.monotonic() < deadline
        time.sleep(0.01)
    assert outcomes(events)["cobot2"].outcome in ("robot lost", "error")
    assert str(a.state) == "running" and a.graph()["robot"] == "cobot"
    moving(first)  # the other run goes on
    assert "cobot" not in outcomes(events)
    a.hear("stop")
    assert a.wait_idle(WAIT_S)
    assert outcomes(events)["cobot"].outcome == "stopped"


def test_the_estop_latches_every_robot_that_runs(two):
    a, events, first, second = two
    assert a.hear("run far on cobot 2").reply == "Running far on cobot2."
    assert a.hear("run far").reply == "Running far."
    moving(first, second)
    assert a.estop(True)["estop"] is True
    assert first.latched and second.latched
    assert a.wait_idle(WAIT_S)
    assert {e.outcome for e in outcomes(events).values()} == {"stopped"}
    assert a.estop(False)["estop"] is False
    assert not first.latched and not second.latched
