"""Bad audio gives a clear AudioError or is handled correctly (converted, or heard as nothing),
never a crash and never a spurious command. Real Vosk model."""

from __future__ import annotations

import numpy as np
import pytest
import soundfile
from hypothesis import given, settings, strategies as st

from api.errors import AudioError
from voice_fixtures import FIXTURES, command_key, entries, hear_one, manifest

SPEECH = next(e for e in entries() if e["id"] == "fig5_03")  # "Forward 5 meters"


def speech_samples():
    data, rate = soundfile.read(FIXTURES / SPEECH["file"], dtype="float32")
    assert rate == 16000
    return data


@pytest.mark.parametrize("name,content,message", [
    ("empty.wav", b"", "empty file"),
    ("text.wav", b"this is not audio at all, just text pretending to be a wav\n" * 20,
     "not an audio file"),
    ("zeros.wav", bytes(4096), "not an audio file"),
    ("header-only.wav", None, None),  # a RIFF header cut right after it (see below)
])
def test_unreadable_files_raise_a_clear_audio_error(tmp_path, name, content, message):
    path = tmp_path / name
    if content is None:
        soundfile.write(tmp_path / "full.wav", speech_samples(), 16000, subtype="PCM_16")
        path.write_bytes((tmp_path / "full.wav").read_bytes()[:30])  # half a header
        message = "not an audio file"
    else:
        path.write_bytes(content)
    with pytest.raises(AudioError, match=message) as error:
        hear_one(path)
    assert str(path) in str(error.value)


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(AudioError, match="no such file"):
        hear_one(tmp_path / "absent.wav")


