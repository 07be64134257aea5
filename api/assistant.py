"""The zenoh assistant API: how remote tools talk to the teachbot daemon.

teachbot is a voice assistant daemon used by push-to-talk, WAV replay and zenoh
remote control; this module is the remote-control part. Everything lives under
`teachbot/assistant/<name>/` (`<name>` defaults to DEFAULT_ASSISTANT):

| leaf        | kind              | payload                                                        |
|-------------|-------------------|----------------------------------------------------------------|
| instruct    | queryable         | `{"text": "..."}` -> Reply JSON                                |
| audio       | queryable         | audio file bytes (encoding `audio/wav`) -> Reply JSON          |
| stop        | queryable         | `{}` or `{"estop": true}` latches the robot's e-stop           |
|             |                   | -> `{"estop": true, "reply": "..."}`; it only latches          |
| release     | queryable         | `{}` or `{"estop": false}` releases the robot's e-stop         |
|             |                   | -> `{"estop": false, "reply": "..."}`                          |
| events      | publisher         | one Event JSON per utterance heard, reply, graph change, step, |
|             |                   | outcome, state change                                          |
| graph       | queryable         | the task being taught or run: task JSON + current vertex id    |
| tasks       | queryable         | `{"tasks": [names]}`; `tasks/<task>` -> `{"name", "task"}`     |
| rename      | queryable         | `{"task": NAME, "to": NEW}` -> `{"name": NEW, "tasks": [...]}`  |
| delete      | queryable         | `{"task": NAME}` -> `{"deleted": NAME, "tasks": [...]}`        |
| alive       | liveliness token  | present while the daemon runs                                  |

Bad input is answered with a zenoh error reply whose payload is `{"error": "..."}`, and changes
nothing. JSON payloads are read strictly: a duplicate key, NaN or Infinity is bad input.

The e-stop has two leaves, as on the robot: `stop` only latches and `release` only releases, so
an access control by key can let every role latch and only an operator release. `{"estop":
false}` on `stop` is refused ("use release"); a `stop` or `release` query without a payload
reads as `{}`. The daemon releases the robot only when `release` asks it to.

Who spoke is the daemon's to say: a `heard` event's `source` is set by the server from the
querier (`remote`, or with security on the querier's authenticated identity), never from the
payload. An `instruct` payload from an older client that still carries `"source"` is accepted,
and that key is ignored.

Queries are answered in lanes, each with threads of its own, so that no flood of one kind
delays another: the stop lane (an `instruct` whose text is "stop" or "cancel", and the `stop`
leaf) is never refused; the release lane holds at most MAX_RELEASE_QUERIES releases, the audio
lane at most MAX_AUDIO_QUERIES recordings (being recognised or waiting), the text lane (other
`instruct`s, `graph`, `tasks`, `rename`, `delete`) at most MAX_TEXT_QUERIES; beyond that a query is refused as busy.

The robot's own API (`teachbot/robot/<name>/...`) is `api/robot.py`'s; this module only adds the
assistant's. Like api/robot.py it imports no zenoh, so clients and tests can use it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from api import jsonio
from api.errors import AssistantError
from api.jsonio import JSONFormatError

PREFIX = "teachbot/assistant"
DEFAULT_ASSISTANT = "teachbot"
AUDIO_ENCODING = "audio/wav"
JSON_ENCODING = "application/json"
MAX_TEXT_CHARS = 1000  # an instruction longer than this is refused (a paragraph, not a command)
MAX_AUDIO_BYTES = 16 * 1024 * 1024  # ~8 min of 16 kHz 16-bit mono WAV; larger is refused
MAX_QUERY_BYTES = 64 * 1024  # JSON payloads on instruct larger than this are refused unread
PAYLOAD_DEPTH = 8  # a query payload is a flat object; deeper nesting is refused


class Leaf(StrEnum):
    """The last part of every assistant key expression."""

    INSTRUCT = "instruct"
    AUDIO = "audio"
    STOP = "stop"
    RELEASE = "release"
    EVENTS = "events"
    GRAPH = "graph"
    TASKS = "tasks"
    RENAME = "rename"  # outside tasks/**, so a role that reads tasks need not change them
    DELETE = "delete"
    ALIVE = "alive"


class State(StrEnum):
    """What the one conversation is doing."""

    IDLE = "idle"  # nothing taught yet (or the last lesson is finished)
    TEACHING = "teaching"  # a lesson is open: utterances build its graph
    RUNNING = "running"  # a task runs on the robot; "stop" / "cancel" stop it
    CORRECTING = "correcting"  # a task runs in correction mode; answers come from the same inputs


def assistant_key(name: str, leaf: Leaf | str) -> str:
    """`teachbot/assistant/<name>/<leaf>`; `name` is one key chunk."""
    if not name or any(c in name for c in "/*$?#") or name != name.strip() or \
            not name.isprintable():
        raise AssistantError(f"assistant name {name!r} must be one non-empty key chunk "
                             "of printable characters without / * $ ? #")
    return f"{PREFIX}/{name}/{Leaf(leaf)}"


def task_key(name: str, stem: str) -> str:
    """`teachbot/assistant/<name>/tasks/<stem>`; `stem` is the task's file stem (`graph.store.slug`)."""
    return f"{assistant_key(name, Leaf.TASKS)}/{stem}"


