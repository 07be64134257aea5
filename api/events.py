"""The assistant's events: what the daemon publishes on `teachbot/assistant/<name>/events`."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from api.errors import AssistantError


class EventKind(StrEnum):
    """The `kind` of each event on `events`."""

    HEARD = "heard"  # an utterance: text (and transcript details for audio)
    REPLY = "reply"  # what the robot answered (also spoken)
    SAID = "said"  # a Say action during a run
    GRAPH = "graph"  # the lesson's graph changed
    STATE = "state"  # the conversation's state changed
    STEP = "step"  # one executed vertex (the trace record)
    OUTCOME = "outcome"  # a run ended
    RESUMED = "resumed"  # the daemon resumed an autosaved lesson on start
    ERROR = "error"  # bad input that was refused



@dataclass(frozen=True)
class Event:
    """One message on `events`: `{"kind", "seq", "time", ...data}` (time: epoch s)."""

    kind: EventKind
    seq: int
    data: dict = field(default_factory=dict)
    time: float = field(default_factory=time.time)

    def to_dict(self) -> dict:
        return {"kind": str(self.kind), "seq": self.seq, "time": round(self.time, 6), **self.data}

    @classmethod
    def from_dict(cls, data: Any) -> "Event":
        if not isinstance(data, dict):
            raise AssistantError(f"event: expected a JSON object, got {type(data).__name__}")
        rest = {k: v for k, v in data.items() if k not in ("kind", "seq", "time")}
        try:
            kind = EventKind(data.get("kind"))
        except ValueError:
            raise AssistantError(f"event: unknown kind {data.get('kind')!r}; kinds are "
                                 f"{', '.join(k.value for k in EventKind)}") from None
        return cls(kind, int(data.get("seq", 0)), rest, float(data.get("time", 0.0)))
