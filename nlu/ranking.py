"""Which of the recognisers' hypotheses the user said, chosen by what they parse to (§4).

The paper (§4) takes "the hypothesis with the maximum likelihood value" from one recogniser.
Ours (voice/recogniser.py) are two: a **grammar** recogniser that only knows the command language
(voice/fsg.py), read at three frame shifts, and a **free** recogniser that knows all of English
and serves the open-vocabulary payloads (the text after "say" / "talk", the task name after
"save" / "load" / "run" / "correct"). For each grammar reading `choose()` picks by the parsed
command, and `vote()` takes the command most readings agree on:

1. the grammar's best hypothesis is parsed; if it is a say/save/load/run/correct command, its
   words up to the keyword are kept and the free recogniser's words spoken after the keyword's
   end time are spliced on (decoder "grammar+free");
2. otherwise, if most of the grammar's words are `[unk]`, the speech is out of vocabulary
   ("what time is it"): not understood, whatever words grammar mode forced onto the rest
   (decoder "free": the free transcript is shown when it parses as not understood too);
3. otherwise the grammar transcript, `[unk]` dropped, is the command (decoder "grammar"), unless
   the free recogniser heard a sentence, no word of it resembles a content word of the command's,
   and it fits the audio clearly better (its lattice score leads by FREE_VETO_MARGIN_PER_S per
   second of speech): then the grammar forced out-of-vocabulary speech onto its words, and the
   utterance is not understood (as in 2);
4. when the voted command is not understood but the free recogniser heard "run it" or a
   correction request from its first word on ("correction mode for get coffee", "start the task
   now"), wordier than the grammar's sentences, the free transcript is the command (decoder
   "free").

5. the doubt (`doubt`): the voted command is asked about ("Did you say landmark 9 or landmark
   8?", nlu/dialogue.py) when a rival is not clearly behind it and no less likely to be meant.
   A rival is a command the readings also hold that is the same but for its numbers (a
   distance, an angle, a bound, a landmark), or the other one of say/save with the same text.
   Each command's support is the mean over the readings of the shares of the hypotheses that
   parse to it (say/save: of the keyword, times the free N-best's share of it, as in
   `_agreed_payload`). A number rival is asked about when its amounts are at least as round as
   the chosen one's (`roundness`, on the amounts as spoken: people teaching a robot say
   "fifteen", "half a meter", "sixty", "thirty centimeters", seldom "fifty-eight" or "0.08";
   our choice, the paper has no doubt; landmark numbers are names and always tie) and it holds
   at least DOUBT_RATIO of the chosen command's support, or ROUNDER_DOUBT_RATIO when it is
   strictly rounder; a say/save rival needs only DOUBT_RATIO. The options are the chosen
   command first, then the rivals by support, at most MAX_OPTIONS. The chosen command stays
   `command`, so code that ignores the options acts on the most likely reading.
   Chosen on the readings of the base and noise families (649 files, bench/voice_bench.py
   --dump): neither the ratio alone, nor how many frame-shift readings pick each command, nor a
   rival that leads in one reading (it asks about no further wrong command), nor the free
   recogniser (in noise it parses to neither) separates a right chosen command from a wrong
   one. Roundness does: a rival as round as the chosen command is as often the wrong one
   ("landmark 1 or 12": where 1 is right, 12 holds 0.06 to 0.69 of its support; where 12 was
   chosen wrongly, 1 holds 0.15), so it needs DOUBT_RATIO (0.4). A strictly rounder rival holds
   0.1 or more in 12 tuned files: in 8 it is the right command ("50 or 30 centimeters" 0.15
   ... "100 or 90 degrees" 3.5), in 2 neither is, in 2 the chosen one is right, at 0.73 ("6 or
   50 meters", 5 dB) and 0.10 ("0.5 or 45 meters", babble 10 dB): ROUNDER_DOUBT_RATIO lies
   between 0.10 and 0.15.
   Measured with bench/voice_bench.py, all families (1012 files): 19 asked about (1.9 %), 1 of
   the 436 clean ones (base clean and the clean families: landmark 9 or 8, right); of the 15
   files wrong only in a number whose expected command the readings hold (the others cannot be
   asked about), 12 are asked about (noise family 6 of 7). On the 649 tuned files 16 are asked
   about (2.5 %): 10 settle a wrong command, 3 ask about a right one (2 of them at 5 dB), 3
   offer neither; at 10 dB 2 of 208, both settling a wrong command. On the 363 files of the
   families it was not tuned on (unseen voices, reverb, tempo, far, pauses, dialogue): 3 asked
   about (0.8 %), all unseen voices at pink 10 dB: 2 settle a wrong command, 1 offers neither,
   none asks about a right one; wrong numbers asked 2 of 3.

Every text is parsed once per utterance (`_Parses`), and the `Choice` carries the command of its
transcript, so nothing downstream parses it again.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field, replace
from enum import StrEnum

from graph.vertices import Say
from nlu.hypotheses import UNK, Hypothesis, Word, posteriors, truecase
from nlu.keywords import (ANGLE_UNITS_RAD, DISTANCE_UNITS_M, FILLER_WORDS, NAME_FILLER,
                          POLITE_WORDS, WORDS, Keyword)
from nlu.numbers import HALF, POINT, SCALES, TEENS, TENS, UNITS, find_numbers
from nlu.parser import HEADS, Command, CommandKind, parse, spot_keywords, tokenize

OOV_UNK_FRACTION = 0.5  # more than this share of [unk] in the grammar hypothesis: out of vocabulary
# The free recogniser vetoes a grammar command it shares no content word with only when its
# lattice score beats the grammar's by this much per second of speech: forced out-of-vocabulary
# speech fits the grammar badly (measured on audio_fixtures/: 12..42 per s for "what time is it"
# and the other negatives, clean to 10 dB), a command the free recogniser merely misheard fits it
# about as well (-14..+10 per s, e.g. "talk hello" heard as "thought the low").
FREE_VETO_MARGIN_PER_S = 11.0
MIN_ALTERNATIVE_SHARE = 0.02  # N-best entries below this share are never promoted
DOUBT_RATIO = 0.4  # a rival with this share of the chosen command's support: ask (rule 5)
ROUNDER_DOUBT_RATIO = 0.125  # the same for a rival rounder than the chosen command (rule 5)
MAX_OPTIONS = 3  # the most commands one question offers
# Commands with open-vocabulary text, by the keyword that opens it (a say action's is SAY).
PAYLOAD_KEYWORDS = {CommandKind.SAVE: Keyword.SAVE, CommandKind.LOAD: Keyword.LOAD,
                    CommandKind.RUN: Keyword.RUN, CommandKind.CORRECT: Keyword.CORRECT}
PAYLOAD_WORDS = frozenset(w for w, k in WORDS.items()
                          if k in (Keyword.SAY, *PAYLOAD_KEYWORDS.values()))


class Decoder(StrEnum):
    """Which recogniser decided the transcript (reported as `decoder` by `teachbot hear`)."""

    GRAMMAR = "grammar"
    FREE = "free"
    GRAMMAR_FREE = "grammar+free"  # grammar command, free-recogniser payload
    NONE = "none"  # nothing was heard


@dataclass(frozen=True)
class Choice:
    """The chosen transcript, where it came from, and its parsed command (see `choose`)."""

    transcript: str
    decoder: Decoder
    confidence: float | None  # the chosen hypothesis's share of its N-best (0..1)
    command: Command  # `parse(transcript)`
    alternatives: list[dict] = field(default_factory=list)  # [{"transcript", "confidence"}]
    # the commands to ask about ("did you mean ...?"), most likely first, `command` among them;
    # empty when the choice is clear (see `doubt`)
    options: tuple[Command, ...] = ()


class _Parses:
    """`parse` for one utterance: each distinct text is parsed once."""

    def __init__(self) -> None:
        self.commands: dict[str, Command] = {}

    def __call__(self, text: str) -> Command:
        command = self.commands.get(text)
        if command is None:
            command = self.commands[text] = parse(text)
        return command

    def choice(self, transcript: str, decoder: Decoder, confidence: float | None,
               alternatives: list[dict] | None = None) -> Choice:
        return Choice(transcript, decoder, confidence, self(transcript), alternatives or [])


def nothing_heard() -> Choice:
    """The choice when there was no speech: the empty transcript, not understood."""
    return _Parses().choice("", Decoder.NONE, None)


def _alternatives(hypotheses: list[Hypothesis]) -> list[dict]:
    shares = posteriors(hypotheses)
    seen, out = set(), []
    for h, p in zip(hypotheses, shares):
        text = truecase(h.known_text)
        if text not in seen:
            seen.add(text)
            out.append({"transcript": text, "confidence": round(p, 4)})
    return out


def is_payload(command: Command) -> bool:
    """Whether a parsed command carries open-vocabulary text: say/talk, or a task name."""
    return _payload_keyword(command) is not None


def _payload_keyword(command: Command) -> Keyword | None:
    """SAY, SAVE, LOAD, RUN or CORRECT for a payload command (None otherwise): a free
    hypothesis replaces the grammar's words only when it heard the same kind of command."""
    if not command.understood:
        return None
    if command.kind == CommandKind.SEQUENCE:  # "turn left then say hello": its say's
        return next((k for k in map(_payload_keyword, command.steps) if k is not None), None)
    if command.kind == CommandKind.ACTION:
        return Keyword.SAY if isinstance(command.action, Say) else None
    return PAYLOAD_KEYWORDS.get(command.kind)


