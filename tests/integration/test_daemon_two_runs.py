"""Two runs at once from one daemon, through its zenoh API (`instruct`): "run TASK" on the default
robot and "run TASK on cobot 2" beside it. Each run ends with its own outcome (its robot named),
each robot ends where it ends when its task runs alone, one "stop" stops both, and a robot that
runs a task refuses a second one. The robots are two sim processes on loopback, each in a world
of its own, so only the daemon could make one run disturb the other."""

from __future__ import annotations

import math
import time

from daemon_fixtures import connected, daemons  # noqa: F401  (fixtures)

POSE_TOLERANCE_M = 0.1  # a run's end position, alone and beside another run
HEADING_TOLERANCE_RAD = 0.1
RUN_TIMEOUT_S = 180.0  # a short task to its outcome on a loaded machine


def teach(client, *lines):
    for line in lines:
        client.instruct(line, timeout_s=RUN_TIMEOUT_S)


def two_robots(sim_factory, daemons, speed):
    first = sim_factory(world="empty", name="cobot", speed=speed)
    second = sim_factory(world="empty", name="cobot2", speed=speed)
    return first, second, daemons(first.endpoint, extra=("--connect", second.endpoint))


def on_cobot2(client, line):
    """`line` ("run TASK on cobot 2") once the daemon knows cobot2's name (its alive token)."""
    deadline = time.monotonic() + 60
    while True:
        reply = client.instruct(line, timeout_s=RUN_TIMEOUT_S)
        if reply.command.get("robot") == "cobot2" or time.monotonic() > deadline:
            return reply
        time.sleep(0.5)


def outcomes(events, count):
    """The first `count` outcome events, by robot."""
    events.wait("outcome", timeout_s=RUN_TIMEOUT_S, count=count)
    return {e.data["robot"]: e.data for e in events.of("outcome")[:count]}


def moved(sim, start):
    """How `sim`'s robot moved from `start`, in its frame at `start` (forward, left, turn),
    ground truth, once at rest."""
    end = sim.settled_truth(30).robot
    dx, dy = end.x - start.x, end.y - start.y
    cos, sin = math.cos(start.theta), math.sin(start.theta)
    turn = math.atan2(math.sin(end.theta - start.theta), math.cos(end.theta - start.theta))
    return cos * dx + sin * dy, -sin * dx + cos * dy, turn


def assert_same_move(alone, beside):
    assert math.hypot(alone[0] - beside[0], alone[1] - beside[1]) < POSE_TOLERANCE_M, \
        (alone, beside)
    assert abs(alone[2] - beside[2]) < HEADING_TOLERANCE_RAD, (alone, beside)


def test_two_runs_at_once_end_with_their_own_outcomes_and_moves(sim_factory, daemons):
    first, second, daemon = two_robots(sim_factory, daemons, speed=2)
    with connected(daemon, timeout_s=RUN_TIMEOUT_S) as (client, events):
        teach(client, "forward 1 meter", "say alpha", "stop", "save ahead")
        teach(client, "turn right", "forward half a meter", "say beta", "stop", "save aside")

        # each task alone: where its robot ends
        start = second.settled_truth(30).robot
        assert on_cobot2(client, "run aside on cobot 2").reply == "Running aside on cobot2."
        alone_2 = outcomes(events, 1)["cobot2"]
        aside_alone = moved(second, start)
        start = first.settled_truth(30).robot
        assert client.instruct("run ahead").reply == "Running ahead."
        alone_1 = outcomes(events, 2)["cobot"]
        ahead_alone = moved(first, start)
        assert alone_1["said"] == ["alpha"] and alone_2["said"] == ["beta"]
        assert abs(ahead_alone[0] - 1.0) < POSE_TOLERANCE_M  # the empty world: it went 1 m

        # both at once
        start_1, start_2 = first.settled_truth(30).robot, second.settled_truth(30).robot
        assert client.instruct("run ahead").reply == "Running ahead."
        beside = client.instruct("run aside on cobot 2", timeout_s=RUN_TIMEOUT_S)
        assert beside.reply == "Running aside on cobot2.", beside.reply
        ended = outcomes(events, 4)
        assert set(ended) == {"cobot", "cobot2"}, ended
        assert ended["cobot"]["task"] == "ahead" and ended["cobot"]["outcome"] == "completed"
        assert ended["cobot"]["said"] == ["alpha"]
        assert ended["cobot2"]["task"] == "aside" and ended["cobot2"]["outcome"] == "completed"
        assert ended["cobot2"]["said"] == ["beta"]
        assert_same_move(ahead_alone, moved(first, start_1))
        assert_same_move(aside_alone, moved(second, start_2))
        assert client.graph()["state"] == "idle"
        steps = {e.data["robot"] for e in events.of("step")}
        assert steps == {"cobot", "cobot2"}


def test_one_stop_stops_both_runs_and_a_busy_robot_refuses_a_second_run(sim_factory, daemons):
    first, second, daemon = two_robots(sim_factory, daemons, speed=1)
    with connected(daemon, timeout_s=RUN_TIMEOUT_S) as (client, events):
        teach(client, "forward 3 meters", "stop", "save far")
        teach(client, "forward 2 meters", "stop", "save near")
        start_1, start_2 = first.settled_truth(30).robot, second.settled_truth(30).robot
        assert on_cobot2(client, "run far on cobot 2").reply == "Running far on cobot2."
        assert client.instruct("run near").reply == "Running near."
        first.wait_for(lambda: first.state.moving, 60)
        second.wait_for(lambda: second.state.moving, 60)

        # both live: the state is running and the graph is the run started last
        assert client.graph()["state"] == "running"
        graph = client.graph()
        assert graph["task"] == "near" and graph["robot"] == "cobot", graph
        refused = client.instruct("run near on cobot 2", timeout_s=RUN_TIMEOUT_S)
        assert refused.reply == "I am running far on cobot2. Say stop to stop me."
        assert client.instruct("run far").reply == "I am running near. Say stop to stop me."
        assert client.instruct("forward 1 meter").reply == \
            "I am running near. Say stop to stop me."  # teaching waits, as with one run

        stopped = client.instruct("stop", timeout_s=RUN_TIMEOUT_S)
        assert stopped.reply == "Stopping far on cobot2 and near on cobot.", stopped.reply
        ended = outcomes(events, 2)
        assert ended["cobot"]["outcome"] == "stopped" and ended["cobot2"]["outcome"] == "stopped"
        far_1 = math.hypot(*moved(first, start_1)[:2])
        far_2 = math.hypot(*moved(second, start_2)[:2])
        assert far_1 < 2.0 - POSE_TOLERANCE_M and far_2 < 3.0 - POSE_TOLERANCE_M, (far_1, far_2)
        assert not first.state.moving and not second.state.moving
        assert client.graph()["state"] == "idle"
