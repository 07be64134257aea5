"""The audio header is a boundary (voice/replay.py, voice/chunks.py): every file or byte string
that claims a sample rate, channel count or length outside the documented ranges is refused with
an AudioError naming the limit, before anything is allocated or resampled; everything else is
read. Hostile headers are built byte by byte (RIFF/WAVE) and with soundfile, and hypothesis
searches them: never another exception, never a resampler at a rate outside the range, and a
subprocess with a bounded address space shows that no header makes replay allocate gigabytes."""

from __future__ import annotations

import struct
import subprocess
import sys

import numpy as np
import pytest
import soundfile
from hypothesis import HealthCheck, assume, given, settings, strategies as st

import voice.chunks
from voice.chunks import MAX_INPUT_CHANNELS, MAX_INPUT_RATE_HZ, MIN_INPUT_RATE_HZ
from api.errors import AudioError, VoiceError
from voice.replay import MAX_AUDIO_BYTES, MAX_AUDIO_S, file_chunks
from voice_fixtures import REPO

PCM, FLOAT, EXTENSIBLE = 1, 3, 0xFFFE


def wav_bytes(rate_hz: int, channels: int, bits: int = 16, data: bytes = b"",
              data_size: int | None = None, tag: int = PCM) -> bytes:
    """A RIFF/WAVE file whose header says whatever it is given (sizes and rates included),
    followed by `data`; `data_size` is what the data chunk claims (default: its true length)."""
    block = max(1, channels * bits // 8) & 0xFFFF
    fmt = struct.pack("<HHIIHH", tag, channels & 0xFFFF, rate_hz & 0xFFFFFFFF,
                      (rate_hz * block) & 0xFFFFFFFF, block, bits & 0xFFFF)
    if tag == EXTENSIBLE:
        subformat = struct.pack("<H", PCM) + b"\x00\x00\x00\x00\x10\x00\x80\x00\x00\xaa\x00\x38\x9b\x71"
        fmt += struct.pack("<HHI", 22, bits & 0xFFFF, 0) + subformat
    size = len(data) if data_size is None else data_size
    body = (b"WAVE" + b"fmt " + struct.pack("<I", len(fmt)) + fmt
            + b"data" + struct.pack("<I", size & 0xFFFFFFFF) + data)
    return b"RIFF" + struct.pack("<I", len(body) & 0xFFFFFFFF) + body


def read_all(source, name="<test>") -> int:
    """Chunks read from a file or bytes (their count); AudioError for refused input."""
    return sum(1 for _ in file_chunks(source, name=name))


@pytest.mark.parametrize("rate_hz", [1, 7_999, 192_001, 2**31 - 1])
def test_a_rate_outside_the_range_is_refused_with_the_limit(rate_hz, tmp_path):
    path = tmp_path / f"{rate_hz}hz.wav"
    path.write_bytes(wav_bytes(rate_hz, 1, data=bytes(20_000)))
    with pytest.raises(AudioError, match=f"{rate_hz} Hz.*{MIN_INPUT_RATE_HZ}.*{MAX_INPUT_RATE_HZ}") as error:
        read_all(path, name=str(path))
    assert str(path) in str(error.value)


def test_too_many_channels_are_refused_with_the_limit():
    with pytest.raises(AudioError, match=f"{MAX_INPUT_CHANNELS + 1} channels.*at most {MAX_INPUT_CHANNELS}"):
        read_all(wav_bytes(16_000, MAX_INPUT_CHANNELS + 1, data=bytes(9 * 2 * 1000)))


def test_the_range_s_ends_are_read():
    for rate_hz in (MIN_INPUT_RATE_HZ, MAX_INPUT_RATE_HZ):
        assert read_all(wav_bytes(rate_hz, MAX_INPUT_CHANNELS, data=bytes(2 * MAX_INPUT_CHANNELS * rate_hz))) > 0


def test_a_header_promising_more_than_the_longest_recording_is_refused(tmp_path):
    # Silence compresses to almost nothing: 16 minutes of FLAC are a few hundred kB, well within
    # the byte limit, and would otherwise be resampled in full.
    path = tmp_path / "long.flac"
    soundfile.write(path, np.zeros(16 * 60 * 8_000, np.int16), 8_000, format="FLAC")
    assert path.stat().st_size < MAX_AUDIO_BYTES
    for source in (path, path.read_bytes()):
        with pytest.raises(AudioError, match=f"header says 960 s of audio; at most {MAX_AUDIO_S:.0f} s"):
            read_all(source)


def test_a_data_size_past_the_end_of_the_file_reads_what_is_there():
    # libsndfile trusts the file's length over a WAV data chunk's size field.
    assert read_all(wav_bytes(16_000, 1, data=bytes(32_000), data_size=2**32 - 2)) == 34


def test_more_samples_than_the_longest_recording_stop_with_an_error(monkeypatch):
    # A stream that delivers more than its header's frame count said is cut off while it is
    # read: the read loop has a guard of its own (here the header check is left out).
    monkeypatch.setattr("voice.replay.MAX_AUDIO_S", 2.0)
    monkeypatch.setattr("voice.replay._check_header", lambda sound, name: None)
    samples = np.zeros(16_000 * 3, np.int16).tobytes()
    with pytest.raises(AudioError, match="more than 2 s of audio; at most 2 s"):
        read_all(wav_bytes(16_000, 1, data=samples, data_size=2**32 - 1))


def test_bytes_over_the_size_limit_are_refused_unread():
    with pytest.raises(AudioError, match=f"at most {MAX_AUDIO_BYTES}"):
        read_all(b"RIFF" + bytes(MAX_AUDIO_BYTES))


def test_a_memoryview_or_bytearray_is_audio_bytes_too():
    data = wav_bytes(16_000, 1, data=bytes(32_000))
    assert read_all(bytearray(data)) == read_all(memoryview(data)) == read_all(data) > 0


def test_the_microphone_path_refuses_a_rate_out_of_range_too():
    with pytest.raises(AudioError, match="1 Hz"):
        voice.chunks.ChunkStream(1)


# --- hypothesis: random and hostile headers ---------------------------------------------------

RATES = st.one_of(st.sampled_from([0, 1, 2, 7_999, 8_000, 11_025, 16_000, 44_100, 48_000, 96_000,
                                   192_000, 192_001, 2**31 - 1, 2**32 - 1]),
                  st.integers(0, 2**32 - 1))
CHANNELS = st.one_of(st.sampled_from([0, 1, 2, 8, 9, 255, 65_535]), st.integers(0, 65_535))
BITS = st.sampled_from([0, 1, 7, 8, 12, 16, 24, 32, 64, 65_535])
TAGS = st.sampled_from([PCM, FLOAT, EXTENSIBLE, 0, 2, 6, 7, 0x55, 0xFFFF])
SIZES = st.one_of(st.none(), st.sampled_from([0, 1, 2**31, 2**32 - 1]), st.integers(0, 2**32 - 1))
NAN_FLOATS = st.lists(st.sampled_from([float("nan"), float("inf"), float("-inf"), 1e38, -1e38, 0.0,
                                       0.5, -0.0, 5e-324]), min_size=0, max_size=600)


class RateSpy:
    """Every Resampler built while replaying, and the largest block it returned."""

    def __init__(self, monkeypatch):
        self.rates, self.largest = [], 0
        original = voice.chunks.Resampler
        spy = self

        class Spied(original):
            def __init__(self, in_rate_hz, *args, **kwargs):
                spy.rates.append(in_rate_hz)
                super().__init__(in_rate_hz, *args, **kwargs)

            def process(self, block):
                out = super().process(block)
                spy.largest = max(spy.largest, len(out))
                return out

        monkeypatch.setattr(voice.chunks, "Resampler", Spied)


def _check_replay(data: bytes, spy: RateSpy) -> None:
    try:
        read_all(data)
    except VoiceError:
        pass  # refused with a clear error: fine; anything else fails the test
    assert all(MIN_INPUT_RATE_HZ <= r <= MAX_INPUT_RATE_HZ for r in spy.rates), spy.rates
    # One 8192-frame block at 8 kHz is 16 384 samples at 16 kHz: nothing is ever much bigger.
    assert spy.largest <= 20_000


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rate=RATES, channels=CHANNELS, bits=BITS, tag=TAGS, size=SIZES, data=st.binary(max_size=4000))
def test_any_raw_wav_header_is_read_or_refused_with_a_voice_error(monkeypatch, rate, channels, bits,
                                                                   tag, size, data):
    spy = RateSpy(monkeypatch)
    _check_replay(wav_bytes(rate, channels, bits, data, size, tag), spy)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rate=RATES, channels=st.integers(1, 12), values=NAN_FLOATS, size=SIZES,
       bits=st.sampled_from([32, 64]))
