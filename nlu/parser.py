"""The keyword parser: one utterance of text -> one `Command` (§3.2, §4), which may hold steps.

Rule-based, as in the paper: find the known keywords in order, take each parameter from next
to its keyword (the nearest number after "forward"; the direction, then the first number after
"turn"), and drop every unknown word. So "turn right for 60 degrees" and "turn to your right
60 degrees" mean the same, and "it is 5 more meters away" is not understood (no keyword).

`parse()` never raises: input it cannot read is a `Command` with `understood=False`, a reply
that asks the user to repeat, and a `reason` naming the missing keyword or parameter. Its
`to_dict()` is the project's command wire format (`teachbot parse` prints it).

An utterance that is only the tail of a step, cut off from it by a pause, is a `FRAGMENT` (see
`read_fragment` for the tails): the dialogue adds it to the step before it. A fragment has no
head keyword, so a whole command is never one.

Numbers are taken as said, within the task language's limits (graph/limits.py): a number out of
range is refused with the limit in the reply ("I can only go forward up to 100 meters at a
time."), a negative one with what to say instead, one that cannot be read ("5.5.5") is asked
again. A say text must be printable: a lone surrogate or a control character is refused. In
every command's `text`, such characters are replaced by U+FFFD (and elsewhere they separate
words), so a stray one never keeps "stop" from being understood.

Several steps in one utterance (our design; the paper takes one command per utterance): the text
is split at "then", "and then", "after that" (keywords.SEQUENCE_SEPARATORS), and at "and" where
the words on each side are whole commands ("go forward 2 meters and turn right 30 degrees", but
not "if landmark 1 is visible and landmark 2 ..." nor "one hundred and twenty degrees"). Each
part is parsed alone; two or more make one `SEQUENCE` command whose `steps` are the parts, in
order. The steps are the ones a user teaches (moves, say, blocks, load, shutdown) and save and
stop, which end it; "run", "undo", the questions and edits are said on their own. A block opener
is a step like any other ("if landmark 3 is visible then say hello" opens the if and teaches its
first step; "end if" closes it, in the same utterance or a later one). A say text ends only at
"then" / "and then" / "after that" followed by a whole command ("say hello and then stop": say
hello, then stop); a plain "and" never ends it ("say salt and pepper"). A plain "and stop" ends
no step ("go until you see landmark 1 and stop" is one move). A part that is not understood makes
the whole utterance not understood: the robot says which part, and nothing is taught.

Words that would change a command and that the parser cannot take are never dropped: a negation
before the command ("don't turn left"), a unit it cannot go by ("forward 5 seconds"), two
directions at once ("turn left 90 degrees clockwise", "forward 2 meters to the left"): the reply
asks what was meant. Units it can convert (feet, inches, yards, millimeters) are converted, and
the confirmation says the meters.

The task questions and edits are read before the keywords (`_task_command`): "what does NAME
do" (DESCRIBE), "try NAME" (DRY_RUN), "go to step 5" (GOTO_STEP), "in NAME, after step 3, add
turn left" (EDIT, an `Edit`). "run NAME on ROBOT" and "try NAME on ROBOT" name a robot when the
caller passes the known robot names (`parse(text, robots=...)`): the spoken name is matched with
number words as digits ("cobot two" is cobot2).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum

from graph import codec, limits
from api.errors import GraphFormatError, ParseError
from graph.vertices import Action, Condition, Move, Predicate, Say, Shutdown, VertexType

from nlu import keywords, replies
from nlu.keywords import Keyword
from nlu.numbers import DIGITS_BODY, SIGN, NumberSpan, find_numbers


class CommandKind(StrEnum):
    """What an utterance asks for (the "kind" of the wire format)."""

    ACTION = "action"
    IF = "if"
    WHILE = "while"
    DO = "do"
    DO_WHILE = "do_while"
    ELSE = "else"
    END = "end"
    SAVE = "save"
    LOAD = "load"
    RUN = "run"
    CORRECT = "correct"  # run a task in correction mode (§3.5, Figure 7)
    RUN_IT = "run_it"  # run the task just taught ("run it", "do it", "start")
    SHUTDOWN = "shutdown"
    STOP = "stop"
    CONFIRM = "confirm"
    REVERT = "revert"
    CANCEL = "cancel"
    FRAGMENT = "fragment"  # only the tail of a step ("max 5 meters"): see `read_fragment`
    SEQUENCE = "sequence"  # several steps in one utterance: `steps`
    DESCRIBE = "describe"  # "what does get coffee do": `name`
    DRY_RUN = "dry_run"  # "try get coffee": `name`, `robot`
    EDIT = "edit"  # "in get coffee, delete step 2": `name`, `edit`
    GOTO_STEP = "goto_step"  # "go to step 5" (correction mode): `step`


class EditOp(StrEnum):
    """What an edit does to a saved task's numbered step (graph/edit.py)."""

    INSERT_AFTER = "insert_after"
    INSERT_BEFORE = "insert_before"
    DELETE = "delete"
    REPLACE = "replace"


# The kinds a sequence may hold: the steps a user teaches, and save and stop, which end it.
SEQUENCE_KINDS = frozenset({"action", "if", "while", "do", "do_while", "else", "end",
                            "shutdown", "load", "save", "stop"})
# The kinds an edit may add: an action, or the check that opens a block (graph/edit.py puts in
# its empty block, or changes a check's condition); several actions said as a sequence.
EDIT_ACTIONS = frozenset({"action", "shutdown"})
EDIT_KINDS = frozenset({"action", "shutdown", "if", "while"})


class Block(StrEnum):
    """Which block an "end ..." names: "end if", "end else", "end loop"/"end while", "end do"."""

    IF = "if"
    ELSE = "else"
    LOOP = "loop"
    DO = "do"


WIRE_VERTEX_KEYS = ("action", "type", "until")  # a command's vertex: no id, no children yet


