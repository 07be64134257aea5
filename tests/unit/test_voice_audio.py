"""The one audio path: resampling, chunking and the energy VAD on synthetic signals (no model)."""

from __future__ import annotations

import numpy as np
import pytest

from voice.chunks import CHUNK_S, CHUNK_SAMPLES, ChunkStream, Chunker, Resampler, chunk_energy_dbfs
from voice.endpointer import Endpointer, EndReason, VadConfig


def tone(freq_hz, seconds, rate, amplitude=0.3):
    t = np.arange(int(seconds * rate)) / rate
    return (amplitude * np.sin(2 * np.pi * freq_hz * t)).astype(np.float32)


def dominant_hz(x, rate):
    spectrum = np.abs(np.fft.rfft(x * np.hanning(len(x))))
    return np.argmax(spectrum) * rate / len(x)


@pytest.mark.parametrize("rate", [8000, 11025, 22050, 44100, 48000, 16000])
def test_resampler_keeps_pitch_level_and_length(rate):
    x = tone(440.0, 1.0, rate)
    y = np.concatenate([Resampler(rate).process(x), Resampler(rate).flush()])
    assert abs(len(y) - 16000) <= 40
    middle = y[2000:14000]
    assert abs(dominant_hz(middle, 16000) - 440.0) < 2.0
    assert np.sqrt(np.mean(middle ** 2)) == pytest.approx(0.3 / np.sqrt(2), rel=0.02)


def test_resampler_streaming_equals_one_block():
    x = tone(1000.0, 0.5, 44100)
    whole = Resampler(44100).process(x)
    r = Resampler(44100)
    pieces = np.concatenate([r.process(x[i:i + 777]) for i in range(0, len(x), 777)])
    np.testing.assert_allclose(pieces[:len(whole)], whole, atol=1e-6)


def test_resampler_removes_what_16k_cannot_hold():
    # A 10 kHz tone at 48 kHz lies above the 8 kHz Nyquist limit: it must not alias into speech.
    y = Resampler(48000).process(tone(10000.0, 0.5, 48000, amplitude=0.5))
    assert np.sqrt(np.mean(y[500:] ** 2)) < 0.01


def test_chunker_gives_whole_chunks_and_pads_the_last():
    c = Chunker()
    out = c.push(np.arange(1000, dtype=np.int16)) + c.push(np.arange(100, dtype=np.int16))
    assert [len(x) for x in out] == [CHUNK_SAMPLES, CHUNK_SAMPLES]
    last = c.flush()
    assert len(last) == 1 and len(last[0]) == CHUNK_SAMPLES and last[0][1100 - 960:].max() == 0


def test_chunk_stream_mixes_channels_to_mono():
    stereo = np.stack([tone(300.0, 0.3, 48000), -tone(300.0, 0.3, 48000)], axis=1)  # cancels
    chunks = ChunkStream(48000).push(stereo)
    assert chunks and max(np.abs(c).max() for c in chunks) <= 1


def chunks_of(signal_16k):
    pcm = np.clip(np.rint(signal_16k * 32768), -32768, 32767).astype(np.int16)
    return [pcm[i:i + CHUNK_SAMPLES] for i in range(0, len(pcm) - CHUNK_SAMPLES + 1, CHUNK_SAMPLES)]


def run(endpointer, chunks):
    fed, started_at = [], None
    for i, chunk in enumerate(chunks):
        step = endpointer.push(chunk)
        if step.started:
            started_at = i
            fed = []
        fed.extend(step.feed)
        if step.ended:
            return step.ended, fed, started_at
    return endpointer.finish(), fed, started_at


def speechlike(seconds_before=0.6, speech=1.2, after=1.5, noise_dbfs=-50.0, seed=1):
    rng = np.random.default_rng(seed)
    total = seconds_before + speech + after
    x = rng.normal(0, 10 ** (noise_dbfs / 20), int(total * 16000)).astype(np.float32)
    start = int(seconds_before * 16000)
    x[start:start + int(speech * 16000)] += tone(220.0, speech, 16000, 0.2)
    return x


