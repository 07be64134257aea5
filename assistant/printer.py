"""The conversation printed as it happens, one line per event (the daemon's terminal)."""

from __future__ import annotations

import sys
from typing import Callable, TextIO

from api.assistant import printable as p
from api.events import ErrorEvent, Event, HeardEvent, OutcomeEvent, ReplyEvent, SaidEvent, StepEvent
from executor.trace import step_line


def event_line(event: Event) -> str | None:
    """The terminal line of `event` (None: it prints none). Every text in it has its control
    characters escaped (line breaks, ESC, NUL, bidi overrides: `api.assistant.printable`), so
    one event is one line and no text can move the cursor, clear the screen or reorder a line."""
    if isinstance(event, HeardEvent) and event.text:
        decoder = f" [{p(event.decoder)}]" if event.decoder else ""
        return f"heard ({p(event.source)}){decoder}: {p(event.text)}"
    if isinstance(event, ReplyEvent):
        return f"robot: {p(event.text)}"
    if isinstance(event, SaidEvent):
        return f"robot (say): {p(event.text)}"
    if isinstance(event, StepEvent) and event.record:
        return "  " + p(step_line(event.record))
    if isinstance(event, OutcomeEvent):
        return f"  outcome: {p(event.outcome)} ({p(event.reason)})"
    if isinstance(event, ErrorEvent):
        if event.count:
            return f"teachbot: error: {event.count} queries refused on {p(event.key)}, the last: {p(event.error)}"
        return f"teachbot: error: {p(event.error)}"
    return None


def print_events(stream: TextIO | None = None) -> Callable[[Event], None]:
    """A listener that prints each event's line on `stream` (default: stdout)."""

    def listener(event: Event) -> None:
        line = event_line(event)
        if line is not None:
            print(line, file=stream or sys.stdout, flush=True)

    return listener