@dataclass(frozen=True)
class Command:
    """One parsed utterance. Fields that do not apply to the kind are None."""

    understood: bool
    text: str
    reply: str
    kind: CommandKind | None = None
    action: Action | None = None  # kind action / shutdown
    until: Condition | None = None  # kind action: the vertex is a DoUntil when set
    condition: Condition | None = None  # kind if / while / do_while
    name: str | None = None  # kind save / load / run: the task name, lower-case words
    block: Block | None = None  # kind end: which block the user named, None for plain "end"
    reason: str | None = None  # why it was not understood
    steps: tuple[Command, ...] = ()  # kind sequence: the steps, in the order said
    edit: Edit | None = None  # kind edit
    step: int | None = None  # kind goto_step: the step number (1-based, as described)
    robot: str | None = None  # kind run / dry_run: the robot named ("on cobot 2"), or None

    def to_dict(self) -> dict:
        """The command wire format (`teachbot parse`)."""
        if not self.understood:
            return {"understood": False, "reply": self.reply, "reason": self.reason,
                    "text": self.text}
        out: dict = {"understood": True, "kind": str(self.kind)}
        if self.kind == CommandKind.SEQUENCE:
            out["commands"] = [step.to_dict() for step in self.steps]
        if self.kind in (CommandKind.ACTION, CommandKind.SHUTDOWN) and self.action is not None:
            vertex: dict = {"type": str(VertexType.DO_UNTIL if self.until else VertexType.DO),
                            "action": codec.encode_action(self.action)}
            if self.until is not None:
                vertex["until"] = codec.encode_condition(self.until)
            out["vertex"] = vertex
        if self.condition is not None:
            out["condition"] = codec.encode_condition(self.condition)
        if self.name is not None:
            out["name"] = self.name
        if self.block is not None:
            out["block"] = str(self.block)
        if self.robot is not None:
            out["robot"] = self.robot
        if self.edit is not None:
            out["edit"] = self.edit.to_dict()
        if self.step is not None:
            out["step"] = self.step
        out["reply"] = self.reply
        out["text"] = self.text
        return out

    @classmethod
    def from_dict(cls, data: dict) -> Command:
        """Read a command back from the wire format; `ParseError` names what is wrong."""
        if not isinstance(data, dict):
            raise ParseError(f"a command must be a JSON object, not {type(data).__name__}")
        understood = data.get("understood")
        if not isinstance(understood, bool):
            raise ParseError("command: 'understood' must be true or false")
        text = _str_field(data, "text", default="")
        reply = _str_field(data, "reply", default="")
        if not understood:
            return cls(False, text, reply, reason=_str_field(data, "reason", default=None))
        try:
            kind = CommandKind(data.get("kind"))
        except ValueError:
            raise ParseError(f"command: unknown kind {data.get('kind')!r}; allowed kinds are "
                             + ", ".join(k.value for k in CommandKind)) from None
        action = until = condition = None
        if kind == CommandKind.SEQUENCE:
            steps = data.get("commands")
            if not isinstance(steps, list) or len(steps) < 2:
                raise ParseError("command: kind 'sequence' needs 'commands', a list of two or more")
            commands = tuple(cls.from_dict(step) for step in steps)
            for step in commands:
                if not step.understood or step.kind not in SEQUENCE_KINDS:
                    raise ParseError(f"command.commands: a sequence holds only the kinds "
                                     f"{', '.join(sorted(SEQUENCE_KINDS))}")
            return cls(True, text, reply, kind=kind, steps=commands)
        if kind == CommandKind.ACTION:
            vertex = data.get("vertex")
            if not isinstance(vertex, dict):
                raise ParseError("command: kind 'action' needs a 'vertex' object")
            unknown = [key for key in vertex if key not in WIRE_VERTEX_KEYS]
            if unknown:
                raise ParseError(f"command.vertex: unknown key(s) "
                                 f"{', '.join(codec.short(key) for key in unknown)}; allowed "
                                 f"keys are {', '.join(WIRE_VERTEX_KEYS)}")
            action = _decoded(codec.decode_action, vertex.get("action"), "command.vertex.action")
            if vertex.get("until") is not None:
                until = _decoded(codec.decode_condition, vertex["until"], "command.vertex.until")
            if vertex.get("type") not in (VertexType.DO, VertexType.DO_UNTIL):
                raise ParseError("command.vertex.type must be 'Do' or 'DoUntil'")
            if (vertex["type"] == VertexType.DO_UNTIL) != (until is not None):
                raise ParseError("command.vertex: a DoUntil needs 'until', a Do has none")
            if until is not None and not isinstance(action, Move):
                raise ParseError("command.vertex: only a move can be closed-loop")
        elif kind == CommandKind.SHUTDOWN:
            action = Shutdown()  # a Shutdown is a Do vertex in a task (§3.1)
        if data.get("condition") is not None:
            condition = _decoded(codec.decode_condition, data["condition"], "command.condition")
        if kind in (CommandKind.IF, CommandKind.WHILE, CommandKind.DO_WHILE) and condition is None:
            raise ParseError(f"command: kind {kind.value!r} needs a 'condition'")
        name = _str_field(data, "name", default=None)
        if kind in (CommandKind.SAVE, CommandKind.LOAD, CommandKind.RUN, CommandKind.CORRECT) \
                and not name:
            raise ParseError(f"command: kind {kind.value!r} needs a 'name'")
        robot = _str_field(data, "robot", default=None)
        edit = Edit.from_dict(data["edit"]) if data.get("edit") is not None else None
        if kind == CommandKind.EDIT and edit is None:
            raise ParseError("command: kind 'edit' needs an 'edit'")
        step = data.get("step")
        if kind == CommandKind.GOTO_STEP and not _is_step_number(step):
            raise ParseError("command: kind 'goto_step' needs a 'step', a whole number from 1")
        if kind in (CommandKind.DESCRIBE, CommandKind.DRY_RUN) and not name:
            raise ParseError(f"command: kind {kind.value!r} needs a 'name'")
        block = data.get("block")
        try:
            block = Block(block) if block is not None else None
        except ValueError:
            raise ParseError(f"command: unknown block {codec.short(block)}; allowed are "
                             + ", ".join(b.value for b in Block)) from None
        return cls(True, text, reply, kind=kind, action=action, until=until,
                   condition=condition, name=name, block=block, edit=edit,
                   step=step if kind == CommandKind.GOTO_STEP else None, robot=robot)


def _is_step_number(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1


@dataclass(frozen=True)
class Edit:
    """An edit of a saved task: `op` on step number `step` (1-based, the numbering of the task's
    description, graph/describe.py); `command` is the new step (None for a delete)."""

    op: EditOp
    step: int
    command: Command | None = None

    def to_dict(self) -> dict:
        out: dict = {"op": str(self.op), "step": self.step}
        if self.command is not None:
            out["command"] = self.command.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: object) -> Edit:
        if not isinstance(data, dict):
            raise ParseError("command.edit must be a JSON object")
        try:
            op = EditOp(data.get("op"))
        except ValueError:
            raise ParseError(f"command.edit: unknown op {codec.short(data.get('op'))}; allowed "
                             "are " + ", ".join(o.value for o in EditOp)) from None
        if not _is_step_number(data.get("step")):
            raise ParseError("command.edit: 'step' must be a whole number from 1")
        command = None
        if data.get("command") is not None:
            command = Command.from_dict(data["command"])
        if (command is None) != (op == EditOp.DELETE):
            raise ParseError("command.edit: a delete has no 'command', every other op has one")
        return cls(op, data["step"], command)


def _str_field(data: dict, key: str, default: str | None) -> str | None:
    value = data.get(key, default)
    if value is not None:
        if not isinstance(value, str):
            raise ParseError(f"command: {key!r} must be a string")
        problem = limits.text_problem(value)
        if problem:
            raise ParseError(f"command: {key!r} {problem}")
    return value


def _decoded(decode, data: object, place: str):
    """`decode(data, place)` by the task language's codec (graph/codec.py), the same rules as a
    task file's; its refusal is the wire format's ParseError."""
    try:
        return decode(data, place)
    except GraphFormatError as error:
        raise ParseError(str(error)) from None


# --- tokens and keyword spotting -------------------------------------------------------------

# A sign belongs to the number only where it starts a word ("-5", not the "-" of "5-10").
_TOKEN = re.compile(rf"(?<![\w.,]){SIGN}{DIGITS_BODY}|{DIGITS_BODY}|[^\W\d_]+|°")


@dataclass(frozen=True)
class Token:
    word: str  # lower case
    start: int  # character offsets in the original text
    end: int


def tokenize(text: str) -> list[Token]:
    """Lower-case word and number tokens with their place in the text; punctuation is dropped.

    "30°" reads as "30 degrees"; "isn't" as "isn not" (the "t" after an "n" word is a "not").
    """
    tokens: list[Token] = []
    for match in _TOKEN.finditer(text):
        word = match.group().lower()
        if word == keywords.DEGREE_SIGN:
            word = "degrees"
        elif word == "t" and tokens and tokens[-1].word.endswith("n") and \
                text[tokens[-1].end:match.start()] in ("'", "’"):
            word = "not"
        tokens.append(Token(word, match.start(), match.end()))
    return tokens


@dataclass(frozen=True)
class Spot:
    """A keyword found at tokens[index : index + length]."""

    keyword: Keyword
    index: int
    length: int = 1


def spot_keywords(words: list[str]) -> list[Spot]:
    """The keywords in the words, in order; phrases before single words, longest first."""
    spots: list[Spot] = []
    longest = max(len(phrase) for phrase in keywords.PHRASES)
    i = 0
    while i < len(words):
        for size in range(longest, 1, -1):
            phrase = tuple(words[i:i + size])
            if len(phrase) == size and phrase in keywords.PHRASES:
                spots.append(Spot(keywords.PHRASES[phrase], i, size))
                i += size
                break
        else:
            if words[i] in keywords.WORDS:
                spots.append(Spot(keywords.WORDS[words[i]], i))
            elif words[i] in keywords.DISTANCE_UNITS_M:
                spots.append(Spot(Keyword.DISTANCE_UNIT, i))
            elif words[i] in keywords.ANGLE_UNITS_RAD:
                spots.append(Spot(Keyword.ANGLE_UNIT, i))
            i += 1
    return spots


