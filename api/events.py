"""The assistant's events: what the daemon publishes on `teachbot/assistant/<name>/events`.

One frozen dataclass per kind, each with typed fields; on the wire an event is one JSON object
`{"kind", "seq", "time", ...fields}` (time: epoch s). `Event.from_dict` decodes any kind.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, fields, replace
from enum import StrEnum
from typing import Any, ClassVar

from api.assistant import State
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


_ENVELOPE = ("kind", "seq", "time")
_WIRE_TYPES = {"str": (str,), "int": (int,), "float": (int, float), "bool": (bool,),
               "dict": (dict,), "list[str]": (list,), "State": (str,)}


def _accepts(annotation: str, value: Any) -> bool:
    """True when a JSON value fits a field annotated `annotation` ("str | None", "int", ...)."""
    names = [name.strip() for name in str(annotation).split("|")]
    if value is None:
        return "None" in names
    if isinstance(value, bool):
        return "bool" in names
    if isinstance(value, list) and "list[str]" in names:
        return all(isinstance(item, str) for item in value)
    return any(isinstance(value, _WIRE_TYPES[name]) for name in names if name != "None")


@dataclass(frozen=True, kw_only=True)
class Event:
    """What every event has: its kind (one per class), `seq` (increases by one per event of one
    daemon; 0 until the daemon numbers it) and `time` (epoch s when it happened)."""

    KIND: ClassVar[EventKind]
    # fields that may be absent from the JSON (left out while they are None)
    OPTIONAL: ClassVar[tuple[str, ...]] = ()

    seq: int = 0
    time: float = field(default_factory=time.time)

    @property
    def kind(self) -> EventKind:
        return self.KIND

    @property
    def data(self) -> dict:
        """The kind's own fields, as on the wire (without kind, seq and time)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            if f.name in ("seq", "time"):
                continue
            value = getattr(self, f.name)
            if value is None and f.name in self.OPTIONAL:
                continue
            out[f.name] = str(value) if isinstance(value, StrEnum) else value
        return out

    def numbered(self, seq: int) -> "Event":
        return replace(self, seq=seq)

    def to_dict(self) -> dict:
        return {"kind": str(self.KIND), "seq": self.seq, "time": round(self.time, 6), **self.data}

    @classmethod
    def from_dict(cls, data: Any) -> "Event":
        """The event a JSON object holds, of the class its "kind" names (AssistantError when it
        is not an event: the error says what is missing or unknown)."""
        if not isinstance(data, dict):
            raise AssistantError(f"event: expected a JSON object, got {type(data).__name__}")
        try:
            kind = EventKind(data.get("kind"))
        except ValueError:
            raise AssistantError(f"event: unknown kind {data.get('kind')!r}; kinds are "
                                 f"{', '.join(k.value for k in EventKind)}") from None
        event_class = EVENT_CLASSES[kind]
        if cls is not Event and cls is not event_class:
            raise AssistantError(f"event: expected kind {cls.KIND}, got {kind}")
        return event_class._decode(data)

    @classmethod
    def _decode(cls, data: dict) -> "Event":
        names = [f.name for f in fields(cls) if f.name not in ("seq", "time")]
        unknown = sorted(set(data) - set(names) - set(_ENVELOPE))
        if unknown:
            raise AssistantError(f"event {cls.KIND}: unknown field(s) {', '.join(unknown)}; its "
                                 f"fields are {', '.join(names)}")
        required = [f.name for f in fields(cls) if f.name in names and f.name not in cls.OPTIONAL]
        missing = [name for name in required if name not in data]
        if missing:
            raise AssistantError(f"event {cls.KIND}: missing field(s) {', '.join(missing)}")
        values = {name: data[name] for name in names if name in data}
        for f in fields(cls):
            if f.name in values and not _accepts(f.type, values[f.name]):
                raise AssistantError(f"event {cls.KIND}: {f.name!r} must be {f.type}, got "
                                     f"{values[f.name]!r:.40}")
        if "state" in values and values["state"] is not None:
            try:
                values["state"] = State(values["state"])
            except ValueError:
                raise AssistantError(f"event {cls.KIND}: unknown state {values['state']!r}; "
                                     f"states are {', '.join(s.value for s in State)}") from None
        try:
            seq, when = int(data.get("seq", 0)), float(data.get("time", 0.0))
        except (TypeError, ValueError):
            raise AssistantError(f"event {cls.KIND}: 'seq' and 'time' must be numbers") from None
        return cls(seq=seq, time=when, **values)