def tasks_selector(name: str) -> str:
    """The key expression the daemon's tasks queryable serves: `tasks` and `tasks/<task>`."""
    return f"{assistant_key(name, Leaf.TASKS)}/**"


def error_payload(message: str) -> bytes:
    return json.dumps({"error": message}).encode()


def decode_object(payload: bytes, what: str, limit: int = MAX_QUERY_BYTES) -> dict:
    """A JSON object from a payload, or AssistantError saying what is wrong with it."""
    if payload is None or not len(payload):
        raise AssistantError(f"{what}: empty payload; expected a JSON object")
    if len(payload) > limit:
        raise AssistantError(f"{what}: payload of {len(payload)} bytes is too large "
                             f"(at most {limit})")
    try:
        data = jsonio.loads(bytes(payload), max_bytes=limit, max_depth=PAYLOAD_DEPTH)
    except JSONFormatError as error:
        raise AssistantError(f"{what}: payload is not JSON ({error})") from None
    if not isinstance(data, dict):
        raise AssistantError(f"{what}: expected a JSON object, got {type(data).__name__}")
    return data


def lone_surrogate(text: str) -> int | None:
    """The index of the first lone surrogate in `text` (not valid Unicode: no UTF-8 encodes
    it), or None."""
    for index, char in enumerate(text):
        if "\ud800" <= char <= "\udfff":
            return index
    return None


def printable(text: Any) -> str:
    """`text` for one line of a log or a terminal: every character Python does not call
    printable as its Python escape: control characters (\\n, \\r, \\x00, \\x1b), format
    characters such as the bidi overrides and isolates (\\u202e, \\u2066), line and paragraph
    separators (\\u2028) and lone surrogates (\\ud800). The rest is left as it is."""
    text = text if isinstance(text, str) else str(text)
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                   for c in text)


@dataclass(frozen=True)
class Instruct:
    """The `instruct` query: one typed utterance. Who sent it is the server's to say (the
    module docstring); a `source` key, which older clients send, is read and ignored."""

    text: str

    ALLOWED = ("text", "source")

    def to_dict(self) -> dict:
        return {"text": self.text}

    @classmethod
    def from_dict(cls, data: Any) -> "Instruct":
        if not isinstance(data, dict):
            raise AssistantError(f"instruct: expected a JSON object, got {type(data).__name__}")
        unknown = sorted(set(data) - set(cls.ALLOWED))
        if unknown:
            raise AssistantError(f"instruct: unknown key(s) {', '.join(unknown)}; allowed keys "
                                 f"are {', '.join(cls.ALLOWED)}")
        text = data.get("text")
        if not isinstance(text, str):
            raise AssistantError(f"instruct: 'text' must be a string, got {text!r:.60}")
        if len(text) > MAX_TEXT_CHARS:
            raise AssistantError(f"instruct: the text is {len(text)} characters long; at most "
                                 f"{MAX_TEXT_CHARS} are allowed")
        bad = lone_surrogate(text)
        if bad is not None:
            raise AssistantError(f"instruct: 'text' is not valid Unicode: character {bad} is a "
                                 f"lone surrogate ({text[bad]!r}); send UTF-8 text")
        return cls(text)


def _task_name(what: str, data: dict, key: str) -> str:
    """A task name field of a `rename` or `delete` request: a non-empty string."""
    value = data.get(key)
    if not isinstance(value, str) or not value.strip():
        raise AssistantError(f"{what}: {key!r} must be a task name (a non-empty string), got "
                             f"{printable(json.dumps(value))!s:.60}")
    if len(value) > MAX_TEXT_CHARS:
        raise AssistantError(f"{what}: {key!r} is {len(value)} characters long; at most "
                             f"{MAX_TEXT_CHARS} are allowed")
    bad = lone_surrogate(value)
    if bad is not None:
        raise AssistantError(f"{what}: {key!r} is not valid Unicode: character {bad} is a lone "
                             "surrogate; send UTF-8 text")
    return value


def _only_keys(what: str, data: Any, allowed: tuple[str, ...]) -> dict:
    if not isinstance(data, dict):
        raise AssistantError(f"{what}: expected a JSON object, got {type(data).__name__}")
    unknown = sorted(set(data) - set(allowed))
    missing = [key for key in allowed if key not in data]
    if unknown or missing:
        said = "; ".join(filter(None, [
            f"unknown key(s) {', '.join(map(printable, unknown))}" if unknown else "",
            f"missing {', '.join(missing)}" if missing else ""]))
        raise AssistantError(f"{what}: {said}; the keys are {', '.join(allowed)}")
    return data


