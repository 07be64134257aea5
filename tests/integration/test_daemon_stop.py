"""Stop always wins, in process: "stop" and "cancel" from every state of a run (a scripted robot
at a real-time pace), the run's states and their table, the e-stop never touched by a stop, and
the replies about it. The same over the real AssistantServer (zenoh on loopback) with an audio
flood: the stop lane is never refused. The real-sim versions are in tests/test_daemon_safety.py.
"""

from __future__ import annotations

import threading
import time

import pytest
from daemon_fixtures import GatedSpeaker, ScriptedRobot, open_assistant

from api.events import EventKind
from api.assistant import State
from assistant.conversation import Assistant
from graph.store import TaskLibrary
from graph.vertices import Do, DoUntil, Graph, Move, Say
from graph.vertices import Condition, Predicate


@pytest.fixture
def library(tmp_path):
    library = TaskLibrary(tmp_path / "tasks")
    library.save("far", Graph((Do(0, _move(dx=50.0), (None,)),), 0, None))
    library.save("talk", Graph((Do(0, Say("a very long sentence"), (1,)),
                                Do(1, _move(dx=50.0), (None,))), 0, None))
    # closed loop: forward until landmark 9 (never there) is 0.1 m away, at most 10 m
    library.save("seek", Graph((DoUntil(0, _move(dx=10.0), Condition(9, Predicate.DISTANCE, 0.1),
                                        (None,)),), 0, None))
    return library


def _move(**fields) -> Move:
    return Move(**{"dx": 0.0, "dy": 0.0, "dtheta": 0.0, "vt": 0.5, "vr": 0.5, **fields})


@pytest.fixture
def robot():
    return ScriptedRobot()


@pytest.fixture
def assistant(library, tmp_path, robot):
    """Opens the Assistant over `robot`: `a, events = assistant(**Assistant keywords)`. After the
    test the robot answers again, each speaker's gate opens, and every assistant is closed."""
    opened: list = []

    def open_(**kw):
        a, events = open_assistant(library, tmp_path / "state", robot=robot, **kw)
        opened.append((a, kw.get("speaker")))
        return a, events

    yield open_
    robot.release()
    for a, speaker in opened:
        if speaker is not None:
            speaker.gate.set()
        a.close()


def _wait(predicate, timeout_s: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.001)
    return True


def _outcomes(events) -> list[dict]:
    return [e.data for e in events if e.kind is EventKind.OUTCOME]


def _usable(a, robot) -> None:
    """The assistant is idle and a new run starts and runs."""
    assert a.wait_idle(30), f"still {a.state} after a stop"
    assert a.state is State.IDLE
    reply = a.hear("run far")
    assert reply.reply == "Running far.", reply.reply
    t0 = robot.t
    assert _wait(lambda: robot.t > t0 + 0.1)
    assert a.hear("stop").reply == "Stopping far."
    assert a.wait_idle(30)


@pytest.mark.parametrize("word", ["stop", "cancel"])
@pytest.mark.parametrize("task", ["far", "seek"])
def test_a_stop_at_any_moment_of_a_run_always_returns_to_idle(robot, assistant, task, word):
    """Many stops at once after the start, after the first tick, and mid-motion: each one ends
    the run `stopped` and the assistant is usable again."""
    a, events = assistant()
    for trial in range(30):
        assert a.hear(f"run {task}").reply == f"Running {task}."
        moment = trial % 3
        if moment == 1:
            t0 = robot.t
            _wait(lambda: robot.t > t0)
        elif moment == 2:
            t0 = robot.t
            _wait(lambda: robot.t > t0 + 0.3)
        reply = a.hear(word)
        assert reply.reply in (f"Stopping {task}.", f"I stopped {task}."), (trial, reply.reply)
        assert a.wait_idle(30), f"trial {trial}: the assistant is stuck in {a.state}"
        assert a.state is State.IDLE
    outcomes = _outcomes(events)
    assert [o["outcome"] for o in outcomes] == ["stopped"] * 30
    assert not [e for e in events if e.kind is EventKind.ERROR]
    assert not any(c.startswith("estop") for c in robot.calls)  # a stop never pulses it
    _usable(a, robot)