def head_keyword(text: str) -> Keyword | None:
    """The keyword that decides what command the text is ("turn", "while", "load"), or None."""
    return next((spot.keyword for spot in spot_keywords(text.lower().split())
                 if spot.keyword in HEADS), None)


def open_slots(text: str) -> int:
    """How many parameters the words leave open: a unit without its number ("forward meter"),
    a landmark without its number ("until landmark visible"), "max" or "point" without what
    follows. A hypothesis with no open slot is a complete command and is preferred in the N-best
    (rule 1)."""
    numbers = {*UNITS, *TEENS, *TENS, *SCALES}
    words = text.lower().split()
    open_ = 0
    for i, w in enumerate(words):
        before = words[i - 1] if i else ""
        after = words[i + 1] if i + 1 < len(words) else ""
        if w in DISTANCE_UNITS_M or w in ANGLE_UNITS_RAD:
            said = before in numbers or before in (HALF, "a") or before.replace(".", "").isdigit()
            open_ += not said
        elif WORDS.get(w) in (Keyword.LANDMARK, Keyword.MAX) or w == POINT:
            open_ += not (after in numbers or after.replace(".", "").isdigit())
    return open_


def _incomplete(text: str, parse: _Parses) -> bool:
    """A command with an open parameter slot; payload text (say/save/load/run) is free."""
    return not is_payload(parse(text)) and open_slots(text) > 0


