"""Correction mode (§3.5, §5.3, Figure 7): step-by-step execution where the user may replace
actions.

Before each action (a Do or DoUntil vertex) the robot says what it is about to do and asks
whether to confirm or revert it:

    Robot: Go forward for 5 meters.
    Robot: Should I confirm this action or revert it?
    User : Revert.
    Robot: Please give me a new command to replace this with.
    User : Forward 6 meters
    Robot: Action revised. The new action is go forward for 6 meters.

The replacement keeps the vertex's id and children, so its place in the graph is unchanged; it
may switch open loop <-> closed loop (Do <-> DoUntil, §3.5's second reason). Anything not
understood is asked again. A direct replacement command at the confirm question ("forward 6
meters" instead of "revert") is taken as revert-and-replace, which is what a user means.
"stop" or "cancel", or a source with no more answers, ends the run as `stopped`.

"Go to step 5" at either question moves the walk to that step instead (the numbers of the task's
description, graph/describe.py): the action asked about is not run, and the walk goes on from
step 5; when step 5 is an action, it is asked about at once, in the same review (so the answer
to "go to step 5" is the next question). A step that does not exist is said and the question
asked again.

A replacement cut by a pause is continued as in teaching (nlu/dialogue.py): a fragment ("sixty
degrees", "max five meters") after a replacement that was not understood for a missing slot
("forward") completes it; one right after a replacement revises it again, when the source already
holds it as the robot finishes saying the revision: a source may have `take_if(predicate)` (the
next utterance if one is waiting and fits, without waiting; scripted answers hold them all), and
whoever hears the user while no question waits may `offer()` what was said while `revising` (the
daemon does, for a fragment heard while the robot says "Action revised. ..."). A fragment with
nothing before it to add to is answered with what is missing and asked again.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass
from typing import Callable

from executor.answers import UtteranceSource
from executor.speech import Speaker
from graph.describe import Step
from graph.describe import describe as describe_task
from graph.vertices import Do, DoUntil, Graph, Move, Shutdown, Vertex
from nlu import replies
from nlu.dialogue import continued
from nlu.parser import Command, CommandKind, read_fragment
from nlu.parser import parse as parse_text

CONFIRM_PROMPT = replies.SHOULD_CONFIRM  # "Should I confirm this action or revert it?"
REPLACE_PROMPT = replies.GIVE_REPLACEMENT  # "Please give me a new command to replace this with."
NOT_UNDERSTOOD = replies.NOT_UNDERSTOOD
REVISED = "Action revised. The new action is {}."
ENDING = "Ending the run."
GOING_TO = "Going to step {}: {}."
ENDS = (CommandKind.STOP, CommandKind.CANCEL)  # what ends the run at either question
ACTION_KINDS = frozenset({CommandKind.ACTION, CommandKind.SHUTDOWN})


@dataclass(frozen=True)
class Review:
    """The user's verdict on one vertex: the vertex to run (maybe revised), or stop."""

    vertex: Vertex
    revised: bool = False
    stop_reason: str | None = None  # set: end the run as stopped
    goto: int | None = None  # set: do not run this vertex; the walk goes on at this vertex id


def _sentence(text: str) -> str:
    text = text.strip()
    return (text[:1].upper() + text[1:] + ("" if text.endswith((".", "!", "?")) else "."))


def _until(vertex: Vertex):
    return vertex.until if isinstance(vertex, DoUntil) else None


def _kind(command: Command) -> CommandKind | None:
    return command.kind if command.understood else None


def replacement(vertex: Do | DoUntil, command: Command) -> Do | DoUntil | None:
    """The vertex rebuilt from a parsed command (same id and children), or None if it is not an
    action. A closed-loop command makes a DoUntil, an open-loop one a Do (§3.5)."""
    kind = _kind(command)
    if kind is CommandKind.SHUTDOWN:
        return Do(vertex.id, Shutdown(), vertex.children)
    if kind is not CommandKind.ACTION or command.action is None:
        return None
    if command.until is not None and isinstance(command.action, Move):
        return DoUntil(vertex.id, command.action, command.until, vertex.children)
    return Do(vertex.id, command.action, vertex.children)


