"""The grammar recogniser's decoding grammar: a weighted finite-state acceptor of the command language.

Vosk's own grammar mode (`KaldiRecognizer(model, rate, '["phrase", ...]')`) does not constrain
much: `UpdateGrammarFst` estimates a bigram model whose every arc has half the maximum-likelihood
probability and whose back-off arc always has the other half (vosk-api `language_model.cc`, "static
backoff"). So any word may follow any word at a quarter of its unigram share: "landmark while" is
only ~2.5x less likely than "landmark one", and the acoustics decide alone (measured: 96% of the
clean fixtures and 81% at 10 dB SNR came out right that way).

Here the grammar is a real finite-state grammar instead: the sentences of the command language,
composed from `nlu`'s one vocabulary table (keyword synonyms, number words, units, landmark
numbers), and nothing else, so "landmark" is followed by a landmark number and nothing else. Open
vocabulary has its place: the text after say / talk and a task name are any words (`[unk]` or a
known word), and out-of-vocabulary speech has its own branch, `[unk]` repeated, so "what time is
it" is not forced onto a command. A last, unlikely branch loops over every word of the grammar
phrases, so each keyword stays reachable even in an order no template has.

The acceptor is written as an OpenFst `VectorFst` binary (`graph/Gr.fst`) into a model directory
beside the real one, whose other files are symbolic links to the real model's: Vosk composes it
with the model's `HCLr.fst` at run time (lookahead composition), exactly as it does the model's own
`Gr.fst`. Word ids are the model's own (`vosk_model_find_word`), listed in `graph/words.txt`.

Several steps in one utterance are commands chained by the separators of the keyword table
("forward two meters then turn left", "say hello and then stop"), one copy of the command
grammar with a loop back through the separator (`Chain`); the task questions and edits ("what
does get coffee do", "try get coffee on cobot two", "in get coffee after step three add turn
left", "go to step five") are a branch of their own, built from the same table.

The same acceptor, commands only, tells the endpointer whether a pause is the end of a command or
a pause inside one (`command_continues`): "turn to your right" can go on with "sixty degrees", "say"
with its text, "from landmark one" with "max five meters"; "stop", "end if" and "forward five
meters" cannot (only a polite word may follow, which changes nothing). A separator that could
start a further step does not make a command go on ("forward five meters" is finished; "forward
five meters then" is not): the endpointer waits for a next step only once one is announced.
"""

from __future__ import annotations

import functools
import math
import os
import re
import struct
from dataclasses import dataclass
from pathlib import Path

from nlu.hypotheses import UNK
from nlu import keywords as table
from nlu.keywords import (ANGLE_UNITS_RAD, CORRECTION_LINKS, CORRECTION_MODE, DISTANCE_UNITS_M,
                          POLITE_WORDS, RUN_IT_ALONE, RUN_IT_OBJECTS, RUN_IT_VERBS, WORDS, Keyword,
                          grammar_phrases)
from nlu.numbers import HALF, POINT, TEENS, TENS, UNITS

KNOWN_SAYINGS = ("hello", "i would like to order a cup of coffee")  # the paper's (Figure 5)
KNOWN_TASKS = ("get coffee", "follow the sign")  # the paper's two tasks (Figures 4, 5)


# -- grammar expressions ---------------------------------------------------------------------

@dataclass(frozen=True)
class Seq:
    items: tuple

    def __init__(self, *items) -> None:
        object.__setattr__(self, "items", items)


@dataclass(frozen=True)
class Alt:
    """One of the branches; `weights` (relative, default equal) become -log probabilities."""

    items: tuple
    weights: tuple | None = None

    def __init__(self, *items, weights=None) -> None:
        object.__setattr__(self, "items", items)
        object.__setattr__(self, "weights", None if weights is None else tuple(weights))


@dataclass(frozen=True)
class Opt:
    item: object
    p: float = 0.5  # probability of taking the item


@dataclass(frozen=True)
class Plus:
    """One or more of the item; each further one with probability `p_more`."""

    item: object
    p_more: float = 0.5


