"""Speech-like noise (babble): the VAD's judgement of the noise before the utterance, the stop
threshold that follows it, and the spectral subtraction used only then; on synthetic signals and
on the babble fixtures' audio (no model)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from paths import REPO
from voice.babble import BabbleConfig, BabbleSuppressor
from voice.chunks import CHUNK_SAMPLES, chunk_energy_dbfs
from voice.endpointer import Endpointer, EndReason, VadConfig
from voice.replay import file_chunks
from voice.transcriber import FrontEnd

RATE = 16000
FIXTURES = REPO / "audio_fixtures"


def chunks_of(x):
    pcm = np.clip(np.rint(x * 32768), -32768, 32767).astype(np.int16)
    return [pcm[i:i + CHUNK_SAMPLES] for i in range(0, len(pcm) - CHUNK_SAMPLES + 1, CHUNK_SAMPLES)]


def noise(seconds, rms_dbfs, speech_like, seed=5):
    """White noise at `rms_dbfs`; speech-like: its level jumps from chunk to chunk by several dB,
    as talkers' syllables do (steady otherwise)."""
    rng = np.random.default_rng(seed)
    n = int(seconds * RATE)
    x = rng.normal(0, 10 ** (rms_dbfs / 20), n)
    if speech_like:
        gains_db = rng.normal(0, 2.5, n // CHUNK_SAMPLES + 1)
        x *= np.repeat(10 ** (gains_db / 20), CHUNK_SAMPLES)[:n]
    return x


def command_over(background, lead_s=0.5, speech_s=1.2, tail_s=1.5):
    """A 1 kHz tone at -15 dBFS RMS ("the command") between stretches of `background`."""
    total = lead_s + speech_s + tail_s
    x = background(total)
    t = np.arange(int(speech_s * RATE)) / RATE
    start = int(lead_s * RATE)
    x[start:start + len(t)] += 0.25 * np.sin(2 * np.pi * 1000 * t)
    return chunks_of(x), lead_s + speech_s


def endpoint(chunks, config=None):
    e = Endpointer(config or VadConfig())
    for chunk in chunks:
        step = e.push(chunk)
        if step.ended is not None:
            return step.ended
    return e.finish()


def test_speech_like_noise_is_found_and_the_utterance_ends_after_the_command():
    chunks, speech_end_s = command_over(lambda s: noise(s, -35, speech_like=True))
    u = endpoint(chunks)
    assert u.speech_like_noise
    assert u.reason == EndReason.SILENCE
    assert speech_end_s - 0.1 <= u.speech_end_s <= speech_end_s + 0.1


def test_without_the_rule_the_same_babble_keeps_the_utterance_open():
    chunks, _ = command_over(lambda s: noise(s, -35, speech_like=True))
    u = endpoint(chunks, VadConfig(babble_spread_db=1000.0))
    assert not u.speech_like_noise
    assert u.reason == EndReason.END_OF_STREAM


def test_steady_noise_is_not_speech_like_and_is_endpointed_as_before():
    chunks, speech_end_s = command_over(lambda s: noise(s, -35, speech_like=False))
    u = endpoint(chunks)
    before = endpoint(chunks, VadConfig(babble_spread_db=1000.0))
    assert not u.speech_like_noise
    assert (u.reason, u.speech_end_s, u.end_s) == (before.reason, before.speech_end_s, before.end_s)


def test_a_recording_that_begins_with_the_first_word_is_not_taken_for_babble():
    """Push-to-talk can start at the first word: the speech before the VAD's start falls silent
    between its syllables, as babble never does, and the utterance is endpointed as before."""
    rng = np.random.default_rng(7)
    t = np.arange(int(0.15 * RATE)) / RATE
    syllables = []
    for _ in range(12):
        amplitude = 10 ** (rng.uniform(-30, -9) / 20)
        syllables += [amplitude * np.sin(2 * np.pi * rng.uniform(300, 2000) * t),
                      np.zeros(int(rng.uniform(0.03, 0.12) * RATE))]
    chunks = chunks_of(np.concatenate(syllables + [np.zeros(RATE)]))
    u = endpoint(chunks)
    before = endpoint(chunks, VadConfig(babble_spread_db=1000.0))
    assert not u.speech_like_noise
    assert (u.start_s, u.speech_end_s, u.end_s) == (before.start_s, before.speech_end_s, before.end_s)


def test_a_quiet_room_is_not_speech_like():
    chunks, _ = command_over(lambda s: noise(s, -75, speech_like=False))
    assert not endpoint(chunks).speech_like_noise


def _fixtures(condition):
    files = json.loads((FIXTURES / "manifest.json").read_text())["files"]
    return [e["file"] for e in files if e.get("condition") == condition]


@pytest.mark.parametrize("condition", ["white 10 dB", "pink 10 dB", "brown 10 dB", "fan 10 dB"])
def test_no_steady_noise_fixture_is_taken_for_babble(condition):
    files = _fixtures(condition) or [e for e in json.loads(
        (FIXTURES / "manifest.json").read_text())["files"] if e.get("snr_db") == 10
        and e["family"] == "base"]
    files = [f if isinstance(f, str) else f["file"] for f in files]
    assert files
    assert not any(endpoint(file_chunks(FIXTURES / f)).speech_like_noise for f in files)


def test_most_babble_fixtures_are_found_and_end_before_the_file_does():
    files = _fixtures("babble 10 dB")
    heard = [endpoint(file_chunks(FIXTURES / f)) for f in files]
    assert sum(u.speech_like_noise for u in heard) >= 0.85 * len(files)
    assert sum(u.reason == EndReason.SILENCE for u in heard) >= 0.85 * len(files)


def test_the_suppressor_lowers_the_noise_it_measured_and_keeps_a_louder_sound():
    measured = chunks_of(noise(0.3, -35, speech_like=False, seed=1))
    later = chunks_of(noise(1.0, -35, speech_like=False, seed=2))
    s = BabbleSuppressor(measured)
    out = [y for c in later for y in s.push(c)] + s.flush()
    assert sum(len(y) for y in out) == sum(len(c) for c in later)
    drop = chunk_energy_dbfs(np.concatenate(later)) - chunk_energy_dbfs(np.concatenate(out))
    assert drop >= 3.0
    t = np.arange(RATE) / RATE
    tone = 0.25 * np.sin(2 * np.pi * 1000 * t)
    loud = chunks_of(noise(1.0, -35, speech_like=False, seed=3) + tone)
    s = BabbleSuppressor(measured)
    out = [y for c in loud for y in s.push(c)] + s.flush()
    kept = chunk_energy_dbfs(np.concatenate(loud)) - chunk_energy_dbfs(np.concatenate(out))
    assert abs(kept) <= 1.0


def test_the_floor_bounds_the_attenuation():
    measured = chunks_of(noise(0.3, -35, speech_like=False, seed=1))
    later = chunks_of(noise(1.0, -35, speech_like=False, seed=2))
    s = BabbleSuppressor(measured, BabbleConfig(over=4.0, floor=0.1))
    out = [y for c in later for y in s.push(c)] + s.flush()
    drop = chunk_energy_dbfs(np.concatenate(later)) - chunk_energy_dbfs(np.concatenate(out))
    assert drop <= 10.0 + 1.0


def test_the_front_end_passes_audio_unchanged_without_babble():
    chunks = chunks_of(noise(0.6, -35, speech_like=False))
    front = FrontEnd(None, None, 300, -60.0)
    out = [y for c in chunks for y in front.push(c)] + front.flush()
    assert all(np.array_equal(a, b) for a, b in zip(chunks, out)) and len(out) == len(chunks)
