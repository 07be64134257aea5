"""Endpointing by what has been heard and levelling, with the model, on the fixture families: a
command with a pause inside comes out whole (through `teachbot hear`, through the daemon's audio
key, and through the decoders, which must not cut it themselves), a finished command is not held,
quiet and near-clipping commands are heard whole, and a command in babble found only after its
words comes out whole."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from daemon_fixtures import connected, daemons  # noqa: F401  (fixtures)
from voice_fixtures import FIXTURES, REPO, command_key, entries, family_entries, hear_all

TEACHBOT = [sys.executable, "-m", "cli"]

# the pauses a continuation must bridge: the longest spliced pause, after words that can go on
LONG_PAUSES = ("pause_turn_degrees", "pause_forward_distance", "pause_if_landmark", "pause_say",
               "pause_max_distance")


def paused(uid: str, condition: str = "sox 1.0 s") -> dict:
    return next(e for e in family_entries("pauses", condition) if e["id"] == uid)


def hear_cli(*paths) -> list[dict]:
    result = subprocess.run([*TEACHBOT, "hear", *map(str, paths)], cwd=REPO, capture_output=True,
                            text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    return [json.loads(line) for line in result.stdout.splitlines()]


def test_a_paused_command_comes_out_whole_through_teachbot_hear():
    picks = [paused(uid) for uid in LONG_PAUSES]
    stop = next(e for e in entries() if e["transcript"] == "stop")
    lines = hear_cli(*(FIXTURES / e["file"] for e in picks), FIXTURES / stop["file"])
    for e, line in zip(picks, lines):
        assert command_key(line["command"]) == command_key(e["expected"]), (e["file"], line["transcript"])
        # the utterance went on past the pause: it ended after the second part began
        assert line["audio"]["end_s"] > e["pause_s"][1], e["file"]
        assert isinstance(line["audio"]["held"], bool)
    # a finished command ("stop") is not held: it ends within the short hangover
    last = lines[-1]
    assert command_key(last["command"]) == command_key(stop["expected"])
    assert last["audio"]["held"] is False and last["audio"]["end_reason"] == "silence"


def test_every_pause_fixture_is_heard_as_its_whole_command():
    family = family_entries("pauses")
    heard = hear_all([e["file"] for e in family])
    wrong = [(e["file"], heard[e["file"]].transcript) for e in family
             if command_key(heard[e["file"]].command.to_dict()) != command_key(e["expected"])]
    cut = [e["file"] for e in family if heard[e["file"]].utterance.end_s <= e["pause_s"][1]]
    assert cut == [] and wrong == []


def test_a_command_that_can_go_on_waits_at_the_end_and_says_so():
    # "say ..." can always go on: after its last word the end is held for the long bound
    from voice.endpointer import VadConfig
    from voice_fixtures import transcriber

    say = next(e for e in entries() if e["id"] == "fig5_06")  # say I would like to order ...
    samples = _samples(FIXTURES / say["file"])
    silence = np.zeros(16000 * 3, np.int16)  # room enough for the long bound
    heard = transcriber().hear_chunks(_chunks(np.concatenate([samples, silence])), vad=VadConfig())
    u = heard.utterance
    assert u.held and u.reason == "silence"
    assert command_key(heard.command.to_dict()) == command_key(say["expected"])
    # and a finished command is not held ("forward five meters")
    forward = next(e for e in entries() if e["id"] == "fig5_03")
    heard = transcriber().hear_chunks(_chunks(np.concatenate([_samples(FIXTURES / forward["file"]),
                                                              silence])))
    assert not heard.utterance.held and heard.utterance.reason == "silence"
    assert command_key(heard.command.to_dict()) == command_key(forward["expected"])


def test_the_decoders_do_not_cut_an_utterance_at_a_long_pause():
    """Vosk's own endpointing is off: a pause of 1 s inside a command gives one segment, and the
    grammar decoder does not start again from the grammar's start after it."""
    from voice.recogniser import CommandRecogniser

    e = paused("pause_turn_degrees")
    samples = _samples(FIXTURES / e["file"])
    with CommandRecogniser() as recogniser:
        recogniser.reset()
        for chunk in _chunks(samples):
            recogniser.accept(chunk)
        recogniser.sync()
        assert all(d.segments == [] for d in recogniser._decoders().values())
        assert recogniser.heard_so_far() == "turn to your right sixty degrees"
        readings, _ = recogniser.finish()
    assert all(r[0].text == "turn to your right sixty degrees" for r in readings)


