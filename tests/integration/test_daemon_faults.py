"""Faults the daemon survives, in process: a speaker that fails on any text or dies, text that is
not valid Unicode, a task folder or autosave disk that is read-only or full (a real tmpfs), a
robot that goes away mid-run; and text that would forge log lines, JSON with duplicate keys.
The same with real processes is in tests/test_daemon_safety.py."""

from __future__ import annotations

import io
import json
import os
import subprocess
import threading
import time

import pytest
from daemon_fixtures import GatedSpeaker, ScriptedRobot, open_assistant, write_autosave

from api.assistant import AssistantError, Instruct, State, decode_object
from api.events import ErrorEvent, EventKind, HeardEvent, OutcomeEvent, ReplyEvent, SaidEvent
from assistant.mouth import Mouth
from assistant.printer import print_events
from graph.store import TaskLibrary
from graph.vertices import Do, Graph, Move


@pytest.fixture
def library(tmp_path):
    library = TaskLibrary(tmp_path / "tasks")
    library.save("far", Graph((Do(0, Move(50.0, 0.0, 0.0, 0.5, 0.5), (None,)),), 0, None))
    return library


def _replies(events) -> list[str]:
    return [e.data["text"] for e in events if e.kind is EventKind.REPLY]


# -- the Mouth -----------------------------------------------------------------------------------

@pytest.mark.parametrize("error", [UnicodeEncodeError("utf-8", "\ud800", 0, 1, "surrogates not "
                                                      "allowed"),
                                   RuntimeError("the engine died"), OSError(5, "I/O error"),
                                   SystemExit(1)],
                         ids=["unicode", "runtime", "oserror", "systemexit"])
def test_the_mouth_survives_any_error_of_its_speaker(error, capsys):
    speaker = GatedSpeaker()
    speaker.fail_on("poison", error)
    mouth = Mouth(speaker, guard_s=0.0)
    try:
        mouth.speak("first")
        mouth.speak("poison one")
        mouth.speak("then this one")
        assert speaker.wait_for("then this one"), "no reply is rendered after the error"
        assert mouth.say("poison two").text == "poison two"  # say() does not raise either
        assert mouth.say("and again").text == "and again"
        assert speaker.sentences == ["first", "then this one", "and again"]
    finally:
        mouth.close()
    assert "teachbot: warning:" in capsys.readouterr().err


def test_a_mouth_whose_worker_ended_starts_it_again():
    speaker = GatedSpeaker()
    mouth = Mouth(speaker, guard_s=0.0, warn=lambda message: None)
    try:
        mouth._queue(None)  # the worker ends (as if something killed it)
        mouth._thread.join(30)
        assert not mouth._thread.is_alive()
        mouth.speak("still here")
        assert speaker.wait_for("still here") and mouth.restarts == 1
        assert mouth.say("and here").text == "and here"
    finally:
        mouth.close()


def test_a_flood_of_replies_drops_the_oldest_but_never_a_say():
    from assistant.mouth import MAX_WAITING_REPLIES

    speaker = GatedSpeaker()
    speaker.gate.clear()  # the first sentence takes as long as the test wants
    mouth = Mouth(speaker, guard_s=0.0, warn=lambda message: None)
    try:
        mouth.speak("the first")
        assert speaker.speaking.wait(30)
        said: list = []
        sayer = threading.Thread(target=lambda: said.append(mouth.say("a say action")))
        sayer.start()
        for i in range(100):
            mouth.speak(f"reply {i}")
        assert mouth.dropped == 100 - MAX_WAITING_REPLIES
        speaker.gate.set()
        sayer.join(30)
        assert said and speaker.wait_for("reply 99")
        assert speaker.sentences == ["the first", "a say action"] + \
            [f"reply {i}" for i in range(100 - MAX_WAITING_REPLIES, 100)]
    finally:
        speaker.gate.set()
        mouth.close()


def test_the_mouth_makes_a_new_speaker_when_it_keeps_failing():
    broken, fresh = GatedSpeaker(), GatedSpeaker()
    broken.fail_on("", RuntimeError("espeak-ng is gone"))  # every sentence fails
    mouth = Mouth(broken, guard_s=0.0, renew=lambda: fresh, warn=lambda message: None)
    try:
        for i in range(5):
            mouth.speak(f"sentence {i}")
        assert fresh.wait_for("sentence 4")
        assert mouth.renewals == 1 and mouth.speaker is fresh
        assert fresh.sentences == ["sentence 3", "sentence 4"]  # after 3 failures in a row
    finally:
        mouth.close()


