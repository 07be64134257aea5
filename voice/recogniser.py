"""Offline speech recognition fitted to the command language: two Vosk recognisers, one stream.

The paper (§4) sends the recording to Google and takes "the hypothesis with the maximum likelihood
value". We decode offline with Vosk's streaming `KaldiRecognizer` at 16 kHz, twice:

* the **grammar** recogniser only knows the command language: a finite-state grammar of its
  sentences composed from `nlu`'s one vocabulary table (voice/fsg.py), with `[unk]` for any
  other word, so a new keyword is heard as soon as it is parsed. It is far more robust than free
  decoding, and cheaper (bench/voice_bench.py);
* the **free** recogniser knows all of English. It serves the open-vocabulary payloads: the text
  after "say" / "talk" and the task name after "save" / "load" / "run" / "correct".

Both get every chunk of the utterance while it is spoken, so after the VAD's hangover only their
final decode remains. During a pause the unshifted grammar decoder's words so far
(`heard_so_far`) tell the endpointer whether the command can still go on (voice/fsg.py). Vosk's
own endpointing is off (`voice.model.NO_ENDPOINT_RULES`): one utterance is one segment, decoded
from the grammar's start once. The grammar recogniser reads the utterance three times, at the acoustic
model's three frame shifts (GRAMMAR_LEADS_MS). `finish()` returns every reading's N-best list
and the free one's, as `nlu.hypotheses.Hypothesis` lists: `nlu.ranking.vote()` chooses among
them by what they parse to.

Each recogniser returns its N-best list (`SetMaxAlternatives`). With alternatives on, Vosk's JSON
is `{"alternatives": [{"text", "confidence", "result": [{"word", "start", "end"}]}]}` and carries
no per-word `conf`; the `confidence` is a total lattice score (higher is better), so we report the
softmax of the N-best scores: the best hypothesis's share, in [0, 1] (`nlu.hypotheses.posteriors`).

Decoding is deterministic: the same audio gives the same hypotheses, in any order and on any
thread. Kaldi's own dither (noise added to every frame) draws from a generator shared by the whole
process, so it is switched off in the model folders we load and each decoder adds the same noise
from its own generator, restarted at every utterance (`voice.model.decoding_overrides`).
"""

from __future__ import annotations

import json
import weakref
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from nlu.hypotheses import Hypothesis, Word
from voice.chunks import SAMPLE_RATE_HZ

MAX_ALTERNATIVES = 12
DITHER_SEED = 0  # each utterance's dither noise starts from this seed (one file, one answer)
# The grammar recogniser decodes each utterance three times, the audio led by 0, 10 and 20 ms of
# silence: the acoustic model emits one output per 30 ms (frame subsampling 3) and was trained on
# all three frame shifts (Kaldi's chain examples), so each is an equally valid reading; which one
# the audio happens to start on decided near ties ("nine" heard as "eight" on one shift, "nine" on
# the other two). The command most shifts agree on is taken (`nlu.ranking.vote`).
GRAMMAR_LEADS_MS = (0, 10, 20)


def _segment_hypotheses(result_json: str, offset_s: float = 0.0) -> list[Hypothesis]:
    data = json.loads(result_json)
    alternatives = data.get("alternatives")
    if alternatives is None:  # SetMaxAlternatives(0): the 1-best shape {"text", "result"}
        alternatives = [{"text": data.get("text", ""), "confidence": 0.0,
                         "result": data.get("result", [])}]
    out = []
    for alt in alternatives:
        words = alt.get("result")
        if words is None:  # older shapes: text only
            words = [{"word": w, "start": 0.0, "end": 0.0} for w in alt.get("text", "").split()]
        out.append(Hypothesis(
            words=tuple(Word(w["word"], float(w.get("start", 0.0)) + offset_s,
                             float(w.get("end", 0.0)) + offset_s) for w in words),
            score=float(alt.get("confidence", 0.0))))
    return [h for h in out if h.words] or ([out[0]] if out else [])


