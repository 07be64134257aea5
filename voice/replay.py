"""WAV replay: any file soundfile reads (WAV, FLAC, OGG; any rate, channels and sample format)
as the same 16 kHz mono chunks the microphone produces (`voice/chunks.py`).

The file is read block by block, so a ten-minute recording is never held in memory whole.
A file that is missing, empty, truncated beyond its header, or not audio at all raises
`AudioError` naming the file and what soundfile said. The header is a boundary: a rate or
channel count outside voice/chunks.py's ranges, or a length past MAX_AUDIO_S, is refused before
anything is allocated, and so are byte strings longer than MAX_AUDIO_BYTES.
"""

from __future__ import annotations

import io
import os
import stat
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from voice.chunks import ChunkStream, check_input_format
from api.errors import AudioError

BLOCK_FRAMES = 8192
MAX_AUDIO_S = 15 * 60.0  # longest recording replayed; an utterance is at most a minute
MAX_AUDIO_BYTES = 16 * 1024 * 1024  # longest audio byte string (~8.7 min of 16 kHz int16 WAV)
AUDIO_BYTES = (bytes, bytearray, memoryview)


def _open(source: str | os.PathLike | bytes, name: str):
    import soundfile

    if isinstance(source, AUDIO_BYTES):
        size = memoryview(source).nbytes
        if not size:
            raise AudioError(f"{name}: no data (0 bytes)")
        if size > MAX_AUDIO_BYTES:
            raise AudioError(f"{name}: {size} bytes is too large; at most {MAX_AUDIO_BYTES} bytes")
        handle = io.BytesIO(bytes(source))
    else:
        try:
            path = Path(source)
            mode = path.stat().st_mode
        except (TypeError, ValueError) as error:  # not a path at all, or a NUL in it
            raise AudioError(f"{name}: not a file name ({error})") from None
        except FileNotFoundError:
            raise AudioError(f"{name}: no such file") from None
        except OSError as error:
            raise AudioError(f"{name}: cannot be read ({error.strerror})") from None
        if stat.S_ISDIR(mode):
            raise AudioError(f"{name}: is a folder, not an audio file")
        if not stat.S_ISREG(mode):  # a FIFO or a device would block or never end
            raise AudioError(f"{name}: not a regular file (a FIFO, socket or device)")
        if path.stat().st_size == 0:
            raise AudioError(f"{name}: empty file (0 bytes)")
        handle = str(path)
    try:
        return soundfile.SoundFile(handle)
    except (soundfile.LibsndfileError, RuntimeError, TypeError, ValueError) as error:
        raise AudioError(f"{name}: not an audio file soundfile can read ({error}); "
                         f"formats: {', '.join(sorted(soundfile.available_formats()))}") from error


def _check_header(sound, name: str) -> None:
    """AudioError for a header outside the ranges (rate, channels, length), before any read."""
    check_input_format(sound.samplerate, sound.channels, name)
    seconds = sound.frames / sound.samplerate
    if seconds > MAX_AUDIO_S:
        raise AudioError(f"{name}: the header says {seconds:.0f} s of audio; at most {MAX_AUDIO_S:.0f} s")


def file_chunks(source: str | os.PathLike | bytes, name: str | None = None) -> Iterator[np.ndarray]:
    """Yield the 16 kHz mono int16 chunks of an audio file (path) or of in-memory file bytes."""
    import soundfile

    name = name or (str(source) if not isinstance(source, AUDIO_BYTES) else "<audio bytes>")
    sound = _open(source, name)
    with sound:
        _check_header(sound, name)
        stream = ChunkStream(sound.samplerate, name)
        most_frames, frames = int(MAX_AUDIO_S * sound.samplerate), 0
        while True:
            try:
                block = sound.read(BLOCK_FRAMES, dtype="float32", always_2d=True)
            except (soundfile.LibsndfileError, RuntimeError, ValueError) as error:
                raise AudioError(f"{name}: unreadable audio data ({error})") from error
            if not len(block):
                break
            frames += len(block)
            if frames > most_frames:  # a stream longer than its header said
                raise AudioError(f"{name}: more than {MAX_AUDIO_S:.0f} s of audio; at most "
                                 f"{MAX_AUDIO_S:.0f} s")
            if not np.all(np.isfinite(block)):  # a float file may hold NaN/inf: treat as silence
                block = np.nan_to_num(block, nan=0.0, posinf=0.0, neginf=0.0)
            yield from stream.push(np.clip(block, -1.0, 1.0))
        yield from stream.flush()


def describe(source: str | os.PathLike) -> str:
    """A one-line description of a file's format, e.g. 'WAV PCM_16, 22050 Hz, 1 channel(s), 3.5 s'."""
    sound = _open(source, str(source))
    with sound:
        _check_header(sound, str(source))
        seconds = sound.frames / sound.samplerate
        return (f"{sound.format} {sound.subtype}, {sound.samplerate} Hz, {sound.channels} "
                f"channel(s), {seconds:.1f} s")