def _sequence_payload(text: str, parse: _Parses) -> bool:
    """Several steps, one of them a say or a task name the grammar heard as `[unk]`."""
    command = parse(text)
    return command.kind == CommandKind.SEQUENCE and is_payload(command)


def _payload_head(words: tuple[Word, ...]) -> Word | None:
    return next((w for w in words if w.word in PAYLOAD_WORDS), None)


def _splice(g: Hypothesis, free: list[Hypothesis], parse: _Parses) -> str | None:
    """The payload of a say/save/load/run command from the free recogniser.

    First choice: the most likely free hypothesis that heard the same keyword; its text is used
    whole when it parses to that kind of command, and when it does not ("hello there" heard as
    "the load their": no task name) there is no payload, and None. Else (the free recogniser
    misheard the keyword itself, "so the kitchen") the free words spoken after the grammar's
    keyword ended, by their time stamps, appended to the grammar's words up to it."""
    keyword = _payload_head(g.known_words)
    if keyword is None or not free:
        return None
    wanted = WORDS[keyword.word]
    for h in free:
        head = _payload_head(h.words)
        if head is not None and WORDS[head.word] == wanted:
            text = truecase(h.text)
            return text if _payload_keyword(parse(text)) == wanted else None
    head = [w.word for w in g.known_words if w.end_s <= keyword.end_s]
    tail = [w.word for w in free[0].words if (w.start_s + w.end_s) / 2 > keyword.end_s]
    spliced = truecase(" ".join(head + tail))
    return spliced if tail and is_payload(parse(spliced)) else None


