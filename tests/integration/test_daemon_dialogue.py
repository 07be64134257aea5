"""Asking about, trying and editing saved tasks through the running daemon's zenoh API
(`instruct`): "what does get coffee do", edits by step number saved as new versions, "try get
coffee" (a dry run: the sim's robot does not move), "go to step N" in correction mode, and "run
TASK on ROBOT" with two robots."""

from __future__ import annotations

import math
import time

from daemon_fixtures import connected, daemons, talk  # noqa: F401  (fixtures)

from graph.describe import describe
from graph.store import TaskLibrary, read_task
from paths import GOLDEN

COFFEE = read_task(GOLDEN / "fig5_get_coffee.graph.json")
COFFEE_TEXT = describe(COFFEE, name="get coffee").text


def save(daemon, name, graph):
    TaskLibrary(daemon.tasks).save(name, graph)


def teach(client, *lines):
    for line in lines:
        client.instruct(line)


def test_what_does_get_coffee_do_is_spoken_from_its_graph(talk):
    _, daemon, client, events = talk(world=None)
    save(daemon, "get coffee", COFFEE)
    reply = client.instruct("what does get coffee do")
    assert reply.command["kind"] == "describe"
    assert reply.reply.startswith(COFFEE_TEXT)
    events.wait_for("reply", lambda e: e.data["text"].startswith(COFFEE_TEXT))


def test_an_edit_by_step_number_is_saved_as_a_new_version(talk):
    _, daemon, client, _ = talk(world=None)
    save(daemon, "get coffee", COFFEE)
    reply = client.instruct("in get coffee, after step 3, add turn left")
    assert reply.command["kind"] == "edit"
    assert "step 4 is turn left for 90 degrees" in reply.reply
    library = TaskLibrary(daemon.tasks)
    edited = library.load("get coffee")
    assert len(edited) == len(COFFEE) + 1
    assert [s.text for s in describe(edited).steps][3] == "turn left for 90 degrees"
    assert len(library.versions("get coffee")) == 1  # the old one is kept
    client.instruct("in get coffee, delete step 4")
    assert library.load("get coffee") == COFFEE.__class__(COFFEE.vertices, 0, "get coffee")
    answer = client.instruct("in get coffee, delete step 12")
    assert "has no step 12" in answer.reply


def test_try_get_coffee_is_a_dry_run_in_the_sims_world_and_the_robot_does_not_move(talk):
    sim, daemon, client, events = talk(world="get_coffee_closed", speed=1, timeout_s=120)
    save(daemon, "get coffee", COFFEE)
    before = sim.truth.robot
    reply = client.instruct("try get coffee", timeout_s=120)
    assert reply.command["kind"] == "dry_run"
    assert "If I did get coffee now, I would go forward 3.1 meters" in reply.reply
    assert "find that Landmark 3 is not seen" in reply.reply  # the closed cafe: its world
    assert "There I would shut down." in reply.reply
    assert events.of("outcome") == [] and events.of("step") == []
    after = sim.truth.robot
    assert math.hypot(after.x - before.x, after.y - before.y) < 0.01


def test_try_warns_of_a_move_into_a_wall(talk):
    sim, daemon, client, _ = talk(world="get_coffee", speed=1, timeout_s=120)
    teach(client, "forward 5 meters", "say arrived", "stop", "save bump")
    reply = client.instruct("try bump", timeout_s=120)
    assert "Watch out: Step 1 (go forward for 5 meters) would hit an obstacle" in reply.reply
    assert sim.truth.robot.x < -0.9  # still at the lab's start


def test_go_to_step_n_in_correction_mode(talk):
    _, daemon, client, events = talk(world="empty", speed=2, timeout_s=120)
    teach(client, "say one", "say two", "say three", "stop", "save count")
    first = client.instruct("correct count", timeout_s=120)
    assert "Say one." in first.reply and "confirm this action or revert it" in first.reply
    moved = client.instruct("go to step 3", timeout_s=120)
    assert moved.reply == ("Going to step 3: say three. Say three. Should I confirm this "
                           "action or revert it?")
    client.instruct("confirm", timeout_s=120)
    outcome = events.wait("outcome", timeout_s=120)
    assert outcome.data["said"] == ["three"] and outcome.data["outcome"] == "completed"


def test_run_on_a_named_robot_moves_that_robot_only(sim_factory, daemons):
    first = sim_factory(world="empty", name="cobot", speed=2)
    second = sim_factory(world="empty", name="cobot2", speed=2)
    daemon = daemons(first.endpoint, extra=("--connect", second.endpoint))
    with connected(daemon, timeout_s=120) as (client, events):
        teach(client, "forward half a meter", "stop", "save nudge")
        start_1, start_2 = first.truth.robot, second.truth.robot
        deadline = time.monotonic() + 30
        while True:  # the daemon learns cobot2's name from its alive token
            reply = client.instruct("run nudge on cobot 2", timeout_s=120)
            if reply.command.get("robot") == "cobot2" or time.monotonic() > deadline:
                break
            time.sleep(0.5)
        assert reply.command["kind"] == "run" and reply.command["robot"] == "cobot2"
        assert reply.reply == "Running nudge on cobot2."
        assert events.wait("outcome", timeout_s=120).data["outcome"] == "completed"
        second.wait_for(lambda: abs(second.truth.robot.x - start_2.x - 0.5) < 0.05, 30)
        assert abs(first.truth.robot.x - start_1.x) < 0.01
        again = client.instruct("run nudge", timeout_s=120)  # the default robot, still there
        assert again.reply == "Running nudge."
        assert events.wait("outcome", timeout_s=120, count=2).data["outcome"] == "completed"
        first.wait_for(lambda: abs(first.truth.robot.x - start_1.x - 0.5) < 0.05, 30)


