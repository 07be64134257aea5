"""The zenoh assistant API: how remote tools talk to the teachbot daemon.

The design card calls teachbot a voice assistant daemon used by push-to-talk, WAV replay and zenoh
remote control; this module is the remote-control part. Everything lives under
`teachbot/assistant/<name>/` (`<name>` defaults to DEFAULT_ASSISTANT):

| leaf        | kind              | payload                                                        |
|-------------|-------------------|----------------------------------------------------------------|
| instruct    | queryable         | `{"text": "..."}` -> Reply JSON                                |
| audio       | queryable         | audio file bytes (encoding `audio/wav`) -> Reply JSON          |
| stop        | queryable         | `{"estop": true}` latches the robot's e-stop, `{"estop":`      |
|             |                   | `false}` releases it -> `{"estop": bool, "reply": "..."}`      |
| events      | publisher         | one Event JSON per utterance heard, reply, graph change, step, |
|             |                   | outcome, state change                                          |
| graph       | queryable         | the task being taught or run: task JSON + current vertex id    |
| tasks       | queryable         | `{"tasks": [names]}`; `tasks/<task>` -> `{"name", "task"}`     |
| alive       | liveliness token  | present while the daemon runs                                  |

Bad input is answered with a zenoh error reply whose payload is `{"error": "..."}`, and changes
nothing. JSON payloads are read strictly: a duplicate key, NaN or Infinity is bad input.

Queries are answered in three lanes, each with threads of its own, so that no flood of one kind
delays another: the stop lane (an `instruct` whose text is "stop" or "cancel", and the `stop`
leaf) is never refused; the audio lane holds at most MAX_AUDIO_QUERIES recordings (being
recognised or waiting), the text lane (other `instruct`s, `graph`, `tasks`) at most
MAX_TEXT_QUERIES; beyond that a query is refused as busy.

The robot's own API (`teachbot/robot/<name>/...`) is `sim/api.py`'s; this module only adds the
assistant's. Like sim/api.py it imports no zenoh, so clients and tests can use it.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from graph import jsonio
from graph.errors import TeachbotError
from graph.jsonio import JSONFormatError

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
    EVENTS = "events"
    GRAPH = "graph"
    TASKS = "tasks"
    ALIVE = "alive"


class State(StrEnum):
    """What the one conversation is doing."""

    IDLE = "idle"  # nothing taught yet (or the last lesson is finished)
    TEACHING = "teaching"  # a lesson is open: utterances build its graph
    RUNNING = "running"  # a task runs on the robot; "stop" / "cancel" stop it
    CORRECTING = "correcting"  # a task runs in correction mode; answers come from the same inputs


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


class AssistantError(TeachbotError):
    """Bad input to the assistant (refused with a clear message), or no assistant answers."""


def assistant_key(name: str, leaf: Leaf | str) -> str:
    """`teachbot/assistant/<name>/<leaf>`; `name` is one key chunk."""
    if not name or any(c in name for c in "/*$?#") or name != name.strip() or \
            not name.isprintable():
        raise AssistantError(f"assistant name {name!r} must be one non-empty key chunk "
                             "of printable characters without / * $ ? #")
    return f"{PREFIX}/{name}/{Leaf(leaf)}"


def task_key(name: str, task: str) -> str:
    """`teachbot/assistant/<name>/tasks/<slug>`, e.g. .../tasks/get-coffee for "get coffee"."""
    from graph.store import slug

    return f"{assistant_key(name, Leaf.TASKS)}/{slug(task)}"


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
    """`text` for one line of a log or a terminal: control characters (line breaks, ESC, ...)
    and lone surrogates as Python escapes (\\n, \\x1b, \\ud800); the rest as it is."""
    text = text if isinstance(text, str) else str(text)
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                   for c in text)


@dataclass(frozen=True)
class Instruct:
    """The `instruct` query: one typed utterance."""

    text: str
    source: str | None = None  # who sent it, shown in events (e.g. "remote")

    ALLOWED = ("text", "source")

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"text": self.text}
        if self.source is not None:
            d["source"] = self.source
        return d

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
        source = data.get("source")
        if source is not None and (not isinstance(source, str) or len(source) > 100
                                   or lone_surrogate(source) is not None):
            raise AssistantError("instruct: 'source' must be a short string")
        return cls(text, source)


@dataclass(frozen=True)
class EStopRequest:
    """The `stop` query: latch (`true`) or release (`false`) the robot's e-stop."""

    estop: bool = True

    def to_dict(self) -> dict:
        return {"estop": self.estop}

    @classmethod
    def from_dict(cls, data: Any) -> "EStopRequest":
        if not isinstance(data, dict) or set(data) != {"estop"}:
            raise AssistantError(f"stop: expected {{\"estop\": true}} or {{\"estop\": false}}, "
                                 f"got {printable(data)!s:.80}")
        if not isinstance(data["estop"], bool):
            raise AssistantError(f"stop: 'estop' must be true or false, got {data['estop']!r:.40}")
        return cls(data["estop"])