@dataclass(frozen=True)
class Chain:
    """One or more of the item, each further one after a separator, with probability `p_more`
    (one copy of the item, looped back to through the separator)."""

    item: object
    separator: object
    p_more: float = 0.1


def words_of(items) -> Alt:
    """Any one of the words (or phrases), equally likely."""
    items = list(dict.fromkeys(items))
    return Alt(*items)


class Acceptor:
    """A weighted acceptor under construction: states 0..n-1, start 0, one final state."""

    def __init__(self) -> None:
        self.arcs: list[list[tuple[str, float, int]]] = [[]]  # state -> (word or "", cost, next)
        self.final_state = self.new_state()

    def new_state(self) -> int:
        self.arcs.append([])
        return len(self.arcs) - 1

    def add(self, expr, src: int, dst: int, cost: float = 0.0) -> None:
        """Paths from src to dst spelling `expr`; `cost` (-log p) goes on their first arc."""
        if isinstance(expr, str):
            words = expr.split()
            if not words:
                self.arcs[src].append(("", cost, dst))
                return
            state = src
            for i, word in enumerate(words):
                nxt = dst if i == len(words) - 1 else self.new_state()
                self.arcs[state].append((word, cost if i == 0 else 0.0, nxt))
                state = nxt
        elif isinstance(expr, Seq):
            items = [x for x in expr.items if x != ""] or [""]
            state = src
            for i, item in enumerate(items):
                nxt = dst if i == len(items) - 1 else self.new_state()
                self.add(item, state, nxt, cost if i == 0 else 0.0)
                state = nxt
        elif isinstance(expr, Alt):
            weights = expr.weights or (1.0,) * len(expr.items)
            total = sum(weights)
            for item, w in zip(expr.items, weights):
                if w > 0:
                    self.add(item, src, dst, cost - math.log(w / total))
        elif isinstance(expr, Opt):
            self.add(expr.item, src, dst, cost - math.log(expr.p))
            self.arcs[src].append(("", cost - math.log(1.0 - expr.p), dst))
        elif isinstance(expr, Chain):
            start, end = self.new_state(), self.new_state()
            self.arcs[src].append(("", cost, start))
            self.add(expr.item, start, end)
            self.add(expr.separator, end, start, -math.log(expr.p_more))
            self.arcs[end].append(("", -math.log(1.0 - expr.p_more), dst))
        elif isinstance(expr, Plus):
            middle = self.new_state()
            self.add(expr.item, src, middle, cost)
            self.add(expr.item, middle, middle, -math.log(expr.p_more))
            self.arcs[middle].append(("", -math.log(1.0 - expr.p_more), dst))
        else:
            raise TypeError(f"not a grammar expression: {expr!r}")

    def accepts(self, sentence: str) -> float | None:
        """The cost (-log p) of the likeliest path spelling `sentence`, or None if none does."""
        best = self._closure({0: 0.0})
        for word in sentence.lower().split():
            step: dict[int, float] = {}
            for state, cost in best.items():
                for w, c, nxt in self.arcs[state]:
                    if w == word and cost + c < step.get(nxt, math.inf):
                        step[nxt] = cost + c
            best = self._closure(step)
        return best.get(self.final_state)

    def _closure(self, costs: dict[int, float]) -> dict[int, float]:
        todo = list(costs)
        while todo:
            state = todo.pop()
            for w, c, nxt in self.arcs[state]:
                if not w and costs[state] + c < costs.get(nxt, math.inf):
                    costs[nxt] = costs[state] + c
                    todo.append(nxt)
        return costs

    def words(self) -> set[str]:
        return {w for arcs in self.arcs for w, _, _ in arcs if w}

    def num_arcs(self) -> int:
        return sum(len(a) for a in self.arcs)


