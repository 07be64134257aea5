"""The daemon's conversation rules, messages and lesson autosave, in process (narrow unit tests;
the zenoh, sim and microphone paths are proved in tests/test_daemon_processes.py and
tests/test_daemon_mic.py)."""

from __future__ import annotations

import json
import re
import time

import pytest
from daemon_fixtures import open_assistant, write_autosave
from executor_fixtures import KinematicRobot

from api.assistant import AssistantError, Instruct, MAX_TEXT_CHARS, Reply, State, decode_object
from api.events import Event, EventKind, StepEvent
from assistant.lesson import Lesson, LessonError
from graph.store import TaskLibrary
from graph.vertices import Do, Move


@pytest.fixture
def library(tmp_path):
    return TaskLibrary(tmp_path / "tasks")


def test_messages_round_trip_and_refuse_bad_input():
    assert Instruct.from_dict(Instruct("turn left").to_dict()) == Instruct("turn left")
    # an older client's "source" is read and ignored: who spoke is the server's to say
    assert Instruct.from_dict({"text": "turn left", "source": "push-to-talk"}) == \
        Instruct("turn left")
    reply = Reply(reply="I will turn left.", state=State.TEACHING, command={"kind": "action"},
                  timing={"ready": 1.0})
    assert Reply.from_dict(json.loads(json.dumps(reply.to_dict()))) == reply
    event = StepEvent(seq=3, time=12.5, task="t", record={"vertex": 0}, current=1)
    assert Event.from_dict(event.to_dict()) == event
    for bad, why in (({"txt": "x"}, "unknown key"), ({"text": 5}, "must be a string"),
                     ({"text": "x" * (MAX_TEXT_CHARS + 1)}, "characters long"), ([1], "JSON object")):
        with pytest.raises(AssistantError, match=why):
            Instruct.from_dict(bad)
    for payload, why in ((b"", "empty"), (b"{not json", "not JSON"), (b"[1, 2]", "JSON object"),
                         (b"\xff\xfe", "not JSON"), (b"x" * 70000, "too large")):
        with pytest.raises(AssistantError, match=why):
            decode_object(payload, "instruct")
    with pytest.raises(AssistantError, match="unknown kind"):
        Event.from_dict({"kind": "party"})


def test_every_confirmed_step_is_autosaved_and_resumed(library, tmp_path):
    library.save("wave", _one_step("say", text="hello"))
    a, events = open_assistant(library, tmp_path / "state")
    for text in ("forward 1 meter", "what time is it", "if landmark 3 is visible", "load wave",
                 "end if"):
        a.hear(text)
    saved = json.loads((tmp_path / "state" / "lessons" / "unit.json").read_text())
    assert [s["text"] for s in saved["steps"]] == ["forward 1 meter", "if landmark 3 is visible",
                                                   "load wave", "end if"]  # not understood: not a step
    before = a.graph()["graph"]
    a.close()
    library.save("wave", _one_step("say", text="changed since"))  # resume keeps what was loaded
    b, events = open_assistant(library, tmp_path / "state")
    assert b.state is State.TEACHING
    assert b.graph()["graph"] == before
    resumed = [e for e in events if e.kind is EventKind.RESUMED]
    assert resumed and "4 steps kept" in resumed[0].data["reply"]
    b.hear("cancel")  # the undo is a step too, and is kept
    b.close()
    c, _ = open_assistant(library, tmp_path / "state")
    assert c.dialogue.builder.steps == 3  # forward, if, load: the "end if" was undone
    assert str(c.dialogue.builder.innermost.kind) == "if"
    c.hear("stop")
    c.hear("save done")
    assert library.exists("done")
    assert not (tmp_path / "state" / "lessons" / "unit.json").exists()  # saved: nothing to lose
    c.close()


def test_a_broken_lesson_file_is_reported_not_fatal(library, tmp_path):
    path = write_autosave(tmp_path / "state", "gibberish")
    with pytest.raises(LessonError, match="does not replay"):
        Lesson(path).resume(library)
    a, events = open_assistant(library, tmp_path / "state")
    assert a.state is State.IDLE
    assert any(e.kind is EventKind.ERROR and "resume" in e.data["error"] for e in events)
    assert a.hear("forward 1 meter").state is State.TEACHING
    a.close()


