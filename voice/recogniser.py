"""Offline speech recognition fitted to the command language: two Vosk recognisers, one stream.

The paper (§4) sends the recording to Google and takes "the hypothesis with the maximum likelihood
value". We decode offline with Vosk's streaming `KaldiRecognizer` at 16 kHz, twice:

* the **grammar** recogniser only knows the command language: a finite-state grammar of its
  sentences composed from `nlu`'s one vocabulary table (voice/fsg.py), with `[unk]` for any
  other word, so a new keyword is heard as soon as it is parsed. It is far more robust than free
  decoding, and cheaper (bench/voice_bench.py);
* the **free** recogniser knows all of English. It serves the open-vocabulary payloads: the text
  after "say" / "talk" and the task name after "save" / "load" / "run".

Both get every chunk of the utterance while it is spoken, so after the VAD's hangover only their
final decode remains. The grammar recogniser reads the utterance three times, at the acoustic
model's three frame shifts (GRAMMAR_LEADS_MS). For each reading `choose()` picks by the parsed
command (README "two recognisers"), and `vote()` takes the command most readings agree on:

1. the grammar's best hypothesis is parsed; if it is a say/save/load/run command, its words up to
   the keyword are kept and the free recogniser's words spoken after the keyword's end time are
   spliced on (decoder "grammar+free");
2. otherwise, if most of the grammar's words are `[unk]`, the speech is out of vocabulary
   ("what time is it"): not understood, whatever words grammar mode forced onto the rest
   (decoder "free": the free transcript is shown when it parses as not understood too);
3. otherwise the grammar transcript, `[unk]` dropped, is the command (decoder "grammar"), unless
   the free recogniser heard a sentence, no word of it resembles a content word of the command's,
   and it fits the audio clearly better (its lattice score leads by FREE_VETO_MARGIN_PER_S per
   second of speech): then the grammar forced out-of-vocabulary speech onto its words, and the
   utterance is not understood (as in 2).

Each recogniser returns its N-best list (`SetMaxAlternatives`). With alternatives on, Vosk's JSON
is `{"alternatives": [{"text", "confidence", "result": [{"word", "start", "end"}]}]}` and carries
no per-word `conf`; the `confidence` is a total lattice score (higher is better), so we report the
softmax of the N-best scores: the best hypothesis's share, in [0, 1].

Decoding is deterministic: the same audio gives the same hypotheses, in any order and on any
thread. Kaldi's own dither (noise added to every frame) draws from a generator shared by the whole
process, so it is switched off in the model folders we load and each decoder adds the same noise
from its own generator, restarted at every utterance (`voice.model.decoding_overrides`).
"""

from __future__ import annotations

import json
import math
import re
import weakref
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from voice.chunks import SAMPLE_RATE_HZ

UNK = "[unk]"
MAX_ALTERNATIVES = 12
DITHER_SEED = 0  # each utterance's dither noise starts from this seed (one file, one answer)
# The grammar recogniser decodes each utterance three times, the audio led by 0, 10 and 20 ms of
# silence: the acoustic model emits one output per 30 ms (frame subsampling 3) and was trained on
# all three frame shifts (Kaldi's chain examples), so each is an equally valid reading; which one
# the audio happens to start on decided near ties ("nine" heard as "eight" on one shift, "nine" on
# the other two). The command most shifts agree on is taken (`vote`).
GRAMMAR_LEADS_MS = (0, 10, 20)
OOV_UNK_FRACTION = 0.5  # more than this share of [unk] in the grammar hypothesis: out of vocabulary
# The free recogniser vetoes a grammar command it shares no content word with only when its
# lattice score beats the grammar's by this much per second of speech: forced out-of-vocabulary
# speech fits the grammar badly (measured on audio_fixtures/: 12..42 per s for "what time is it"
# and the other negatives, clean to 10 dB), a command the free recogniser merely misheard fits it
# about as well (-14..+10 per s, e.g. "talk hello" heard as "thought the low").
FREE_VETO_MARGIN_PER_S = 11.0
MIN_ALTERNATIVE_SHARE = 0.02  # N-best entries below this share are never promoted
# commands with open-vocabulary text (and say)
PAYLOAD_KINDS = frozenset({"save", "load", "run", "correct"})
PAYLOAD_WORDS = frozenset({"say", "talk", "save", "load", "run", "correct"})