class Continuations:
    """Word prefixes of an acceptor: can they still go on with a word that matters?

    A prefix continues when, after reading it, some state is reached from which a word other than
    a polite one (`ignored`) can still be read. A sequence that leaves the acceptor (a word it has
    no arc for) continues nothing. The states that can still read a word that matters are found
    once (backwards from their arcs), so a check is one pass over the prefix."""

    def __init__(self, fsa: Acceptor, ignored: frozenset[str] = frozenset(),
                 barriers: frozenset[str] = frozenset()) -> None:
        """`ignored`: words that never make a prefix go on (polite words). `barriers`: words
        that make a prefix go on only once said (a separator before a further step)."""
        self.fsa = fsa
        back: list[set[int]] = [set() for _ in fsa.arcs]
        live: set[int] = set()
        for state, arcs in enumerate(fsa.arcs):
            for word, _, nxt in arcs:
                if word in barriers:
                    continue
                back[nxt].add(state)
                if word and word not in ignored:
                    live.add(state)
        todo = list(live)
        while todo:
            for prev in back[todo.pop()]:
                if prev not in live:
                    live.add(prev)
                    todo.append(prev)
        self.live = frozenset(live)

    def states(self, words: list[str] | tuple[str, ...]) -> set[int]:
        """The states reachable by reading `words` (empty: they are no prefix)."""
        arcs = self.fsa.arcs
        current = self._closure({0})
        for word in words:
            current = self._closure({nxt for s in current for w, _, nxt in arcs[s] if w == word})
            if not current:
                break
        return current

    def _closure(self, states: set[int]) -> set[int]:
        todo, seen = list(states), set(states)
        while todo:
            for w, _, nxt in self.fsa.arcs[todo.pop()]:
                if not w and nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        return seen

    def continues(self, text: str) -> bool:
        """Is `text` (words as the grammar writes them, `[unk]` included) a prefix that a word
        other than a polite one can still continue? Nothing heard yet continues nothing."""
        words = text.lower().split()
        return bool(words) and not self.live.isdisjoint(self.states(words))

    def complete(self, text: str) -> bool:
        """Is `text` a whole sentence of the acceptor?"""
        words = text.lower().split()
        return bool(words) and self.fsa.final_state in self.states(words)


@functools.lru_cache(maxsize=1)
def command_continuations() -> Continuations:
    """The commands' continuation check (compiled once per process; the out-of-vocabulary
    branches are left out: "what [unk] is it" is no command to wait for)."""
    return Continuations(compile_grammar(command_grammar(commands_only=True)),
                         ignored=frozenset(POLITE_WORDS), barriers=SEPARATOR_HEADS)


def command_continues(text: str) -> bool:
    """Can the words heard so far still be continued into a different command? ("turn to your
    right": yes, an angle may follow; "stop", "forward five meters": no.)"""
    return command_continuations().continues(text)


def command_finished(text: str) -> bool:
    """Are the words heard so far a whole command that nothing but a polite word can follow?"""
    c = command_continuations()
    return c.complete(text) and not c.continues(text)


def compile_grammar(expr) -> Acceptor:
    fsa = Acceptor()
    fsa.add(expr, 0, fsa.final_state)
    return fsa


# -- the command language --------------------------------------------------------------------

# Keywords whose phrases of the table are said in the grammar's motion templates too ("back up",
# "counter clockwise").
PHRASE_KEYWORDS = (Keyword.FORWARD, Keyword.BACKWARD, Keyword.GO, Keyword.TURN, Keyword.LEFT,
                   Keyword.RIGHT)


def _synonyms(keyword: Keyword) -> list[str]:
    words = sorted(word for word, kw in WORDS.items() if kw == keyword)
    if keyword in PHRASE_KEYWORDS:
        words += sorted(" ".join(p) for p, kw in table.PHRASES.items() if kw == keyword)
    return words


