"""Babble judged after the words (`Endpointer.late_babble`): when too little noise was heard before
the utterance to be sure it is steady and the utterance never paused, the noise at its end is
judged by the same rule, and a second pass with that babble's threshold ends the utterance after
the command; on synthetic signals and on the babble fixtures' audio (no model)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_voice_babble import FIXTURES, RATE, chunks_of, command_over, noise

from voice.chunks import CHUNK_S
from voice.endpointer import Endpointer, EndReason, VadConfig
from voice.replay import file_chunks


def babble(seconds, rms_dbfs=-35, seed=5, dip_s=0.09):
    """Speech-like noise whose first `dip_s` are 10 dB quieter (the talkers between two words):
    the VAD's floor is set there and the babble after it keeps the VAD open, as in the
    fixtures."""
    x = noise(seconds, rms_dbfs, speech_like=True, seed=seed)
    x[:int(dip_s * RATE)] *= 10 ** (-10 / 20)
    return x


def endpoint(chunks, config=None, babble_level=None, finished=None):
    e = Endpointer(config or VadConfig(), babble_level=babble_level, finished=finished)
    for chunk in chunks:
        if e.push(chunk).ended is not None:
            break
    if e.result is None:
        e.finish()
    return e


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_babble_after_a_short_lead_in_is_found_at_the_end(seed):
    chunks, speech_end_s = command_over(lambda s: babble(s, seed=seed), lead_s=0.5)
    first = endpoint(chunks)
    assert not first.result.speech_like_noise  # the VAD started on the babble: nothing to judge
    assert first.result.reason == EndReason.END_OF_STREAM
    late = first.late_babble()
    assert late is not None
    level, tail = late
    assert len(tail) == VadConfig().babble_tail_chunks
    u = endpoint(chunks, babble_level=level).result
    assert u.speech_like_noise and u.reason == EndReason.SILENCE
    # after the command, before the stream ends (a babble chunk above the threshold may hold it)
    assert speech_end_s - 0.1 <= u.speech_end_s <= speech_end_s + 0.5


def test_steady_noise_after_a_short_lead_in_is_not_babble():
    chunks, _ = command_over(lambda s: noise(s, -35, speech_like=False), lead_s=0.09)
    assert endpoint(chunks).late_babble() is None


def _steady_then_babble(seconds):
    """Steady noise, then from 1.5 s babble 6 dB louder (it keeps the VAD open)."""
    x = noise(seconds, -41, speech_like=False)
    later = noise(seconds, -35, speech_like=True, seed=9)
    x[int(1.5 * RATE):] = later[int(1.5 * RATE):]
    return x


def test_a_long_lead_in_is_trusted_and_not_judged_again():
    """Steady noise long enough before the words is a sure verdict: babble that begins during
    the utterance is not looked for; after a short lead-in the same noise is."""
    chunks, _ = command_over(_steady_then_babble, lead_s=0.6)
    first = endpoint(chunks)
    assert not first.result.speech_like_noise
    assert first.result.reason == EndReason.END_OF_STREAM
    assert first.late_babble() is None
    short, _ = command_over(_steady_then_babble, lead_s=0.09)
    assert endpoint(short).late_babble() is not None


def test_an_utterance_that_ended_at_a_pause_is_not_judged_again():
    quiet = lambda s: noise(s, -75, speech_like=False)  # noqa: E731
    chunks, _ = command_over(quiet, lead_s=0.09, tail_s=1.0)
    first = endpoint(chunks)
    assert first.result.reason == EndReason.SILENCE
    assert first.late_babble() is None


def test_words_at_the_end_of_the_stream_are_not_taken_for_babble():
    """A recording cut during the words: its end is as loud as the speech, not babble below it."""
    rng = np.random.default_rng(3)
    t = np.arange(int(0.12 * RATE)) / RATE
    syllables = [noise(0.09, -75, speech_like=False)]
    for _ in range(20):
        amplitude = 10 ** (rng.uniform(-20, -9) / 20)
        syllables += [amplitude * np.sin(2 * np.pi * rng.uniform(300, 2000) * t),
                      amplitude * 0.3 * np.sin(2 * np.pi * rng.uniform(300, 2000) * t[:480])]
    first = endpoint(chunks_of(np.concatenate(syllables)))
    assert first.result.reason == EndReason.END_OF_STREAM
    assert first.late_babble() is None


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_babble_after_a_finished_command_ends_the_utterance_while_it_goes_on(seed):
    """On a microphone the babble would keep the VAD open to `max_utterance_s`: once the words
    heard are a whole command nothing can continue and the last chunks look like babble, the
    utterance ends there, and the late judgement follows."""
    chunks, speech_end_s = command_over(lambda s: babble(s, seed=seed), lead_s=0.5, tail_s=12.0)
    first = endpoint(chunks, finished=lambda: True)
    assert first.result.reason == EndReason.BABBLE
    assert first.result.end_s <= speech_end_s + 2 * VadConfig().babble_tail_chunks * CHUNK_S
    assert first.late_babble() is not None


def test_babble_after_words_that_can_go_on_is_waited_out():
    chunks, _ = command_over(lambda s: babble(s, seed=1), lead_s=0.5, tail_s=4.0)
    asked = []
    first = endpoint(chunks, finished=lambda: asked.append(1) or False)
    assert first.result.reason == EndReason.END_OF_STREAM and asked
    assert first.late_babble() is not None  # judged at the end, as without a recogniser


def test_a_trusted_lead_in_is_never_judged_during_the_utterance():
    chunks, _ = command_over(_steady_then_babble, lead_s=0.6, tail_s=4.0)
    asked = []
    first = endpoint(chunks, finished=lambda: asked.append(1) or True)
    assert first.result.reason == EndReason.END_OF_STREAM and not asked


def test_on_the_fixtures_late_babble_is_found_only_in_babble():
    found, during = {}, {}
    for e in json.loads((FIXTURES / "manifest.json").read_text())["files"]:
        condition = e.get("condition") or e.get("snr_db")
        if endpoint(file_chunks(FIXTURES / e["file"])).late_babble() is not None:
            found.setdefault(condition, []).append(e["file"])
        # as if every command heard were finished: babble during the utterance, only in babble
        if endpoint(file_chunks(FIXTURES / e["file"]),
                    finished=lambda: True).result.reason == EndReason.BABBLE:
            during.setdefault(condition, []).append(e["file"])
    assert found and during, "no fixture needs the late judgement"
    assert set(found) <= {"babble 10 dB", "babble 5 dB"}, found
    assert set(during) <= {"babble 10 dB", "babble 5 dB"}, during
