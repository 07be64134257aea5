"""A cut command continued, through the running daemon over zenoh: typed by the test's client,
by `teachbot remote`, and spoken (the fragments fixture family); the amended lesson survives a
restart.

The continuation window is the daemon's own (AMEND_WINDOW_S); the fragment is sent right after
its step, so it falls well inside it.
"""

from __future__ import annotations

import math

import pytest
from daemon_fixtures import connected, daemons  # noqa: F401  (fixtures)
from voice_fixtures import family_entries

from nlu.dialogue import AMEND_WINDOW_S
from paths import AUDIO_FIXTURES

CUT = "move forward until you are 0.1 meters from landmark 1"
AMENDED = ("I will go forward until I am 0.1 meters from Landmark 1, at most 5 meters. What "
           "should I do next?")


def test_a_typed_fragment_amends_the_step_and_undo_removes_it(daemons):
    assert AMEND_WINDOW_S >= 2.0
    daemon = daemons()
    with connected(daemon) as (client, events):
        first = client.instruct(CUT)
        assert "at most 10 meters" in first.reply
        reply = client.instruct("max five meters")
        assert reply.reply == AMENDED and reply.choices == []
        assert reply.command["kind"] == "action"
        vertices = client.graph()["graph"]["vertices"]
        assert len(vertices) == 1 and vertices[0]["action"]["dx"] == 5.0
        assert vertices[0]["until"]["landmark"] == 1
        events.wait_for("reply", lambda e: e.data["text"] == AMENDED)  # spoken too
        # a fragment with nothing to amend: the reply says so, and nothing changes
        client.instruct("undo")
        lonely = client.instruct("max five meters")
        assert lonely.reply.startswith("I heard only the end of a step, at most 5 meters, and "
                                       "there is no step before it to add it to.")
        assert client.graph()["graph"]["vertices"] == []


def test_teachbot_remote_continues_a_cut_turn_and_the_lesson_survives_a_restart(daemons):
    daemon = daemons()
    assert daemon.remote("turn to your right").returncode == 0
    amended = daemon.remote("sixty degrees")
    assert amended.returncode == 0, amended.stderr
    assert amended.stdout.strip() == "I will turn right for 60 degrees. What should I do next?"
    with connected(daemon) as (client, _):
        before = client.graph()["graph"]
    assert before["vertices"][0]["action"]["dtheta"] == pytest.approx(-math.radians(60))
    daemon.kill()
    daemon.start()  # same autosave: the amended step replays as it was taught
    daemon.wait_log("I resumed the lesson you were teaching me, with 1 step kept.")
    with connected(daemon) as (client, _):
        assert client.graph()["graph"] == before


def test_a_spoken_fragment_amends_a_typed_step(daemons):
    entry = next(e for e in family_entries("fragments") if e["transcript"] == "max five meters")
    daemon = daemons()
    with connected(daemon) as (client, _):
        audio = (AUDIO_FIXTURES / entry["file"]).read_bytes()
        client.audio(audio)  # the recogniser's first utterance: loaded before the timed pair
        client.instruct("undo")
        client.instruct(CUT)
        reply = client.audio(audio)
        assert reply.transcript == "max five meters"
        assert reply.reply == AMENDED
        vertices = client.graph()["graph"]["vertices"]
        assert len(vertices) == 1 and vertices[0]["action"]["dx"] == 5.0