def test_truncated_file_is_heard_up_to_where_it_ends(tmp_path):
    full = tmp_path / "full.wav"
    soundfile.write(full, speech_samples(), 16000, subtype="PCM_16")
    data = full.read_bytes()
    cut = tmp_path / "cut.wav"
    cut.write_bytes(data[: len(data) // 2])  # header promises more than is there
    heard = hear_one(cut)  # libsndfile reads what is there
    assert heard.utterance.heard_speech
    # half of "forward five meters" is not the whole command: never the full command by luck...
    # ...and whatever it is, it is what the parser makes of the transcript
    assert heard.command.to_dict() == __import__("nlu.parser", fromlist=["parse"]).parse(
        heard.transcript).to_dict()


def test_corrupt_middle_does_not_crash_or_invent_a_command(tmp_path):
    full = tmp_path / "full.wav"
    soundfile.write(full, speech_samples(), 16000, subtype="PCM_16")
    data = bytearray(full.read_bytes())
    rng = np.random.default_rng(7)
    data[44:] = rng.integers(0, 256, len(data) - 44, dtype=np.uint8).tobytes()  # all noise
    corrupt = tmp_path / "corrupt.wav"
    corrupt.write_bytes(bytes(data))
    heard = hear_one(corrupt)
    assert not heard.command.understood


@pytest.mark.parametrize("rate,channels,subtype", [
    (8000, 2, "PCM_16"),  # 8 kHz stereo
    (48000, 1, "FLOAT"),  # 48 kHz float
    (22050, 1, "PCM_U8"),  # 8-bit
    (44100, 2, "PCM_24"),
])
def test_other_formats_are_converted_and_heard(tmp_path, rate, channels, subtype):
    from voice.chunks import Resampler

    x = speech_samples()
    r = Resampler(16000, rate)
    y = np.concatenate([r.process(x), r.flush()])
    if channels == 2:
        y = np.stack([y, y * 0.8], axis=1)
    path = tmp_path / f"speech_{rate}_{channels}_{subtype}.wav"
    soundfile.write(path, y, rate, subtype=subtype)
    heard = hear_one(path)
    assert command_key(heard.command.to_dict()) == command_key(SPEECH["expected"]), heard.transcript


def test_float_file_with_nan_and_clipping_is_handled(tmp_path):
    x = speech_samples().copy() * 3.0  # clipped
    x[100:200] = np.nan
    path = tmp_path / "nan.wav"
    soundfile.write(path, x, 16000, subtype="FLOAT")
    heard = hear_one(path)
    assert heard.utterance.heard_speech  # heard, no crash; clipping may change the words


def test_pure_silence_is_no_speech(tmp_path):
    path = tmp_path / "silence.wav"
    soundfile.write(path, np.zeros(16000 * 5, np.float32), 16000)
    heard = hear_one(path)
    assert not heard.utterance.heard_speech and not heard.command.understood
    assert heard.transcript == "" and heard.decoder == "none"


def test_ten_minutes_of_noise_is_no_command(tmp_path):
    rng = np.random.default_rng(10)
    path = tmp_path / "noise10min.flac"
    with soundfile.SoundFile(path, "w", 16000, 1, subtype="PCM_16") as f:
        for _ in range(60):  # written in 10 s blocks
            f.write(rng.normal(0, 0.05, 160000).astype(np.float32))
    heard = hear_one(path)
    assert not heard.command.understood
    assert not heard.utterance.heard_speech  # the adaptive floor absorbs steady noise


def test_nonspeech_fixtures_are_never_commands():
    nonspeech = [e for e in manifest() if e["set"] == "nonspeech"]
    assert len(nonspeech) >= 4
    for e in nonspeech:
        heard = hear_one(FIXTURES / e["file"])
        assert not heard.command.understood, (e["file"], heard.transcript)


def test_a_one_hertz_header_is_refused_before_anything_is_allocated(tmp_path):
    # At 1 Hz, one block of 8192 frames would be resampled into 131 million samples (31 GiB of
    # indices); the header check refuses it, through the file and the bytes paths alike.
    path = tmp_path / "one-hertz.wav"
    soundfile.write(path, np.zeros(40_000, np.int16), 1, subtype="PCM_16")
    with pytest.raises(AudioError, match="1 Hz.*8000.*192000"):
        hear_one(path)
    from voice_fixtures import transcriber

    with pytest.raises(AudioError, match="zenoh audio: .*1 Hz"):
        transcriber().hear_bytes(path.read_bytes(), name="zenoh audio")


def test_hear_bytes_never_takes_a_string_for_a_path():
    # Bytes from zenoh go to hear_bytes; a str there must not open a file on the daemon's disk.
    from voice_fixtures import transcriber

    speech = str(FIXTURES / SPEECH["file"])
    for data in (speech, None, 42, [1, 2]):
        with pytest.raises(AudioError, match="expected the bytes of an audio file"):
            transcriber().hear_bytes(data, name="zenoh audio")


@settings(max_examples=25, deadline=None)
@given(data=st.one_of(st.binary(max_size=3000),
                      st.builds(lambda head, tail: _riff(head) + tail, st.binary(min_size=0, max_size=40),
                                st.binary(max_size=3000))))
def test_any_bytes_through_the_real_recogniser_are_heard_or_an_audio_error(data):
    from voice_fixtures import transcriber

    try:
        heard = transcriber().hear_bytes(data, name="zenoh audio")
    except AudioError:
        return
    assert heard.command.to_dict()["understood"] in (True, False)


def _riff(fmt: bytes) -> bytes:
    """A RIFF/WAVE start with a fmt chunk made of `fmt` (padded to 16 bytes)."""
    import struct

    fmt = fmt.ljust(16, b"\x00")
    return b"RIFF" + struct.pack("<I", 0xFFFFFFFF) + b"WAVEfmt " + struct.pack("<I", len(fmt)) + fmt + b"data"


def test_a_fifo_a_device_or_a_bad_name_is_a_clear_error(tmp_path):
    import os

    fifo = tmp_path / "pipe.wav"
    os.mkfifo(fifo)
    for path, message in ((fifo, "not a regular file"), ("/dev/zero", "not a regular file"),
                          ("bad\x00name.wav", "not a file name")):
        with pytest.raises(AudioError, match=message):
            hear_one(path)