def number_grammar():
    """Spoken numbers the parser reads (`nlu.numbers`): 0-999 in words, decimals with "point",
    "half a", "N and a half"."""
    digits = words_of(w for w in UNITS if w != "oh")
    nonzero = words_of(w for w in UNITS if w not in ("oh", "zero"))
    tens = words_of(w for w in TENS if w != "fourty")
    # People round: a number that ends in five is several times more frequent than its neighbours
    # (Dehaene & Mehler 1992, "Cross-linguistic regularities in the frequency of number words";
    # Jansen & Pollmann 2001, "On round numbers"), so after a tens word "five" is 3x the others.
    others = [w for w in UNITS if w not in ("oh", "zero", "five")]
    tens_units = Seq(tens, Alt(words_of(others), "five", weights=(len(others), 3)))
    below_100 = Alt(nonzero, words_of(TEENS), tens, tens_units, weights=(3, 2, 2, 2))
    hundreds = Seq(Alt("a", nonzero, weights=(1, 3)), "hundred", Opt(Seq(Opt("and"), below_100), 0.6))
    whole = Alt(digits, words_of(TEENS), tens, tens_units, hundreds, weights=(6, 2, 2, 2, 1))
    decimal = Seq(Opt(digits, 0.8), POINT, digits, Opt(digits, 0.2))
    halves = Alt(f"{HALF} a", Seq(whole, f"and a {HALF}"))
    return Alt(whole, decimal, halves, weights=(6, 2, 1))


def landmark_number_grammar():
    # Landmarks are numbered from one; rooms have a few, so one to nine are the usual numbers
    # (the paper's tasks use 1-3) and a teen is twenty times less likely than a digit.
    return Alt(words_of(w for w in UNITS if w != "oh"), words_of(TEENS), weights=(20, 1))


# The short utterances that are no command on their own, each branch at a low prior (our choice:
# rarer than commands, likelier than out-of-vocabulary speech): a fragment that completes the
# previous step ("max five meters", "sixty degrees", "from landmark two") and the answer to a
# did-you-mean question ("yes", "no", "the first one", "sixty").
FRAGMENT_PRIOR = 0.01
ANSWER_PRIOR = 0.01
ANSWERS = ("yes", "no", "the first one", "the second one", "the first", "the second",
           "the third one")


# Several steps in one utterance: after a step, a further one follows with this probability (our
# choice: most utterances are one step). The first words of the separators are the barriers of
# the continuation check.
P_MORE_STEPS = 0.1
SEPARATOR_HEADS = frozenset(s.split()[0] for s in (*table.SEQUENCE_SEPARATORS,
                                                   table.SEQUENCE_AND))
NEGATED_STEP_PRIOR = 0.01
# The task questions and edits, against the commands (our choice: rarer than a step).
TASK_QUESTION_WEIGHT = 1.0
SPOKEN_DIGITS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine")
SPOKEN_TEENS = ("ten", "eleven", "twelve", "thirteen", "fourteen", "fifteen", "sixteen",
                "seventeen", "eighteen", "nineteen")


def spoken_robot(name: str) -> str:
    """A robot name as it is said: "cobot2" -> "cobot two", "arm_12" -> "arm twelve"."""
    words = []
    for part in re.findall(r"[a-z]+|\d+", name.lower()):
        if not part.isdigit():
            words.append(part)
        elif int(part) < 10:
            words.append(SPOKEN_DIGITS[int(part)])
        elif int(part) < 20:
            words.append(SPOKEN_TEENS[int(part) - 10])
        else:
            words.extend(SPOKEN_DIGITS[int(d)] for d in part)
    return " ".join(words)