def test_vad_finds_speech_keeps_pre_roll_and_ends_after_the_hangover():
    config = VadConfig()
    u, fed, _ = run(Endpointer(config), chunks_of(speechlike()))
    assert u.reason == EndReason.SILENCE
    assert u.start_s == pytest.approx(0.6, abs=2 * CHUNK_S)
    assert u.speech_end_s == pytest.approx(1.8, abs=2 * CHUNK_S)
    assert u.end_s - u.speech_end_s == pytest.approx(config.hangover_ms / 1000, abs=CHUNK_S)
    # the recogniser got the pre-roll, the speech and the hangover, nothing else
    assert len(fed) * CHUNK_S == pytest.approx(config.pre_roll_ms / 1000 + 1.2 + 0.3, abs=3 * CHUNK_S)
    assert len(u.samples) == len(fed) * CHUNK_SAMPLES
    assert u.noise_floor_dbfs == pytest.approx(-50.0, abs=3.0)


def test_vad_hangover_is_configurable():
    u, _, _ = run(Endpointer(VadConfig(hangover_ms=600)), chunks_of(speechlike()))
    assert u.end_s - u.speech_end_s == pytest.approx(0.6, abs=CHUNK_S)


def test_steady_noise_raises_the_floor_and_never_starts_speech():
    rng = np.random.default_rng(2)
    loud = rng.normal(0, 0.1, 16000 * 20).astype(np.float32)  # -20 dBFS hiss for 20 s
    u, fed, _ = run(Endpointer(), chunks_of(loud))
    assert not u.heard_speech and u.reason == EndReason.END_OF_STREAM and fed == []


def test_digital_silence_is_no_speech_and_timeout_ends_the_wait():
    u, _, _ = run(Endpointer(VadConfig(no_speech_timeout_s=1.0)), chunks_of(np.zeros(16000 * 3)))
    assert u.reason == EndReason.NO_SPEECH and not u.heard_speech
    assert u.end_s == pytest.approx(1.0, abs=CHUNK_S)


def test_a_click_is_not_speech():
    x = speechlike(speech=0.0)
    x[16000:16000 + 800] += 0.5  # a 50 ms knock
    u, _, _ = run(Endpointer(), chunks_of(x))
    assert not u.heard_speech


def test_max_length_ends_endless_speech():
    u, _, _ = run(Endpointer(VadConfig(max_utterance_s=2.0)),
                  chunks_of(speechlike(speech=5.0, after=0.5)))
    assert u.reason == EndReason.MAX_LENGTH
    assert u.end_s - u.start_s == pytest.approx(2.0, abs=CHUNK_S)


def test_fixed_noise_floor_from_calibration():
    # with a calibrated floor of -30 dBFS, a -45 dBFS tone is below the start threshold
    quiet = speechlike(noise_dbfs=-70.0)
    quiet *= 10 ** (-25 / 20)
    u_fixed, _, _ = run(Endpointer(VadConfig(noise_floor_dbfs=-30.0)), chunks_of(quiet))
    u_adapt, _, _ = run(Endpointer(VadConfig()), chunks_of(quiet))
    assert not u_fixed.heard_speech and u_adapt.heard_speech


def test_invalid_thresholds_are_refused():
    with pytest.raises(ValueError):
        VadConfig(start_margin_db=3.0, stop_margin_db=6.0)
    with pytest.raises(ValueError):
        VadConfig(max_utterance_s=0)


def test_energy_of_silence_and_full_scale():
    assert chunk_energy_dbfs(np.zeros(480, np.int16)) == -120.0
    square = np.where(np.arange(480) % 2, 32767, -32767).astype(np.int16)
    assert chunk_energy_dbfs(square) == pytest.approx(0.0, abs=0.01)