def vote(readings: list[list[Hypothesis]], free: list[Hypothesis]) -> tuple[Choice, int]:
    """The choice for one utterance from every frame shift's grammar N-best (voice/recogniser.py's
    GRAMMAR_LEADS_MS): `choose` on each reading, then the command most readings chose (on a tie,
    the earliest reading's). Returns it and the index of its reading. No readings (no grammar
    recogniser): the free transcript as it is."""
    parse = _Parses()
    if not readings:
        return _choose([], free, parse, free_only=True), 0
    choices = [_choose(g, free, parse) for g in readings]
    keys = [_command_key(c.command) for c in choices]
    counts = {k: keys.count(k) for k in keys}
    best = max(range(len(choices)), key=lambda i: (counts[keys[i]], -i))
    if not choices[best].command.understood:
        return _free_task_request(free, parse) or choices[best], best
    options = doubt(readings, free, choices[best].command, parse)
    return (replace(choices[best], options=options) if options else choices[best]), best


def _free_task_request(free: list[Hypothesis], parse: _Parses) -> Choice | None:
    """Rule 4: the free recogniser's best hypothesis when it is a run-it or correct command
    whose verb is its first word (polite words aside), else None."""
    if not free or not free[0].words:
        return None
    text = truecase(free[0].text)
    command = parse(text)
    if not command.understood or command.kind not in (CommandKind.RUN_IT, CommandKind.CORRECT):
        return None
    words = [w for w in text.lower().split() if w not in POLITE_WORDS]
    if WORDS.get(words[0]) not in (Keyword.RUN, Keyword.DO, Keyword.CORRECT):
        return None
    return parse.choice(text, Decoder.FREE, round(posteriors(free)[0], 4), _alternatives(free))


def _command_key(command: Command) -> str:
    """What a command means, without the words it was said in (all not-understood are one)."""
    if not command.understood:
        return "not understood"
    data = command.to_dict()
    data.pop("text", None)
    return json.dumps(data, sort_keys=True)


def choose(grammar: list[Hypothesis], free: list[Hypothesis], free_veto: bool = True,
           free_only: bool = False) -> Choice:
    """Pick the transcript of one utterance from both recognisers' N-best lists, by the command
    the grammar hypothesis parses to (rules 1-3 of the module docstring). `free_only`: there is
    no grammar recogniser, and the free transcript is used as it is.

    `free_veto`: whether the free recogniser may veto a grammar command (rule 3, which also
    needs the free hypothesis to fit the audio clearly better: FREE_VETO_MARGIN_PER_S).

    Within the grammar's N-best, the most likely hypothesis that parses is taken (the best one
    when none parses), so "landmark to" loses to its runner-up "landmark two"."""
    return _choose(grammar, free, _Parses(), free_veto, free_only)


