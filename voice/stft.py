"""A streaming short-time Fourier transform for front-end processing, chunk in, chunk out.

The front end (voice/dereverb.py) works on spectra, but the rest of voice/ works on 30 ms chunks
of int16 samples (voice/chunks.py). `StreamingStft` sits between the two: 40 ms frames (a
square-root Hann window, so analysis and synthesis windows together make a Hann window) every
10 ms, so one chunk is exactly three frames. Each chunk's frames go to a processing function,
and the overlap-add of the processed frames comes back out as chunks of the same size.

* **Aligned.** The overlap-add lags the input by one frame less one hop (30 ms, one chunk); that
  lag is dropped at the start and given back by `flush()`, so the output lines up with the input
  sample for sample and is exactly as long.
* **Transparent.** With a processing function that returns its frames unchanged the output equals
  the input (to the rounding of int16).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from voice.chunks import CHUNK_SAMPLES

HOP_SAMPLES = CHUNK_SAMPLES // 3  # 10 ms at 16 kHz
FRAME_SAMPLES = 4 * HOP_SAMPLES  # 40 ms: 75 % overlap
BINS = FRAME_SAMPLES // 2 + 1

# frames (n, BINS) complex -> frames (n, BINS) complex, called with one chunk's frames at a time
Process = Callable[[np.ndarray], np.ndarray]


def _window() -> np.ndarray:
    hann = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(FRAME_SAMPLES) / FRAME_SAMPLES)  # periodic
    return np.sqrt(hann)


class StreamingStft:
    """`push(chunk)` -> the processed chunk (one chunk late internally, aligned on the outside);
    `flush()` -> the last chunk. One utterance per instance."""

    WINDOW = _window()
    OVERLAP_GAIN = FRAME_SAMPLES / HOP_SAMPLES / 2  # sum of the Hann window over the hops: 2

    def __init__(self, process: Process) -> None:
        self.process = process
        self.frame = np.zeros(FRAME_SAMPLES)  # the last FRAME_SAMPLES input samples
        self.overlap = np.zeros(FRAME_SAMPLES)  # overlap-add accumulator
        self.to_skip = FRAME_SAMPLES - HOP_SAMPLES  # the lag, dropped from the start
        self.pending = np.zeros(0)  # input samples not yet a whole hop
        self.fed = 0  # input samples taken (for flush: how much output is owed)
        self.given = 0

    def _frames(self, samples: np.ndarray) -> np.ndarray:
        """Spectra of the frames ending at each hop of `samples` (a whole number of hops)."""
        hops = len(samples) // HOP_SAMPLES
        history = np.concatenate([self.frame[HOP_SAMPLES:], samples])
        self.frame = history[-FRAME_SAMPLES:]
        starts = np.arange(hops) * HOP_SAMPLES
        frames = history[starts[:, None] + np.arange(FRAME_SAMPLES)] * self.WINDOW
        return np.fft.rfft(frames, axis=1)

    def _synthesise(self, spectra: np.ndarray) -> np.ndarray:
        frames = np.fft.irfft(spectra, FRAME_SAMPLES, axis=1) * (self.WINDOW / self.OVERLAP_GAIN)
        out = np.empty(len(frames) * HOP_SAMPLES)
        for i, frame in enumerate(frames):
            self.overlap += frame
            out[i * HOP_SAMPLES:(i + 1) * HOP_SAMPLES] = self.overlap[:HOP_SAMPLES]
            self.overlap = np.concatenate([self.overlap[HOP_SAMPLES:], np.zeros(HOP_SAMPLES)])
        return out

    def _run(self, samples: np.ndarray) -> np.ndarray:
        samples = np.concatenate([self.pending, samples])
        whole = len(samples) // HOP_SAMPLES * HOP_SAMPLES
        self.pending = samples[whole:]
        if not whole:
            return np.zeros(0)
        out = self._synthesise(self.process(self._frames(samples[:whole])))
        skip = min(self.to_skip, len(out))
        self.to_skip -= skip
        return out[skip:]

    def push(self, chunk: np.ndarray) -> np.ndarray:
        x = np.asarray(chunk, dtype=np.float64)
        self.fed += len(x)
        out = self._run(x)
        self.given += len(out)
        return _to_int16(out)

    def flush(self) -> np.ndarray:
        """The output still owed (the last chunk's worth), from a tail of zeros."""
        owed = self.fed - self.given
        if owed <= 0:
            return np.zeros(0, np.int16)
        pad = FRAME_SAMPLES + (-len(self.pending)) % HOP_SAMPLES
        out = self._run(np.zeros(pad))[:owed]
        self.given += len(out)
        return _to_int16(out)


class SpectralFilter:
    """A filter on spectra between chunks: chunks in, chunks out (aligned, as `StreamingStft`),
    each chunk's frames through `process`; `push` and `flush` give lists (empty while nothing is
    out yet). Subclasses override `process`."""

    def __init__(self) -> None:
        self.stft = StreamingStft(self.process)

    def process(self, frames: np.ndarray) -> np.ndarray:
        return frames

    def push(self, chunk: np.ndarray) -> list[np.ndarray]:
        out = self.stft.push(np.asarray(chunk, dtype=np.int16))
        return [out] if len(out) else []

    def flush(self) -> list[np.ndarray]:
        tail = self.stft.flush()
        return [tail] if len(tail) else []


def mean_power_spectrum(chunks: list[np.ndarray]) -> np.ndarray | None:
    """The mean power spectrum (per bin) of the frames of `chunks`, as `StreamingStft` frames
    them; None for no chunks."""
    spectra = []

    def measure(frames: np.ndarray) -> np.ndarray:
        spectra.append(np.abs(frames) ** 2)
        return frames

    stft = StreamingStft(measure)
    for chunk in chunks:
        stft.push(chunk)
    return np.mean(np.concatenate(spectra), axis=0) if spectra else None


def _to_int16(x: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(x), -32768, 32767).astype(np.int16)
