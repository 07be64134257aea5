"""One utterance from chunks to a parsed command: VAD -> two recognisers -> nlu's choice and parse.

This is the single path both sources use (§4: record while the signal is strong, recognise, take
the most likely hypothesis, hand the text to the parser). `Transcriber.hear_chunks()` takes any
iterator of 16 kHz chunks (a file from `voice/replay.py`, the microphone from `voice/recorder.py`),
feeds the recognisers while the utterance is spoken, hands their hypotheses to `nlu.ranking`,
which chooses one and parses it, and returns a `Heard` value that carries that command (nothing
parses the transcript again). Not understood is a value (`heard.command.understood is False`),
never an exception.

A pause ends the utterance by what the grammar recogniser has heard so far (voice/endpointer.py):
a whole command that nothing can continue ends soon after its last word, words that can still go
on ("turn to your right", "say") are waited for up to `VadConfig.continue_hangover_ms`. Microphone,
file replay and audio received over zenoh all come through `hear_chunks`, so all are endpointed
alike, and all pass through the same front end (`FrontEnd`) on their way to the recognisers:
dereverberation in a room found reverberant (voice/dereverb.py), or, in noise the VAD found
speech-like (babble), that noise's spectrum subtracted (voice/babble.py), or, in other noise above
a quiet room's floor, a Wiener gain against it (voice/denoise.py), then the streaming gain
(voice/level.py). Babble found only at the end of an utterance that never paused
(`Endpointer.late_babble`) has its chunks endpointed and decoded a second time, with it known.
"""

from __future__ import annotations

import os
import time
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from api.errors import AudioError
from nlu.hypotheses import Hypothesis
from nlu.parser import Command
from nlu.ranking import Decoder, nothing_heard, vote
from voice.babble import BabbleConfig, BabbleSuppressor
from voice.chunks import CHUNK_S
from voice.denoise import DenoiseConfig, NoiseSuppressor
from voice.dereverb import Dereverberator, DereverbConfig
from voice.endpointer import BABBLE_ONSET_CHUNKS, Endpointer, Utterance, VadConfig
from voice.fsg import command_continues, command_finished
from voice.level import Leveller, LevelConfig
from voice.recogniser import GRAMMAR_LEADS_MS, CommandRecogniser


@dataclass(frozen=True)
class Heard:
    """What was heard in one utterance and what it means."""

    transcript: str  # the text the command was parsed from
    confidence: float | None  # the chosen hypothesis's share of the N-best (0..1)
    alternatives: list[dict]  # [{"transcript", "confidence"}], best first ("did you mean ...?")
    decoder: Decoder
    command: Command  # the parsed `transcript`, parsed once (by nlu.ranking)
    utterance: Utterance
    grammar: list[Hypothesis] = field(default_factory=list, repr=False)  # raw N-best lists
    free: list[Hypothesis] = field(default_factory=list, repr=False)
    compute_s: float = 0.0  # wall time from the VAD's end decision to the parsed command
    source: str | None = None
    options: tuple[Command, ...] = ()  # near-equal readings to ask about (`nlu.ranking.Choice`)
    front_end: str | None = None  # what the front end did besides levelling (`FrontEnd.applied`)

    @property
    def hangover_s(self) -> float | None:
        """From the end of speech to the end decision (the VAD's hangover, or less at end of file)."""
        u = self.utterance
        return None if u.speech_end_s is None else max(0.0, u.end_s - u.speech_end_s)

    def to_dict(self) -> dict:
        """The JSON line `teachbot hear` prints: `command` is exactly `teachbot parse`'s output for
        `transcript`; `heard` and `audio` add the raw hypotheses and the VAD's timing."""
        u = self.utterance
        out = {
            "file": self.source,
            "transcript": self.transcript,
            "confidence": self.confidence,
            "alternatives": self.alternatives,
            "decoder": str(self.decoder),
            "command": self.command.to_dict(),
            "heard": {"grammar": self.grammar[0].text if self.grammar else None,
                      "free": self.free[0].text if self.free else None},
            "audio": {"speech": u.heard_speech, "start_s": _r(u.start_s),
                      "speech_end_s": _r(u.speech_end_s), "end_s": _r(u.end_s),
                      "end_reason": str(u.reason), "held": u.held,
                      "noise_floor_dbfs": _r(u.noise_floor_dbfs, 1), "snr_db": _r(u.snr_db, 1),
                      "front_end": self.front_end},
        }
        if self.options:
            out["options"] = [c.to_dict() for c in self.options]
        return out


def _r(value: float | None, digits: int = 3) -> float | None:
    return None if value is None else round(value, digits)