class Decoder(StrEnum):
    """Which recogniser decided the transcript (reported as `decoder` by `teachbot hear`)."""

    GRAMMAR = "grammar"
    FREE = "free"
    GRAMMAR_FREE = "grammar+free"  # grammar command, free-recogniser payload
    NONE = "none"  # nothing was heard


@dataclass(frozen=True)
class Word:
    """One recognised word with its time in seconds from the start of the utterance audio."""

    word: str
    start_s: float
    end_s: float


@dataclass(frozen=True)
class Hypothesis:
    """One entry of a recogniser's N-best list."""

    words: tuple[Word, ...]
    score: float  # Vosk's total lattice score (higher is better); summed over segments

    @property
    def text(self) -> str:
        return " ".join(w.word for w in self.words)

    @property
    def known_words(self) -> tuple[Word, ...]:
        return tuple(w for w in self.words if w.word != UNK)

    @property
    def unk_fraction(self) -> float:
        return 1.0 - len(self.known_words) / len(self.words) if self.words else 0.0


def posteriors(hypotheses: list[Hypothesis]) -> list[float]:
    """Softmax of the N-best scores: each hypothesis's share of the listed probability mass."""
    if not hypotheses:
        return []
    top = max(h.score for h in hypotheses)
    weights = [math.exp(h.score - top) for h in hypotheses]
    total = sum(weights)
    return [w / total for w in weights]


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

    def finish(self) -> list[Hypothesis]:
        self.segments.append(_segment_hypotheses(self.recognizer.FinalResult(), -self.lead_ms / 1000))
        result = _join_segments(self.segments, self.max_alternatives)
        self.segments = []
        self.lead_pending = True
        return result


_PRONOUN_I = re.compile(r"\b(i)('m|'d|'ll|'ve)?\b")


def truecase(text: str) -> str:
    """Vosk writes lower case; the English pronoun "I" is restored so a spoken say-payload reads
    as the typed one ("say I would like to order a cup of coffee")."""
    return _PRONOUN_I.sub(lambda m: "I" + (m.group(2) or ""), text)


@dataclass(frozen=True)
class Choice:
    """The chosen transcript and where it came from (see `choose`)."""

    transcript: str
    decoder: Decoder
    confidence: float | None
    alternatives: list[dict] = field(default_factory=list)


def _alternatives(hypotheses: list[Hypothesis]) -> list[dict]:
    shares = posteriors(hypotheses)
    seen, out = set(), []
    for h, p in zip(hypotheses, shares):
        text = truecase(" ".join(w.word for w in h.known_words))
        if text not in seen:
            seen.add(text)
            out.append({"transcript": text, "confidence": round(p, 4)})
    return out


def is_payload(command) -> bool:
    """Whether a parsed command carries open-vocabulary text: say/talk, or a task name."""
    if not command.understood:
        return False
    if str(command.kind) in PAYLOAD_KINDS:
        return True
    action = getattr(command, "action", None)
    return str(command.kind) == "action" and str(getattr(action, "primitive", "")) == "say"


def head_keyword(text: str):
    """The keyword that decides what command the text is ("turn", "while", "load"), or None."""
    from nlu.parser import HEADS, spot_keywords

    return next((spot.keyword for spot in spot_keywords(text.lower().split())
                 if spot.keyword in HEADS), None)