def test_float_wavs_full_of_nan_and_inf_are_read_or_refused(monkeypatch, rate, channels, values, size, bits):
    spy = RateSpy(monkeypatch)
    data = np.array(values, dtype=np.float32 if bits == 32 else np.float64).tobytes()
    _check_replay(wav_bytes(rate, channels, bits, data, size, FLOAT), spy)


# libsndfile sometimes asks a byte string to seek before its start; soundfile's callback reports
# that as an unraisable ValueError and libsndfile reads on from position 0.
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rate=st.integers(1, 655_350), channels=st.integers(1, 12),
       fmt=st.sampled_from([("WAV", "PCM_16"), ("FLAC", "PCM_16"), ("FLAC", "PCM_24"),
                            ("OGG", "VORBIS"), ("AIFF", "PCM_U8"), ("WAV", "ULAW"), ("AU", "FLOAT")]),
       frames=st.integers(0, 3000), cut=st.floats(0.0, 1.0), flip=st.integers(0, 2**16))
def test_soundfile_written_files_cut_or_corrupted_are_read_or_refused(monkeypatch, tmp_path_factory,
                                                                      rate, channels, fmt, frames,
                                                                      cut, flip):
    import io

    assume(fmt[0] != "OGG" or rate <= 200_000)  # libvorbis's encoder itself crashes above that
    spy = RateSpy(monkeypatch)
    buffer = io.BytesIO()
    try:
        soundfile.write(buffer, np.zeros((frames, channels), np.float32), rate, format=fmt[0],
                        subtype=fmt[1])
    except (soundfile.LibsndfileError, RuntimeError, ValueError):
        return  # soundfile will not write that combination: nothing to replay
    data = bytearray(buffer.getvalue())
    data = data[: max(1, int(len(data) * cut))] if cut < 1.0 else data
    if data and flip:
        data[flip % len(data)] ^= 0xFF
    _check_replay(bytes(data), spy)