def _choose(grammar: list[Hypothesis], free: list[Hypothesis], parse: _Parses,
            free_veto: bool = True, free_only: bool = False) -> Choice:
    f = free[0] if free else None
    free_text = truecase(f.text) if f else ""
    if not grammar or not grammar[0].words:
        if f is None or not f.words:
            return parse.choice("", Decoder.NONE, None)
        if free_only:  # a model without grammar support
            return parse.choice(free_text, Decoder.FREE, round(posteriors(free)[0], 4),
                                _alternatives(free))
        return _out_of_vocabulary(free_text, "", free, parse)
    shares = posteriors(grammar)
    if grammar[0].unk_fraction > OOV_UNK_FRACTION and \
            _payload_head(grammar[0].known_words) is None:
        return _out_of_vocabulary(free_text, grammar[0].text, free, parse)
    best = 0
    first_text = grammar[0].known_text
    first_parses = parse(first_text).understood
    # Only a hypothesis that names a command may be repaired from a lower-ranked one that parses
    # ("landmark to" -> "landmark two"), never out-of-vocabulary speech; and a repair keeps the
    # command it names: it never turns "load that" into "say hello now".
    head = head_keyword(first_text)
    repairable = (not first_parses and head is not None) or \
        (first_parses and _incomplete(first_text, parse))
    eligible = [i for i, h in enumerate(grammar if repairable else [])
                if shares[i] >= MIN_ALTERNATIVE_SHARE and h.unk_fraction <= OOV_UNK_FRACTION and
                head_keyword(h.known_text) == head and parse(h.known_text).understood]
    # the most likely complete command (every unit, landmark and "max" with its number), else
    # the most likely one that parses at all
    complete = [i for i in eligible if not _incomplete(grammar[i].known_text, parse)]
    if complete or eligible:
        best = (complete or eligible)[0]
    best = _agreed_payload(grammar, shares, free, best, parse)
    g = grammar[best]
    grammar_text = g.known_text
    command = parse(grammar_text)
    alternatives = _alternatives([g] + grammar[:best] + grammar[best + 1:])
    keyword = _payload_head(g.words)
    payload_unknown = keyword is not None and any(
        w.word == UNK for w in g.words if w.start_s >= keyword.start_s)
    if payload_unknown and (is_payload(command) or
                            _payload_head(g.known_words) == g.known_words[0] or
                            _sequence_payload(g.text, parse)):
        # The grammar heard a say/save/load/run command but not all of its text: the free
        # recogniser supplies the text. A payload made only of grammar words stays as heard.
        spliced = _splice(g, free, parse)
        if spliced is not None:
            return parse.choice(spliced, Decoder.GRAMMAR_FREE, round(shares[best], 4),
                                [{"transcript": spliced,
                                  "confidence": round(posteriors(free)[0], 4)}] + alternatives)
    if command.understood and free_veto and not _free_agrees(g, free) and \
            _free_fits_better(g, free):
        return _out_of_vocabulary(free_text, grammar_text, free, parse)
    return parse.choice(truecase(grammar_text), Decoder.GRAMMAR, round(shares[best], 4),
                        alternatives)


def _agreed_payload(grammar: list[Hypothesis], shares: list[float], free: list[Hypothesis],
                    best: int, parse: _Parses) -> int:
    """Which payload command ("say", "save", "load", ...) both recognisers heard.

    "say" and "save" differ by one consonant, and the grammar knows no more than the free
    recogniser about the words after them. When the grammar's chosen hypothesis is a payload
    command, each payload kind in its N-best (share >= MIN_ALTERNATIVE_SHARE) is scored by its
    grammar share times its share in the free N-best (floored at MIN_ALTERNATIVE_SHARE: the free
    recogniser may miss a keyword altogether), and the grammar's most likely hypothesis of the
    best-scoring kind is taken. Returns the index to use (`best` when they agree)."""
    chosen = _payload_keyword(parse(grammar[best].known_text))
    if chosen is None or not free:
        return best
    first: dict[Keyword, int] = {}
    in_grammar: dict[Keyword, float] = {}
    for i, (h, share) in enumerate(zip(grammar, shares)):
        kind = _payload_keyword(parse(h.known_text))
        if kind is not None and (share >= MIN_ALTERNATIVE_SHARE or i == best):
            first.setdefault(kind, i)
            in_grammar[kind] = in_grammar.get(kind, 0.0) + share
    in_free: dict[Keyword, float] = {}
    for h, share in zip(free, posteriors(free)):
        kind = _payload_keyword(parse(truecase(h.text)))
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


_FILLER = set(FILLER_WORDS) | NAME_FILLER | POLITE_WORDS


def _content_words(g: Hypothesis) -> list[Word]:
    """The grammar words that carry the command (keywords, numbers, units), not the fillers
    between them ("the", "you", "is"), which any English sentence shares."""
    return [w for w in g.known_words if w.word not in _FILLER] or list(g.known_words)