def open_slots(text: str) -> int:
    """How many parameters the words leave open: a unit without its number ("forward meter"),
    a landmark without its number ("until landmark visible"), "max" or "point" without what
    follows. The vocabulary is nlu's (units, landmark words, number words); a hypothesis with no
    open slot is a complete command and is preferred in the N-best (rule 1)."""
    from nlu.keywords import ANGLE_UNITS_RAD, DISTANCE_UNITS_M, WORDS, Keyword
    from nlu.numbers import HALF, POINT, SCALES, TEENS, TENS, UNITS

    numbers = {*UNITS, *TEENS, *TENS, *SCALES}
    words = text.lower().split()
    open_ = 0
    for i, w in enumerate(words):
        before = words[i - 1] if i else ""
        after = words[i + 1] if i + 1 < len(words) else ""
        if w in DISTANCE_UNITS_M or w in ANGLE_UNITS_RAD:
            open_ += not (before in numbers or before in (HALF, "a") or before.replace(".", "").isdigit())
        elif WORDS.get(w) in (Keyword.LANDMARK, Keyword.MAX) or w == POINT:
            open_ += not (after in numbers or after.replace(".", "").isdigit())
    return open_


def _incomplete(text: str, parse) -> bool:
    """A command with an open parameter slot; payload text (say/save/load/run) is free."""
    return not is_payload(parse(text)) and open_slots(text) > 0


def _payload_kind(command) -> str | None:
    """"say", "save", "load", "run" or "correct" for a payload command (None otherwise): a free hypothesis
    replaces the grammar's words only when it heard the same kind of command."""
    if not is_payload(command):
        return None
    return "say" if str(command.kind) == "action" else str(command.kind)


def _payload_head(words: tuple[Word, ...]) -> Word | None:
    return next((w for w in words if w.word in PAYLOAD_WORDS), None)


def _kind_of_word(word: str) -> str:
    return "say" if word == "talk" else word


def _splice(g: Hypothesis, free: list[Hypothesis], parse) -> str | None:
    """The payload of a say/save/load/run command from the free recogniser.

    First choice: the most likely free hypothesis that heard the same keyword; its text is used
    whole when it parses to that kind of command, and when it does not ("hello there" heard as
    "the load their": no task name) there is no payload, and None. Else (the free recogniser
    misheard the keyword itself, "so the kitchen") the free words spoken after the grammar's
    keyword ended, by their time stamps, appended to the grammar's words up to it."""
    keyword = _payload_head(g.known_words)
    if keyword is None or not free:
        return None
    wanted = _kind_of_word(keyword.word)
    for h in free:
        head = _payload_head(h.words)
        if head is not None and _kind_of_word(head.word) == wanted:
            text = truecase(h.text)
            return text if _payload_kind(parse(text)) == wanted else None
    head = [w.word for w in g.known_words if w.end_s <= keyword.end_s]
    tail = [w.word for w in free[0].words if (w.start_s + w.end_s) / 2 > keyword.end_s]
    spliced = truecase(" ".join(head + tail))
    return spliced if tail and is_payload(parse(spliced)) else None


def vote(readings: list[list[Hypothesis]], free: list[Hypothesis], parse) -> tuple[Choice, int]:
    """The choice for one utterance from every frame shift's grammar N-best (GRAMMAR_LEADS_MS):
    `choose` on each reading, then the command most readings chose (on a tie, the earliest
    reading's). Returns it and the index of its reading. No readings (no grammar recogniser):
    the free transcript as it is."""
    if not readings:
        return choose([], free, parse, free_only=True), 0
    choices = [choose(g, free, parse) for g in readings]
    keys = [_command_key(parse(c.transcript)) for c in choices]
    counts = {k: keys.count(k) for k in keys}
    best = max(range(len(choices)), key=lambda i: (counts[keys[i]], -i))
    return choices[best], best


def _command_key(command) -> str:
    """What a command means, without the words it was said in (all not-understood are one)."""
    if not command.understood:
        return "not understood"
    data = command.to_dict()
    data.pop("text", None)
    return json.dumps(data, sort_keys=True)


