"""The energy VAD that ends a push-to-talk recording (§4: "the recording continues as long as there
is a substantially strong audio signal ... terminated if the input signal is weaker than a specified
threshold").

It works on the 30 ms chunks of `voice/chunks.py`, so microphone and file replay are endpointed by
the same code. Per chunk it measures the RMS level (dBFS) and keeps an adaptive noise floor:

* the first chunk sets the floor (push-to-talk: the user speaks after pressing, not during);
  digital silence (a dropout of zeros) does not lower a floor measured on real sound;
* before speech, the floor follows the level down at once and up slowly (time constant
  `floor_rise_s`), so a steady fan or hiss raises the floor and never starts an utterance;
* speech starts when `start_chunks` consecutive chunks are `start_margin_db` above the floor
  (and above `min_level_dbfs`); the `pre_roll_ms` before that are kept, so the first consonant
  is not clipped;
* speech goes on while chunks stay `stop_margin_db` above the floor (the lower second threshold
  bridges soft consonants); a pause ends the utterance by what has been heard (below);
* `max_utterance_s` bounds it; `no_speech_timeout_s` (microphone only) gives up on silence.

Speech-like noise (babble: other people talking) is not a floor: its level rises and falls with
its talkers' syllables, so it stays above the floor's stop threshold, and an utterance in babble
never paused (it ran to the end of the file, or to `max_utterance_s` on a microphone) while the
recognisers turned the babble after the command into words ("stop" heard as "stop like"). So the
noise before the utterance is also measured in the speech band (pre-emphasised, so that the slow
swell of brown noise does not count). The noise is speech-like (`Utterance.speech_like_noise`)
when those levels (at least `babble_chunks` of them, the last 90 ms before the start left out:
they may hold the speech's soft onset) spread by `babble_spread_db` or more between their
quietest and their 90th percentile AND change from chunk to chunk by `babble_step_db` or more
(median): on the fixtures, white, pink, brown and fan noise spread by at most 2 dB and change by
0.1-0.9 dB, four talkers change by 0.8-12 dB (a speech onset after the start spreads the levels
but is one rise, not a median change). Then speech goes on only while a chunk is also
`babble_margin_db` above that 90th percentile in the speech band: the command's own voice, which
is louder than the babble around it. Every other noise is endpointed as before, chunk for chunk.

Babble can also start the utterance: a swell of it after a dip of less than 300 ms
(`babble_sure_chunks`) leaves too little to judge before the start, or a steady-looking 90 ms.
Babble then keeps the VAD open to the end of the stream (or `max_utterance_s`), and what was heard
last is the babble after the command. `late_babble()` judges those last `babble_tail_chunks` by
the same rule, if they lie 3-15 dB below the utterance (not the words themselves, nor a room's
decaying reverberation); the transcriber then endpoints the same chunks again with that babble
known (`Endpointer(babble_level=...)`), as if it had been judged before the start. So that a
microphone does not wait for `max_utterance_s`, the same judgement is made while the utterance
goes on, every 150 ms: once its last chunks look like babble and the words heard so far are a
whole command that nothing can continue (`finished`, as for a pause), it ends there
(`EndReason.BABBLE`). Words that can still go on ("say ...") wait for the end as before.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from voice.chunks import CHUNK_MS, CHUNK_S, chunk_energy_dbfs


DIGITAL_SILENCE_DBFS = -100.0  # quieter than the int16 floor: zeros, not a room
BABBLE_HISTORY_CHUNKS = 33  # the speech-band levels of the last 1 s before the start
BABBLE_ONSET_CHUNKS = 3  # ...not counting the last 90 ms (the speech's soft onset)
BABBLE_CHECK_CHUNKS = 5  # during an utterance, babble after its words is looked for every 150 ms
PRE_EMPHASIS = 0.97


def speech_band_dbfs(chunk: np.ndarray) -> float:
    """The level of a chunk after pre-emphasis (x[n] - 0.97 x[n-1], a high-pass that weighs
    the speech band over the lowest frequencies), in dBFS; -120 for digital silence."""
    x = np.asarray(chunk, dtype=np.float64)
    d = x[1:] - PRE_EMPHASIS * x[:-1]
    power = float(np.mean(d * d)) / (32768.0 ** 2) if len(d) else 0.0
    return 10.0 * math.log10(power) if power > 1e-12 else -120.0


def babble_threshold(levels: np.ndarray, config: "VadConfig") -> float | None:
    """The speech-band level speech must keep in the noise whose chunk levels are `levels`, if
    that noise is speech-like (the rule of the module docstring); None if it is steady."""
    upper = float(np.percentile(levels, 90))
    spread = upper - float(levels.min())
    if not config.babble_spread_db <= spread <= config.babble_max_spread_db or \
            float(np.median(np.abs(np.diff(levels)))) < config.babble_step_db:
        return None
    return upper + config.babble_margin_db


class EndReason(StrEnum):
    """Why an utterance (or the wait for one) ended."""

    SILENCE = "silence"  # hangover elapsed after speech: the normal end
    MAX_LENGTH = "max_length"
    END_OF_STREAM = "end_of_stream"  # the file (or stream) ended, during speech or before any
    NO_SPEECH = "no_speech"  # nothing loud enough within the timeout
    BABBLE = "babble"  # a whole command heard, and what follows it judged babble (`late_babble`)


@dataclass(frozen=True)
class VadConfig:
    """Endpointer thresholds. Levels in dB (dBFS = relative to int16 full scale), times in ms/s."""

    start_margin_db: float = 9.0  # speech starts this far above the noise floor
    stop_margin_db: float = 4.0  # ...and continues while this far above it
    min_level_dbfs: float = -80.0  # guard: nothing quieter is ever speech (digital silence)
    start_chunks: int = 2  # consecutive loud chunks needed to start (2 x 30 ms)
    hangover_ms: int = 300  # silence that ends the utterance
    finished_hangover_ms: int = 210  # ...or from this on, after a command nothing can continue
    # (our choice: gaps inside speech are mostly shorter; from 90-150 ms a wrong partial read in
    # a gap of a noisy "save the task as ..." ended it as "thank nothing")
    continue_hangover_ms: int = 1200  # ...or this much after words that can still go on (tuned:
    # the pauses fixtures, 0.4-1.0 s, are all bridged from 1.1 s; 1.2 leaves a margin)
    pre_roll_ms: int = 300  # audio kept from before the detected start
    min_speech_ms: int = 120  # shorter bursts (clicks, door knocks) are dropped
    max_utterance_s: float = 15.0
    no_speech_timeout_s: float | None = None  # None: wait for speech until the stream ends
    floor_rise_s: float = 1.5  # time constant of the floor following a rising level
    noise_floor_dbfs: float | None = None  # fixed floor (calibrated); None = adaptive
    # speech-like noise (babble), judged from the speech-band levels of the chunks before the
    # start: their 90th percentile this far above their quietest (steady noises: <= 2 dB)
    babble_spread_db: float = 3.0
    # ...and at most this far: babble never falls silent (on the fixtures it spreads by 4-17 dB),
    # while speech heard before the start (a recording that begins with the first word) falls
    # between its words to the room's floor, or to digital silence
    babble_max_spread_db: float = 24.0
    babble_step_db: float = 0.75  # ...and change from chunk to chunk by this much (median;
    # steady noises 0.1-0.9 dB on the fixtures, babble 0.8-12)
    babble_chunks: int = 3  # at least this many chunks (90 ms) before the onset to judge
    babble_margin_db: float = 2.0  # in babble, speech goes on this far above its 90th percentile
    # a steady verdict on fewer chunks than this (300 ms) is not sure (babble falls and rises
    # slower than that: 90 ms of it can look steady), so the noise after the words is judged too
    babble_sure_chunks: int = 10
    babble_tail_chunks: int = 15  # ...the last 450 ms of an utterance that never paused
    # ...by the same rule, if their 90th percentile is 3-15 dB below the utterance's (our choice:
    # closer, the words may still be in them; further, it is a room's decaying reverberation,
    # which the fixtures put 19-34 dB below, while babble at 10 dB is 7-11 dB below)
    babble_tail_below_db: tuple[float, float] = (3.0, 15.0)

    def __post_init__(self) -> None:
        if self.stop_margin_db > self.start_margin_db:
            raise ValueError("stop_margin_db must not exceed start_margin_db")
        if min(self.hangover_ms, self.pre_roll_ms, self.min_speech_ms,
               self.finished_hangover_ms) < 0 or self.start_chunks < 1:
            raise ValueError("VAD times must be >= 0 and start_chunks >= 1")
        if self.continue_hangover_ms < self.hangover_ms:
            raise ValueError("continue_hangover_ms must not be shorter than hangover_ms")
        if self.max_utterance_s <= 0:
            raise ValueError("max_utterance_s must be > 0")


@dataclass(frozen=True)
class Utterance:
    """One endpointed utterance: its 16 kHz int16 samples (pre-roll included) and its timing,
    in seconds from the start of the stream."""

    samples: np.ndarray = field(repr=False)
    reason: EndReason
    start_s: float | None  # first chunk above the start threshold (None: no speech)
    speech_end_s: float | None  # end of the last chunk above the stop threshold
    end_s: float  # when the endpointer decided (speech_end_s + hangover for SILENCE)
    noise_floor_dbfs: float
    peak_dbfs: float
    speech_dbfs: float | None = None  # mean power of the voiced chunks
    held: bool = False  # the end waited for `continue_hangover_ms` (the words could go on)
    speech_like_noise: bool = False  # babble before the start: the stop threshold followed it

    @property
    def snr_db(self) -> float | None:
        """Speech level over the noise floor: how far the free recogniser can be trusted."""
        return None if self.speech_dbfs is None else self.speech_dbfs - self.noise_floor_dbfs

    @property
    def heard_speech(self) -> bool:
        return self.start_s is not None

    @property
    def duration_s(self) -> float:
        return len(self.samples) / 16_000


@dataclass
class Step:
    """What one chunk did: the chunks to hand to the recogniser now (pre-roll on the start, then
    each chunk of the utterance), and the utterance once it has ended."""

    feed: list[np.ndarray]
    started: bool = False
    ended: Utterance | None = None


class Endpointer:
    """Streaming VAD state machine: `push(chunk) -> Step` for each 30 ms chunk, `finish()` at the
    end of the stream. One utterance per instance (push-to-talk records one at a time).
    `continues` and `finished` (each () -> bool) judge a pause by what has been heard (see the
    module docstring): `continues` at most once per pause, `finished` at each chunk of its window."""

    def __init__(self, config: VadConfig | None = None,
                 continues: Callable[[], bool] | None = None,
                 finished: Callable[[], bool] | None = None,
                 babble_level: float | None = None) -> None:
        self.config = config or VadConfig()
        c = self.config
        self.continues, self.finished = continues, finished
        self.known_babble = babble_level  # the noise is known to be babble (`late_babble`)
        self.lead_sure = False  # enough was heard before the start to trust a steady verdict
        self.holding = False  # this pause may last up to continue_hangover_ms
        self.floor = c.noise_floor_dbfs
        self.rise = CHUNK_S / c.floor_rise_s
        self.pre_roll: deque[np.ndarray] = deque(maxlen=max(1, c.pre_roll_ms // CHUNK_MS))
        self.noise_band_levels: deque[float] = deque(maxlen=BABBLE_HISTORY_CHUNKS)
        self.babble_level: float | None = None  # speech-band threshold in speech-like noise
        self.candidate: list[np.ndarray] = []  # loud chunks not yet confirmed as a start
        self.taken: list[np.ndarray] = []
        self.taken_band: list[float] = []  # the speech-band level of each chunk taken
        self.index = 0  # chunks seen
        self.start_index: int | None = None
        self.last_voiced: int | None = None  # index of the last chunk above the stop threshold
        self.voiced_chunks = 0
        self.voiced_power = 0.0
        self.peak = -120.0
        self.result: Utterance | None = None
        self.hangover_chunks = max(1, round(c.hangover_ms / CHUNK_MS))
        self.finished_chunks = max(1, round(c.finished_hangover_ms / CHUNK_MS))
        self.continue_chunks = max(self.hangover_chunks, round(c.continue_hangover_ms / CHUNK_MS))

    @property
    def in_speech(self) -> bool:
        return self.start_index is not None

    @property
    def pausing(self) -> bool:
        """In an utterance, and the last chunk was below the stop threshold."""
        return self.in_speech and self.last_voiced is not None and self.last_voiced < self.index - 1

    @property
    def noise_floor_dbfs(self) -> float:
        return self.floor if self.floor is not None else self.config.min_level_dbfs

    def _update_floor(self, level: float) -> None:
        if self.config.noise_floor_dbfs is not None:
            return
        if level < DIGITAL_SILENCE_DBFS < (self.floor or -math.inf):
            return  # a dropout in a room that has a floor: the room is as loud as before
        if self.floor is None or level < self.floor:
            self.floor = level
        else:
            self.floor += self.rise * (level - self.floor)

    def _end(self, reason: EndReason, held: bool = False) -> Utterance:
        seconds = lambda i: None if i is None else i * CHUNK_S  # noqa: E731
        samples = np.concatenate(self.taken) if self.taken else np.empty(0, np.int16)
        speech_end = None if self.last_voiced is None else (self.last_voiced + 1) * CHUNK_S
        speech = (10 * math.log10(self.voiced_power / self.voiced_chunks)
                  if self.in_speech and self.voiced_chunks and self.voiced_power > 0 else None)
        self.result = Utterance(samples=samples, reason=reason, start_s=seconds(self.start_index),
                                speech_end_s=speech_end if self.in_speech else None,
                                end_s=self.index * CHUNK_S, noise_floor_dbfs=self.noise_floor_dbfs,
                                peak_dbfs=self.peak, speech_dbfs=speech, held=held,
                                speech_like_noise=self.babble_level is not None)
        return self.result

    def push(self, chunk: np.ndarray) -> Step:
        if self.result is not None:
            return Step(feed=[], ended=self.result)
        c = self.config
        level = chunk_energy_dbfs(chunk)
        self.index += 1
        if self.floor is None:  # the first chunk is taken as background (the user starts
            self.floor = level  # speaking after pressing the button, not during)
        floor = self.noise_floor_dbfs
        if not self.in_speech:
            loud = level >= max(floor + c.start_margin_db, c.min_level_dbfs)
            if loud:
                self.candidate.append(chunk)
                if len(self.candidate) >= c.start_chunks:
                    self.babble_level = self.known_babble
                    if self.babble_level is None:
                        self.babble_level = self._babble_level()
                    self.start_index = self.index - len(self.candidate)
                    self.last_voiced = self.index - 1
                    self.voiced_chunks = len(self.candidate)
                    self.voiced_power = sum(10 ** (chunk_energy_dbfs(x) / 10) for x in self.candidate)
                    self.peak = level
                    self.taken = list(self.pre_roll) + self.candidate
                    self.taken_band = [speech_band_dbfs(x) for x in self.taken]
                    feed = self.taken.copy()
                    self.candidate = []
                    return Step(feed=feed, started=True)
                return Step(feed=[])
            for pending in self.candidate:  # a burst too short to start: it was noise
                self.pre_roll.append(pending)
                self.noise_band_levels.append(speech_band_dbfs(pending))
            self.candidate = []
            self.noise_band_levels.append(speech_band_dbfs(chunk))
            self._update_floor(level)
            self.pre_roll.append(chunk)
            timeout = c.no_speech_timeout_s
            if timeout is not None and self.index * CHUNK_S >= timeout:
                return Step(feed=[], ended=self._end(EndReason.NO_SPEECH))
            return Step(feed=[])
        self.taken.append(chunk)
        self.taken_band.append(speech_band_dbfs(chunk))
        self.peak = max(self.peak, level)
        if level >= max(floor + c.stop_margin_db, c.min_level_dbfs) and (
                self.babble_level is None or self.taken_band[-1] >= self.babble_level):
            self.last_voiced = self.index - 1
            self.voiced_chunks += 1
            self.voiced_power += 10 ** (level / 10)
            self.holding = False  # speech resumed: its next pause is judged afresh
        ended = None
        pause = self.index - 1 - self.last_voiced  # chunks since the last voiced one
        if pause and self.voiced_chunks * CHUNK_MS >= c.min_speech_ms and self._pause_ends(pause):
            ended = self._end(EndReason.SILENCE, held=self.holding)
        elif pause >= self.hangover_chunks and self.voiced_chunks * CHUNK_MS < c.min_speech_ms:
            return self._restart(chunk)
        elif self._babble_after_command():
            ended = self._end(EndReason.BABBLE)
        elif (self.index - self.start_index) * CHUNK_S >= c.max_utterance_s:
            ended = self._end(EndReason.MAX_LENGTH)
        return Step(feed=[chunk], ended=ended)

    def _babble_level(self) -> float | None:
        """The speech-band level speech must keep in speech-like noise (None: steady noise, or
        too little heard before the start to tell)."""
        c = self.config
        # the last chunks before the start may hold the first, soft sound of the speech itself
        levels = np.array(self.noise_band_levels)[:-BABBLE_ONSET_CHUNKS]
        self.lead_sure = len(levels) >= c.babble_sure_chunks
        if len(levels) < c.babble_chunks:
            return None
        return babble_threshold(levels, c)

    def late_babble(self) -> tuple[float, list[np.ndarray]] | None:
        """After an utterance that never paused (it ran to the end of the stream or to
        `max_utterance_s`) with too little heard before it to be sure the noise was steady: is
        the noise after its words babble? Then the speech-band threshold it implies and the
        chunks it was judged on (babble alone, for its spectrum); None otherwise. (Babble keeps
        the VAD open, so the end of such an utterance is the babble after the command.)"""
        u = self.result
        if (u is None or not u.heard_speech or self.babble_level is not None or self.lead_sure
                or u.reason not in (EndReason.END_OF_STREAM, EndReason.MAX_LENGTH,
                                    EndReason.BABBLE)):
            return None
        return self._babble_tail()

    def _babble_tail(self) -> tuple[float, list[np.ndarray]] | None:
        """Are the last `babble_tail_chunks` taken babble after the words: 3-15 dB below the
        utterance and speech-like? Then its threshold and those chunks; None otherwise."""
        c = self.config
        if len(self.taken) < 2 * c.babble_tail_chunks:
            return None
        levels = np.array(self.taken_band[-c.babble_tail_chunks:])
        below = float(np.percentile(self.taken_band, 90)) - float(np.percentile(levels, 90))
        if not c.babble_tail_below_db[0] <= below <= c.babble_tail_below_db[1]:
            return None
        level = babble_threshold(levels, c)
        return None if level is None else (level, self.taken[-c.babble_tail_chunks:])

    def _babble_after_command(self) -> bool:
        """While an utterance that never paused goes on, with too little heard before it to
        judge the noise: do its last chunks look like babble after a whole command that nothing
        can continue? (Checked every BABBLE_CHECK_CHUNKS; then it ends here, not at the end of
        the stream or `max_utterance_s`, and `late_babble` judges it.)"""
        return (self.babble_level is None and not self.lead_sure and self.finished is not None
                and (self.index - self.start_index) % BABBLE_CHECK_CHUNKS == 0
                and self.voiced_chunks * CHUNK_MS >= self.config.min_speech_ms
                and self._babble_tail() is not None and self.finished())

    def _pause_ends(self, pause: int) -> bool:
        """Does a pause of `pause` chunks end the utterance? (The rule of the module docstring.)"""
        if self.holding:
            return pause >= self.continue_chunks
        if (self.finished_chunks <= pause < self.hangover_chunks
                and self.finished is not None and self.finished()):
            return True
        if pause == self.hangover_chunks and self.continues is not None and self.continues():
            self.holding = True
            return self.continue_chunks == self.hangover_chunks
        return pause >= self.hangover_chunks

    def _restart(self, chunk: np.ndarray) -> Step:
        """A click too short to be speech: forget it and wait again (the recogniser is told to
        reset by `Step.started` on the next real start)."""
        tail = self.taken[-self.pre_roll.maxlen:]
        self.pre_roll.clear()
        self.pre_roll.extend(tail)
        self.noise_band_levels.extend(speech_band_dbfs(x) for x in self.taken)
        self.babble_level = None
        self.taken, self.start_index, self.last_voiced, self.voiced_chunks = [], None, None, 0
        self.taken_band = []
        self.voiced_power = 0.0
        self.peak = -120.0
        return Step(feed=[], started=False)

    def finish(self) -> Utterance:
        """End of the stream: the utterance so far (or 'no speech')."""
        if self.result is not None:
            return self.result
        if self.in_speech and self.voiced_chunks * CHUNK_MS < self.config.min_speech_ms:
            self.taken, self.start_index, self.last_voiced = [], None, None
        return self._end(EndReason.END_OF_STREAM)