def test_new_lesson_after_stop_and_run_refused_without_task(library, tmp_path):
    a, _ = open_assistant(library, tmp_path / "state")
    a.hear("forward 1 meter")
    assert "Say save NAME" in a.hear("stop").reply
    assert a.state is State.IDLE
    assert "saved the task as one" in a.hear("save one").reply
    a.hear("turn left")  # a teaching command after the end starts a new lesson
    assert a.state is State.TEACHING and len(a.graph()["graph"]["vertices"]) == 1
    assert "I cannot run nothing" in a.hear("run nothing").reply
    a.close()


def test_correction_mode_takes_answers_from_the_same_inputs(library, tmp_path):
    """Figure 7 through the daemon: correct, revert, replacement, confirm; saved as a new version."""
    library.save("fetch", _one_step("move", dx=5.0))
    robot = KinematicRobot()
    a, events = open_assistant(library, tmp_path / "state", robot=robot)
    first = a.hear("correct fetch")
    assert first.state is State.CORRECTING
    assert first.reply == "Go forward for 5 meters. Should I confirm this action or revert it?"
    assert a.hear("revert").reply == "Please give me a new command to replace this with."
    revised = a.hear("forward 6 meters")
    assert revised.reply.startswith("Action revised. The new action is go forward for 6 meters.")
    assert a.wait_idle(30)
    assert str(a.last_trace.outcome) == "completed"
    assert robot.x == pytest.approx(6.0, abs=0.05)
    assert library.load("fetch").vertices[0].action.dx == 6.0
    assert len(library.versions("fetch")) == 1  # the old one is kept
    assert any(e.kind is EventKind.OUTCOME for e in events)
    a.close()


def _one_step(primitive, **fields):
    from graph.vertices import Graph, Say

    action = Move(**{"dx": 0.0, "dy": 0.0, "dtheta": 0.0, "vt": 0.5, "vr": 0.5, **fields}) \
        if primitive == "move" else Say(fields["text"])
    return Graph((Do(0, action, (None,)),), 0, None)


def test_run_it_right_after_stop_runs_the_task_just_taught(library, tmp_path):
    robot = KinematicRobot()
    a, events = open_assistant(library, tmp_path / "state", robot=robot)
    assert "Which task" in a.hear("run it").reply  # nothing taught yet
    a.hear("forward 1 meter")
    a.hear("stop")
    assert a.hear("run it").reply == "Running the new task."
    assert a.wait_idle(30) and str(a.last_trace.outcome) == "completed"
    assert robot.x == pytest.approx(1.0, abs=0.02)
    steps = [e for e in events if e.kind is EventKind.STEP]
    assert [e.data["record"]["vertex"] for e in steps] == [0]
    a.close()


WIRE_EVENTS = [  # one of each kind, as the daemon publishes it (docs/assistant-api.md, Events)
    {"kind": "heard", "seq": 1, "time": 1.5, "text": "forward 1 meter", "source": "remote"},
    {"kind": "heard", "seq": 2, "time": 1.5, "text": "turn left", "source": "zenoh audio",
     "transcript": "turn left", "decoder": "grammar", "confidence": None},
    {"kind": "heard", "seq": 3, "time": 1.5, "text": "", "source": "mic", "speech": False},
    {"kind": "reply", "seq": 4, "time": 1.5, "text": "I will turn left.", "state": "teaching"},
    {"kind": "said", "seq": 5, "time": 1.5, "text": "hello"},
    {"kind": "graph", "seq": 6, "time": 1.5, "state": "teaching", "task": None,
     "source": "lesson", "graph": {"vertices": []}, "current": None, "depth": 0,
     "finished": False},
    {"kind": "graph", "seq": 7, "time": 1.5, "state": "running", "task": "t", "source": "run",
     "graph": {"vertices": []}, "current": 0, "run_state": "running"},
    {"kind": "state", "seq": 8, "time": 1.5, "state": "running", "task": "t",
     "graph": {"vertices": []}, "correct": False},
    {"kind": "state", "seq": 9, "time": 1.5, "state": "idle", "task": None},
    {"kind": "step", "seq": 10, "time": 1.5, "task": "t", "record": {"vertex": 0}, "current": 1},
    {"kind": "outcome", "seq": 11, "time": 1.5, "task": "t", "outcome": "stopped",
     "reason": "the user said 'stop'", "final_pose": {"x": 0.0, "y": 0.0, "theta": 0.0},
     "said": [], "wavs": [], "steps": 1, "saved": None, "sim_time_s": 0.5},
    {"kind": "resumed", "seq": 12, "time": 1.5, "steps": ["forward 1 meter"], "reply": "I ..."},
    {"kind": "error", "seq": 13, "time": 1.5, "error": "the run of t failed"},
    {"kind": "error", "seq": 14, "time": 1.5, "key": "teachbot/assistant/teachbot/instruct",
     "error": "instruct: payload is not JSON"},
]