def choose(grammar: list[Hypothesis], free: list[Hypothesis], parse, free_veto: bool = True,
           free_only: bool = False) -> Choice:
    """Pick the transcript of one utterance from both recognisers' N-best lists, by the command
    the grammar hypothesis parses to (rules 1-3 of the module docstring). `parse` is
    `nlu.parser.parse`. `free_only`: there is no grammar recogniser, and the free transcript is
    used as it is.

    `free_veto`: whether the free recogniser may veto a grammar command (rule 3, which also
    needs the free hypothesis to fit the audio clearly better: FREE_VETO_MARGIN_PER_S).

    Within the grammar's N-best, the most likely hypothesis that parses is taken (the best one
    when none parses), so "landmark to" loses to its runner-up "landmark two"."""
    f = free[0] if free else None
    free_text = truecase(f.text) if f else ""
    if not grammar or not grammar[0].words:
        if f is None or not f.words:
            return Choice("", Decoder.NONE, None, [])
        if free_only:  # a model without grammar support
            return Choice(free_text, Decoder.FREE, round(posteriors(free)[0], 4), _alternatives(free))
        return _out_of_vocabulary(free_text, "", free, parse)
    shares = posteriors(grammar)
    if grammar[0].unk_fraction > OOV_UNK_FRACTION and \
            _payload_head(grammar[0].known_words) is None:
        return _out_of_vocabulary(free_text, grammar[0].text, free, parse)
    best = 0
    first_text = " ".join(w.word for w in grammar[0].known_words)
    first_parses = parse(first_text).understood
    # Only a hypothesis that names a command may be repaired from a lower-ranked one that parses
    # ("landmark to" -> "landmark two"), never out-of-vocabulary speech; and a repair keeps the
    # command it names: it never turns "load that" into "say hello now".
    head = head_keyword(first_text)
    repairable = (not first_parses and head is not None) or \
        (first_parses and _incomplete(first_text, parse))
    eligible = [i for i, h in enumerate(grammar if repairable else [])
                if shares[i] >= MIN_ALTERNATIVE_SHARE and h.unk_fraction <= OOV_UNK_FRACTION and
                head_keyword(" ".join(w.word for w in h.known_words)) == head and
                parse(" ".join(w.word for w in h.known_words)).understood]
    # the most likely complete command (every unit, landmark and "max" with its number), else
    # the most likely one that parses at all
    complete = [i for i in eligible
                if not _incomplete(" ".join(w.word for w in grammar[i].known_words), parse)]
    if complete or eligible:
        best = (complete or eligible)[0]
    best = _agreed_payload(grammar, shares, free, best, parse)
    g = grammar[best]
    grammar_text = " ".join(w.word for w in g.known_words)
    command = parse(grammar_text)
    alternatives = _alternatives([g] + grammar[:best] + grammar[best + 1:])
    keyword = _payload_head(g.words)
    payload_unknown = keyword is not None and any(
        w.word == UNK for w in g.words if w.start_s >= keyword.start_s)
    if payload_unknown and (is_payload(command) or _payload_head(g.known_words) == g.known_words[0]):
        # The grammar heard a say/save/load/run command but not all of its text: the free
        # recogniser supplies the text. A payload made only of grammar words stays as heard.
        spliced = _splice(g, free, parse)
        if spliced is not None:
            return Choice(spliced, Decoder.GRAMMAR_FREE, round(shares[best], 4),
                          [{"transcript": spliced, "confidence": round(posteriors(free)[0], 4)}]
                          + alternatives)
    if command.understood and free_veto and not _free_agrees(g, free) and _free_fits_better(g, free):
        return _out_of_vocabulary(free_text, grammar_text, free, parse)
    return Choice(truecase(grammar_text), Decoder.GRAMMAR, round(shares[best], 4), alternatives)