def command_grammar(commands_only: bool = False, robots: tuple[str, ...] = ()):
    """The command language as one grammar expression (see the module docstring): the commands,
    the fragments and answers, the out-of-vocabulary branch and the unlikely any-word fallback;
    `commands_only`: the commands alone. `robots`: the robot names a run or a dry run may name
    ("on cobot two"; none: any words)."""
    kw = lambda k: words_of(_synonyms(k))  # noqa: E731
    number = number_grammar()
    # units as they are said: not the written "m", "cm", "deg", "rad"
    said_d_units = [u for u in DISTANCE_UNITS_M if len(u) > 2]
    said_a_units = [u for u in ANGLE_UNITS_RAD if len(u) > 3]
    written = set(DISTANCE_UNITS_M) | set(ANGLE_UNITS_RAD)
    written -= {*said_d_units, *said_a_units}
    # the paper's units (meters, centimeters, degrees, radians) 4x the converted ones
    d_unit = Alt(*said_d_units, weights=[4 if DISTANCE_UNITS_M[u] in (1.0, 0.01) else 1
                                         for u in said_d_units])
    a_unit = Alt(*said_a_units, weights=[4 if ANGLE_UNITS_RAD[u] < 1.5 else 1
                                         for u in said_a_units])
    # a unit the robot cannot go by ("five seconds") is heard, so that it is asked about, not
    # forced onto "five meters" (our choice: 3 % of the units said)
    unsupported = words_of(sorted(u for u in table.UNSUPPORTED_UNITS if len(u) > 4))
    d_unit = Alt(d_unit, unsupported, weights=(0.97, 0.03))
    a_unit = Alt(a_unit, unsupported, weights=(0.97, 0.03))
    distance, angle = Seq(number, d_unit), Seq(number, a_unit)
    direction = Alt(kw(Keyword.LEFT), kw(Keyword.RIGHT))
    go, forward, backward, turn = kw(Keyword.GO), kw(Keyword.FORWARD), kw(Keyword.BACKWARD), kw(Keyword.TURN)
    translate = Alt(Seq(go, Opt(Alt(forward, backward), 0.8)), forward, backward, weights=(2, 2, 1))
    side = Alt(direction, Seq("to your", direction))  # "left", "to your left"
    rotate = Seq(turn, Opt(side, 0.6))
    landmark = Seq(kw(Keyword.LANDMARK), landmark_number_grammar())
    visible, not_ = kw(Keyword.VISIBLE), kw(Keyword.NOT)

    condition = Alt(
        Seq(landmark, Opt("is", 0.97), Alt(visible, Seq(not_, visible), "no longer visible",
                                          "ahead", "in front", "straight ahead")),
        Seq(Opt("you", 0.7), Opt(Alt("can", "cannot"), 0.3), "see", landmark),
        Seq(Opt("you are", 0.6), kw(Keyword.FACING), landmark),
        Seq(Opt("you are", 0.6), Alt(distance, angle, weights=(2, 1)), "from", landmark),
        weights=(4, 1, 1, 3))
    until = kw(Keyword.UNTIL)
    bound = Seq(Alt(kw(Keyword.MAX), "at most", weights=(3, 1)), Alt(distance, angle, weights=(2, 1)))
    motion = Alt(
        Seq(translate, Opt("for", 0.2), distance),
        Seq(turn, side, Opt(Seq(Opt(Alt("for", "by"), 0.2), angle), 0.6)),
        Seq(turn, Opt(Alt("for", "by"), 0.2), angle, Opt(side, 0.7)),  # "turn 90 degrees clockwise"
        Seq(turn, "around"),
        Seq(Alt(translate, rotate), until, condition, Opt(bound, 0.3)),
        weights=(3, 3, 0.5, 0.5, 4))
    blocks = Alt(Seq(Alt("if", "while", Seq(kw(Keyword.DO), "while"), weights=(3, 3, 2)), condition),
                 Seq(kw(Keyword.END), Opt(Alt("if", "else", "while", "loop", "do"), 0.5)),
                 kw(Keyword.ELSE), Seq(kw(Keyword.DO), Opt("the following", 0.3)), "nothing",
                 weights=(6, 3, 1, 1, 0.5))
    control = words_of([*_synonyms(Keyword.STOP), *_synonyms(Keyword.CONFIRM),
                        *_synonyms(Keyword.REVERT), *_synonyms(Keyword.CANCEL),
                        *_synonyms(Keyword.SHUTDOWN), "shut down", "cancel that", "undo that"])
    vocabulary = sorted({w for p in grammar_phrases() for w in p.lower().split()} - written)
    # Say text and task names are open vocabulary: the free recogniser supplies their words
    # (voice/recogniser.py). Here they are any words, `[unk]` first, or the paper's own sayings
    # and task names, which users of the paper's tasks say most.
    any_word = Alt(UNK, words_of(vocabulary), weights=(3, 1))
    payload = Alt(*KNOWN_SAYINGS, Plus(any_word, 0.75), weights=(1,) * len(KNOWN_SAYINGS) + (3,))
    task_name = Alt(*KNOWN_TASKS, Plus(any_word, 0.6), weights=(1,) * len(KNOWN_TASKS) + (3,))
    name = Seq(Opt(Alt("the task", "this task", "it", "this"), 0.3),
               Opt(Alt("as", "called", "named"), 0.5), task_name)
    correct = Seq(kw(Keyword.CORRECT), Opt(CORRECTION_MODE, 0.1),
                  Opt(words_of(CORRECTION_LINKS), 0.1))  # "correction mode for NAME"
    named = Alt(*(kw(k) for k in (Keyword.SAVE, Keyword.LOAD, Keyword.RUN)), correct)
    run_it = Alt(Seq(words_of(RUN_IT_VERBS), words_of(RUN_IT_OBJECTS)), RUN_IT_ALONE,
                 weights=(4, 1))
    library = Alt(Seq(kw(Keyword.SAY), payload), Seq(named, name), run_it, weights=(1, 1, 0.2))
    polite = words_of(POLITE_WORDS - {"you"})
    # a negation before a step ("don't turn left") is heard, so that it is asked about, not
    # dropped (our choice: 1 % of the steps)
    negation = words_of(table.NEGATIONS_SAID)
    step = Seq(Opt(negation, NEGATED_STEP_PRIOR),
               Alt(motion, blocks, control, library, weights=(8, 5, 2, 2)))
    separator = words_of(table.SEQUENCE_SEPARATORS + (table.SEQUENCE_AND,))
    steps = Chain(step, separator, P_MORE_STEPS)
    tasks = _task_questions(name, task_name, motion, condition, payload, kw, any_word, robots)
    command = Seq(Opt(polite, 0.05), Alt(steps, tasks, weights=(17, TASK_QUESTION_WEIGHT)),
                  Opt(polite, 0.05))
    if commands_only:
        return command
    fragment = Alt(bound, Alt(distance, angle, weights=(2, 1)), Seq("from", landmark, Opt(bound, 0.3)),
                   weights=(2, 2, 1))
    answer = Alt(words_of(ANSWERS), Seq(number, Opt(Alt(d_unit, a_unit), 0.3)), weights=(3, 2))
    # unknown words, and known ones among them ("what time is it": "what [unk] is it")
    out_of_vocabulary = Plus(Alt(UNK, words_of(vocabulary), weights=(1, 1)), 0.7)
    anything = Plus(words_of(vocabulary), 0.8)  # every word stays reachable, in any order
    return Alt(command, Seq(Opt(polite, 0.05), fragment, Opt(polite, 0.05)), answer,
               out_of_vocabulary, anything,
               weights=(0.975 - FRAGMENT_PRIOR - ANSWER_PRIOR, FRAGMENT_PRIOR, ANSWER_PRIOR,
                        0.02, 0.005))