# Keywords that decide what kind of command an utterance is: the first one found wins.
HEADS = frozenset({
    Keyword.SAY, Keyword.SAVE, Keyword.LOAD, Keyword.RUN, Keyword.CORRECT, Keyword.END, Keyword.DO,
    Keyword.WHILE, Keyword.IF, Keyword.ELSE, Keyword.FORWARD, Keyword.BACKWARD, Keyword.GO,
    Keyword.TURN, Keyword.SHUTDOWN, Keyword.STOP, Keyword.CONFIRM, Keyword.REVERT,
    Keyword.CANCEL, Keyword.NOTHING,
})


@dataclass
class _Pieces:
    """The pieces of one utterance the rules look at."""

    text: str  # printable: every unprintable character replaced (see the module docstring)
    raw: str  # as given, for the say rule's check
    tokens: list[Token]
    words: list[str]
    spots: list[Spot]
    numbers: list[NumberSpan]
    robots: tuple[str, ...] = field(default=())  # the known robot names ("run X on ROBOT")

    def spots_between(self, start: int, end: int) -> list[Spot]:
        return [s for s in self.spots if start <= s.index < end]

    def first(self, keyword: Keyword, start: int = 0, end: int | None = None) -> Spot | None:
        end = len(self.words) if end is None else end
        return next((s for s in self.spots if s.keyword == keyword and start <= s.index < end),
                    None)

    def number_after(self, start: int, end: int | None = None) -> NumberSpan | None:
        end = len(self.words) if end is None else end
        return next((n for n in self.numbers if start <= n.start < end), None)

    def number_before(self, end: int, start: int = 0) -> NumberSpan | None:
        before = [n for n in self.numbers if start <= n.start and n.end <= end]
        return before[-1] if before else None

    def unit_after(self, number: NumberSpan) -> str | None:
        """The unit word right after a number ("5 meters"), if any."""
        if number.end < len(self.words):
            word = self.words[number.end]
            if word in keywords.DISTANCE_UNITS_M or word in keywords.ANGLE_UNITS_RAD:
                return word
        return None


def parse(text: str, robots: Sequence[str] = ()) -> Command:
    """Parse one utterance. Never raises; see the module docstring. `robots`: the robot names
    the caller knows, for "run NAME on ROBOT" (none: "on ..." is part of the task name)."""
    u = _pieces(text if isinstance(text, str) else str(text), robots)
    return _task_command(u) or _sequence(u) or _one(u)


def _pieces(text: str, robots: Sequence[str] = ()) -> _Pieces:
    raw, text = text, limits.printable(text)  # same length: token offsets hold in both
    tokens = tokenize(text)
    words = [t.word for t in tokens]
    return _Pieces(text, raw, tokens, words, spot_keywords(words), find_numbers(words),
                   tuple(robots))


def _one(utterance: _Pieces) -> Command:
    """The utterance as one command (the paper's parse: the first head keyword decides)."""
    head = next((s for s in utterance.spots if s.keyword in HEADS), None)
    if head is None:
        fragment = _fragment(utterance)
        if fragment is not None:
            return Command(True, utterance.text, replies.fragment_alone(fragment.spoken(),
                                                                        fragment.example()),
                           kind=CommandKind.FRAGMENT)
        return _not_understood(utterance.text, "no action keyword (forward, turn, say, if, "
                                               "while, do, end, save, load, run, shutdown, "
                                               "stop, cancel)")
    negation = _negation(utterance, head)
    if negation is not None:
        return negation
    rule = _RULES[head.keyword]
    return rule(utterance, head)


def _negation(u: _Pieces, head: Spot) -> Command | None:
    """A negation before the command ("don't turn left", "do not stop", "never say that"): the
    robot asks what to do instead rather than drop it."""
    before = u.words[:head.index]
    if head.keyword == Keyword.DO and u.words[head.index + 1:head.index + 2] == ["not"]:
        before = ["do not"]
    said = next((w for w in before if w in keywords.NEGATIONS or w == "do not"), None)
    if said is None:
        return None
    word = {"don": "don't", "dont": "don't", "mustn": "mustn't", "shouldn": "shouldn't"}.get(
        said, said)
    return _not_understood(u.text, f"a negation ({word}) before the command",
                           replies.negation(word))


# --- several steps in one utterance ------------------------------------------------------

# Words that may come before a step's keyword without changing it ("and then please turn left",
# "can you go forward"): a step after a separator starts with these and then its keyword.
LEAD_IN = keywords.POLITE_WORDS | {"also", "you", "can", "could", "would", "will", "i", "want",
                                   "need", "to", "should", "um", "uh", "er", "ok", "okay", "so",
                                   "next", "finally", "then", "and", "robot"}
_SEPARATORS = sorted((tuple(s.split()) for s in keywords.SEQUENCE_SEPARATORS), key=len,
                     reverse=True)


def _part(u: _Pieces, start: int, end: int) -> _Pieces:
    """The words [start, end) as an utterance of their own (the last part keeps the text's end:
    a say text's final punctuation)."""
    first = u.tokens[start].start
    last = u.tokens[end - 1].end if end < len(u.tokens) else len(u.raw)
    return _pieces(u.raw[first:last], u.robots)


def _starts_command(u: _Pieces, start: int, end: int) -> bool:
    """Do words [start, end) begin with a head keyword, after lead-in words only?"""
    head = next((s for s in u.spots if start <= s.index < end and s.keyword in HEADS), None)
    return head is not None and all(w in LEAD_IN for w in u.words[start:head.index])


def _step(command: Command) -> bool:
    """Can the command be one step of a sequence?"""
    return command.understood and command.kind in SEQUENCE_KINDS


def _says(command: Command) -> bool:
    return command.understood and isinstance(command.action, Say)


# The longest step looked for before an "and" (the paper's longest, "move forward until you are
# 0.1 meters from landmark 1 max 5 meters", is 13 words): longer ones are read as one command.
MAX_STEP_WORDS = 40


def _read(u: _Pieces, start: int, end: int) -> list[Command]:
    """Words [start, end) as commands: split at the first "and" between a whole step and words
    that start with a command's keyword, else one command. A say takes the rest (a plain "and"
    never ends its text); "and stop" ends no step."""
    head = next((s for s in u.spots if start <= s.index < end and s.keyword in HEADS), None)
    if head is not None and head.keyword != Keyword.SAY:
        for cut in range(head.index + 1, min(end - 1, start + MAX_STEP_WORDS + 1)):
            if u.words[cut] != keywords.SEQUENCE_AND or not _starts_command(u, cut + 1, end):
                continue
            left = _parse_part(_part(u, start, cut))
            if not _step(left):
                continue
            after = next(s for s in u.spots if cut < s.index < end and s.keyword in HEADS)
            if after.keyword == Keyword.STOP:
                continue  # "go until you see landmark 1 and stop": one step
            return [left, *_read(u, cut + 1, end)]  # a part not understood is said so
    return [_parse_part(_part(u, start, end))]


def _parse_part(u: _Pieces) -> Command:
    return _task_command(u) or _one(u)


