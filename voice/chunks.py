"""The one audio format inside teachbot: 16 kHz mono int16, cut into fixed 30 ms chunks.

§4 of the paper records "a mono FLAC file at 16KHz"; we keep the same rate and stream it. Every
source (the microphone in `voice/recorder.py`, a file in `voice/replay.py`) turns whatever it reads
(any rate, any channel count, any sample format) into these chunks with the same `Resampler` and
`Chunker`, so the VAD and the recognisers never know where the audio came from.

Input rates and channel counts are a boundary: `check_input_format()` refuses anything outside
MIN_INPUT_RATE_HZ..MAX_INPUT_RATE_HZ and 1..MAX_INPUT_CHANNELS before a resampler is built (at
1 Hz, one block of 8192 frames would become 131 million samples at 16 kHz).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator

import numpy as np

from api.errors import AudioError

SAMPLE_RATE_HZ = 16_000
CHUNK_MS = 30
CHUNK_SAMPLES = SAMPLE_RATE_HZ * CHUNK_MS // 1000  # 480 samples per chunk
CHUNK_S = CHUNK_SAMPLES / SAMPLE_RATE_HZ
MIN_INPUT_RATE_HZ = 8_000  # telephone speech; nothing slower holds the words Vosk needs
MAX_INPUT_RATE_HZ = 192_000  # the highest rate sound cards and studio files use
MAX_INPUT_CHANNELS = 8  # 7.1 audio; a microphone array is mixed down by its own driver


def check_input_format(rate_hz: object, channels: object = 1, name: str = "audio") -> None:
    """AudioError unless `rate_hz` and `channels` are whole numbers within the input ranges."""
    if (isinstance(rate_hz, bool) or not isinstance(rate_hz, (int, np.integer))
            or not MIN_INPUT_RATE_HZ <= rate_hz <= MAX_INPUT_RATE_HZ):
        raise AudioError(f"{name}: sample rate {rate_hz!r} Hz is out of range; allowed "
                         f"{MIN_INPUT_RATE_HZ}..{MAX_INPUT_RATE_HZ} Hz")
    if (isinstance(channels, bool) or not isinstance(channels, (int, np.integer))
            or not 1 <= channels <= MAX_INPUT_CHANNELS):
        raise AudioError(f"{name}: {channels!r} channels is out of range; allowed 1 to at most "
                         f"{MAX_INPUT_CHANNELS}")


def to_mono(block: np.ndarray) -> np.ndarray:
    """float32 mono from a (frames,) or (frames, channels) block: the mean of the channels."""
    block = np.asarray(block, dtype=np.float32)
    if block.ndim == 2:
        block = block.mean(axis=1, dtype=np.float32) if block.shape[1] > 1 else block[:, 0]
    return block


def float_to_int16(block: np.ndarray) -> np.ndarray:
    """float samples in [-1, 1] to int16, rounded and clipped."""
    return np.clip(np.rint(np.asarray(block, dtype=np.float64) * 32768.0), -32768, 32767).astype(np.int16)


class Resampler:
    """Streaming polyphase resampler (Kaiser-windowed sinc) from `in_rate_hz` to `out_rate_hz`.

    Rational ratio up/down = out/in (reduced by the gcd); each output sample is a dot product of
    `taps` input samples with one phase of the filter. The cut-off is 0.9 of the lower Nyquist
    frequency, so 48 kHz or 44.1 kHz input is band-limited before it is decimated to 16 kHz.
    State is kept between calls, so a stream cut into any blocks gives the same output as the
    whole signal at once. Delay: `taps / 2` input samples (< 1 ms), not compensated.
    """

    def __init__(self, in_rate_hz: int, out_rate_hz: int = SAMPLE_RATE_HZ, taps: int = 32) -> None:
        if in_rate_hz <= 0 or out_rate_hz <= 0:
            raise ValueError(f"sample rates must be positive, got {in_rate_hz} -> {out_rate_hz}")
        g = math.gcd(int(in_rate_hz), int(out_rate_hz))
        self.up, self.down = int(out_rate_hz) // g, int(in_rate_hz) // g
        self.identity = self.up == self.down
        self.taps = taps
        if self.identity:
            return
        length = taps * self.up
        n = np.arange(length) - (length - 1) / 2
        cutoff = 0.45 * min(1.0 / self.up, 1.0 / self.down)  # cycles per upsampled sample
        h = 2 * cutoff * np.sinc(2 * cutoff * n) * np.kaiser(length, 8.0)
        h *= self.up / h.sum()
        # bank[p, k] = h[p + k * up]: the taps of phase p, newest input sample first.
        self.bank = h.reshape(taps, self.up).T.copy()
        self.history = np.zeros(taps - 1)
        self.base = -(taps - 1)  # global input index of history[0]
        self.next_out = 0  # global index of the next output sample

    def process(self, block: np.ndarray) -> np.ndarray:
        """Resample one block of float mono samples; returns the output samples now available."""
        block = np.asarray(block, dtype=np.float64)
        if self.identity:
            return block.astype(np.float32)
        buffer = np.concatenate([self.history, block])
        last = self.base + len(buffer) - 1
        end = ((last + 1) * self.up + self.down - 1) // self.down  # outputs whose input is here
        out = np.arange(self.next_out, end, dtype=np.int64)
        result = np.empty(0, dtype=np.float32)
        if len(out):
            position = out * self.down
            newest = position // self.up - self.base
            phase = position % self.up
            index = newest[:, None] - np.arange(self.taps)[None, :]
            result = np.einsum("ij,ij->i", buffer[index], self.bank[phase]).astype(np.float32)
            self.next_out = end
        keep = self.taps - 1
        self.history = buffer[-keep:]
        self.base = last + 1 - keep
        return result

    def flush(self) -> np.ndarray:
        """The tail still inside the filter (the stream has ended)."""
        return self.process(np.zeros(self.taps // 2)) if not self.identity else np.empty(0, np.float32)


class Chunker:
    """Collects 16 kHz int16 samples and hands them out as whole `CHUNK_SAMPLES` chunks."""

    def __init__(self, chunk_samples: int = CHUNK_SAMPLES) -> None:
        self.chunk_samples = chunk_samples
        self.pending = np.empty(0, dtype=np.int16)

    def push(self, samples: np.ndarray) -> list[np.ndarray]:
        data = np.concatenate([self.pending, np.asarray(samples, dtype=np.int16)])
        whole = len(data) // self.chunk_samples * self.chunk_samples
        self.pending = data[whole:]
        return [data[i:i + self.chunk_samples] for i in range(0, whole, self.chunk_samples)]

    def flush(self) -> list[np.ndarray]:
        """The last partial chunk, padded with silence (nothing when none is pending)."""
        if not len(self.pending):
            return []
        last = np.zeros(self.chunk_samples, dtype=np.int16)
        last[:len(self.pending)] = self.pending
        self.pending = np.empty(0, dtype=np.int16)
        return [last]


class ChunkStream:
    """Float blocks at any input rate and channel count within the ranges in; 16 kHz mono int16
    chunks out. The single conversion both the microphone and file replay use."""

    def __init__(self, in_rate_hz: int, name: str = "audio") -> None:
        check_input_format(in_rate_hz, 1, name)
        self.in_rate_hz = int(in_rate_hz)
        self.resampler = Resampler(self.in_rate_hz)
        self.chunker = Chunker()

    def push(self, block: np.ndarray) -> list[np.ndarray]:
        return self.chunker.push(float_to_int16(self.resampler.process(to_mono(block))))

    def flush(self) -> list[np.ndarray]:
        return self.chunker.push(float_to_int16(self.resampler.flush())) + self.chunker.flush()


def chunks_from_blocks(blocks: Iterable[np.ndarray], in_rate_hz: int) -> Iterator[np.ndarray]:
    """Chunks from an iterable of float blocks at `in_rate_hz` (flushed at the end)."""
    stream = ChunkStream(in_rate_hz)
    for block in blocks:
        yield from stream.push(block)
    yield from stream.flush()


def chunk_energy_dbfs(chunk: np.ndarray) -> float:
    """RMS level of one chunk in dB relative to full scale (DC removed); -120 for digital silence."""
    x = np.asarray(chunk, dtype=np.float64)
    x = x - x.mean()
    power = float(np.mean(x * x)) / (32768.0 ** 2)
    return 10.0 * math.log10(power) if power > 1e-12 else -120.0
