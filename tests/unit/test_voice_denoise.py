"""Steady-noise suppression (voice/denoise.py) and when the front end uses it, on synthetic
signals (no model)."""

from __future__ import annotations

import numpy as np
import pytest

from voice.chunks import CHUNK_SAMPLES, chunk_energy_dbfs
from voice.denoise import DenoiseConfig, NoiseSuppressor
from voice.babble import BabbleSuppressor
from voice.transcriber import FrontEnd

RATE = 16000


def chunks_of(x):
    pcm = np.clip(np.rint(x * 32768), -32768, 32767).astype(np.int16)
    return [pcm[i:i + CHUNK_SAMPLES] for i in range(0, len(pcm) - CHUNK_SAMPLES + 1, CHUNK_SAMPLES)]


def white(seconds, rms_dbfs, seed):
    return np.random.default_rng(seed).normal(0, 10 ** (rms_dbfs / 20), int(seconds * RATE))


def tone(seconds, amplitude=0.25, hz=1000.0):
    return amplitude * np.sin(2 * np.pi * hz * np.arange(int(seconds * RATE)) / RATE)


def run(processor, chunks):
    return np.concatenate([y for c in chunks for y in processor.push(c)] + processor.flush())


def test_noise_alone_is_lowered_by_about_the_gain_floor():
    measured = chunks_of(white(0.5, -35, seed=1))
    later = chunks_of(white(1.0, -35, seed=2))
    out = run(NoiseSuppressor(measured), later)
    assert len(out) == sum(len(c) for c in later)
    drop = chunk_energy_dbfs(np.concatenate(later)) - chunk_energy_dbfs(out)
    assert 4.0 <= drop <= 6.0 + 0.5  # the -6 dB floor bounds it


def test_a_deeper_floor_lowers_the_noise_further():
    measured = chunks_of(white(0.5, -35, seed=1))
    later = chunks_of(white(1.0, -35, seed=2))
    out = run(NoiseSuppressor(measured, DenoiseConfig(gain_floor=0.1)), later)
    assert chunk_energy_dbfs(np.concatenate(later)) - chunk_energy_dbfs(out) >= 10.0


def test_a_louder_sound_passes_nearly_unchanged():
    measured = chunks_of(white(0.5, -35, seed=1))
    loud = white(1.0, -35, seed=3) + tone(1.0)
    out = run(NoiseSuppressor(measured), chunks_of(loud))
    t = np.arange(len(out)) / RATE
    # the tone's own amplitude, by correlation: kept within 1 dB
    kept = 2 * np.abs(np.mean(out / 32768 * np.exp(-2j * np.pi * 1000 * t)))
    assert abs(20 * np.log10(kept / 0.25)) <= 1.0


def test_without_a_measurement_the_audio_passes_unchanged():
    chunks = chunks_of(white(0.6, -35, seed=4))
    out = run(NoiseSuppressor([]), chunks)
    assert np.abs(out.astype(int) - np.concatenate(chunks)).max() <= 1


def test_the_front_end_suppresses_steady_noise_only_above_a_quiet_rooms_floor():
    noise = chunks_of(white(0.5, -35, seed=1))
    config = DenoiseConfig()
    loud_room = FrontEnd(None, None, 300, -38.0, steady=noise, denoise=config)
    quiet_room = FrontEnd(None, None, 300, config.min_floor_dbfs - 10, steady=noise, denoise=config)
    off = FrontEnd(None, None, 300, -38.0, steady=noise, denoise=None)
    assert isinstance(loud_room.suppressor, NoiseSuppressor)
    assert quiet_room.suppressor is None and off.suppressor is None


def test_babble_keeps_its_own_subtraction():
    noise = chunks_of(white(0.5, -35, seed=1))
    front = FrontEnd(None, None, 300, -38.0, babble=noise, steady=noise, denoise=DenoiseConfig())
    assert isinstance(front.suppressor, BabbleSuppressor)


@pytest.mark.parametrize("settings", [{"gain_floor": 0.0}, {"gain_floor": 1.5},
                                      {"smoothing": 1.0}, {"noise_chunks": 0},
                                      {"spectrum_bins": 0}])
def test_bad_settings_are_refused(settings):
    with pytest.raises(ValueError):
        DenoiseConfig(**settings)