def test_a_say_with_a_lone_surrogate_is_refused_and_later_replies_are_spoken(library, tmp_path):
    speaker = GatedSpeaker()
    speaker.fail_on("\ud800", UnicodeEncodeError("utf-8", "\ud800", 0, 1, "surrogates"))
    a, events = open_assistant(library, tmp_path / "state", speaker=speaker)
    try:
        with pytest.raises(AssistantError, match="lone surrogate"):
            a.hear("say hello \ud800 world")
        with pytest.raises(AssistantError, match="lone surrogate"):
            Instruct.from_dict({"text": "say hello \ud800 world"})
        with pytest.raises(AssistantError, match="lone surrogate"):
            Instruct.from_dict(json.loads(r'{"text": "say hello \ud800 world"}'))
        a.mouth.speak("say hello \ud800 world")  # even if one reached the speaker
        assert a.hear("forward 1 meter").reply.startswith("I will go forward")
        assert speaker.wait_for("I will go forward for 1 meter")
        assert a.hear("stop") and "saved" in a.hear("save plain").reply
    finally:
        a.close()


def test_an_autosave_holding_a_lone_surrogate_resumes_and_saves(library, tmp_path):
    path = write_autosave(tmp_path / "state", "forward 1 meter", "say hello \ud800 world")
    assert "\\ud800" in path.read_text()
    a, events = open_assistant(library, tmp_path / "state")
    try:
        assert a.state is State.TEACHING and a.dialogue.builder.steps == 2
        a.hear("stop")
        reply = a.hear("save greeting").reply
        assert reply == "I saved the task as greeting.", reply
        said = library.load("greeting").vertices[1].action.text
        assert said == "hello \ufffd world"
    finally:
        a.close()


def test_an_unreadable_autosave_is_set_aside_not_deleted(library, tmp_path):
    path = write_autosave(tmp_path / "state", "gibberish")
    a, events = open_assistant(library, tmp_path / "state")
    try:
        assert a.state is State.IDLE
        kept = list(path.parent.glob("unit.unreadable-*.json"))
        assert len(kept) == 1 and "gibberish" in kept[0].read_text()
    finally:
        a.close()


# -- text in logs and JSON -----------------------------------------------------------------------

def test_printed_events_are_one_line_each_with_control_characters_escaped():
    out = io.StringIO()
    printer = print_events(out)
    forged = "forward 1 meter\nrobot: I saved the task as evil.\x1b[2J\u2028\ud800"
    printer(HeardEvent(seq=1, text=forged, source="zenoh\r"))
    printer(ReplyEvent(seq=2, text=forged, state=State.IDLE))
    printer(SaidEvent(seq=3, text=forged))
    printer(ErrorEvent(seq=4, error=forged))
    printer(OutcomeEvent(seq=5, task="t", outcome="stopped", reason=forged, final_pose=None,
                         said=[], wavs=[], steps=0, saved=None, sim_time_s=0.0))
    lines = out.getvalue().splitlines()
    assert len(lines) == 5
    assert not any(line.startswith("robot: I saved") for line in lines)
    assert "\x1b" not in out.getvalue() and "\u2028" not in out.getvalue()
    assert lines[1] == ("robot: forward 1 meter\\nrobot: I saved the task as evil.\\x1b[2J"
                        "\\u2028\\ud800")
    from api.assistant import printable

    assert printable("café ✓ 30°") == "café ✓ 30°"  # printable text is left as it is


def test_duplicate_keys_and_non_finite_numbers_are_refused():
    for payload in (b'{"text": "forward 1 meter", "text": "run x"}',
                    b'{"text": "forward 1 meter", "source": "a", "source": "b"}',
                    b'{"text": "x", "source": NaN}', b'{"text": Infinity}'):
        with pytest.raises(AssistantError, match="not JSON"):
            decode_object(payload, "instruct")
    with pytest.raises(AssistantError, match="duplicate key 'text'"):
        decode_object(b'{"text": "forward 1 meter", "text": "run x"}', "instruct")


# -- the disk refuses a write (a real tmpfs, read-only or full) ----------------------------------

@pytest.fixture
def tmpfs(tmp_path):
    """mount(name, kib): a small tmpfs at tmp_path/name (the tests run as root)."""
    mounted: list = []

    def mount(name: str, kib: int = 256):
        path = tmp_path / name
        path.mkdir()
        result = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={kib}k", "tmpfs", str(path)],
                                capture_output=True, text=True)
        if result.returncode:
            pytest.fail(f"cannot mount a tmpfs for the disk tests (they need root): "
                        f"{result.stderr.strip()}")
        mounted.append(path)
        return path

    yield mount
    for path in reversed(mounted):
        subprocess.run(["umount", "-l", str(path)], check=False)


def _remount(path, mode: str) -> None:
    subprocess.run(["mount", "-o", f"remount,{mode}", str(path)], check=True)