def test_a_stop_before_the_run_thread_starts_ends_the_run_without_moving(robot, assistant):
    """The robot is slow to answer while the run starts (the state `starting`): a stop then
    ends the run before its thread ever runs, and nothing moves."""
    from assistant.runs import RunState

    a, events = assistant()
    robot.hold()
    replies: list = []
    starter = threading.Thread(target=lambda: replies.append(a.hear("run far")))
    starter.start()
    assert robot.held.wait(30)
    assert a.run_state is RunState.STARTING
    assert a.hear("stop").reply == "Stopping far."
    robot.release()
    starter.join(30)
    assert replies and replies[0].reply == "I stopped far before it started."
    assert a.wait_idle(30) and a.state is State.IDLE
    assert _outcomes(events)[-1]["outcome"] == "stopped"
    assert "move" not in robot.calls
    _usable(a, robot)


def test_stop_while_a_say_is_spoken_ends_the_run_at_once(robot, assistant):
    """A Say blocks the run while it is spoken; "stop" does not wait for the sentence."""
    speaker = GatedSpeaker()
    a, events = assistant(speaker=speaker)
    speaker.gate.clear()
    assert a.hear("run talk").reply == "Running talk."
    assert speaker.speaking.wait(30)
    assert a.hear("stop").reply == "Stopping talk."
    assert a.wait_idle(30), "the run waited for the sentence to end"
    assert _outcomes(events)[-1]["outcome"] == "stopped"
    assert "move" not in robot.calls
    speaker.gate.set()
    assert speaker.wait_for("a very long sentence")
    _usable(a, robot)


@pytest.mark.parametrize("when", ["first question", "replacement question", "during the action"])
def test_stop_in_correction_mode_ends_the_run(robot, assistant, when):
    a, events = assistant()
    first = a.hear("correct far")
    assert first.state is State.CORRECTING and "Should I confirm" in first.reply
    if when == "replacement question":
        assert "new command" in a.hear("revert").reply
    elif when == "during the action":
        a.hear("confirm")
        t0 = robot.t
        assert _wait(lambda: robot.t > t0 + 0.1)
    a.hear("stop")
    assert a.wait_idle(30)
    assert a.state is State.IDLE
    assert _outcomes(events)[-1]["outcome"] == "stopped"
    _usable(a, robot)


def test_a_second_stop_and_a_stop_after_the_end_are_harmless(robot, assistant):
    a, events = assistant()
    a.hear("run far")
    first, second = a.hear("stop"), a.hear("stop")
    assert first.reply == "Stopping far."
    assert second.reply in ("Stopping far.", "I stopped far.",
                            "OK, the instruction is finished, with no steps.")
    assert a.wait_idle(30)
    assert len(_outcomes(events)) == 1
    _usable(a, robot)


def test_stops_from_many_threads_at_once(robot, assistant):
    a, events = assistant()
    for _ in range(10):
        a.hear("run seek")
        threads = [threading.Thread(target=a.hear, args=(word,))
                   for word in ("stop", "cancel", "stop", "cancel")]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(30)
        assert a.wait_idle(30)
    assert [o["outcome"] for o in _outcomes(events)] == ["stopped"] * 10
    _usable(a, robot)


def test_the_run_states_and_their_table():
    from api.errors import RunStateError
    from assistant.runs import TRANSITIONS, RunLife, RunState

    assert set(TRANSITIONS) == set(RunState)
    assert TRANSITIONS[RunState.ENDED] == frozenset()  # the end is final
    for state in (RunState.STARTING, RunState.RUNNING):  # a stop from every live state
        assert RunState.STOPPING in TRANSITIONS[state]
        assert RunState.ENDED in TRANSITIONS[state]  # and each may end by itself
    life = RunLife()
    assert life.state is RunState.STARTING
    with pytest.raises(RunStateError, match="starting -> starting"):
        life.advance(RunState.STARTING)
    assert life.advance(RunState.RUNNING)
    assert life.stop("the user said 'stop'")
    assert not life.stop("again")  # already stopping: the first reason is kept
    assert life.reason == "the user said 'stop'"
    assert not life.advance(RunState.RUNNING)  # a stopping run never runs again
    assert life.advance(RunState.ENDED)
    assert not life.stop("too late")
    assert [s for s, _ in life.history] == [RunState.STARTING, RunState.RUNNING,
                                            RunState.STOPPING, RunState.ENDED]