def _free_fits_better(g: Hypothesis, free: list[Hypothesis]) -> bool:
    """Whether the free recogniser's best hypothesis fits the audio clearly better than the
    grammar's: its lattice score leads by FREE_VETO_MARGIN_PER_S per second of speech."""
    f = free[0]
    spoken = [w for w in f.words + g.words]
    duration_s = max(w.end_s for w in spoken) - min(w.start_s for w in spoken)
    return (f.score - g.score) / max(duration_s, 0.3) >= FREE_VETO_MARGIN_PER_S


def _out_of_vocabulary(free_text: str, grammar_text: str, free: list[Hypothesis],
                       parse: _Parses) -> Choice:
    """Out-of-vocabulary speech must come out as not understood, never as a forced command: the
    free transcript when it parses as not understood (the user sees what was heard), else the
    empty transcript."""
    if free_text and not parse(free_text).understood:
        return parse.choice(free_text, Decoder.FREE, round(posteriors(free)[0], 4),
                            _alternatives(free))
    if grammar_text and not parse(grammar_text).understood:
        return parse.choice(grammar_text, Decoder.GRAMMAR, None)
    return parse.choice("", Decoder.NONE, None)


def doubt(readings: list[list[Hypothesis]], free: list[Hypothesis], chosen: Command,
          parse: _Parses | None = None) -> tuple[Command, ...]:
    """The commands to ask about instead of acting on `chosen` (rule 5), most likely first:
    empty when `chosen` is clearly ahead.

    A rival is a command that differs from `chosen` only in a number or a landmark (same kind,
    same words otherwise, `_differs_in_numbers`: "left" / "right" or "visible" / "not visible"
    are never asked about), or, for a say or save command, the other one of the two with the
    same text. A rival whose support (see `support`) is at least DOUBT_RATIO times `chosen`'s is
    not clearly behind, and then `chosen` and its rivals (at most MAX_OPTIONS in all, by
    support) are the options."""
    parse = parse or _Parses()
    if not chosen.understood:
        return ()
    numbers, kinds = support(readings, free, parse)
    kind = _payload_keyword(chosen)
    if kind in (Keyword.SAY, Keyword.SAVE):
        other = Keyword.SAVE if kind == Keyword.SAY else Keyword.SAY
        own, rival = kinds.get(kind, 0.0), kinds.get(other, 0.0)
        counterpart = _other_payload(chosen, parse)
        if counterpart is not None and rival > 0 and rival >= DOUBT_RATIO * own:
            return chosen, counterpart
        return ()
    own = numbers.get(_command_key(chosen), (0.0, chosen))[0]
    rivals = sorted(((score, command) for key, (score, command) in numbers.items()
                     if key != _command_key(chosen) and _differs_in_numbers(chosen, command)),
                    key=lambda sc: -sc[0])
    close = [command for score, command in rivals if score > 0 and
             roundness(command) >= roundness(chosen) and
             score >= (ROUNDER_DOUBT_RATIO if roundness(command) > roundness(chosen)
                       else DOUBT_RATIO) * own]
    return (chosen, *close[:MAX_OPTIONS - 1]) if close else ()


def _number_roundness(value: float) -> int:
    """How round a spoken number is: one point each for not zero, whole or a half, a multiple
    of 5, a multiple of 15 ("0.08" 1, "0.5" 2, "8" 2, "50" 3, "45" 4; "0" 1)."""
    nonzero = value != 0
    return (nonzero + (value * 2 == int(value * 2)) + (nonzero and value % 5 == 0) +
            (nonzero and value % 15 == 0))


def roundness(command: Command) -> int:
    """The summed `_number_roundness` of the amounts in a command as spoken ("fifty centimeters"
    is 50, not the 0.5 meters it means: people pick round numbers in the unit they say);
    landmark numbers are names, none rounder than another, and do not count."""
    words = [t.word for t in tokenize(command.text)]
    total = 0
    for span in find_numbers(words):
        before = words[span.start - 1] if span.start else ""
        if WORDS.get(before) != Keyword.LANDMARK and before != "number":
            total += _number_roundness(span.value)
    return total