def _sequence(u: _Pieces) -> Command | None:
    """Several steps said in one utterance (see the module docstring), or None for one."""
    words = u.words
    cuts: list[tuple[int, int]] = []
    i = 0
    while i < len(words):
        sep = next((s for s in _SEPARATORS if tuple(words[i:i + len(s)]) == s), None)
        if sep is None:
            i += 1
        else:
            cuts.append((i, i + len(sep)))
            i += len(sep)
    if not cuts and keywords.SEQUENCE_AND not in words:
        return None
    starts = [0] + [e for _, e in cuts]
    ends = [s for s, _ in cuts] + [len(words)]
    parts: list[tuple[int, int, list[Command]]] = []
    for start, end in zip(starts, ends):
        if parts and _says(parts[-1][2][-1]):
            read = _read(u, start, end) if start < end and _starts_command(u, start, end) \
                else None
            if read is None or not all(_step(c) for c in read):  # the say text goes on
                first = parts[-1][0]
                parts[-1] = (first, end, _read(u, first, end))
                continue
        if start == end:
            continue  # "forward 2 meters then": nothing more
        if parts and not _starts_command(u, start, end):
            said = _part(u, start, end).text
            return _not_understood(u.text, f"{said!r} after a step is no command",
                                   replies.part_not_understood(said))
        parts.append((start, end, _read(u, start, end)))
    steps = [c for _, _, commands in parts for c in commands]
    if len(steps) < 2:
        return None
    for k, step in enumerate(steps):
        if not step.understood or step.kind == CommandKind.FRAGMENT:
            reply = step.reply if step.understood is False and step.reply != \
                replies.NOT_UNDERSTOOD else replies.part_not_understood(step.text)
            return _not_understood(u.text, f"step {k + 1} ({step.text!r}): "
                                           f"{step.reason or 'only the end of a step'}", reply)
        if step.kind not in SEQUENCE_KINDS:
            return _not_understood(u.text, f"step {k + 1} ({step.text!r}) is a {step.kind} "
                                           "command, said on its own",
                                   replies.on_its_own(step.text))
        if step.kind == CommandKind.STOP and k != len(steps) - 1:
            return _not_understood(u.text, "stop ends the instruction: nothing can follow it",
                                   replies.STOP_LAST)
    return Command(True, u.text, replies.sequence_confirmation([phrase(c) for c in steps]),
                   kind=CommandKind.SEQUENCE, steps=tuple(steps))


def phrase(command: Command) -> str:
    """A step as a part of a sentence: "go forward for 2 meters", "if Landmark 3 is seen"."""
    kind = command.kind
    if command.action is not None:
        return replies.describe(command.action, command.until)
    if kind in (CommandKind.IF, CommandKind.WHILE):
        return f"{kind} {replies.condition_state(command.condition)}"
    if kind == CommandKind.DO_WHILE:
        return f"repeat that while {replies.condition_state(command.condition)}"
    words = {CommandKind.DO: "repeat", CommandKind.ELSE: "otherwise",
             CommandKind.STOP: "finish the instruction"}
    if kind in words:
        return words[kind]
    if kind == CommandKind.END:
        return {Block.LOOP: "end the loop", Block.DO: "end the loop"}.get(command.block,
                                                                          "end the if")
    if kind == CommandKind.LOAD:
        return f"do {command.name}"
    if kind == CommandKind.SAVE:
        return f"save the task as {command.name}"
    return command.text


# --- task questions, dry runs and edits -----------------------------------------------------

def robot_name(words: Sequence[str], robots: Sequence[str]) -> str | None:
    """The known robot that spoken words name ("cobot two", "cobot 2", "Cobot-2" -> cobot2), or
    None. Number words are read as digits; case, spaces and punctuation do not count."""
    words = list(words)
    if not words or not robots:
        return None
    spoken = []
    numbers = {n.start: n for n in find_numbers(words) if n.problem is None}
    i = 0
    while i < len(words):
        number = numbers.get(i)
        if number is not None and number.value == int(number.value):
            spoken.append(str(int(number.value)))
            i = number.end
        else:
            spoken.append(words[i])
            i += 1
    known = {_squashed(r): r for r in robots}
    return known.get(_squashed("".join(spoken)))


def _squashed(name: str) -> str:
    return re.sub(r"[\W_]", "", name.lower())


def _clean_name(words: Sequence[str]) -> str:
    """A task name from its words: filler before it ("the task", "my") and "task" after it gone."""
    words = [w for w in words if w != "please"]
    while len(words) > 1 and words[0] in keywords.NAME_FILLER:
        words = words[1:]
    if len(words) > 1 and words[-1] == "task":
        words = words[:-1]
    name = " ".join(words)
    pointing = keywords.NAME_FILLER | keywords.POLITE_WORDS | keywords.POINTING_WORDS
    return "" if not name or all(w in pointing for w in words) else name


def _name_and_robot(u: _Pieces, words: list[str]) -> tuple[list[str], str | None]:
    """A task name's words without a final "on ROBOT" that names a known robot, and the robot."""
    for k in range(len(words) - 2, 0, -1):
        if words[k] == keywords.ROBOT_LINK:
            robot = robot_name(words[k + 1:], u.robots)
            if robot is not None:
                return words[:k], robot
    return words, None


def _task_command(u: _Pieces) -> Command | None:
    """The questions about a saved task, its dry run and its edits, or None for anything else."""
    w = u.words
    i, j = 0, len(w)
    while i < j and w[i] in keywords.POLITE_WORDS:
        i += 1
    while j > i and w[j - 1] in keywords.POLITE_WORDS:
        j -= 1
    if i >= j:
        return None
    return _goto(u, i, j) or _describe(u, i, j) or _dry_run(u, i, j) or _edit(u, i, j)


def _step_number(u: _Pieces, at: int) -> NumberSpan | None:
    """The number said right after "step" at `at` (words[at] == "step"), if there is one."""
    if at >= len(u.words) or u.words[at] != keywords.STEP_WORD:
        return None
    return next((n for n in u.numbers if n.start == at + 1), None)


def _step_refusal(u: _Pieces, number: NumberSpan) -> Command | None:
    value = number.value
    if number.problem or not math.isfinite(value) or value != int(value) or value < 1:
        return _not_understood(u.text, f"a step number is a whole number from 1, not "
                                       f"{_written(u, number)}", replies.STEP_NUMBER)
    return None


def _goto(u: _Pieces, i: int, j: int) -> Command | None:
    w = u.words
    if w[i] not in keywords.GOTO_VERBS:
        return None
    k = i + 1
    while k < j and w[k] in keywords.GOTO_WORDS:
        k += 1
    number = _step_number(u, k)
    if keywords.GOTO_WORDS[1] not in w[i + 1:k] or number is None or number.end != j:
        return None
    refusal = _step_refusal(u, number)
    if refusal is not None:
        return refusal
    step = int(number.value)
    return Command(True, u.text, f"I will go to step {step}.", kind=CommandKind.GOTO_STEP,
                   step=step)


def _opened(w: list[str], i: int, j: int, openers) -> int | None:
    """Where the words after one of the openers start, or None."""
    for opener in openers:
        if tuple(w[i:i + len(opener)]) == opener:
            return i + len(opener)
    return None


def _describe(u: _Pieces, i: int, j: int) -> Command | None:
    w = u.words
    start = _opened(w, i, j, keywords.DESCRIBE_OPENERS)
    if start is None:
        return None
    if w[i:i + 2] == ["what", "does"]:  # "what does NAME do"
        if w[j - 1] != keywords.DESCRIBE_CLOSER:
            return None
        j -= 1
    name = _clean_name(w[start:j])
    if not name:
        return None
    return Command(True, u.text, f"I will tell you what {name} does.",
                   kind=CommandKind.DESCRIBE, name=name)


def _dry_run(u: _Pieces, i: int, j: int) -> Command | None:
    w = u.words
    start = _opened(w, i, j, keywords.DRY_RUN_OPENERS)
    if start is None:
        return None
    if w[i:i + 2] == ["what", "would"]:  # "what would NAME do"
        if w[j - 1] != keywords.DRY_RUN_CLOSER:
            return None
        j -= 1
    elif w[i] != "dry" and start < j:
        # "try to go forward 2 meters": a command, not a task name
        rest = _one(_part(u, start, j))
        if rest.understood and rest.kind != CommandKind.FRAGMENT:
            return None
    words, robot = _name_and_robot(u, w[start:j])
    name = _clean_name(words)
    if not name:
        return None
    where = f" on {robot}" if robot else ""
    return Command(True, u.text, f"I will try {name}{where} without moving.",
                   kind=CommandKind.DRY_RUN, name=name, robot=robot)