_STOP_WORDS = ("stop", "cancel", "undo")


def is_stop(text: str) -> bool:
    """True when `text` is a "stop" or "cancel" command (the parser decides; cheap words first)."""
    lowered = text.lower()
    if not any(word in lowered for word in _STOP_WORDS):
        return False
    from nlu.parser import parse

    command = parse(text)
    return command.understood and str(command.kind) in ("stop", "cancel")


@dataclass(frozen=True)
class Reply:
    """The answer to `instruct` and `audio`: the robot's reply and what it understood.

    `command` is the parser's wire format (`teachbot parse`) for the text; for audio, `transcript`,
    `decoder`, `confidence` and `alternatives` say what was heard. `timing` holds wall-clock
    seconds: `decided` (epoch s when the utterance was complete: the VAD's end decision for
    audio, arrival for text), `ready` (epoch s the reply was ready), `hangover_s` (audio only).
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

    def to_dict(self) -> dict:
        return {"reply": self.reply, "state": str(self.state), "command": self.command,
                "transcript": self.transcript, "decoder": self.decoder,
                "confidence": self.confidence, "alternatives": list(self.alternatives),
                "task": self.task, "timing": dict(self.timing)}

    @classmethod
    def from_dict(cls, data: Any) -> "Reply":
        if not isinstance(data, dict) or not isinstance(data.get("reply"), str):
            raise AssistantError(f"reply: expected an object with a 'reply' string, got {data!r:.80}")
        try:
            state = State(data.get("state"))
        except ValueError:
            raise AssistantError(f"reply: unknown state {data.get('state')!r}") from None
        return cls(data["reply"], state, data.get("command"), data.get("transcript"),
                   data.get("decoder"), data.get("confidence"), list(data.get("alternatives") or []),
                   data.get("task"), dict(data.get("timing") or {}))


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


def encode(message) -> bytes:
    """A message (anything with to_dict) as UTF-8 JSON bytes."""
    return json.dumps(message.to_dict() if hasattr(message, "to_dict") else message).encode()


# -- serving and calling the API over zenoh (zenoh imported lazily) ------------------------------

MAX_TEXT_QUERIES = 16  # text queries in progress or waiting beyond this are refused ("busy")
TEXT_WORKERS = 8
MAX_AUDIO_QUERIES = 8  # recordings being recognised or waiting beyond this are refused
AUDIO_WORKERS = 2  # the recogniser hears one utterance at a time; a second one waits ready
STOP_WORKERS = 4  # never refused; a latch waiting for the robot does not hold up a "stop"


class LaneName(StrEnum):
    """The server's lanes: queries of one lane never wait for another lane's."""

    STOP = "stop"  # "stop" / "cancel" instructions and the `stop` leaf: never refused
    TEXT = "text"  # other instructions, graph, tasks
    AUDIO = "audio"  # recordings


class Lane:
    """Threads of their own for one kind of query; at most `capacity` of them in progress or
    waiting (None: the lane never refuses)."""

    def __init__(self, name: LaneName, workers: int, capacity: int | None):
        import threading

        from concurrent.futures import ThreadPoolExecutor

        self.name = name
        self.capacity = capacity
        self.refused = 0
        self._slots = threading.BoundedSemaphore(capacity) if capacity is not None else None
        # A pool, not a thread per query: reused threads keep the daemon's memory flat.
        self._pool = ThreadPoolExecutor(workers, thread_name_prefix=f"teachbot-{name}")

    def submit(self, work) -> bool:
        """Run `work()` on the lane; False (and nothing runs) when the lane is full. Raises
        RuntimeError when the lane is closed."""
        if self._slots is not None and not self._slots.acquire(blocking=False):
            self.refused += 1
            return False
        try:
            self._pool.submit(self._run, work)
        except RuntimeError:
            self._release()
            raise
        return True

    def _run(self, work) -> None:
        try:
            work()
        finally:
            self._release()

    def _release(self) -> None:
        if self._slots is not None:
            self._slots.release()

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)


class AssistantServer:
    """Serves an `executor.daemon.Assistant` under `teachbot/assistant/<name>/`.

    zenoh's callback only reads and sorts a query into its lane (see the module docstring);
    the lane's threads answer it, so a slow query (audio being recognised, a correction answer
    waiting for the robot) never blocks zenoh nor another lane. The assistant serialises the
    conversation itself, and a stop reaches the robot without waiting for the conversation.
    """

    def __init__(self, session, assistant, name: str = DEFAULT_ASSISTANT):
        self.session = session
        self.assistant = assistant
        self.name = name
        self.key = {leaf: assistant_key(name, leaf) for leaf in Leaf}
        self._entities: list = []
        self._publisher = None
        self.lanes: dict[LaneName, Lane] = {}
        self.errors = 0  # bad queries refused (for tests and logs)

    def open(self) -> "AssistantServer":
        import nlu.parser  # noqa: F401  (is_stop parses in zenoh's callback: imported before)

        self.lanes = {LaneName.STOP: Lane(LaneName.STOP, STOP_WORKERS, None),
                      LaneName.TEXT: Lane(LaneName.TEXT, TEXT_WORKERS, MAX_TEXT_QUERIES),
                      LaneName.AUDIO: Lane(LaneName.AUDIO, AUDIO_WORKERS, MAX_AUDIO_QUERIES)}
        self._publisher = self.session.declare_publisher(self.key[Leaf.EVENTS])
        self.assistant.listeners.append(self.publish)
        for key, sort in ((self.key[Leaf.INSTRUCT], self._sort_instruct),
                          (self.key[Leaf.AUDIO], lambda q: (LaneName.AUDIO, self._audio)),
                          (self.key[Leaf.STOP], self._sort_stop),
                          (self.key[Leaf.GRAPH], lambda q: (LaneName.TEXT, self._graph)),
                          (tasks_selector(self.name), lambda q: (LaneName.TEXT, self._tasks))):
            self._entities.append(self.session.declare_queryable(
                key, lambda query, sort=sort: self._dispatch(query, sort)))
        self._entities.append(self.session.liveliness().declare_token(self.key[Leaf.ALIVE]))
        return self

    def close(self) -> None:
        if self.publish in self.assistant.listeners:
            self.assistant.listeners.remove(self.publish)
        for entity in reversed(self._entities):
            try:
                entity.undeclare()
            except Exception:  # noqa: BLE001 - the session may be closing
                pass
        self._entities.clear()
        for lane in self.lanes.values():
            lane.close()
        if self._publisher is not None:
            try:
                self._publisher.undeclare()
            except Exception:  # noqa: BLE001
                pass
            self._publisher = None

    def __enter__(self) -> "AssistantServer":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def publish(self, event: Event) -> None:
        if self._publisher is not None:
            self._publisher.put(encode(event), encoding=JSON_ENCODING)

    # -- queries ------------------------------------------------------------------------------
    def _dispatch(self, query, sort) -> None:
        """zenoh's callback: read the query just enough to pick its lane, and queue it there."""
        try:
            lane, handler = sort(query)
        except TeachbotError as error:
            self._refuse(query, str(error))
            return
        except Exception as error:  # noqa: BLE001 - answer, log, keep serving
            self._refuse(query, f"internal error: {error!r}")
            return
        try:
            accepted = self.lanes[lane].submit(lambda: self._answer(query, handler))
        except RuntimeError:  # the lane is shut down: the daemon is closing
            self._refuse(query, "the daemon is shutting down")
            return
        if not accepted:
            what = "recordings are" if lane is LaneName.AUDIO else "text queries are"
            self._refuse(query, f"busy: {self.lanes[lane].capacity} {what} waiting or in "
                                "progress; try again (stop and cancel are never refused)")

    def _answer(self, query, handler) -> None:
        with query:
            try:
                key, data = handler(query)
                query.reply(key, json.dumps(data).encode(), encoding=JSON_ENCODING)
            except TeachbotError as error:
                self._refuse(query, str(error))
            except Exception as error:  # noqa: BLE001 - answer, log, keep serving
                self._refuse(query, f"internal error: {error!r}")

    def _refuse(self, query, message: str) -> None:
        self.errors += 1
        key = str(query.key_expr)
        try:
            self.assistant._emit(EventKind.ERROR, key=key, error=message)
            query.reply_err(error_payload(message), encoding=JSON_ENCODING)
        except Exception:  # noqa: BLE001 - the querier may have gone
            pass

    @staticmethod
    def _payload(query) -> bytes:
        payload = query.payload
        return b"" if payload is None else payload.to_bytes()

    def _sort_instruct(self, query):
        message = Instruct.from_dict(decode_object(self._payload(query), "instruct"))
        lane = LaneName.STOP if is_stop(message.text) else LaneName.TEXT
        return lane, lambda q: self._instruct(message)

    def _sort_stop(self, query):
        request = EStopRequest.from_dict(decode_object(self._payload(query), "stop"))
        return LaneName.STOP, lambda q: self._estop(request)

    def _instruct(self, message: Instruct):
        reply = self.assistant.hear(message.text, source=message.source or "zenoh")
        return self.key[Leaf.INSTRUCT], reply.to_dict()

    def _estop(self, request: EStopRequest):
        return self.key[Leaf.STOP], self.assistant.estop(request.estop)

    def _audio(self, query):
        payload = self._payload(query)
        if len(payload) > MAX_AUDIO_BYTES:
            raise AssistantError(f"audio: {len(payload)} bytes is too large (at most "
                                 f"{MAX_AUDIO_BYTES})")
        reply = self.assistant.hear_audio(payload, name="zenoh audio")
        return self.key[Leaf.AUDIO], reply.to_dict()

    def _graph(self, query):
        return self.key[Leaf.GRAPH], self.assistant.graph()

    def _tasks(self, query):
        key = str(query.key_expr)
        base = self.key[Leaf.TASKS]
        if key == base:
            return base, self.assistant.tasks()
        if not key.startswith(base + "/") or any(c in key for c in "*$?#"):
            raise AssistantError(f"tasks: ask for {base} or {base}/<task>, not {key}")
        task = key[len(base) + 1:]
        if "/" in task:
            raise AssistantError(f"tasks: a task name is one key chunk, not {task!r}")
        data = self.assistant.task(task.replace("-", " "))
        return key, data