def _agreed_payload(grammar: list[Hypothesis], shares: list[float], free: list[Hypothesis],
                    best: int, parse) -> int:
    """Which payload command ("say", "save", "load", ...) both recognisers heard.

    "say" and "save" differ by one consonant, and the grammar knows no more than the free
    recogniser about the words after them. When the grammar's chosen hypothesis is a payload
    command, each payload kind in its N-best (share >= MIN_ALTERNATIVE_SHARE) is scored by its
    grammar share times its share in the free N-best (floored at MIN_ALTERNATIVE_SHARE: the free
    recogniser may miss a keyword altogether), and the grammar's most likely hypothesis of the
    best-scoring kind is taken. Returns the index to use (`best` when they agree)."""
    chosen = _payload_kind(parse(" ".join(w.word for w in grammar[best].known_words)))
    if chosen is None or not free:
        return best
    first: dict[str, int] = {}
    in_grammar: dict[str, float] = {}
    for i, (h, share) in enumerate(zip(grammar, shares)):
        kind = _payload_kind(parse(" ".join(w.word for w in h.known_words)))
        if kind is not None and (share >= MIN_ALTERNATIVE_SHARE or i == best):
            first.setdefault(kind, i)
            in_grammar[kind] = in_grammar.get(kind, 0.0) + share
    in_free: dict[str, float] = {}
    for h, share in zip(free, posteriors(free)):
        kind = _payload_kind(parse(truecase(h.text)))
        if kind is not None:
            in_free[kind] = in_free.get(kind, 0.0) + share
    joint = {k: in_grammar[k] * max(in_free.get(k, 0.0), MIN_ALTERNATIVE_SHARE) for k in in_grammar}
    agreed = max(joint, key=lambda k: (joint[k], k == chosen))
    return best if agreed == chosen else first[agreed]


def _similar(a: str, b: str) -> bool:
    """Two words that may be the same word heard differently ("shutdown" / "shut", "backward" /
    "back"): a common start of three letters or more."""
    return len(a) >= 3 and len(b) >= 3 and a[:3] == b[:3]


def _free_agrees(g: Hypothesis, free: list[Hypothesis], top: int = 3) -> bool:
    """The cross-check against forced words: when the free recogniser heard a sentence (three
    words or more) and no word of it resembles a word of the grammar's command, the speech was
    something else ("what time is it" forced onto "while five is eight"). When it heard little
    (noise, a one- or two-word command) the grammar is trusted."""
    if not free or len(free[0].words) < 3:
        return True
    heard = {w.word for h in free[:top] for w in h.words}
    return any(_similar(w.word, f) for w in _content_words(g) for f in heard)


def _content_words(g: Hypothesis) -> list[Word]:
    """The grammar words that carry the command (keywords, numbers, units), not the fillers
    between them ("the", "you", "is"), which any English sentence shares."""
    from nlu.keywords import FILLER_WORDS, NAME_FILLER, POLITE_WORDS

    filler = set(FILLER_WORDS) | NAME_FILLER | POLITE_WORDS
    return [w for w in g.known_words if w.word not in filler] or list(g.known_words)


def _free_fits_better(g: Hypothesis, free: list[Hypothesis]) -> bool:
    """Whether the free recogniser's best hypothesis fits the audio clearly better than the
    grammar's: its lattice score leads by FREE_VETO_MARGIN_PER_S per second of speech."""
    f = free[0]
    spoken = [w for w in f.words + g.words]
    duration_s = max(w.end_s for w in spoken) - min(w.start_s for w in spoken)
    return (f.score - g.score) / max(duration_s, 0.3) >= FREE_VETO_MARGIN_PER_S


def _out_of_vocabulary(free_text: str, grammar_text: str, free: list[Hypothesis], parse) -> Choice:
    """Out-of-vocabulary speech must come out as not understood, never as a forced command: the
    free transcript when it parses as not understood (the user sees what was heard), else the
    empty transcript."""
    if free_text and not parse(free_text).understood:
        return Choice(free_text, Decoder.FREE, round(posteriors(free)[0], 4), _alternatives(free))
    if grammar_text and not parse(grammar_text).understood:
        return Choice(grammar_text, Decoder.GRAMMAR, None, [])
    return Choice("", Decoder.NONE, None, [])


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

    def finish(self) -> tuple[list[list[Hypothesis]], list[Hypothesis]]:
        """([grammar N-best per frame shift], free N-best); an absent recogniser gives [] (no
        grammar readings, or no free hypotheses). All decode at once."""
        results = self._each("finish")
        readings = [results[kind] for kind in self._decoders() if kind.startswith("grammar")]
        return readings, results.get("free", [])