def _edit(u: _Pieces, i: int, j: int) -> Command | None:
    """ "in NAME, after step 3, add turn left", "in NAME, delete step 2", "in NAME, change step
    3 to forward 6 meters", "add turn left before step 2" (no NAME: the caller's task)."""
    w = u.words
    edit_words = {*keywords.EDIT_PLACES, *keywords.EDIT_ADD, *keywords.EDIT_DELETE,
                  *keywords.EDIT_REPLACE}
    name = None
    k = i
    if w[k] in keywords.EDIT_IN:
        m = next((x for x in range(k + 1, j) if w[x] in edit_words
                  and _edit_shape(u, x, j) is not None), None)
        if m is None:
            return None
        name = _clean_name(w[k + 1:m]) or None
        if name is None:
            return None
        k = m
    shape = _edit_shape(u, k, j)
    if shape is None:
        return None
    op, number, command_start, command_end = shape
    refusal = _step_refusal(u, number)
    if refusal is not None:
        return refusal
    step = int(number.value)
    command = None
    if op != EditOp.DELETE:
        said = _part(u, command_start, command_end)
        command = parse(said.raw, u.robots)
        allowed = command.understood and (command.kind in EDIT_KINDS or (
            command.kind == CommandKind.SEQUENCE and all(c.kind in EDIT_ACTIONS
                                                         for c in command.steps)))
        if not allowed:
            reply = command.reply if not command.understood and \
                command.reply != replies.NOT_UNDERSTOOD else replies.edit_step_unknown(said.text)
            return _not_understood(u.text, f"an edit adds a step such as forward 2 meters, not "
                                           f"{said.text!r}", reply)
    edit = Edit(op, step, command)
    return Command(True, u.text, replies.edit_confirmation(str(op), step, name,
                                                           phrase(command) if command else None),
                   kind=CommandKind.EDIT, name=name, edit=edit)


def _edit_shape(u: _Pieces, k: int, j: int) -> tuple[EditOp, NumberSpan, int, int] | None:
    """The edit said in words [k, j): its op, step number and the new step's words."""
    w = u.words
    if w[k] in keywords.EDIT_PLACES:  # after step 3 [add] COMMAND
        number = _step_number(u, k + 1)
        if number is None or number.end >= j:
            return None
        start = number.end + (w[number.end] in keywords.EDIT_ADD)
        return (EditOp(keywords.EDIT_PLACES[w[k]]), number, start, j) if start < j else None
    if w[k] in keywords.EDIT_ADD:  # add COMMAND after step 3
        for x in range(j - 3, k + 1, -1):
            if w[x] in keywords.EDIT_PLACES:
                number = _step_number(u, x + 1)
                if number is not None and number.end == j:
                    return EditOp(keywords.EDIT_PLACES[w[x]]), number, k + 1, x
        return None
    if w[k] in keywords.EDIT_DELETE:  # delete step 2
        number = _step_number(u, k + 1)
        if number is None or number.end != j:
            return None
        return EditOp.DELETE, number, j, j
    if w[k] in keywords.EDIT_REPLACE:  # change step 3 to COMMAND
        number = _step_number(u, k + 1)
        if number is None or number.end >= j - 1 or \
                w[number.end] not in keywords.EDIT_REPLACE_LINKS:
            return None
        return EditOp.REPLACE, number, number.end + 1, j
    return None


def _not_understood(text: str, reason: str, reply: str = replies.NOT_UNDERSTOOD) -> Command:
    return Command(False, text, reply, reason=reason)


@dataclass(frozen=True)
class _Refusal:
    """Why a parameter cannot be taken, and what the robot says (the limit, or "repeat that")."""

    reason: str
    reply: str = replies.NOT_UNDERSTOOD

    def command(self, u: _Pieces, prefix: str = "") -> Command:
        return _not_understood(u.text, prefix + self.reason, self.reply)


# --- the rules, one per head keyword ---------------------------------------------------------

def _say(u: _Pieces, head: Spot) -> Command:
    rest = u.raw[u.tokens[head.index].end:]
    problem = limits.text_problem(rest.strip().replace("\t", " "))
    if problem:
        return _not_understood(u.text, f"the text to say {problem}", replies.UNSAYABLE)
    quotes = "\"'“”‘’`"
    message = rest.strip().lstrip(":,-–— ").strip().strip(quotes).strip()
    message = message.rstrip(".").strip().strip(quotes).strip()  # 'say "hello".'
    message = re.sub(r"\s+", " ", message)
    if not message or not any(ch.isalnum() for ch in message):
        return _not_understood(u.text, "say needs the text to say (say hello)")
    action = Say(message)
    return Command(True, u.text, replies.confirmation(action), kind=CommandKind.ACTION,
                   action=action)


def _task_name(u: _Pieces, head: Spot) -> str:
    words = u.words[head.index + head.length:]
    words = [w for w in words if w != "please"]
    if head.keyword == Keyword.CORRECT:  # "correction mode for NAME", "correction of NAME"
        if words[:1] == [keywords.CORRECTION_MODE]:
            words = words[1:]
        if words[:1] and words[0] in keywords.CORRECTION_LINKS:
            words = words[1:]
    while len(words) > 1 and words[0] in keywords.NAME_FILLER:
        words = words[1:]
    if len(words) > 1 and words[-1] == "task":
        words = words[:-1]
    return " ".join(words)


def _run_it(u: _Pieces, head: Spot) -> Command | None:
    """"run it", "do it", "start", "run this task now": a run verb and nothing after it but one
    of RUN_IT_OBJECTS (and polite words), or "start" alone; None for anything else."""
    if u.words[head.index] not in keywords.RUN_IT_VERBS:
        return None
    rest = " ".join(w for w in u.words[head.index + head.length:] if w not in keywords.POLITE_WORDS)
    alone = not rest and u.words[head.index] == keywords.RUN_IT_ALONE
    if rest in keywords.RUN_IT_OBJECTS or alone:
        return Command(True, u.text, "I will run the task just taught.", kind=CommandKind.RUN_IT)
    return None


def _named(kind: CommandKind, verb: str, reply: str):
    def rule(u: _Pieces, head: Spot) -> Command:
        name = _task_name(u, head)
        if not name or all(w in keywords.NAME_FILLER | keywords.POLITE_WORDS | keywords.POINTING_WORDS
                           for w in name.split()):
            # "load that", "run now", "load their": no name at all
            run_it = _run_it(u, head) if kind == CommandKind.RUN else None
            if run_it is not None:
                return run_it
            return _not_understood(u.text, f"{verb} needs a task name ({verb} get coffee)")
        robot = None
        if kind == CommandKind.RUN:
            words, robot = _name_and_robot(u, name.split())
            name = " ".join(words)
        where = f" on {robot}" if robot else ""
        return Command(True, u.text, reply.format(name=name + where), kind=kind, name=name,
                       robot=robot)
    return rule


def _end(u: _Pieces, head: Spot) -> Command:
    after = u.spots_between(head.index + head.length, len(u.words))
    block = None
    if after:
        block = {Keyword.IF: Block.IF, Keyword.ELSE: Block.ELSE, Keyword.WHILE: Block.LOOP,
                 Keyword.LOOP: Block.LOOP, Keyword.DO: Block.DO}.get(after[0].keyword)
    reply = replies.LOOP_ENDED if block == Block.LOOP else "OK."
    return Command(True, u.text, reply, kind=CommandKind.END, block=block)


def _nothing(u: _Pieces, head: Spot) -> Command:
    return Command(True, u.text, "OK.", kind=CommandKind.END)


def _condition_command(kind: CommandKind, what: str):
    def rule(u: _Pieces, head: Spot) -> Command:
        condition = _condition(u, head.index + head.length, len(u.words))
        if isinstance(condition, _Refusal):
            return condition.command(u, f"{what} needs a condition: ")
        if kind == CommandKind.IF:
            reply = replies.if_prompt(condition)
        else:
            reply = replies.IN_LOOP
        return Command(True, u.text, reply, kind=kind, condition=condition)
    return rule


def _do(u: _Pieces, head: Spot) -> Command:
    run_it = _run_it(u, head)  # "do it"; "do" alone opens a do loop
    if run_it is not None:
        return run_it
    loop_while = u.first(Keyword.WHILE, head.index + 1)
    if loop_while is not None:
        condition = _condition(u, loop_while.index + 1, len(u.words))
        if isinstance(condition, _Refusal):
            return condition.command(u, "do while needs a condition: ")
        return Command(True, u.text, replies.LOOP_ENDED, kind=CommandKind.DO_WHILE,
                       condition=condition)
    return Command(True, u.text, replies.IN_LOOP, kind=CommandKind.DO)