def _join_segments(segments: list[list[Hypothesis]], n: int) -> list[Hypothesis]:
    """N-best of an utterance Vosk split into segments: the i-th joins each segment's i-th best."""
    segments = [s for s in segments if s and s[0].words]
    if not segments:
        return []
    width = min(n, max(len(s) for s in segments))
    return [Hypothesis(words=sum((s[min(i, len(s) - 1)].words for s in segments), ()),
                       score=sum(s[min(i, len(s) - 1)].score for s in segments))
            for i in range(width)]


class VoskDecoder:
    """One streaming `KaldiRecognizer` for one utterance at a time: `accept(chunk)` while it is
    spoken, `finish()` for its N-best list, then reusable. The model decides what it can hear:
    the real one (free), or a grammar model folder (voice/fsg.py)."""

    def __init__(self, model, max_alternatives: int = MAX_ALTERNATIVES, dither: float = 0.0,
                 lead_ms: int = 0) -> None:
        import vosk

        self.max_alternatives = max_alternatives
        self.recognizer = vosk.KaldiRecognizer(model, SAMPLE_RATE_HZ)
        self.recognizer.SetWords(True)
        self.recognizer.SetMaxAlternatives(max_alternatives)
        self.segments: list[list[Hypothesis]] = []
        # Kaldi's dither, added here (the model's is off): Gaussian, `dither` sample units
        self.dither = dither
        self.noise = np.random.default_rng(DITHER_SEED)
        # silence fed before each utterance (a frame shift, GRAMMAR_LEADS_MS); times exclude it
        self.lead_ms = lead_ms
        self.lead = np.zeros(SAMPLE_RATE_HZ * lead_ms // 1000, dtype=np.int16)
        self.lead_pending = True

    def reset(self) -> None:
        # Vosk's Reset() only ends the search: the feature pipeline (the i-vector and CMVN
        # statistics) and the frame count go on into the next utterance, so audio the VAD threw
        # away (a click, noise) changed how the next command was heard. A final result drops
        # them: feed nothing, so that the recogniser is running, and finish.
        self.recognizer.AcceptWaveform(b"")
        self.recognizer.FinalResult()
        self.segments = []
        self.noise = np.random.default_rng(DITHER_SEED)
        self.lead_pending = True

    def accept(self, chunk: np.ndarray) -> None:
        if self.lead_pending:
            self.lead_pending = False
            if len(self.lead):
                chunk = np.concatenate([self.lead, np.asarray(chunk, dtype=np.int16)])
        if self.dither:
            noisy = chunk + self.dither * self.noise.standard_normal(len(chunk), dtype=np.float32)
            chunk = np.clip(np.rint(noisy), -32768, 32767)
        # Vosk ends a segment at its own endpoint (a long pause); keep every segment.
        if self.recognizer.AcceptWaveform(np.ascontiguousarray(chunk, dtype=np.int16).tobytes()):
            self.segments.append(_segment_hypotheses(self.recognizer.Result(), -self.lead_ms / 1000))

    def heard_so_far(self) -> str:
        """The words decoded so far: every segment's best and the partial result."""
        partial = json.loads(self.recognizer.PartialResult()).get("partial", "")
        return " ".join([*(s[0].text for s in self.segments if s and s[0].words), partial]).strip()

    def finish(self) -> list[Hypothesis]:
        self.segments.append(_segment_hypotheses(self.recognizer.FinalResult(), -self.lead_ms / 1000))
        result = _join_segments(self.segments, self.max_alternatives)
        self.segments = []
        self.lead_pending = True
        return result


def _shut_down(workers) -> None:
    for worker in workers:
        worker.shutdown(wait=False)


class CommandRecogniser:
    """The grammar and free recognisers fed the same chunks; one utterance at a time.

    `open()` builds the recognisers (the model itself is loaded once per process by
    `voice.model.load_model`); `reset()` starts an utterance; `accept(chunk)`; `finish()` gives
    the N-best lists. The grammar recogniser is one decoder per frame shift (`leads_ms`, see
    GRAMMAR_LEADS_MS). `grammar=False` or a model without a lookahead graph gives free-only
    decoding; `free=False` grammar-only (used by the benchmark to compare the paths)."""

    def __init__(self, model_path=None, grammar: bool = True, free: bool = True,
                 leads_ms: tuple[int, ...] = GRAMMAR_LEADS_MS) -> None:
        self.model_path = model_path
        self.use_grammar, self.use_free = grammar, free
        self.leads_ms = tuple(leads_ms)
        self.grammar_decoders: list[VoskDecoder] = []
        self.free_decoder: VoskDecoder | None = None
        self.missing_words: list[str] = []  # grammar words the model cannot say (left out)
        # each decoder on its own worker thread: all decode the same chunks at once, on the
        # machine's cores, and each one's calls run in the order they were made
        self._workers: dict[str, ThreadPoolExecutor] = {}
        self._queued: list[Future] = []  # accepted chunks not yet checked for errors

    @property
    def grammar_decoder(self) -> VoskDecoder | None:
        """The grammar decoder without lead (the first frame shift)."""
        return self.grammar_decoders[0] if self.grammar_decoders else None

    def open(self) -> "CommandRecogniser":
        from voice.fsg import grammar_model_dir
        from voice.model import decoding_model_dir, find_model, load_model, supports_grammar

        path = find_model(self.model_path)
        free_dir, dither = decoding_model_dir(path)  # the model, Kaldi's dither off
        model = load_model(free_dir)
        if self.use_grammar and supports_grammar(path):
            grammar_dir, self.missing_words = grammar_model_dir(path, model)
            grammar_model = load_model(grammar_dir)
            self.grammar_decoders = [VoskDecoder(grammar_model, dither=dither, lead_ms=lead)
                                     for lead in self.leads_ms]
        if self.use_free or not self.grammar_decoders:
            self.free_decoder = VoskDecoder(model, dither=dither)
        self._workers = {kind: ThreadPoolExecutor(1, thread_name_prefix=f"vosk-{kind}")
                         for kind in self._decoders()}
        # the threads end with the recogniser, closed or not
        weakref.finalize(self, _shut_down, list(self._workers.values()))
        return self

    def __enter__(self) -> "CommandRecogniser":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        _shut_down(self._workers.values())
        self._workers = {}
        self.grammar_decoders, self.free_decoder = [], None

    def _decoders(self) -> dict[str, VoskDecoder]:
        """{"grammar": ..., "grammar+10ms": ..., "free": ...}: the decoders there are."""
        decoders = {"grammar" + (f"+{d.lead_ms}ms" if d.lead_ms else ""): d
                    for d in self.grammar_decoders}
        if self.free_decoder is not None:
            decoders["free"] = self.free_decoder
        return decoders

    def _each(self, method: str) -> dict[str, object]:
        """Run `method` on every decoder, each on its own thread behind the chunks queued
        there, and wait for all: {"grammar": result, "free": result}."""
        futures = {kind: self._workers[kind].submit(getattr(d, method))
                   for kind, d in self._decoders().items()}
        queued, self._queued = self._queued, []
        for future in queued:
            future.result()  # an error while decoding a chunk is raised here
        return {kind: future.result() for kind, future in futures.items()}

    def reset(self) -> None:
        self._each("reset")

    def accept(self, chunk: np.ndarray) -> None:
        """Queue the chunk for every decoder and return at once (see `sync`)."""
        for kind, decoder in self._decoders().items():
            self._queued.append(self._workers[kind].submit(decoder.accept, chunk))

    def sync(self) -> None:
        """Wait until every chunk accepted so far is decoded (live audio never waits here: all
        four decoders together run several times faster than real time on two cores)."""
        for future in self._queued:
            future.result()
        self._queued = []

    def heard_so_far(self) -> str | None:
        """The unshifted grammar decoder's words so far (as the grammar writes them, `[unk]`
        included), asked on its own thread behind the chunks queued there; None without a grammar
        recogniser. The endpointer asks it during a pause (is this the end of a command?)."""
        decoder = self.grammar_decoder
        if decoder is None:
            return None
        return self._workers["grammar"].submit(decoder.heard_so_far).result()

    def finish(self) -> tuple[list[list[Hypothesis]], list[Hypothesis]]:
        """([grammar N-best per frame shift], free N-best); an absent recogniser gives [] (no
        grammar readings, or no free hypotheses). All decode at once."""
        results = self._each("finish")
        readings = [results[kind] for kind in self._decoders() if kind.startswith("grammar")]
        return readings, results.get("free", [])