class AssistantClient:
    """Calls a daemon's assistant API (what `teachbot remote` and the tests use)."""

    def __init__(self, session, name: str = DEFAULT_ASSISTANT, timeout_s: float = 60.0):
        self.session = session
        self.name = name
        self.timeout_s = timeout_s

    def wait_alive(self, timeout_s: float = 10.0) -> None:
        """Wait for the daemon's liveliness token; AssistantError when it does not come."""
        deadline = time.monotonic() + timeout_s
        key = assistant_key(self.name, Leaf.ALIVE)
        while True:
            if any(r.ok is not None for r in self.session.liveliness().get(key, timeout=1.0)):
                return
            if time.monotonic() > deadline:
                raise AssistantError(f"no teachbot daemon named {self.name!r} answers on "
                                     f"{key} (is `teachbot daemon` running, and are "
                                     "--connect/--listen right?)")
            time.sleep(0.1)

    def query(self, key: str, payload: bytes | None = None, encoding: str | None = None,
              timeout_s: float | None = None) -> dict:
        """One query; the JSON reply, or AssistantError with the daemon's error message."""
        timeout = timeout_s or self.timeout_s
        kwargs = {"timeout": timeout}
        if payload is not None:
            kwargs["payload"] = payload
        if encoding is not None:
            kwargs["encoding"] = encoding
        for reply in self.session.get(key, **kwargs):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_bytes())
            raw = reply.err.payload.to_bytes()
            try:
                message = json.loads(raw).get("error", raw.decode(errors="replace"))
            except (ValueError, AttributeError):
                message = raw.decode(errors="replace")
            raise AssistantError(message)
        raise AssistantError(f"no answer on {key} within {timeout:g} s")

    def instruct(self, text: str, source: str | None = "remote", timeout_s: float | None = None) -> Reply:
        payload = encode(Instruct(text, source))
        return Reply.from_dict(self.query(assistant_key(self.name, Leaf.INSTRUCT), payload,
                                          JSON_ENCODING, timeout_s))

    def estop(self, latched: bool = True, timeout_s: float | None = None) -> dict:
        """Latch (or release) the robot's e-stop through the daemon's stop lane."""
        return self.query(assistant_key(self.name, Leaf.STOP), encode(EStopRequest(latched)),
                          JSON_ENCODING, timeout_s)

    def audio(self, data: bytes, timeout_s: float | None = None) -> Reply:
        return Reply.from_dict(self.query(assistant_key(self.name, Leaf.AUDIO), data,
                                          AUDIO_ENCODING, timeout_s))

    def graph(self) -> dict:
        return self.query(assistant_key(self.name, Leaf.GRAPH))

    def tasks(self) -> list[str]:
        return self.query(assistant_key(self.name, Leaf.TASKS))["tasks"]

    def task(self, task: str) -> dict:
        return self.query(task_key(self.name, task))

    def follow(self, callback) -> object:
        """Subscribe to `events`: callback(Event) for each; returns the subscriber (undeclare it)."""
        def on_sample(sample):
            try:
                callback(Event.from_dict(json.loads(sample.payload.to_bytes())))
            except (ValueError, AssistantError):
                pass  # not an event (someone else published garbage): ignored

        return self.session.declare_subscriber(assistant_key(self.name, Leaf.EVENTS), on_sample)