def _simple(kind: CommandKind, reply: str):
    def rule(u: _Pieces, head: Spot) -> Command:
        action = Shutdown() if kind == CommandKind.SHUTDOWN else None
        return Command(True, u.text, reply, kind=kind, action=action)
    return rule


def _motion(u: _Pieces, head: Spot) -> Command:
    until = u.first(Keyword.UNTIL, head.index)
    end = until.index if until is not None else len(u.words)
    is_turn = head.keyword == Keyword.TURN
    if head.keyword == Keyword.GO:
        has_direction = any(s.keyword in (Keyword.FORWARD, Keyword.BACKWARD)
                            for s in u.spots_between(head.index, end))
        if not has_direction:
            if u.first(Keyword.TURN, head.index, end) is not None:
                is_turn = True
            elif any(s.keyword in (Keyword.LEFT, Keyword.RIGHT)
                     for s in u.spots_between(head.index, end)):
                return _not_understood(u.text, "to turn, say turn left or turn right")
    if is_turn:
        return _turn(u, head, until, end)
    return _move(u, head, until, end)


def _max_bound(u: _Pieces, start: int) -> NumberSpan | None:
    bound = u.first(Keyword.MAX, start)
    return u.number_after(bound.index + bound.length) if bound is not None else None


def _distance_m(u: _Pieces, number: NumberSpan) -> float | _Refusal:
    """The number in meters as said (sign kept), or why it is not a distance."""
    if number.problem:
        return _Refusal(number.problem, replies.unreadable(_written(u, number)))
    unit = u.unit_after(number)
    if unit in keywords.ANGLE_UNITS_RAD:
        return _Refusal(f"a distance is in meters, not {unit}")
    other = _unsupported_unit(u, number)
    if other is not None:
        return _Refusal(f"a distance is in meters, not {other}",
                        replies.unsupported_unit(other, "meters", "forward 2 meters"))
    return number.value * keywords.DISTANCE_UNITS_M.get(unit or "meters", 1.0)


def _angle_rad(u: _Pieces, number: NumberSpan,
               default_unit: str = "degrees") -> float | _Refusal:
    """The number in radians as said (sign kept), or why it is not an angle."""
    if number.problem:
        return _Refusal(number.problem, replies.unreadable(_written(u, number)))
    unit = u.unit_after(number)
    if unit in keywords.DISTANCE_UNITS_M:
        return _Refusal(f"an angle is in degrees or radians, not {unit}")
    other = _unsupported_unit(u, number)
    if other is not None:
        return _Refusal(f"an angle is in degrees or radians, not {other}",
                        replies.unsupported_unit(other, "degrees", "turn left 90 degrees"))
    return number.value * keywords.ANGLE_UNITS_RAD[unit or default_unit]


def _unsupported_unit(u: _Pieces, number: NumberSpan) -> str | None:
    """A unit word after the number that the robot cannot go by ("5 seconds"), or None."""
    if number.end < len(u.words) and u.words[number.end] in keywords.UNSUPPORTED_UNITS:
        return u.words[number.end]
    return None


def _written(u: _Pieces, number: NumberSpan) -> str:
    return " ".join(u.words[number.start:number.end])


def _travel_m(u: _Pieces, number: NumberSpan, direction: str, what: str) -> float | _Refusal:
    """How far a move goes: above zero and within the limits (graph/limits.py)."""
    distance = _distance_m(u, number)
    if isinstance(distance, _Refusal):
        return distance
    if distance < 0:
        return _Refusal(f"{direction} takes a distance, and {_written(u, number)} is negative",
                        replies.negative_distance(direction, -distance)
                        if -distance <= limits.MAX_MOVE_DISTANCE_M else replies.NEGATIVE_DISTANCE)
    if not distance > 0:
        return _Refusal(f"{direction} needs {what} above zero")
    if distance > limits.MAX_MOVE_DISTANCE_M:
        return _Refusal(f"{direction} {distance:g} meters is more than the "
                        f"{limits.MAX_MOVE_DISTANCE_M:g} meters a move may go",
                        replies.too_far(direction))
    if distance < limits.MIN_SAID_DISTANCE_M:
        return _Refusal(f"{direction} {distance:g} meters is less than the "
                        f"{limits.MIN_SAID_DISTANCE_M:g} meters a move must go",
                        replies.too_short(direction))
    return distance


def _rotation_rad(u: _Pieces, number: NumberSpan, side: str, what: str) -> float | _Refusal:
    """How far a turn turns: above zero and within the limits (graph/limits.py)."""
    angle = _angle_rad(u, number)
    if isinstance(angle, _Refusal):
        return angle
    if angle < 0:
        return _Refusal(f"turn takes an angle, and {_written(u, number)} is negative",
                        replies.negative_angle(side, -angle)
                        if -angle <= limits.MAX_MOVE_ROTATION_RAD else replies.NEGATIVE_ANGLE)
    if not angle > 0:
        return _Refusal(f"turn needs {what} above zero")
    if angle > limits.MAX_MOVE_ROTATION_RAD:
        return _Refusal(f"turning {math.degrees(angle):g} degrees is more than the "
                        f"{math.degrees(limits.MAX_MOVE_ROTATION_RAD):g} degrees a turn may go",
                        replies.too_much_turn())
    if angle < limits.MIN_SAID_ANGLE_RAD:
        return _Refusal(f"turning {math.degrees(angle):g} degrees is less than the "
                        f"{math.degrees(limits.MIN_SAID_ANGLE_RAD):g} degree a turn must go",
                        replies.too_little_turn())
    return angle


def _move(u: _Pieces, head: Spot, until: Spot | None, end: int) -> Command:
    region = u.spots_between(head.index, end)
    ways = {s.keyword for s in region if s.keyword in (Keyword.FORWARD, Keyword.BACKWARD)}
    if len(ways) > 1:  # "go forward 2 meters and come back": never one of them silently
        return _not_understood(u.text, "both forward and backward in one move",
                               replies.WHICH_WAY_TO_GO)
    side = next((s for s in region if s.keyword in (Keyword.LEFT, Keyword.RIGHT)), None)
    if side is not None:  # "forward 2 meters to the left": a move goes straight
        return _not_understood(u.text, f"a move goes straight, and {u.words[side.index]!r} is a "
                                       "side", replies.straight_only(u.words[side.index]))
    backward = any(s.keyword == Keyword.BACKWARD for s in u.spots_between(head.index, end))
    sign = -1.0 if backward else 1.0
    direction = "backward" if backward else "forward"
    if until is not None:
        condition = _condition(u, until.index + 1, len(u.words), stop_at_max=True)
        if isinstance(condition, _Refusal):
            return condition.command(u, f"{direction} until needs a condition: ")
        bound = _max_bound(u, until.index + 1)
        bound_m = keywords.CLOSED_LOOP_MOVE_BOUND_M
        if bound is not None:
            bound_m = _travel_m(u, bound, direction, "a maximum distance")
            if isinstance(bound_m, _Refusal):
                return bound_m.command(u)
        action = Move(sign * bound_m, 0.0, 0.0, keywords.FORWARD_VT_MPS,
                      keywords.FORWARD_VR_RADPS)
        return Command(True, u.text, replies.confirmation(action, condition),
                       kind=CommandKind.ACTION, action=action, until=condition)
    # §4: the nearest number after the keyword (else the nearest before it: "go 5 meters forward").
    keyword_spot = next((s for s in u.spots_between(head.index, end)
                         if s.keyword in (Keyword.FORWARD, Keyword.BACKWARD)), head)
    number = u.number_after(keyword_spot.index, end) or u.number_before(keyword_spot.index,
                                                                         head.index)
    if number is None:
        return _not_understood(u.text, f"{direction} needs a distance ({direction} 2 meters)")
    distance = _travel_m(u, number, direction, "a distance")
    if isinstance(distance, _Refusal):
        return distance.command(u)
    action = Move(sign * distance, 0.0, 0.0, keywords.FORWARD_VT_MPS, keywords.FORWARD_VR_RADPS)
    return Command(True, u.text, replies.confirmation(action), kind=CommandKind.ACTION,
                   action=action)