def test_an_edit_mid_lesson_leaves_the_lesson_and_its_autosave_alone(talk):
    _, daemon, client, _ = talk(world=None)
    save(daemon, "get coffee", COFFEE)
    client.instruct("forward 1 meter")
    reply = client.instruct("in get coffee, delete step 2")
    assert reply.reply.endswith("What should I do next?")
    assert len(TaskLibrary(daemon.tasks).load("get coffee")) == len(COFFEE) - 1
    assert len(client.graph()["graph"]["vertices"]) == 1
    daemon.kill()
    daemon.start()  # the autosave replays the lesson only, not the edit
    daemon.wait_log("I resumed the lesson you were teaching me, with 1 step kept.")
    assert len(TaskLibrary(daemon.tasks).load("get coffee")) == len(COFFEE) - 1
    assert len(TaskLibrary(daemon.tasks).versions("get coffee")) == 1


def test_stop_ends_a_dry_run_under_way(talk):
    """Stops from another client, one every half second once the daemon has heard "try patrol"
    (a stop takes effect on arrival; one that comes before the dry run has begun is rightly not
    kept for it): the dry run, whose budget would keep it going for hours, ends, however fast or
    slow the machine."""
    import threading

    _, daemon, client, _ = talk(world=None, timeout_s=120,
                                extra=("--budget", "steps=1000000,time=86400"))
    teach(client, "while landmark 9 is not visible", "turn left", "end loop", "stop",
          "save patrol")
    stopper = daemon.session()
    answered = threading.Event()
    senders: list[threading.Thread] = []
    try:
        from assistant.client import AssistantClient

        other = AssistantClient(stopper, daemon.name, timeout_s=120)

        def stop():
            try:
                other.instruct("stop")
            except Exception:  # noqa: BLE001 - a stop answered late or not at all is no matter
                pass

        def stop_until_answered():
            daemon.wait_log(": try patrol", timeout_s=60)
            while not answered.wait(0.5):
                senders.append(threading.Thread(target=stop))
                senders[-1].start()

        thread = threading.Thread(target=stop_until_answered)
        thread.start()
        reply = client.instruct("try patrol", timeout_s=120)
        answered.set()
        thread.join()
        for sender in senders:
            sender.join(120)
    finally:
        stopper.close()
    assert senders  # the first stop came after the daemon heard the request
    assert reply.reply.startswith("I stopped trying patrol.")


def test_run_on_a_robot_of_a_fleet_in_one_sim_process(sim_factory, daemons):
    from api import robot as api

    fleet = sim_factory(world="empty", name="cobot", speed=2, args=["--robots", "cobot,cobot2"])
    seen: list = []
    handle = fleet.session.declare_subscriber(
        api.robot_key("cobot2", api.TRUTH),
        lambda sample: seen.append(api.Truth.from_dict(api.decode_json(
            sample.payload.to_bytes(), "truth")).robot))
    try:
        fleet.wait_for(lambda: bool(seen), 30)
        start_2, start_1 = seen[-1], fleet.truth.robot
        daemon = daemons(fleet.endpoint)
        with connected(daemon, timeout_s=120) as (client, events):
            teach(client, "forward half a meter", "stop", "save nudge")
            deadline = time.monotonic() + 30
            while True:
                reply = client.instruct("run nudge on cobot 2", timeout_s=120)
                if reply.command.get("robot") == "cobot2" or time.monotonic() > deadline:
                    break
                time.sleep(0.5)
            assert reply.reply == "Running nudge on cobot2."
            assert events.wait("outcome", timeout_s=120).data["outcome"] == "completed"
        fleet.wait_for(lambda: math.hypot(seen[-1].x - start_2.x, seen[-1].y - start_2.y)
                       > 0.45, 30)
        assert math.hypot(fleet.truth.robot.x - start_1.x, fleet.truth.robot.y - start_1.y) \
            < 0.01
    finally:
        handle.undeclare()


def test_the_daemons_estop_latches_the_named_robot_its_run_is_on_and_releases_it(sim_factory,
                                                                                  daemons):
    first = sim_factory(world="empty", name="cobot", speed=1)
    second = sim_factory(world="empty", name="cobot2", speed=1)
    daemon = daemons(first.endpoint, extra=("--connect", second.endpoint))
    with connected(daemon, timeout_s=120) as (client, events):
        teach(client, "forward 3 meters", "stop", "save far")
        deadline = time.monotonic() + 30
        while True:
            reply = client.instruct("run far on cobot 2", timeout_s=120)
            if reply.command.get("robot") == "cobot2" or time.monotonic() > deadline:
                break
            time.sleep(0.5)
        assert reply.reply == "Running far on cobot2."
        time.sleep(1.0)  # the move is under way
        assert client.estop(True)["estop"] is True
        assert events.wait("outcome", timeout_s=120).data["outcome"] == "stopped"
        assert second.state.estop and first.state.estop
        assert client.release()["estop"] is False
        second.wait_for(lambda: not second.state.estop, 30)
        assert not first.state.estop
