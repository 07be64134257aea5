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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from executor.answers import UtteranceSource
from executor.speech import Speaker
from graph.vertices import Do, DoUntil, Graph, Move, Shutdown, Vertex
from nlu import replies
from nlu.parser import Command, CommandKind
from nlu.parser import parse as parse_text

CONFIRM_PROMPT = replies.SHOULD_CONFIRM  # "Should I confirm this action or revert it?"
REPLACE_PROMPT = replies.GIVE_REPLACEMENT  # "Please give me a new command to replace this with."
NOT_UNDERSTOOD = replies.NOT_UNDERSTOOD
REVISED = "Action revised. The new action is {}."
ENDING = "Ending the run."
ENDS = (CommandKind.STOP, CommandKind.CANCEL)  # what ends the run at either question


@dataclass(frozen=True)
class Review:
    """The user's verdict on one vertex: the vertex to run (maybe revised), or stop."""

    vertex: Vertex
    revised: bool = False
    stop_reason: str | None = None  # set: end the run as stopped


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
    and tests inject their own).
    """

    def __init__(self, source: UtteranceSource, speaker: Speaker,
                 parse: Callable[[str], Command] | None = None,
                 describe: Callable | None = None):
        self.source = source
        self.speaker = speaker
        self.parse = parse or parse_text
        self.describe = describe or replies.describe

    def _ask(self, prompt: str) -> Command | None:
        """Say the prompt, hear one answer and parse it; None when the source has run dry."""
        self.speaker.say(prompt)
        text = self.source.next_utterance(prompt)
        return None if text is None else self.parse(text)

    def review(self, vertex: Do | DoUntil) -> Review:
        self.speaker.say(_sentence(self.describe(vertex.action, _until(vertex))))
        while True:
            command = self._ask(CONFIRM_PROMPT)
            if command is None or _kind(command) in ENDS:
                return self._ended(vertex, command)
            if _kind(command) is CommandKind.CONFIRM:
                return Review(vertex)
            if _kind(command) is CommandKind.REVERT:
                return self._replace(vertex)
            new = replacement(vertex, command)
            if new is not None:
                return self._revised(new)
            self.speaker.say(NOT_UNDERSTOOD)

    def _replace(self, vertex: Do | DoUntil) -> Review:
        while True:
            command = self._ask(REPLACE_PROMPT)
            if command is None or _kind(command) in ENDS:
                return self._ended(vertex, command)
            new = replacement(vertex, command)
            if new is not None:
                return self._revised(new)
            self.speaker.say(NOT_UNDERSTOOD)

    def _ended(self, vertex: Do | DoUntil, command: Command | None) -> Review:
        """The run ends: the source ran dry (`command` None), or the user said stop or cancel."""
        if command is None:
            return Review(vertex, stop_reason="no more answers in correction mode")
        self.speaker.say(ENDING)
        return Review(vertex, stop_reason=f"the user said {command.text!r} in correction mode")

    def _revised(self, new: Do | DoUntil) -> Review:
        self.speaker.say(REVISED.format(self.describe(new.action, _until(new))))
        return Review(new, revised=True)


def with_vertex(graph: Graph, vertex: Vertex) -> Graph:
    """The graph with one vertex replaced (same id): the "update in place" of §3.5."""
    vertices = list(graph.vertices)
    vertices[vertex.id] = vertex
    return Graph(tuple(vertices), graph.start, graph.name)