def _turn(u: _Pieces, head: Spot, until: Spot | None, end: int) -> Command:
    # §4: the direction next to "turn", then the first number after the direction.
    sides = [s for s in u.spots_between(head.index, end)
             if s.keyword in (Keyword.LEFT, Keyword.RIGHT)]
    side = sides[0] if sides else None
    if len({s.keyword for s in sides}) > 1:  # "turn left 90 degrees clockwise"
        said = [u.words[s.index] if s.length == 1 else " ".join(u.words[s.index:s.index + s.length])
                for s in sides]
        return _not_understood(u.text, f"two directions in one turn ({', '.join(said)})",
                               replies.which_way_to_turn(said))
    sign = -1.0 if side is not None and side.keyword == Keyword.RIGHT else 1.0
    side_name = "right" if sign < 0 else "left"
    if until is not None:
        condition = _condition(u, until.index + 1, len(u.words), stop_at_max=True,
                               angle_default=True)
        if isinstance(condition, _Refusal):
            return condition.command(u, "turn until needs a condition: ")
        bound = _max_bound(u, until.index + 1)
        bound_rad = keywords.CLOSED_LOOP_TURN_BOUND_RAD
        if bound is not None:
            bound_rad = _rotation_rad(u, bound, side_name, "a maximum angle")
            if isinstance(bound_rad, _Refusal):
                return bound_rad.command(u)
        action = Move(0.0, 0.0, sign * bound_rad, keywords.TURN_VT_MPS, keywords.TURN_VR_RADPS)
        return Command(True, u.text, replies.confirmation(action, condition),
                       kind=CommandKind.ACTION, action=action, until=condition)
    start = side.index + 1 if side is not None else head.index + 1
    number = u.number_after(start, end) or u.number_after(head.index + 1, end)
    if number is not None:
        angle = _rotation_rad(u, number, side_name, "an angle")
        if isinstance(angle, _Refusal):
            return angle.command(u)
    elif u.first(Keyword.AROUND, head.index, end) is not None:
        angle = keywords.TURN_AROUND_RAD
    else:
        angle = keywords.DEFAULT_TURN_RAD
    action = Move(0.0, 0.0, sign * angle, keywords.TURN_VT_MPS, keywords.TURN_VR_RADPS)
    return Command(True, u.text, replies.confirmation(action), kind=CommandKind.ACTION,
                   action=action)


def _landmark(u: _Pieces, number: NumberSpan) -> int | _Refusal:
    if number.problem:
        return _Refusal(number.problem, replies.unreadable(_written(u, number)))
    value = number.value
    if value < 0:
        return _Refusal(f"landmark {_written(u, number)} is negative", replies.NEGATIVE_LANDMARK)
    if not (math.isfinite(value) and value == int(value)):
        return _Refusal("a landmark number is a whole number (landmark 1)")
    if int(value) not in limits.LANDMARK_ID:
        return _Refusal(f"landmark {int(value)} is not one of {limits.LANDMARK_ID}",
                        replies.UNKNOWN_LANDMARK)
    return int(value)


def _condition(u: _Pieces, start: int, end: int, stop_at_max: bool = False,
               angle_default: bool = False) -> Condition | _Refusal:
    """A landmark condition from words[start:end], or why there is none.

    Facing ("landmark 1 is ahead", "facing landmark 1") wins over a number, which is a distance
    (meters, the default) or an angle (degrees / radians; a bearing magnitude); else visibility
    ("is visible", "is seen", "you see"), which is also the default. "not" negates.
    """
    if stop_at_max:
        bound = u.first(Keyword.MAX, start, end)
        if bound is not None:
            end = bound.index
    mark = u.first(Keyword.LANDMARK, start, end)
    if mark is None:
        return _Refusal("which landmark? (landmark 1)")
    if sum(1 for s in u.spots_between(start, end) if s.keyword == Keyword.LANDMARK) > 1:
        # "landmark 1 is visible and landmark 2 is visible": never one of them silently
        return _Refusal("a condition is about one landmark", replies.ONE_LANDMARK)
    number = u.number_after(mark.index + 1, end)
    if number is None or number.start > mark.index + 2:  # "landmark 1", "landmark number 1"
        return _Refusal("a landmark needs its number (landmark 1)")
    landmark = _landmark(u, number)
    if isinstance(landmark, _Refusal):
        return landmark
    region = u.spots_between(start, end)
    negate = any(s.keyword == Keyword.NOT for s in region)
    if any(s.keyword == Keyword.FACING for s in region):
        return Condition(landmark, Predicate.FACING, None, negate)
    amounts = [n for n in u.numbers if start <= n.start < end and n is not number]
    if not amounts:
        return Condition(landmark, Predicate.VISIBLE, None, negate)
    amount = amounts[0]
    unit = u.unit_after(amount)
    if unit in keywords.ANGLE_UNITS_RAD or (unit is None and angle_default):
        # "turn until you are 30 from landmark 2": degrees
        predicate, allowed = Predicate.ANGLE, limits.LANDMARK_ANGLE_RAD
        value = _angle_rad(u, amount)
        negative, too_large = replies.NEGATIVE_ANGLE, replies.BEARING_LIMIT
    else:
        predicate, allowed = Predicate.DISTANCE, limits.LANDMARK_DISTANCE_M
        value = _distance_m(u, amount)
        negative, too_large = replies.NEGATIVE_DISTANCE, replies.TOO_FAR_TO_SEE
    if isinstance(value, _Refusal):
        return value
    if value < 0:
        return _Refusal(f"a {predicate} of {_written(u, amount)} is negative", negative)
    if value not in allowed:
        return _Refusal(f"a {predicate} of {value:g} is out of range; allowed: {allowed}",
                        too_large)
    return Condition(landmark, predicate, value, negate)


# --- fragments: the tail of a step said on its own -------------------------------------------

class AmountKind(StrEnum):
    DISTANCE = "distance"
    ANGLE = "angle"


@dataclass(frozen=True)
class Amount:
    """A number with its unit as said in a fragment: `value` is meters or radians (`kind`), or
    the bare number when no unit was said (`kind` None); `said` is the number as spoken."""

    value: float
    kind: AmountKind | None
    said: float


@dataclass(frozen=True)
class Fragment:
    """The parts of a fragment, in the order they are said:
    [AMOUNT] ["from" LANDMARK N] [BOUND], or CONDITION [BOUND]; at least one part.

    - `amount`: "60 degrees", "for 60 degrees", "by 2 meters", "0.5 meters" (the unit is needed
      unless "from landmark N" follows: "0.5 from landmark 1");
    - `landmark`: "from landmark 2" (the end of "... until you are 0.5 meters from landmark 2");
    - `bound`: "max 5 meters", "at most 2 meters", "maximum 90 degrees" (unit optional);
    - `condition`: a landmark condition with its predicate word, the end of "... until", "if
      ..." or "while ...": "you see landmark 2", "landmark 3 is visible", "you are facing
      landmark 1", "landmark 4 is not visible" (a distance or an angle from a landmark is
      AMOUNT "from" LANDMARK N).

    These are the places where a command of the language is commonly cut by a pause: before
    the bound, before the angle or distance ("turn to your right ... 60 degrees"), before
    "from landmark N", and after "until", "if" or "while". A bare number is not a fragment (it
    answers a did-you-mean question), nor is "landmark 3" alone.
    """

    amount: Amount | None = None
    landmark: int | None = None
    bound: Amount | None = None
    condition: Condition | None = None  # a whole condition: "you see landmark 2"

    def spoken(self) -> str:
        """The fragment as the robot repeats it: "max 5 meters", "60 degrees", "from Landmark 2"."""
        parts = []
        if self.amount is not None:
            parts.append(_said(self.amount))
        if self.landmark is not None:
            parts.append(f"from {replies.landmark(self.landmark)}")
        if self.condition is not None:
            parts.append(replies.condition_state(self.condition))
        text = " ".join(parts)
        if self.bound is not None:
            text += (", " if text else "") + f"at most {_said(self.bound)}"
        return text

    def example(self) -> str:
        """A whole step this fragment could end, to show the user what to say."""
        mark = f"landmark {self.landmark if self.landmark is not None else 1}"
        if self.condition is not None:
            return _condition_example(self.condition, self.bound)
        if self.bound is not None and self.bound.kind is AmountKind.ANGLE:
            return f"turn until you are facing {mark}, max {_said(self.bound)}"
        if self.bound is not None or self.landmark is not None:
            angle = self.amount is not None and self.amount.kind is AmountKind.ANGLE
            verb = "turn" if angle else "forward"
            amount = _said(self.amount) if self.amount is not None else "0.5 meters"
            if self.amount is not None and self.amount.kind is None:
                amount = replies.meters(self.amount.said)
            bound = ""
            if self.bound is not None:
                bound = ", max " + (replies.meters(self.bound.said) if self.bound.kind is None
                                    else _said(self.bound))
            return f"{verb} until you are {amount} from {mark}{bound}"
        if self.amount is not None and self.amount.kind is AmountKind.ANGLE:
            return f"turn right {_said(self.amount)}"
        return f"forward {_said(self.amount)}" if self.amount is not None else "forward 2 meters"