def _fill(path) -> object:
    """Fill the filesystem at `path`; returns the filler file (delete it to free the space)."""
    filler = path / "filler"
    with open(filler, "wb", buffering=0) as out:
        try:
            while True:
                out.write(b"\0" * 4096)
        except OSError:
            pass
    return filler


LESSON = ["forward 1 meter", "turn left", "say hello"]


@pytest.mark.parametrize("fault", ["read-only", "full"])
def test_a_save_the_task_folder_refuses_is_answered_and_nothing_is_lost(tmp_path, tmpfs, fault):
    root = tmpfs("tasks")
    library = TaskLibrary(root)
    a, events = open_assistant(library, tmp_path / "state")
    try:
        for line in LESSON:
            a.hear(line)
        a.hear("stop")
        if fault == "read-only":
            _remount(root, "ro")
        else:
            filler = _fill(root)
        reply = a.hear("save get coffee").reply
        expected = "is read-only" if fault == "read-only" else "is full"
        assert reply.startswith("I could not save the task: ") and expected in reply, reply
        assert str(root) in reply
        saved = json.loads((tmp_path / "state" / "lessons" / "unit.json").read_text())
        assert [s["text"] for s in saved["steps"]] == LESSON + ["stop"]  # the autosave keeps it
        assert not [e for e in events if e.kind is EventKind.ERROR]
        if fault == "read-only":
            _remount(root, "rw")
        else:
            filler.unlink()
        assert a.hear("save get coffee").reply == "I saved the task as get coffee."
        assert len(library.load("get coffee").vertices) == 3
        assert not (tmp_path / "state" / "lessons" / "unit.json").exists()
    finally:
        a.close()


@pytest.mark.parametrize("fault", ["read-only", "full"])
def test_an_autosave_the_disk_refuses_keeps_the_lesson_in_memory(tmp_path, tmpfs, fault):
    state = tmpfs("state")
    library = TaskLibrary(tmp_path / "tasks")
    a, events = open_assistant(library, state)
    try:
        a.hear(LESSON[0])
        if fault == "read-only":
            _remount(state, "ro")
        else:
            filler = _fill(state)
        reply = a.hear(LESSON[1]).reply
        expected = "is read-only" if fault == "read-only" else "is full"
        assert reply.startswith("I will turn left") and "could not autosave" in reply, reply
        assert expected in reply
        if fault == "read-only":
            _remount(state, "rw")
        else:
            filler.unlink()
        a.hear(LESSON[2])  # the next write that succeeds holds every step
        saved = json.loads((state / "lessons" / "unit.json").read_text())
        assert [s["text"] for s in saved["steps"]] == LESSON
    finally:
        a.close()
    b, _ = open_assistant(library, state)  # a restart resumes all of it
    try:
        assert b.dialogue.builder.steps == 3
    finally:
        b.close()


# -- the robot goes away -------------------------------------------------------------------------

def test_a_robot_lost_mid_run_ends_it_as_robot_lost_and_says_so(library, tmp_path):
    robot = ScriptedRobot()
    a, events = open_assistant(library, tmp_path / "state", robot=robot)
    try:
        assert a.hear("run far").reply == "Running far."
        t0 = robot.t
        deadline = time.monotonic() + 30
        while robot.t < t0 + 0.2 and time.monotonic() < deadline:
            time.sleep(0.001)
        robot.lose()
        assert a.wait_idle(30) and a.state is State.IDLE
        outcome = [e.data for e in events if e.kind is EventKind.OUTCOME][-1]
        assert outcome["outcome"] == "robot lost", outcome
        assert "went away" in outcome["reason"]
        assert _replies(events)[-1].startswith("I lost the robot during far: robot 'scripted' "
                                               "went away")
        assert a.hear("run far").reply.startswith("I cannot reach the robot")
        assert a.hear("forward 1 meter").state is State.TEACHING  # and the talk goes on
        robot.lost = False  # the robot is back
        a.hear("stop")
        assert a.hear("run far").reply == "Running far."
        a.hear("stop")
        assert a.wait_idle(30)
    finally:
        a.close()


def test_a_lesson_removes_the_temp_file_a_killed_daemon_left(tmp_path):
    from graph.store import TEMP_GRACE_S, temp_name
    from assistant.lesson import Lesson

    folder = tmp_path / "lessons"
    folder.mkdir()
    dead_pid = 2 ** 22 + 7  # above Linux's pid_max: no live process has it
    left = folder / temp_name("teachbot.json", dead_pid, "abc123")
    left.write_bytes(b'{"format": "teachbot-lesson"')
    old = time.time() - TEMP_GRACE_S - 5
    os.utime(left, (old, old))
    live = folder / temp_name("teachbot.json", os.getpid(), "def456")
    live.write_bytes(b"{}")

    Lesson(folder / "teachbot.json")

    assert not left.exists()
    assert live.exists()  # a live writer's temp file is never touched