# --- memory: replay in a process that cannot allocate gigabytes -------------------------------

BOUNDED = """
import resource, sys
limit = int(sys.argv[1])
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
from api.errors import VoiceError
from voice.replay import file_chunks
outcome = []
for path in sys.argv[2:]:
    try:
        outcome.append(str(sum(1 for _ in file_chunks(path))))
    except VoiceError as error:
        outcome.append("VoiceError")
print(" ".join(outcome))
"""
ADDRESS_SPACE_BYTES = 1536 * 1024 * 1024  # numpy, soundfile and the interpreter fit in ~400 MiB


@pytest.mark.integration
def test_no_header_makes_replay_allocate_gigabytes(tmp_path):
    hostile = {
        "1hz": wav_bytes(1, 1, data=bytes(40_000)),
        "2hz-float": wav_bytes(2, 1, 32, np.full(5000, np.nan, np.float32).tobytes(), tag=FLOAT),
        "max-rate": wav_bytes(2**32 - 1, 1, data=bytes(40_000)),
        "many-channels": wav_bytes(16_000, 65_535, data=bytes(200_000)),
    }
    paths = []
    for name, data in hostile.items():
        paths.append(tmp_path / f"{name}.wav")
        paths[-1].write_bytes(data)
    good = tmp_path / "good.wav"
    soundfile.write(good, np.zeros(16_000, np.float32), 16_000)
    result = subprocess.run([sys.executable, "-c", BOUNDED, str(ADDRESS_SPACE_BYTES), *map(str, paths), str(good)],
                            cwd=REPO, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    *refused, read = result.stdout.split()
    assert refused == ["VoiceError"] * len(hostile) and int(read) > 0, result.stdout