class FrontEnd:
    """What one utterance's chunks pass through before the recognisers: dereverberation
    (voice/dereverb.py), then the streaming gain (voice/level.py); either may be off. In noise,
    instead of the dereverberation (noisy speech is never judged reverberant): in speech-like
    noise (`babble`: the noise chunks before the speech, when the VAD found them speech-like) the
    babble's spectrum is subtracted (voice/babble.py); in other noise (`steady`: the chunks before
    the speech, when their floor is above `denoise.min_floor_dbfs`) a Wiener gain suppresses it
    (voice/denoise.py)."""

    def __init__(self, dereverb: DereverbConfig | None, level: LevelConfig | None,
                 held_ms: int, floor_dbfs: float, babble: list[np.ndarray] | None = None,
                 babble_config: BabbleConfig | None = None,
                 steady: list[np.ndarray] | None = None,
                 denoise: DenoiseConfig | None = None) -> None:
        self.leveller = None if level is None else Leveller(level, held_ms)
        self.suppressor: BabbleSuppressor | NoiseSuppressor | None = None
        if babble is not None:
            self.suppressor = BabbleSuppressor(babble, babble_config)
        elif steady and denoise is not None and floor_dbfs > denoise.min_floor_dbfs:
            self.suppressor = NoiseSuppressor(steady, denoise)
        self.dereverberator = None if dereverb is None or self.suppressor is not None else \
            Dereverberator(dereverb, floor_dbfs)  # one or the other

    @property
    def applied(self) -> str | None:
        """What this front end does besides levelling: "babble" or "steady noise" (suppressed),
        "dereverberation" (a room judged reverberant), or None."""
        if isinstance(self.suppressor, BabbleSuppressor):
            return "babble"
        if self.suppressor is not None:
            return "steady noise"
        if self.dereverberator is not None and self.dereverberator.reverberant:
            return "dereverberation"
        return None

    def push(self, chunk: np.ndarray) -> list[np.ndarray]:
        stage = self.suppressor or self.dereverberator
        return self._level([chunk] if stage is None else stage.push(chunk))

    def release(self) -> list[np.ndarray]:
        """At a pause: what was held back for judging the room (the recognisers need the words
        before a pause to tell whether the command goes on)."""
        return self._level([] if self.dereverberator is None else self.dereverberator.release())

    def flush(self) -> list[np.ndarray]:
        stage = self.suppressor or self.dereverberator
        out = self._level([] if stage is None else stage.flush())
        return out + ([] if self.leveller is None else self.leveller.flush())

    def _level(self, pieces: list[np.ndarray]) -> list[np.ndarray]:
        if self.leveller is None:
            return pieces
        return [ready for piece in pieces for ready in self.leveller.push(piece)]