@pytest.mark.parametrize("wire", WIRE_EVENTS, ids=lambda w: f"{w['kind']}-{w['seq']}")
def test_each_event_kind_is_a_typed_class_that_round_trips_its_exact_json(wire):
    event = Event.from_dict(json.loads(json.dumps(wire)))
    assert type(event).KIND is EventKind(wire["kind"]) and event.kind is EventKind(wire["kind"])
    assert json.dumps(event.to_dict()) == json.dumps(wire)  # same fields, in the same order
    assert type(event).from_dict(event.to_dict()) == event


def test_events_that_miss_a_field_or_name_an_unknown_one_are_refused():
    with pytest.raises(AssistantError, match="missing field.*state"):
        Event.from_dict({"kind": "reply", "seq": 1, "time": 0, "text": "hi"})
    with pytest.raises(AssistantError, match="unknown field.*colour; its fields are text"):
        Event.from_dict({"kind": "said", "seq": 1, "time": 0, "text": "hi", "colour": "red"})
    with pytest.raises(AssistantError, match="'steps' must be int, got '3'"):
        Event.from_dict({**WIRE_EVENTS[10], "steps": "3"})
    with pytest.raises(AssistantError, match=re.escape("'speech' must be bool | None, got 0")):
        Event.from_dict({**WIRE_EVENTS[2], "speech": 0})
    with pytest.raises(AssistantError, match="unknown state"):
        Event.from_dict({"kind": "reply", "seq": 1, "time": 0, "text": "hi", "state": "dancing"})


@pytest.mark.parametrize("status", ["commander_lost", "rejected"])
def test_a_users_stop_ends_the_run_stopped_whatever_the_robot_answers_the_move_after_it(
        library, tmp_path, status):
    """The stop brakes the robot, and the brake renews the robot's lease: a robot that sees the
    old lease go before the brake ends the move 'commander_lost' (the user's e-stop latched at
    that moment changes nothing). The user's stop came first, so the run ends stopped."""
    from daemon_fixtures import ScriptedRobot

    from api.robot import MoveStatus

    library.save("far", _one_step("move", dx=50.0, vt=0.5, vr=0.5))
    robot = ScriptedRobot()
    robot.brake_ends_move_as = MoveStatus(status)
    a, events = open_assistant(library, tmp_path / "state", robot=robot)
    try:
        assert a.hear("run far").reply == "Running far."
        t0 = robot.t
        while robot.t < t0 + 0.1:  # the move is under way
            time.sleep(0.001)
        assert a.hear("stop").reply in ("Stopping far.", "I stopped far.")
        assert a.wait_idle(30)
        outcome = [e for e in events if e.kind is EventKind.OUTCOME][-1]
        assert outcome.outcome == "stopped", outcome
        assert outcome.reason == "the user said 'stop'"
        assert [e.text for e in events if e.kind is EventKind.REPLY][-1] == "I stopped."
    finally:
        a.close()


def test_the_ears_build_their_transcriber_with_the_daemons_voice_settings(monkeypatch):
    import voice.transcriber
    from assistant.ears import Ears
    from cli.main import build_parser
    from cli.voice import front_end_from_args, vad_from_args

    built = []

    class Recorded:
        def __init__(self, model, **settings):
            built.append((model, settings))

        def open(self):
            return self

        def __exit__(self, *exc):
            pass

    monkeypatch.setattr(voice.transcriber, "Transcriber", Recorded)
    args = build_parser().parse_args(["daemon", "--no-level", "--continue-hangover-ms", "900"])
    ears = Ears("some-model", vad_from_args(args), **front_end_from_args(args)).open()
    ears.close()
    args = build_parser().parse_args(["daemon", "--no-dereverb"])
    Ears("some-model", vad_from_args(args), **front_end_from_args(args)).open().close()
    args = build_parser().parse_args(["daemon", "--no-denoise"])
    Ears("some-model", vad_from_args(args), **front_end_from_args(args)).open().close()
    (model, settings), (_, dry), (_, quiet) = built
    assert model == "some-model" and settings["level"] is None and "dereverb" not in settings
    assert settings["vad"].continue_hangover_ms == 900
    assert dry["dereverb"] is None and "level" not in dry
    assert quiet["denoise"] is None and "dereverb" not in quiet and "denoise" not in dry