class Corrector:
    """Asks about each action through `speaker`, hears answers from `source`.

    `parse` is nlu.parser.parse and `describe` nlu.replies.describe unless given (the daemon
    and tests inject their own). `graph`: the task being corrected, whose description numbers
    the steps "go to step N" names (None: there are no step numbers to go to).
    """

    def __init__(self, source: UtteranceSource, speaker: Speaker,
                 parse: Callable[[str], Command] | None = None,
                 describe: Callable | None = None, graph: Graph | None = None):
        self.source = source
        self.speaker = speaker
        self.parse = parse or parse_text
        self.describe = describe or replies.describe
        self.graph = graph  # kept as the executor's: each revision is made here too
        self.steps: list[Step] = describe_task(graph).steps if graph is not None else []
        self.task = graph.name if graph is not None and graph.name else "the task"
        self.revising = False  # saying a revision: an utterance offered now may continue it
        self._offered: deque[str] = deque()
        self._lock = threading.Lock()

    def offer(self, text: str) -> None:
        """An utterance heard while no question waits; a revision being said looks at it before
        its action runs (see the module docstring)."""
        with self._lock:
            self._offered.append(text)

    @property
    def offered(self) -> tuple[str, ...]:
        """The utterances offered and not looked at yet."""
        with self._lock:
            return tuple(self._offered)

    def withdraw(self, text: str) -> bool:
        """Take back an offered utterance; True when it was still there (never looked at)."""
        with self._lock:
            try:
                self._offered.remove(text)
            except ValueError:
                return False
            return True

    def _waiting(self, fits: Callable[[str], bool]) -> str | None:
        """An utterance already said that fits: the source's, else one offered."""
        text = _take_if(self.source, fits)
        if text is not None:
            return text
        with self._lock:
            return self._offered.popleft() if self._offered and fits(self._offered[0]) else None

    def _ask(self, prompt: str) -> Command | None:
        """Say the prompt, hear one answer and parse it; None when the source has run dry."""
        self.speaker.say(prompt)
        text = self.source.next_utterance(prompt)
        return None if text is None else self.parse(text)

    def review(self, vertex: Do | DoUntil) -> Review:
        """Ask about `vertex`: the Review says what to run (see the module docstring); with
        `goto`, the walk moves to that vertex id, and `vertex` is that vertex, reviewed, when it
        is an action."""
        review = self._review(vertex)
        if review.revised and self.graph is not None:
            self.graph = with_vertex(self.graph, review.vertex)
        return review

    def _review(self, vertex: Do | DoUntil) -> Review:
        self.speaker.say(_sentence(self.describe(vertex.action, _until(vertex))))
        before: Command | None = None  # the last answer, for a fragment that continues it
        while True:
            command = self._ask(CONFIRM_PROMPT)
            if command is None or _kind(command) in ENDS:
                return self._ended(vertex, command)
            if _kind(command) is CommandKind.CONFIRM:
                return Review(vertex)
            if _kind(command) is CommandKind.REVERT:
                return self._replace(vertex)
            if _kind(command) is CommandKind.GOTO_STEP:
                moved = self._goto(vertex, command)
                if moved is not None:
                    return moved
                continue
            new, command = self._understood(vertex, command, before)
            if new is not None:
                return self._revised(vertex, new, command)
            before = command

    def _replace(self, vertex: Do | DoUntil) -> Review:
        before: Command | None = None
        while True:
            command = self._ask(REPLACE_PROMPT)
            if command is None or _kind(command) in ENDS:
                return self._ended(vertex, command)
            if _kind(command) is CommandKind.GOTO_STEP:
                moved = self._goto(vertex, command)
                if moved is not None:
                    return moved
                continue
            new, command = self._understood(vertex, command, before)
            if new is not None:
                return self._revised(vertex, new, command)
            before = command

    def _understood(self, vertex: Do | DoUntil, command: Command,
                    before: Command | None) -> tuple[Do | DoUntil | None, Command]:
        """The replacement an answer gives (a fragment completes the answer before it, if that
        was not understood), and the command it was read as; says why when there is none."""
        if _kind(command) is CommandKind.FRAGMENT:
            whole = continued(before, command, ACTION_KINDS) \
                if before is not None and not before.understood else None
            if whole is None:
                self.speaker.say(_fragment_unused(command, before))
                return None, command
            command = whole
        new = replacement(vertex, command)
        if new is None:
            self.speaker.say(NOT_UNDERSTOOD)
        return new, command

    def _revised(self, vertex: Do | DoUntil, new: Do | DoUntil, command: Command) -> Review:
        self.revising = True
        try:
            self.speaker.say(REVISED.format(self.describe(new.action, _until(new))))
            while True:  # a fragment already said continues the replacement just given
                text = self._waiting(lambda said: read_fragment(said) is not None)
                if text is None:
                    return Review(new, revised=True)
                fragment = self.parse(text)
                whole = continued(command, fragment, ACTION_KINDS)
                amended = replacement(vertex, whole) if whole is not None else None
                if amended is None:
                    self.speaker.say(_fragment_unused(fragment, command))
                    return Review(new, revised=True)
                new, command = amended, whole
                self.speaker.say(REVISED.format(self.describe(new.action, _until(new))))
        finally:
            self.revising = False

    def _goto(self, vertex: Do | DoUntil, command: Command) -> Review | None:
        """"Go to step N": the Review that moves the walk there, or None (said why) when the
        task has no step N."""
        number = getattr(command, "step", None)
        if isinstance(number, int) and 1 <= number <= len(self.steps):
            step = self.steps[number - 1]
            self.speaker.say(GOING_TO.format(number, step.text))
            target = self.graph[step.vertex]
            if not isinstance(target, (Do, DoUntil)):
                return Review(vertex, goto=step.vertex)  # a check: judged when the walk is there
            there = self.review(target)
            return Review(there.vertex, there.revised, there.stop_reason,
                          goto=there.goto if there.goto is not None else step.vertex)
        have = f"steps 1 to {len(self.steps)}" if len(self.steps) > 1 else \
            "only step 1" if self.steps else "no numbered steps"
        self.speaker.say(f"There is no step {number}; {self.task} has {have}.")
        return None

    def _ended(self, vertex: Do | DoUntil, command: Command | None) -> Review:
        """The run ends: the source ran dry (`command` None), or the user said stop or cancel."""
        if command is None:
            return Review(vertex, stop_reason="no more answers in correction mode")
        self.speaker.say(ENDING)
        return Review(vertex, stop_reason=f"the user said {command.text!r} in correction mode")



def _take_if(source: UtteranceSource, fits: Callable[[str], bool]) -> str | None:
    """The source's next utterance if one is already waiting and fits, else None (a source
    without `take_if` never has one waiting)."""
    take_if = getattr(source, "take_if", None)
    return take_if(fits) if take_if is not None else None


def _fragment_unused(fragment: Command, before: Command | None) -> str:
    """What the robot says to a fragment it cannot add to the answer before it."""
    parts = read_fragment(fragment.text)
    if parts is None:
        return NOT_UNDERSTOOD
    if before is None or not before.text.strip():
        why = "and there is no command before it to add it to"
    elif before.understood:
        why = f"and it does not fit the command before it (\"{before.text}\")"
    else:
        why = replies.fragment_does_not_complete(before.text)
    return replies.fragment_unused(parts.spoken(), why, parts.example())


def with_vertex(graph: Graph, vertex: Vertex) -> Graph:
    """The graph with one vertex replaced (same id): the "update in place" of §3.5."""
    vertices = list(graph.vertices)
    vertices[vertex.id] = vertex
    return Graph(tuple(vertices), graph.start, graph.name)