# -- the e-stop ----------------------------------------------------------------------------------

def test_a_run_while_the_estop_is_latched_is_refused(robot, assistant):
    robot.estop(True)
    a, events = assistant()
    reply = a.hear("run far")
    assert reply.reply == ("The e-stop is latched; release it first "
                           "(teachbot remote --release).")
    assert a.state is State.IDLE and not _outcomes(events)
    assert "move" not in robot.calls and robot.latched
    robot.estop(False)
    _usable(a, robot)


def test_a_run_ended_by_the_estop_says_so_and_the_latch_stays(robot, assistant):
    a, events = assistant()
    for task in ("far", "seek"):
        a.hear(f"run {task}")
        t0 = robot.t
        assert _wait(lambda: robot.t > t0 + 0.2)
        robot.estop(True)  # the user's e-stop
        assert a.wait_idle(30)
        outcome = _outcomes(events)[-1]
        assert outcome["outcome"] == "stopped" and "e-stop" in outcome["reason"]
        replies = [e.data["text"] for e in events if e.kind is EventKind.REPLY]
        assert replies[-1] == "I stopped: the e-stop was pressed."
        a.hear("stop")
        assert robot.latched  # nothing the software does releases it
        robot.estop(False)


def test_a_stop_never_touches_the_estop_only_brakes(robot, assistant):
    a, _ = assistant()
    a.hear("run far")
    t0 = robot.t
    assert _wait(lambda: robot.t > t0 + 0.2)
    robot.estop(True)  # the user latches it as the stop comes
    calls = len(robot.calls)
    a.hear("stop")
    assert a.wait_idle(30)
    assert robot.latched
    assert "brake" in robot.calls[calls:]
    assert not any(c.startswith("estop") for c in robot.calls[calls:])


# -- the lanes of the real AssistantServer over zenoh -------------------------------------------

class _GatedEars:
    """Ears that hold every recording until `gate` is set (a slow recogniser)."""

    def __init__(self):
        self.gate = threading.Event()
        self.waiting = 0
        self._lock = threading.Lock()

    def hear_bytes(self, data, name):
        with self._lock:
            self.waiting += 1
        self.gate.wait()
        from api.errors import AudioError

        raise AudioError("not a recording")

    def close(self):
        self.gate.set()


@pytest.fixture
def served(library, tmp_path):
    """An Assistant (scripted robot, gated ears) behind the real AssistantServer, and a client
    session, on a free loopback port."""
    from assistant.client import AssistantClient
    from assistant.server import AssistantServer
    from api.session import free_endpoint, open_session

    endpoint = free_endpoint()
    server_session = open_session(connect=[], listen=[endpoint])
    client_session = open_session(connect=[endpoint], listen=[])
    robot = ScriptedRobot()
    ears = _GatedEars()
    a = Assistant(library, robot=robot, ears=ears).open()
    server = AssistantServer(server_session, a).open()
    client = AssistantClient(client_session, timeout_s=30)
    client.wait_alive()
    yield a, robot, ears, client, client_session
    ears.gate.set()
    server.close()
    a.close()
    client_session.close()
    server_session.close()


def _flood(session, key: str, count: int, refused: list, stop: threading.Event) -> None:
    def on_reply(reply):
        if reply.ok is None:
            refused.append(reply.err.payload.to_bytes())

    for _ in range(count):
        if stop.is_set():
            return
        session.get(key, on_reply, payload=b"RIFF....WAVEfmt ", timeout=60)


