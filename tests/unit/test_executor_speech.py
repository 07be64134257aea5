"""The executor's speaker seam (executor/speech.py): its TextToSpeech is voice.tts's (pyttsx3 by
default, the espeak-ng command line on request), renders whole sentences to WAV files and never
fails for want of an audio device; PrintingSpeaker prints and hands on. voice/tts.py itself is
tested in tests/test_voice_tts.py."""

from __future__ import annotations

import json
import wave

import io

import pytest

import voice.tts
from executor.speech import Backend, PrintingSpeaker, SpeechError, TextToSpeech, Spoken
from executor.trace import Outcome, StepRecord, StepStatus, Trace


def test_the_executor_speaks_through_voice_tts_with_pyttsx3_by_default(tmp_path):
    assert TextToSpeech is voice.tts.TextToSpeech and Spoken is voice.tts.Spoken
    assert TextToSpeech(tmp_path, device=False).backend is Backend.PYTTSX3
    assert TextToSpeech(tmp_path, device=False, backend="espeak-ng").backend is Backend.ESPEAK_NG
    with pytest.raises(SpeechError, match="choose one of: pyttsx3, espeak-ng"):
        TextToSpeech(tmp_path, device=False, backend="festival")


@pytest.mark.parametrize("backend", ["pyttsx3", "espeak-ng"])
def test_say_renders_a_wav_and_never_fails_for_want_of_a_speaker(tmp_path, backend):
    warnings = []
    tts = TextToSpeech(tmp_path, device=True, backend=backend, warn=warnings.append)
    first = tts.say("I would like to order a cup of coffee")
    second = tts.say("Go forward for 5 meters.")
    assert first.wav.name == "001-i-would-like-to-order-a-cup-of-coffee.wav"
    assert second.wav.name.startswith("002-")
    with wave.open(str(first.wav)) as wav:
        seconds = wav.getnframes() / wav.getframerate()
    assert 1.5 < seconds < 5.0  # the whole sentence, not a truncated buffer
    # Either the device played it, or exactly one warning says speech went WAV-only.
    assert first.played or (len(warnings) == 1 and "WAV files only" in warnings[0])


def test_say_without_device_and_without_dir_is_silent(tmp_path):
    tts = TextToSpeech(None, device=False)
    spoken = tts.say("hello")
    assert spoken.wav is None and not spoken.played and list(tmp_path.iterdir()) == []


def test_printing_speaker_prints_and_hands_on(tmp_path):
    out = io.StringIO()
    spoken = PrintingSpeaker(TextToSpeech(tmp_path, device=False), stream=out).say("hello")
    assert out.getvalue() == "robot: hello\n" and spoken.wav.exists()
    assert PrintingSpeaker(stream=out).say("hi") == Spoken("hi")


def test_trace_json_round_trips_its_fields(tmp_path):
    trace = Trace(task="t", robot="cobot")
    trace.steps.append(StepRecord(0, 3, "Do", StepStatus.SAID, 1.0, 1.5, {"x": 0, "y": 0, "theta": 0},
                                  None, action={"primitive": "say", "text": "hi"}))
    trace.said.append("hi")
    trace.outcome, trace.reason = Outcome.COMPLETED, "reached the end of the task"
    trace.write(tmp_path / "sub" / "trace.json")
    data = json.loads((tmp_path / "sub" / "trace.json").read_text())
    assert data["format"] == "teachbot-trace" and data["outcome"] == "completed"
    assert data["steps"][0]["result"] == "said" and data["steps"][0]["vertex"] == 3
    assert data["said"] == ["hi"]
