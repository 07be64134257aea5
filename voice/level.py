"""A streaming gain for the recognisers: speech reaches them at a similar level whatever the input.

A speaker two metres from the microphone arrives 20-30 dB quieter than one beside it. The energy
VAD copes (its thresholds follow the noise floor, voice/endpointer.py), but the recognisers are
tuned on speech at an ordinary level, and Kaldi's dither (a fixed noise of about one sample unit)
weighs more against quiet speech. So every chunk fed to the recognisers, the pre-roll included,
passes through a gain that brings the speech level into a band:

* the speech level is the loudest chunk RMS of the utterance (its vowels), estimated from the
  first `lookahead_ms` of the utterance before anything is fed (the chunks are held back that
  long, so the first word is levelled like the rest; the decoders catch up faster than real time);
* speech within [`low_dbfs`, `high_dbfs`] is left exactly as it is (gain 1: a file at an ordinary
  level is decoded unchanged); quieter speech is boosted up to `low_dbfs`, louder turned down to
  `high_dbfs`, within [`min_gain_db`, `max_gain_db`] so a silent room is never blown up to speech;
* louder speech turns the gain down at once (no clipping), quieter speech raises it slowly
  (`boost_db_per_s`), and only speech-like chunks (within `speech_range_db` of the level) move it,
  so pauses do not.

The levels are those of `voice.chunks.chunk_energy_dbfs` (RMS of a 30 ms chunk, dBFS).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from voice.chunks import CHUNK_S, chunk_energy_dbfs


@dataclass(frozen=True)
class LevelConfig:
    """Leveller settings; levels in dBFS (chunk RMS), gains in dB."""

    # the fixtures' espeak speech (peak -6 dBFS) has its loudest chunk at -18 to -7 dBFS: inside
    low_dbfs: float = -20.0
    high_dbfs: float = -6.0
    max_gain_db: float = 30.0  # a speaker at -50 dBFS is raised to -20, no further
    min_gain_db: float = -12.0
    boost_db_per_s: float = 3.0  # how fast the gain rises when the speech gets quieter
    speech_range_db: float = 12.0  # chunks this far below the speech level are pauses, ignored
    lookahead_ms: int = 240  # speech measured before the first chunk is fed (after the pre-roll)

    def __post_init__(self) -> None:
        if self.low_dbfs > self.high_dbfs or self.min_gain_db > 0 or self.max_gain_db < 0:
            raise ValueError("need low_dbfs <= high_dbfs and min_gain_db <= 0 <= max_gain_db")
        if self.boost_db_per_s < 0 or self.lookahead_ms < 0:
            raise ValueError("boost_db_per_s and lookahead_ms must be >= 0")


class Leveller:
    """One utterance's gain: `push(chunk)` returns the chunks ready for the recognisers (none while
    the look-ahead is gathered), `flush()` the rest at the end. `held_ms` is how much audio comes
    before the speech it measures (the VAD's pre-roll)."""

    def __init__(self, config: LevelConfig | None = None, held_ms: int = 0) -> None:
        self.config = config or LevelConfig()
        self.hold = max(0, round((held_ms + self.config.lookahead_ms) / (CHUNK_S * 1000)))
        self.pending: list[np.ndarray] = []
        self.level: float | None = None  # the speech level (dBFS), once measured
        self.gain_db = 0.0
        self.gains_db: list[float] = []  # the gain of each chunk passed on (for tests and tools)

    def _target_db(self) -> float:
        c = self.config
        gain = max(0.0, c.low_dbfs - self.level) - max(0.0, self.level - c.high_dbfs)
        return min(c.max_gain_db, max(c.min_gain_db, gain))

    def _observe(self, level: float) -> None:
        c = self.config
        if level >= self.level:
            self.level = level  # louder: at once
        elif level > self.level - c.speech_range_db:  # quieter speech: slowly
            self.level = max(level, self.level - c.boost_db_per_s * CHUNK_S)

    def _apply(self, chunk: np.ndarray) -> np.ndarray:
        self.gains_db.append(self.gain_db)
        if self.gain_db == 0.0:
            return chunk
        scaled = np.asarray(chunk, dtype=np.float64) * 10 ** (self.gain_db / 20)
        return np.clip(np.rint(scaled), -32768, 32767).astype(np.int16)

    def push(self, chunk: np.ndarray) -> list[np.ndarray]:
        level = chunk_energy_dbfs(chunk)
        if self.level is None:
            self.pending.append(chunk)
            if len(self.pending) < self.hold:
                return []
            return self.flush()
        self._observe(level)
        self.gain_db = self._target_db()
        return [self._apply(chunk)]

    def flush(self) -> list[np.ndarray]:
        """The chunks held back, levelled by what they measure (also at the end of a short
        utterance)."""
        if not self.pending:
            return []
        if self.level is None:
            self.level = max(chunk_energy_dbfs(x) for x in self.pending)
            self.gain_db = self._target_db()
        out = [self._apply(x) for x in self.pending]
        self.pending = []
        return out
