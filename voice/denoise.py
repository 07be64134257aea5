"""Noise suppression for steady noise (a fan, an air conditioner, a hiss), in front of the recognisers.

Used when the VAD's noise floor before the utterance is above `DenoiseConfig.min_floor_dbfs` and
the noise is not speech-like (babble has its own subtraction, voice/babble.py); in a quiet room
the audio passes unchanged. The noise's power spectrum N is measured on the chunks before the
speech (up to `noise_chunks` of them, without the last ones, which may hold the speech's soft
onset) and smoothed across frequency: a short measurement of white noise is ragged bin by bin,
and subtracting the raggedness leaves musical noise. Each frame is then scaled by a Wiener gain,
G = xi / (1 + xi), whose a-priori SNR xi is estimated decision-directed (Ephraim & Malah 1984;
Scalart & Vieira Filho 1996): mostly the previous frame's cleaned power over N, a little of this
frame's excess over N. That estimate changes slowly in noise alone, so what is left of the noise
sounds like quieter noise, not like chirps.

The gain never falls below `gain_floor`, -6 dB: the weak consonants under the noise ("five",
"fifty", "sixty") are what the acoustic model needs and what a deeper cut takes away. On the
fixtures a floor of -10 or -20 dB turned "seventy five" into "seventy eight" and a negative into
a command; -6 dB lost none (bench/voice_bench.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from voice.stft import SpectralFilter, mean_power_spectrum


@dataclass(frozen=True)
class DenoiseConfig:
    """When and how hard steady noise is suppressed."""

    min_floor_dbfs: float = -50.0  # only in noise above this floor (a quiet room: -60 to -80)
    noise_chunks: int = 33  # the noise is measured on at most this many chunks (1 s) before
    smoothing: float = 0.98  # decision-directed weight of the previous frame (the usual 0.98)
    gain_floor: float = 0.5  # amplitude: -6 dB (see the module docstring)
    spectrum_bins: int = 5  # the noise spectrum is averaged over this many bins (125 Hz)

    def __post_init__(self) -> None:
        if not 0.0 < self.gain_floor <= 1.0 or not 0.0 <= self.smoothing < 1.0:
            raise ValueError("gain_floor must be in (0, 1] and smoothing in [0, 1)")
        if self.noise_chunks < 1 or self.spectrum_bins < 1:
            raise ValueError("noise_chunks and spectrum_bins must be >= 1")


class NoiseSuppressor(SpectralFilter):
    """Chunks in, chunks out (aligned, as voice/stft.py): `push`, `flush`. `noise`: chunks of the
    noise alone, its spectrum measured on them."""

    def __init__(self, noise: list[np.ndarray], config: DenoiseConfig | None = None) -> None:
        self.config = config or DenoiseConfig()
        power = mean_power_spectrum(noise)
        bins = self.config.spectrum_bins
        if power is not None and bins > 1:
            padded = np.pad(power, bins // 2, mode="edge")
            power = np.convolve(padded, np.ones(bins) / bins, mode="valid")[:len(power)]
        self.noise_power = None if power is None else np.maximum(power, 1e-9)
        self.cleaned: np.ndarray | None = None  # the previous frame's cleaned power
        super().__init__()

    def process(self, frames: np.ndarray) -> np.ndarray:
        if self.noise_power is None:
            return frames
        c = self.config
        out = np.empty_like(frames)
        for i, frame in enumerate(frames):
            power = np.abs(frame) ** 2
            excess = np.maximum(power / self.noise_power - 1.0, 0.0)
            if self.cleaned is None:
                xi = excess
            else:
                xi = c.smoothing * self.cleaned / self.noise_power + (1.0 - c.smoothing) * excess
            gain = np.maximum(xi / (1.0 + xi), c.gain_floor)
            out[i] = frame * gain
            self.cleaned = gain ** 2 * power
        return out