def support(readings: list[list[Hypothesis]], free: list[Hypothesis],
            parse: _Parses | None = None
            ) -> tuple[dict[str, tuple[float, Command]], dict[Keyword, float]]:
    """How much of the recognisers' probability each understood command holds: by its
    `_command_key`, the mean over the frame shifts' readings of the shares of the grammar
    hypotheses that parse to it (each at least MIN_ALTERNATIVE_SHARE, mostly known words), with
    the first such command. Say and save commands, whose text the grammar does not know, are
    scored by their keyword (the one that opens the hypothesis) instead, as `_agreed_payload`
    does: the grammar's mean share of the kind times the free N-best's share of it (floored at
    MIN_ALTERNATIVE_SHARE)."""
    parse = parse or _Parses()
    numbers: dict[str, tuple[float, Command]] = {}
    in_grammar: dict[Keyword, float] = {}
    for g in readings:
        for h, share in zip(g, posteriors(g)):
            if share < MIN_ALTERNATIVE_SHARE or h.unk_fraction > OOV_UNK_FRACTION and \
                    _payload_head(h.known_words) is None:
                continue
            kind = head_keyword(h.known_text)
            if kind in (Keyword.SAY, Keyword.SAVE):  # the text after the keyword is free
                in_grammar[kind] = in_grammar.get(kind, 0.0) + share / len(readings)
                continue
            command = parse(h.known_text)
            if command.understood and not is_payload(command):
                key = _command_key(command)
                total, first = numbers.get(key, (0.0, command))
                numbers[key] = (total + share / len(readings), first)
    in_free: dict[Keyword, float] = {}
    for h, share in zip(free, posteriors(free)):
        kind = _payload_keyword(parse(truecase(h.text)))
        if kind in in_grammar:
            in_free[kind] = in_free.get(kind, 0.0) + share
    kinds = {k: share * max(in_free.get(k, 0.0), MIN_ALTERNATIVE_SHARE)
             for k, share in in_grammar.items()}
    return numbers, kinds


def _other_payload(command: Command, parse: _Parses) -> Command | None:
    """"say hello" for "save the task as hello" and the other way round (None if it does not
    parse so)."""
    if command.kind == CommandKind.SAVE:
        text = f"say {command.name}"
    elif isinstance(command.action, Say):
        text = f"save the task as {command.action.text}"
    else:
        return None
    other = parse(text)
    return other if _payload_keyword(other) in (Keyword.SAY, Keyword.SAVE) else None


def askable(a: Command, b: Command) -> bool:
    """Whether `b` is a rival `doubt` may ask about against `a`: the same command but for numbers
    or landmarks, or the other one of say/save with the same text."""
    if not (a.understood and b.understood):
        return False
    other = _other_payload(a, _Parses()) if _payload_keyword(a) in (Keyword.SAY, Keyword.SAVE) \
        else None
    if other is not None:
        return _command_key(other) == _command_key(b)
    return _differs_in_numbers(a, b)


def _leaves(data, path: str = "") -> dict[str, object]:
    if isinstance(data, dict):
        return {k: v for key, value in data.items() if key not in ("text", "reply")
                for k, v in _leaves(value, f"{path}.{key}").items()}
    if isinstance(data, list):  # a sequence's commands, each on its own
        return {k: v for i, item in enumerate(data)
                for k, v in _leaves(item, f"{path}[{i}]").items()}
    return {path: data}


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _differs_in_numbers(a: Command, b: Command) -> bool:
    """Whether two understood commands are the same but for numbers (a distance, an angle, a
    bound, a landmark): every wire-format field that differs is a number in both, and their
    replies are the same words around the numbers ("turn left" / "turn right", "visible" / "not
    visible" and "forward" / "turn" are words, and differ)."""
    la, lb = _leaves(a.to_dict()), _leaves(b.to_dict())
    if la.keys() != lb.keys() or _NUMBER.sub("#", a.reply) != _NUMBER.sub("#", b.reply):
        return False
    differ = [k for k in la if la[k] != lb[k]]
    return bool(differ) and all(_is_number(la[k]) and _is_number(lb[k]) for k in differ)


_NUMBER = re.compile(r"\d+(\.\d+)?")
