"""Spectral subtraction for speech-like noise (babble), in front of the recognisers.

Used only when the VAD found the noise before the utterance speech-like
(`voice.endpointer.Utterance.speech_like_noise`); in any other noise the audio passes unchanged.
The noise's mean power spectrum is measured on the chunks before the speech (the VAD's pre-roll,
without its last chunks, which may hold the speech's soft onset), and each frame's power is
reduced by it (Boll 1979; Berouti et al. 1979: over-subtraction and a spectral floor), frame by
frame through the streaming STFT (voice/stft.py), so it streams like the rest of the front end.
Babble is speech: its spectrum at any moment is not its mean, so the floor stays high (the
attenuation is bounded) and what is left sounds like quieter babble, not like musical noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from voice.stft import SpectralFilter, mean_power_spectrum


@dataclass(frozen=True)
class BabbleConfig:
    """Spectral subtraction settings (powers relative to the noise's mean power spectrum)."""

    over: float = 1.0  # over-subtraction factor
    floor: float = 0.1  # the gain never falls below this (power), -10 dB


class BabbleSuppressor(SpectralFilter):
    """Chunks in, chunks out (one chunk late inside, aligned outside, as voice/stft.py): `push`,
    `flush`. `noise` are the chunks of noise alone the spectrum is measured on."""

    def __init__(self, noise: list[np.ndarray], config: BabbleConfig | None = None) -> None:
        self.config = config or BabbleConfig()
        self.noise_power = mean_power_spectrum(noise)
        super().__init__()

    def process(self, frames: np.ndarray) -> np.ndarray:
        if self.noise_power is None:
            return frames
        c = self.config
        power = np.abs(frames) ** 2
        gain = np.maximum(1.0 - c.over * self.noise_power / np.maximum(power, 1e-9), c.floor)
        return frames * np.sqrt(gain)