def _condition_example(condition: Condition, bound: Amount | None) -> str:
    """A whole step that ends with this condition (and bound)."""
    mark = f"landmark {condition.landmark}"
    facing = condition.predicate == Predicate.FACING
    if bound is None and not facing:
        return f"if {mark} is {'not ' if condition.negate else ''}visible"
    angle = facing or bound is not None and bound.kind is AmountKind.ANGLE
    goal = ("you are facing " if facing else "you see " if not condition.negate
            else "you no longer see ") + mark
    step = f"{'turn' if angle else 'forward'} until {goal}"
    if bound is None:
        return step
    unit = replies.degrees if angle else replies.meters
    said = unit(math.radians(bound.said) if angle else bound.said) if bound.kind is None \
        else _said(bound)
    return f"{step}, max {said}"


def _said(amount: Amount) -> str:
    if amount.kind is AmountKind.DISTANCE:
        return replies.meters(amount.value)
    if amount.kind is AmountKind.ANGLE:
        return replies.degrees(amount.value)
    return replies.number(amount.said)


# Words a fragment may hold besides its parts ("and max 5 meters please", "um, 60 degrees").
FRAGMENT_FILLER = frozenset({"and", "then", "um", "uh", "er", "erm", "ok", "okay", "so", "you",
                             "are", "i", "am"}) | keywords.POLITE_WORDS
# ... and a condition besides: "landmark 3 is visible", "you can see landmark 2".
CONDITION_FILLER = FRAGMENT_FILLER | {"is", "the", "can", "number"}
CONDITION_WORDS = (Keyword.LANDMARK, Keyword.VISIBLE, Keyword.NOT, Keyword.FACING)
AMOUNT_LINKS = ("for", "by")  # "for 60 degrees", "by 2 meters"
FROM = "from"


def read_fragment(text: str) -> Fragment | None:
    """The fragment `text` is (see `Fragment`), or None when it is not only a step's tail."""
    text = limits.printable(text if isinstance(text, str) else str(text))
    tokens = tokenize(text)
    words = [t.word for t in tokens]
    u = _Pieces(text, text, tokens, words, spot_keywords(words), find_numbers(words))
    if any(s.keyword in HEADS for s in u.spots):
        return None
    return _fragment(u)


def _fragment(u: _Pieces) -> Fragment | None:
    numbers = {n.start: n for n in u.numbers if n.problem is None}
    words, i = u.words, 0

    def skip_filler(i: int) -> int:
        while i < len(words) and words[i] in FRAGMENT_FILLER:
            i += 1
        return i

    def amount_at(i: int, unit_needed: bool) -> tuple[Amount, int] | None:
        number = numbers.get(i)
        if number is None:
            return None
        unit = u.unit_after(number)
        if unit in keywords.DISTANCE_UNITS_M:
            kind, value = AmountKind.DISTANCE, number.value * keywords.DISTANCE_UNITS_M[unit]
        elif unit in keywords.ANGLE_UNITS_RAD:
            kind, value = AmountKind.ANGLE, number.value * keywords.ANGLE_UNITS_RAD[unit]
        elif unit_needed:
            return None
        else:
            kind, value = None, number.value
        return Amount(value, kind, number.value), number.end + (unit is not None)

    amount = landmark = bound = None
    i = skip_filler(i)
    start = i + 1 if i < len(words) and words[i] in AMOUNT_LINKS else i
    found = amount_at(start, unit_needed=False)
    if found is not None:
        amount, i = found
        i = skip_filler(i)
    if i + 1 < len(words) and words[i] == FROM and keywords.WORDS.get(words[i + 1]) \
            == Keyword.LANDMARK:
        number = numbers.get(i + 2)
        if number is None or number.value != int(number.value) or \
                int(number.value) not in limits.LANDMARK_ID:
            return None
        landmark, i = int(number.value), skip_filler(number.end)
    elif amount is not None and amount.kind is None:
        return None  # a bare number is no fragment
    condition = None
    if amount is None and landmark is None:
        condition, i = _condition_tail(u, i)
    spot = next((s for s in u.spots if s.index == i and s.keyword == Keyword.MAX), None)
    if spot is not None:
        found = amount_at(skip_filler(spot.index + spot.length), unit_needed=False)
        if found is None:
            return None
        bound, i = found
        i = skip_filler(i)
    if i < len(words) or (amount is None and landmark is None and bound is None
                          and condition is None):
        return None
    return Fragment(amount, landmark, bound, condition)


def _condition_tail(u: _Pieces, start: int) -> tuple[Condition | None, int]:
    """A condition said alone from words[start:] up to a bound, and where it ends; (None,
    start) unless those words are only a landmark, its number, the predicate words (a
    "visible" or "facing" one is needed) and CONDITION_FILLER."""
    bound = u.first(Keyword.MAX, start)
    end = bound.index if bound is not None else len(u.words)
    region = [s for s in u.spots_between(start, end) if s.keyword in CONDITION_WORDS]
    if not any(s.keyword in (Keyword.VISIBLE, Keyword.FACING) for s in region):
        return None, start
    covered = {k for s in region for k in range(s.index, s.index + s.length)}
    mark = u.first(Keyword.LANDMARK, start, end)
    number = u.number_after(mark.index + 1, end) if mark is not None else None
    if number is not None:
        covered.update(range(number.start, number.end))
    if any(k not in covered and u.words[k] not in CONDITION_FILLER for k in range(start, end)):
        return None, start
    condition = _condition(u, start, end)
    return (None, start) if isinstance(condition, _Refusal) else (condition, end)


_RULES = {
    Keyword.SAY: _say,
    Keyword.SAVE: _named(CommandKind.SAVE, "save", "I will save the task as {name}."),
    Keyword.LOAD: _named(CommandKind.LOAD, "load", "I will load {name}."),
    Keyword.RUN: _named(CommandKind.RUN, "run", "I will run {name}."),
    Keyword.CORRECT: _named(CommandKind.CORRECT, "correct", "I will run {name} in correction mode."),
    Keyword.END: _end,
    Keyword.NOTHING: _nothing,
    Keyword.DO: _do,
    Keyword.WHILE: _condition_command(CommandKind.WHILE, "while"),
    Keyword.IF: _condition_command(CommandKind.IF, "if"),
    Keyword.ELSE: _simple(CommandKind.ELSE, replies.OTHER_CASE),
    Keyword.FORWARD: _motion,
    Keyword.BACKWARD: _motion,
    Keyword.GO: _motion,
    Keyword.TURN: _motion,
    Keyword.SHUTDOWN: _simple(CommandKind.SHUTDOWN, "I will shut down."),
    Keyword.STOP: _simple(CommandKind.STOP, "OK, the instruction is finished."),
    Keyword.CONFIRM: _simple(CommandKind.CONFIRM, "Confirmed."),
    Keyword.REVERT: _simple(CommandKind.REVERT, replies.GIVE_REPLACEMENT),
    Keyword.CANCEL: _simple(CommandKind.CANCEL, "I will remove the last step."),
}