def test_an_audio_flood_never_refuses_a_stop_nor_starves_text(served):
    """Recordings that never finish fill the audio lane; stops (and e-stop requests) have a lane
    of their own and text its own: none of them is refused."""
    from api.assistant import AssistantError, Leaf, assistant_key

    a, robot, ears, client, session = served
    audio_refused: list = []
    done = threading.Event()
    flood = threading.Thread(target=_flood, args=(session, assistant_key("teachbot", Leaf.AUDIO),
                                                  300, audio_refused, done))
    flood.start()
    try:
        assert _wait(lambda: ears.waiting >= 2)
        stops_refused = []
        for i in range(30):
            if i % 10 == 0:
                assert client.instruct("run far").reply == "Running far."
            try:
                reply = client.instruct("stop" if i % 2 else "cancel")
                assert reply.reply in ("Stopping far.", "I stopped far.") or \
                    str(reply.state) in ("idle", "teaching"), reply.reply
            except AssistantError as error:
                stops_refused.append(str(error))
        assert stops_refused == []
        assert client.instruct("forward 1 meter").reply.startswith("I will go forward")
        assert client.estop(True)["estop"] is True and robot.latched
        assert client.estop(False)["estop"] is False and not robot.latched
        flood.join(60)
        assert audio_refused, "the audio lane is bounded: a flood is refused, not queued for ever"
        assert all(b"busy" in r for r in audio_refused)
    finally:
        done.set()
        ears.gate.set()
        flood.join(60)


# -- any sequence of inputs --------------------------------------------------------------------

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

INPUTS = ["run far", "run seek", "run talk", "correct far", "stop", "cancel", "confirm", "revert",
          "forward 1 meter", "estop", "release", "tick"]


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.sampled_from(INPUTS), min_size=1, max_size=12))
def test_any_sequence_of_inputs_ends_usable_after_a_stop(library, tmp_path_factory, inputs):
    """Runs, corrections, stops, cancels, e-stops and answers in any order: one "stop" (and the
    user's release) always brings the assistant back to a state that takes a new run."""
    robot = ScriptedRobot()
    a, events = open_assistant(library, tmp_path_factory.mktemp("seq") / "state", robot=robot,
                               speaker=GatedSpeaker())
    try:
        for text in inputs:
            if text == "estop":
                robot.estop(True)
            elif text == "release":
                robot.estop(False)
            elif text == "tick":
                t0 = robot.t
                _wait(lambda: robot.t > t0 + 0.05 or a.run_state is None, 10)
            else:
                a.hear(text)
        a.hear("stop")
        robot.estop(False)
        assert a.wait_idle(30), f"stuck in {a.run_state} after {inputs}"
        assert a.run_state is None and a.state in (State.IDLE, State.TEACHING)
        a.hear("stop")  # a lesson left open ends too
        reply = a.hear("run far")
        assert reply.reply == "Running far.", (inputs, reply.reply)
        a.hear("stop")
        assert a.wait_idle(30)
        assert not [e for e in events if e.kind is EventKind.ERROR], inputs
    finally:
        robot.estop(False)
        a.close()


def test_a_stop_is_answered_when_the_robot_connection_closes_under_it(tmp_path):
    """The run's robot connection is closing while "stop" brakes it: zenoh's own error for an
    undeclared publisher must not turn the stop into a refusal."""
    from assistant.robot_link import brake

    class Closing:
        def brake(self):
            raise RuntimeError("Undeclared publisher")  # what zenoh.ZError says

        def halt(self):
            raise RuntimeError("Undeclared publisher")

    brake(Closing())  # returns: nothing is left to stop through a closed connection


def test_the_estop_during_a_correction_question_ends_the_run(robot, assistant):
    """A question waits for its answer; the user's e-stop latched meanwhile ends the run (it
    does not stay 'correcting' until someone answers)."""
    a, events = assistant()
    first = a.hear("correct far")
    assert first.state is State.CORRECTING and "Should I confirm" in first.reply
    robot.estop(True)
    assert a.wait_idle(30), f"still {a.state} with the e-stop latched"
    assert _outcomes(events)[-1]["outcome"] == "stopped"
    assert robot.latched
    robot.estop(False)
    _usable(a, robot)