@dataclass(frozen=True)
class RenameRequest:
    """The `rename` query: rename the saved task `task` to `to` (its kept versions move with
    it). Both are task names, looked up in the library only; an unknown `task` is an error
    that lists the saved tasks, and so is a `to` that another task already has."""

    task: str
    to: str

    ALLOWED = ("task", "to")

    def to_dict(self) -> dict:
        return {"task": self.task, "to": self.to}

    @classmethod
    def from_dict(cls, data: Any) -> "RenameRequest":
        data = _only_keys("rename", data, cls.ALLOWED)
        return cls(_task_name("rename", data, "task"), _task_name("rename", data, "to"))


@dataclass(frozen=True)
class DeleteRequest:
    """The `delete` query: remove the saved task `task` and its kept versions."""

    task: str

    ALLOWED = ("task",)

    def to_dict(self) -> dict:
        return {"task": self.task}

    @classmethod
    def from_dict(cls, data: Any) -> "DeleteRequest":
        data = _only_keys("delete", data, cls.ALLOWED)
        return cls(_task_name("delete", data, "task"))


def _estop_flag(leaf: str, data: Any, wanted: bool) -> None:
    """Check a `stop` (wanted True) or `release` (wanted False) payload: `{}` or
    `{"estop": wanted}`; AssistantError says what is wrong and which leaf does the other."""
    if not isinstance(data, dict) or set(data) - {"estop"}:
        raise AssistantError(f"{leaf}: expected {{}} or {{\"estop\": {str(wanted).lower()}}}, "
                             f"got {printable(data)!s:.80}")
    value = data.get("estop", wanted)
    if value is not wanted:
        other = "release" if wanted else "stop"
        does = "releases" if wanted else "latches"
        raise AssistantError(f"{leaf}: 'estop' must be {str(wanted).lower()} (or absent), got "
                             f"{printable(json.dumps(value))!s:.40}; the {other} leaf {does} the e-stop")


@dataclass(frozen=True)
class EStopRequest:
    """The `stop` query, `{}` or `{"estop": true}`: latch the robot's e-stop. It only latches;
    `{"estop": false}` is refused (the `release` leaf releases)."""

    def to_dict(self) -> dict:
        return {"estop": True}

    @classmethod
    def from_dict(cls, data: Any) -> "EStopRequest":
        _estop_flag("stop", data, True)
        return cls()


@dataclass(frozen=True)
class ReleaseRequest:
    """The `release` query, `{}` or `{"estop": false}`: release the robot's e-stop (restarts
    nothing)."""

    def to_dict(self) -> dict:
        return {"estop": False}

    @classmethod
    def from_dict(cls, data: Any) -> "ReleaseRequest":
        _estop_flag("release", data, False)
        return cls()


@dataclass(frozen=True, kw_only=True)
class Reply:
    """The answer to `instruct` and `audio`: the robot's reply and what it understood.

    `command` is the parser's wire format (`teachbot parse`) for the text; for audio, `transcript`,
    `decoder`, `confidence` and `alternatives` say what was heard. `choices`: when the robot asks
    which of two or three commands was meant ("Did you say 60 or 16 degrees?"), the options as
    short texts ("60 degrees", "16 degrees"), for buttons; empty otherwise. `timing` holds
    wall-clock seconds: `decided` (epoch s when the utterance was complete: the VAD's end
    decision for audio, arrival for text), `ready` (epoch s the reply was ready), `hangover_s`
    (audio only).
    """

    reply: str
    state: State
    command: dict | None = None
    transcript: str | None = None
    decoder: str | None = None
    confidence: float | None = None
    alternatives: list = field(default_factory=list)
    task: str | None = None  # the task running or being taught
    timing: dict = field(default_factory=dict)
    choices: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"reply": self.reply, "state": str(self.state), "command": self.command,
                "transcript": self.transcript, "decoder": self.decoder,
                "confidence": self.confidence, "alternatives": list(self.alternatives),
                "task": self.task, "timing": dict(self.timing), "choices": list(self.choices)}

    @classmethod
    def from_dict(cls, data: Any) -> "Reply":
        if not isinstance(data, dict) or not isinstance(data.get("reply"), str):
            raise AssistantError(f"reply: expected an object with a 'reply' string, got {data!r:.80}")
        try:
            state = State(data.get("state"))
        except ValueError:
            raise AssistantError(f"reply: unknown state {data.get('state')!r}") from None
        choices = data.get("choices") or []  # absent in a reply of an older daemon
        if not isinstance(choices, list) or not all(isinstance(c, str) for c in choices):
            raise AssistantError(f"reply: 'choices' must be a list of strings, got {choices!r:.60}")
        return cls(reply=data["reply"], state=state, command=data.get("command"),
                   transcript=data.get("transcript"), decoder=data.get("decoder"),
                   confidence=data.get("confidence"),
                   alternatives=list(data.get("alternatives") or []), task=data.get("task"),
                   timing=dict(data.get("timing") or {}), choices=list(choices))


def encode(message) -> bytes:
    """A message (anything with to_dict) as UTF-8 JSON bytes."""
    return json.dumps(message.to_dict() if hasattr(message, "to_dict") else message).encode()
