"""WAV replay: any file soundfile reads (WAV, FLAC, OGG; any rate, channels and sample format)
as the same 16 kHz mono chunks the microphone produces (`voice/chunks.py`).

The file is read block by block, so a ten-minute recording is never held in memory whole.
A file that is missing, empty, truncated beyond its header, or not audio at all raises
`AudioError` naming the file and what soundfile said.
"""

from __future__ import annotations

import io
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from voice.chunks import ChunkStream
from voice.errors import AudioError

BLOCK_FRAMES = 8192


def _open(source: str | os.PathLike | bytes, name: str):
    import soundfile

    if isinstance(source, (bytes, bytearray)):
        if not source:
            raise AudioError(f"{name}: no data (0 bytes)")
        handle = io.BytesIO(source)
    else:
        path = Path(source)
        if not path.exists():
            raise AudioError(f"{name}: no such file")
        if path.is_dir():
            raise AudioError(f"{name}: is a folder, not an audio file")
        if path.stat().st_size == 0:
            raise AudioError(f"{name}: empty file (0 bytes)")
        handle = str(path)
    try:
        return soundfile.SoundFile(handle)
    except (soundfile.LibsndfileError, RuntimeError, TypeError, ValueError) as error:
        raise AudioError(f"{name}: not an audio file soundfile can read ({error}); "
                         f"formats: {', '.join(sorted(soundfile.available_formats()))}") from error


def file_chunks(source: str | os.PathLike | bytes, name: str | None = None) -> Iterator[np.ndarray]:
    """Yield the 16 kHz mono int16 chunks of an audio file (path) or of in-memory file bytes."""
    import soundfile

    name = name or (str(source) if not isinstance(source, (bytes, bytearray)) else "<audio bytes>")
    sound = _open(source, name)
    with sound:
        if sound.samplerate <= 0 or sound.channels <= 0:
            raise AudioError(f"{name}: invalid header ({sound.samplerate} Hz, {sound.channels} channels)")
        stream = ChunkStream(sound.samplerate)
        while True:
            try:
                block = sound.read(BLOCK_FRAMES, dtype="float32", always_2d=True)
            except (soundfile.LibsndfileError, RuntimeError) as error:
                raise AudioError(f"{name}: unreadable audio data ({error})") from error
            if not len(block):
                break
            if not np.all(np.isfinite(block)):  # a float file may hold NaN/inf: treat as silence
                block = np.nan_to_num(block, nan=0.0, posinf=0.0, neginf=0.0)
            yield from stream.push(np.clip(block, -1.0, 1.0))
        yield from stream.flush()


def describe(source: str | os.PathLike) -> str:
    """A one-line description of a file's format, e.g. 'WAV PCM_16, 22050 Hz, 1 channel(s), 3.5 s'."""
    sound = _open(source, str(source))
    with sound:
        seconds = sound.frames / sound.samplerate if sound.samplerate else 0.0
        return (f"{sound.format} {sound.subtype}, {sound.samplerate} Hz, {sound.channels} "
                f"channel(s), {seconds:.1f} s")