def _task_questions(name, task_name, motion, condition, payload, kw, any_word, robots):
    """ "what does NAME do", "try NAME [on ROBOT]", "go to step N", and the edits of a saved
    task by step number, from the keyword table's words (nlu/keywords.py)."""
    phrases = lambda items: words_of(" ".join(item) for item in items)  # noqa: E731
    step_number = Seq(table.STEP_WORD, landmark_number_grammar())
    robot = words_of(spoken_robot(r) for r in robots) if robots else Plus(any_word, 0.3)
    on_robot = Opt(Seq(table.ROBOT_LINK, robot), 0.2)
    describe = Alt(Seq("what does", task_name, table.DESCRIBE_CLOSER),
                   Seq(phrases(o for o in table.DESCRIBE_OPENERS if o != ("what", "does")), name))
    dry_run = Alt(Seq(phrases(o for o in table.DRY_RUN_OPENERS if o != ("what", "would")), name,
                      on_robot),
                  Seq("what would", task_name, table.DRY_RUN_CLOSER))
    run_on = Seq(kw(Keyword.RUN), name, Seq(table.ROBOT_LINK, robot))
    goto = Seq(words_of(table.GOTO_VERBS), Opt("back", 0.2), "to", step_number)
    new_step = Alt(motion, Seq(kw(Keyword.SAY), payload), Seq(Alt("if", "while"), condition),
                   weights=(4, 1, 1))
    add = words_of(table.EDIT_ADD)
    place = words_of(table.EDIT_PLACES)
    edit = Alt(Seq(place, step_number, Opt(add, 0.7), new_step),
               Seq(add, new_step, place, step_number),
               Seq(words_of(table.EDIT_DELETE), step_number),
               Seq(words_of(table.EDIT_REPLACE), step_number, words_of(table.EDIT_REPLACE_LINKS),
                   new_step),
               weights=(3, 1, 2, 2))
    edit_in = Seq(Opt(Seq(words_of(table.EDIT_IN), task_name), 0.8), edit)
    return Alt(describe, dry_run, run_on, goto, edit_in, weights=(3, 2, 1, 1, 3))