class Transcriber:
    """VAD settings + the two recognisers; `hear_chunks`, `hear_file`. Open it once (loading the
    model takes ~1 s) and hear many utterances with it; not thread-safe (one per thread)."""

    def __init__(self, model_path: str | os.PathLike | None = None, vad: VadConfig | None = None,
                 grammar: bool = True, free: bool = True,
                 leads_ms: tuple[int, ...] = GRAMMAR_LEADS_MS,
                 level: LevelConfig | None = LevelConfig(),
                 dereverb: DereverbConfig | None = DereverbConfig(),
                 babble: BabbleConfig | None = BabbleConfig(),
                 denoise: DenoiseConfig | None = DenoiseConfig()) -> None:
        self.vad = vad or VadConfig()
        self.level = level  # None: the recognisers get the input as it is
        self.dereverb = dereverb  # None: no dereverberation
        self.babble = babble  # None: no babble suppression
        self.denoise = denoise  # None: no steady-noise suppression
        self.recogniser = CommandRecogniser(model_path, grammar=grammar, free=free, leads_ms=leads_ms)

    def open(self) -> "Transcriber":
        self.recogniser.open()
        return self

    def __enter__(self) -> "Transcriber":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.recogniser.__exit__(*exc)

    def hear_chunks(self, chunks: Iterable[np.ndarray], source: str | None = None,
                    vad: VadConfig | None = None, on_start=None) -> Heard:
        """Endpoint and recognise one utterance from `chunks` (stops reading at its end).

        Babble found only after the words (`Endpointer.late_babble`: too little noise before
        them to judge it, and the utterance never paused) is handled as if found before them: the
        chunks heard are endpointed and decoded again with that babble's threshold and spectrum.
        Only then is the audio decoded twice (`Heard.compute_s` counts the second pass; the
        utterance is the second pass's); every other utterance is decoded once."""
        vad = vad or self.vad
        # the stream so far, for that second pass (bounded: a stream may wait long for speech)
        heard: deque[np.ndarray] = deque(maxlen=round((vad.max_utterance_s + 1.0) / CHUNK_S))

        def kept(stream):
            for chunk in stream:
                heard.append(chunk)
                yield chunk

        endpointer, front, fed = self._endpoint(kept(chunks), vad, on_start)
        late = endpointer.late_babble() if self.babble is not None and fed else None
        if late is not None:
            self.recogniser.sync()
            decided = time.perf_counter()  # the second pass is part of the compute
            level, noise = late
            endpointer, front, fed = self._endpoint(iter(heard), vad, None, level, noise)
        utterance = endpointer.finish()  # set by the pass: its result
        for ready in ([] if front is None else front.flush()):
            self.recogniser.accept(ready)
        self.recogniser.sync()  # replay feeds faster than real time; live audio is decoded by now
        if late is None:
            decided = time.perf_counter()
        grammar, free = [], []
        if utterance.heard_speech and fed:
            readings, free = self.recogniser.finish()
            choice, index = vote(readings, free)
            grammar = readings[index] if readings else []
        else:
            self.recogniser.reset()
            choice = nothing_heard()
        compute = time.perf_counter() - decided
        return Heard(transcript=choice.transcript, confidence=choice.confidence,
                     alternatives=choice.alternatives, decoder=choice.decoder,
                     command=choice.command,
                     utterance=utterance, grammar=grammar, free=free, compute_s=compute,
                     source=source, options=choice.options,
                     front_end=None if front is None else front.applied)

    def _endpoint(self, chunks: Iterable[np.ndarray], vad: VadConfig, on_start,
                  babble_level: float | None = None,
                  babble_noise: list[np.ndarray] | None = None
                  ) -> tuple[Endpointer, FrontEnd | None, bool]:
        """One pass of the VAD over `chunks`, feeding the recognisers through the front end until
        the utterance ends (then `endpointer.result` is set, or the chunks ran out): (endpointer,
        front end to flush, whether anything was fed). `babble_level` and `babble_noise`: the
        noise is known to be babble, with this threshold and these chunks of it alone."""
        endpointer = Endpointer(vad, continues=self._continues, finished=self._finished,
                                babble_level=babble_level)
        fed = False
        front: FrontEnd | None = None
        # the chunks up to the start, for measuring steady noise (without the speech's onset)
        before: deque[np.ndarray] = deque(maxlen=(self.denoise.noise_chunks if self.denoise else 0)
                                          + vad.start_chunks + BABBLE_ONSET_CHUNKS)
        for chunk in chunks:
            before.append(chunk)
            step = endpointer.push(chunk)
            if step.started:
                self.recogniser.reset()  # a click dropped earlier may have been fed
                fed = True
                onset = vad.start_chunks + BABBLE_ONSET_CHUNKS
                noise = babble_noise
                if noise is None and self.babble is not None and endpointer.babble_level is not None:
                    noise = step.feed[:-onset]
                front = FrontEnd(self.dereverb, self.level, vad.pre_roll_ms,
                                 max(endpointer.noise_floor_dbfs, vad.min_level_dbfs),
                                 noise or None, self.babble,
                                 steady=list(before)[:-onset], denoise=self.denoise)
                if on_start is not None:
                    on_start()
            for piece in step.feed:
                for ready in front.push(piece):
                    self.recogniser.accept(ready)
            if front is not None and endpointer.pausing:
                for ready in front.release():
                    self.recogniser.accept(ready)
            if step.ended is not None:
                break
        endpointer.finish()  # the chunks ran out: the utterance so far (else a no-op)
        return endpointer, front, fed

    def _continues(self) -> bool:
        """Can the words heard so far still go on into a different command?"""
        text = self.recogniser.heard_so_far()
        return text is not None and command_continues(text)

    def _finished(self) -> bool:
        """Are the words heard so far a whole command that nothing can continue?"""
        text = self.recogniser.heard_so_far()
        return text is not None and command_finished(text)

    def hear_file(self, path: str | os.PathLike, vad: VadConfig | None = None) -> Heard:
        """Replay an audio file through the same VAD and recognisers (the first utterance in it)."""
        from voice.replay import file_chunks

        return self.hear_chunks(file_chunks(path), source=str(path), vad=vad)

    def hear_bytes(self, data: bytes, name: str = "<audio bytes>", vad: VadConfig | None = None) -> Heard:
        """The same for in-memory file bytes (e.g. WAV bytes received over zenoh); anything but
        bytes is refused (a string is never taken for a path)."""
        from voice.replay import AUDIO_BYTES, file_chunks

        if not isinstance(data, AUDIO_BYTES):
            raise AudioError(f"{name}: expected the bytes of an audio file, got {type(data).__name__}")
        return self.hear_chunks(file_chunks(data, name=name), source=name, vad=vad)