@dataclass(frozen=True, kw_only=True)
class HeardEvent(Event):
    """An utterance arrived. For audio also `transcript`, `decoder` and `confidence` (all three,
    confidence may be null); a recording with no speech has text "" and `speech` false."""

    KIND = EventKind.HEARD
    OPTIONAL = ("transcript", "decoder", "confidence", "speech")

    text: str
    source: str
    transcript: str | None = None
    decoder: str | None = None
    confidence: float | None = None
    speech: bool | None = None

    @property
    def data(self) -> dict:
        out: dict[str, Any] = {"text": self.text, "source": self.source}
        if self.transcript is not None:
            out.update(transcript=self.transcript, decoder=self.decoder,
                       confidence=self.confidence)
        if self.speech is not None:
            out["speech"] = self.speech
        return out


@dataclass(frozen=True, kw_only=True)
class ReplyEvent(Event):
    """The robot answered (also spoken): replies, correction questions, e-stop confirmations.
    `choices`: a did-you-mean question's options as short texts ("60 degrees", "16 degrees");
    left out of the JSON when there are none."""

    KIND = EventKind.REPLY
    OPTIONAL = ("choices",)

    text: str
    state: State
    choices: list[str] = field(default_factory=list)

    @property
    def data(self) -> dict:
        out: dict[str, Any] = {"text": self.text, "state": str(self.state)}
        if self.choices:
            out["choices"] = list(self.choices)
        return out


@dataclass(frozen=True, kw_only=True)
class SaidEvent(Event):
    """A Say action during a run."""

    KIND = EventKind.SAID
    OPTIONAL = ("robot",)

    text: str
    robot: str | None = None  # the robot whose run said it


@dataclass(frozen=True, kw_only=True)
class GraphEvent(Event):
    """The task being taught or run, as the `graph` query answers: `depth` and `finished` for
    a lesson (source "lesson"), `run_state` for a run (source "run")."""

    KIND = EventKind.GRAPH
    OPTIONAL = ("depth", "finished", "run_state", "robot")

    state: State
    task: str | None
    source: str
    graph: dict  # TASK_JSON
    current: int | None  # a lesson: the last vertex added; a run: the vertex about to run
    depth: int | None = None  # open blocks of the lesson
    finished: bool | None = None  # the lesson has ended
    run_state: str | None = None  # assistant.runs.RunState
    robot: str | None = None  # a run: the robot it runs on


@dataclass(frozen=True, kw_only=True)
class StateEvent(Event):
    """A run started (with its `graph` and whether it runs in correction mode) or ended."""

    KIND = EventKind.STATE
    OPTIONAL = ("graph", "correct", "robot")

    state: State
    task: str | None
    graph: dict | None = None  # TASK_JSON, at the start
    correct: bool | None = None  # at the start
    robot: str | None = None  # the robot the run that started or ended is on


@dataclass(frozen=True, kw_only=True)
class StepEvent(Event):
    """One vertex was executed: its trace record (as `teachbot run --trace`) and the next."""

    KIND = EventKind.STEP
    OPTIONAL = ("robot",)

    task: str
    record: dict
    current: int | None
    robot: str | None = None  # the robot the run is on


@dataclass(frozen=True, kw_only=True)
class OutcomeEvent(Event):
    """A run ended: `outcome` is a run outcome (completed, shutdown, stopped, budget, error) or
    "robot lost" when an error came from the robot going away."""

    KIND = EventKind.OUTCOME
    OPTIONAL = ("robot",)

    task: str
    outcome: str
    reason: str
    final_pose: dict | None
    said: list[str]
    wavs: list[str]
    steps: int  # executed steps
    saved: str | None  # the corrected task's file
    sim_time_s: float
    robot: str | None = None  # the robot the run was on


@dataclass(frozen=True, kw_only=True)
class ResumedEvent(Event):
    """The daemon resumed an autosaved lesson at start: the steps' texts and what it said."""

    KIND = EventKind.RESUMED

    steps: list[str]
    reply: str


@dataclass(frozen=True, kw_only=True)
class ErrorEvent(Event):
    """Bad input was refused (`key`: the refused query's key), or a run failed. Refusals on one
    key are reported at most once a second: `count` is how many refused queries one report
    stands for when it is more than one (`error` is then the last one's)."""

    KIND = EventKind.ERROR
    OPTIONAL = ("key", "count")

    key: str | None = None
    error: str
    count: int | None = None


EVENT_CLASSES: dict[EventKind, type[Event]] = {
    c.KIND: c for c in (HeardEvent, ReplyEvent, SaidEvent, GraphEvent, StateEvent, StepEvent,
                        OutcomeEvent, ResumedEvent, ErrorEvent)}