# -- OpenFst binary and the grammar model directory ----------------------------------------

_FST_MAGIC = 2125659606
_PROPERTIES = 0x1 | 0x2 | 0x10000 | 0x10000000 | 0x40000000  # expanded, mutable, acceptor, i/o sorted


def _string(s: str) -> bytes:
    b = s.encode()
    return struct.pack("<i", len(b)) + b


def openfst_bytes(fsa: Acceptor, word_ids: dict[str, int]) -> bytes:
    """`fsa` as an OpenFst VectorFst<StdArc> file (version 2, no symbol tables), arcs sorted by
    label (an acceptor: input = output label; 0 is epsilon)."""
    num_arcs = fsa.num_arcs()
    out = [struct.pack("<i", _FST_MAGIC), _string("vector"), _string("standard"),
           struct.pack("<iiQqqq", 2, 0, _PROPERTIES, 0, len(fsa.arcs), num_arcs)]
    for state, arcs in enumerate(fsa.arcs):
        final = 0.0 if state == fsa.final_state else math.inf
        labelled = sorted((word_ids[w] if w else 0, cost, nxt) for w, cost, nxt in arcs)
        out.append(struct.pack("<fq", final, len(labelled)))
        out.extend(struct.pack("<iifi", label, label, cost, nxt) for label, cost, nxt in labelled)
    return b"".join(out)


def grammar_model_dir(model_path: str | os.PathLike, model,
                      cache: Path | None = None,
                      robots: tuple[str, ...] = ()) -> tuple[Path, list[str]]:
    """A model directory that decodes with the command grammar: the real model's files linked,
    `graph/Gr.fst` and `graph/words.txt` ours (and Kaldi's dither off, as for the free
    recogniser: `voice.model.decoding_overrides`). Built once per grammar and model (cached by
    their hash); returns it and the grammar words the model does not know (left out).
    `robots`: the robot names a run or dry run may name (command_grammar)."""
    from voice.model import decoding_overrides, overlay_model_dir

    fsa = compile_grammar(command_grammar(robots=tuple(robots)))
    ids = {w: model.vosk_model_find_word(w) for w in sorted(fsa.words())}
    missing = sorted(w for w, i in ids.items() if i < 0)
    if missing:
        fsa = _without(fsa, set(missing))
        ids = {w: i for w, i in ids.items() if i >= 0}
    lines = ["<eps> 0"] + [f"{w} {i}" for w, i in sorted(ids.items(), key=lambda kv: kv[1])]
    files, _ = decoding_overrides(model_path)
    files = files | {"graph/Gr.fst": openfst_bytes(fsa, ids),
                     "graph/words.txt": ("\n".join(lines) + "\n").encode()}
    root = overlay_model_dir(model_path, "grammar", files,
                             hide=frozenset({"graph/HCLG.fst"}), cache=cache)
    return root, missing


def _without(fsa: Acceptor, words: set[str]) -> Acceptor:
    """The acceptor without arcs on the given words (a model lacking a word cannot say it)."""
    fsa.arcs = [[a for a in arcs if a[0] not in words] for arcs in fsa.arcs]
    return fsa