@pytest.mark.parametrize("condition", ["-30 dBFS", "-40 dBFS", "near clipping"])
def test_quiet_and_loud_commands_are_heard_whole(condition):
    family = family_entries("far", condition)
    heard = hear_all([e["file"] for e in family])
    wrong = [(e["file"], heard[e["file"]].transcript) for e in family
             if command_key(heard[e["file"]].command.to_dict()) != command_key(e["expected"])]
    assert len(wrong) <= len(family) // 10, wrong  # at least 90% whole commands right
    # the quietest: the VAD found the speech (over the room tone's floor, not a fixed level)
    assert all(heard[e["file"]].utterance.heard_speech for e in family
               if e["expected"]["understood"])


def test_a_quiet_command_is_heard_whole_through_teachbot_hear():
    quiet = next(e for e in family_entries("far", "-40 dBFS") if e["id"] == "fig5_03")
    line, = hear_cli(FIXTURES / quiet["file"])
    assert command_key(line["command"]) == command_key(quiet["expected"])
    assert line["audio"]["noise_floor_dbfs"] < -60  # the room tone, not a fixed floor


def test_a_paused_command_sent_to_the_daemons_audio_key_is_taught_whole(daemons):
    e = paused("pause_turn_degrees")
    daemon = daemons()
    with connected(daemon) as (client, _events):
        reply = client.audio((FIXTURES / e["file"]).read_bytes(), timeout_s=120)
        assert command_key(reply.command) == command_key(e["expected"]), reply
        vertices = client.graph()["graph"]["vertices"]
        assert len(vertices) == 1
        assert vertices[0]["action"] == e["expected"]["vertex"]["action"]


def test_babble_that_started_the_utterance_is_judged_after_it():
    """In the babble fixtures at 10 dB whose VAD started on the babble itself (too little before
    it to judge), the babble is found after the words and the command comes out whole."""
    from voice.endpointer import Endpointer
    from voice.replay import file_chunks

    def late(path):
        e = Endpointer()
        for chunk in file_chunks(FIXTURES / path):
            if e.push(chunk).ended is not None:
                break
        if e.result is None:
            e.finish()
        return e.late_babble() is not None

    family = [e for e in family_entries("noise", "babble 10 dB") if late(e["file"])]
    assert family
    heard = hear_all([e["file"] for e in family])
    assert all(heard[e["file"]].utterance.speech_like_noise for e in family)
    wrong = [(e["file"], heard[e["file"]].transcript) for e in family
             if command_key(heard[e["file"]].command.to_dict()) != command_key(e["expected"])]
    assert wrong == []


def test_babble_after_a_finished_command_does_not_hold_a_microphone_open():
    """A microphone in babble: the command, then babble that goes on (the file's last second
    again and again, 12 s of it). The utterance ends soon after the words, not at the 15 s
    bound, and the command comes out whole."""
    from voice_fixtures import transcriber

    e = next(x for x in family_entries("noise", "babble 10 dB") if x["id"] == "fig5_05")
    samples = _samples(FIXTURES / e["file"])
    stream = np.concatenate([samples] + [samples[-16000:]] * 12)
    heard = transcriber().hear_chunks(_chunks(stream), source=e["file"])
    assert command_key(heard.command.to_dict()) == command_key(e["expected"]), heard.transcript
    assert heard.utterance.speech_like_noise
    assert heard.utterance.end_s < len(samples) / 16000 + 1.0


def _samples(path) -> np.ndarray:
    import soundfile

    data, rate = soundfile.read(str(path), dtype="int16")
    assert rate == 16000
    return data


def _chunks(samples: np.ndarray):
    for i in range(0, len(samples) - 480 + 1, 480):
        yield samples[i:i + 480]
