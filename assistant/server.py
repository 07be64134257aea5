"""The daemon's side of the assistant API over zenoh: queryables in lanes, events, alive.

Who sent a query is the server's to say (`source_of`): the `source` of the events it causes is
never read from the payload. Renaming and deleting a saved task (`rename`, `delete`) go to a
graph.store.TaskLibrary on the conversation's library folder, by name only, like every lookup
of the daemon; the library's file lock serialises them with the conversation's saves.
"""

from __future__ import annotations

import json
from enum import StrEnum

from api.assistant import (DEFAULT_ASSISTANT, JSON_ENCODING, MAX_AUDIO_BYTES, DeleteRequest,
                           EStopRequest, Instruct, Leaf, ReleaseRequest, RenameRequest, State,
                           assistant_key, decode_object, encode, error_payload, tasks_selector)
from api.errors import AssistantError, TeachbotError
from api.events import ErrorEvent, Event
from api.throttle import Throttle

_STOP_WORDS = ("stop", "cancel", "undo")


def is_stop(text: str) -> bool:
    """True when `text` is a "stop" or "cancel" command (the parser decides; cheap words first)."""
    lowered = text.lower()
    if not any(word in lowered for word in _STOP_WORDS):
        return False
    from nlu.parser import CommandKind, parse

    command = parse(text)
    return command.understood and command.kind in (CommandKind.STOP, CommandKind.CANCEL)


MAX_TEXT_QUERIES = 16  # text queries in progress or waiting beyond this are refused ("busy")
TEXT_WORKERS = 8
MAX_AUDIO_QUERIES = 8  # recordings being recognised or waiting beyond this are refused
AUDIO_WORKERS = 2  # the recogniser hears one utterance at a time; a second one waits ready
STOP_WORKERS = 4  # never refused; a latch waiting for the robot does not hold up a "stop"
MAX_RELEASE_QUERIES = 4  # releases waiting or in progress beyond this are refused ("busy")
RELEASE_WORKERS = 1  # a flood of releases waits here, not on the stop lane's threads
REMOTE_SOURCE = "remote"  # the source of what a querier sends when security is off


def source_of(session, query) -> str:
    """Who sent `query`, as its events name them, whatever its payload says: the querier's
    authenticated identity (its certificate's common name, `api.security.identity_of`) when
    this session has an authenticated link to it; else, with security on (a SecureSession),
    the role the policy allows on the query's key ("operator" for instruct and audio: zenoh's
    ACL let the query in); else REMOTE_SOURCE."""
    from api.security import Action, Role, SecureSession, allows, identity_of

    identity = identity_of(session, query)
    if identity:
        return identity
    if not isinstance(session, SecureSession):
        return REMOTE_SOURCE
    key = str(query.key_expr)
    return " or ".join(str(role) for role in Role if allows(role, Action.QUERY, key)) or \
        REMOTE_SOURCE


class LaneName(StrEnum):
    """The server's lanes: queries of one lane never wait for another lane's."""

    STOP = "stop"  # "stop" / "cancel" instructions and the `stop` leaf: never refused
    RELEASE = "release"  # the `release` leaf: a flood of it never delays a latch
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
    """Serves an `assistant.conversation.Assistant` under `teachbot/assistant/<name>/`.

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
        self.refusals = Throttle(self._emit_refusal)  # one error event a second per key

    def open(self) -> "AssistantServer":
        import nlu.parser  # noqa: F401  (is_stop parses in zenoh's callback: imported before)

        self.lanes = {LaneName.STOP: Lane(LaneName.STOP, STOP_WORKERS, None),
                      LaneName.RELEASE: Lane(LaneName.RELEASE, RELEASE_WORKERS,
                                             MAX_RELEASE_QUERIES),
                      LaneName.TEXT: Lane(LaneName.TEXT, TEXT_WORKERS, MAX_TEXT_QUERIES),
                      LaneName.AUDIO: Lane(LaneName.AUDIO, AUDIO_WORKERS, MAX_AUDIO_QUERIES)}
        self._publisher = self.session.declare_publisher(self.key[Leaf.EVENTS])
        self.assistant.listeners.append(self.publish)
        for key, sort in ((self.key[Leaf.INSTRUCT], self._sort_instruct),
                          (self.key[Leaf.AUDIO], lambda q: (LaneName.AUDIO, self._audio)),
                          (self.key[Leaf.STOP], self._sort_stop),
                          (self.key[Leaf.RELEASE], self._sort_release),
                          (self.key[Leaf.GRAPH], lambda q: (LaneName.TEXT, self._graph)),
                          (self.key[Leaf.RENAME], self._sort_rename),
                          (self.key[Leaf.DELETE], self._sort_delete),
                          (tasks_selector(self.name), lambda q: (LaneName.TEXT, self._tasks))):
            self._entities.append(self.session.declare_queryable(
                key, lambda query, sort=sort: self._dispatch(query, sort)))
        self._entities.append(self.session.liveliness().declare_token(self.key[Leaf.ALIVE]))
        return self

    def close(self) -> None:
        self.refusals.close()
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
            what = {LaneName.AUDIO: "recordings are", LaneName.RELEASE: "releases are"}.get(
                lane, "text queries are")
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
        self.refusals(str(query.key_expr), message)
        try:
            query.reply_err(error_payload(message), encoding=JSON_ENCODING)
        except Exception:  # noqa: BLE001 - the querier may have gone
            pass

    def _emit_refusal(self, key: str, error: str, count: int) -> None:
        try:
            self.assistant.emit(ErrorEvent(key=key, error=error, count=count if count > 1 else None))
        except Exception:  # noqa: BLE001 - a listener's failure is not the querier's
            pass

    @staticmethod
    def _payload(query) -> bytes:
        payload = query.payload
        return b"" if payload is None else payload.to_bytes()

    def _sort_instruct(self, query):
        message = Instruct.from_dict(decode_object(self._payload(query), "instruct"))
        lane = LaneName.STOP if is_stop(message.text) else LaneName.TEXT
        return lane, lambda q: self._instruct(message, source_of(self.session, q))

    def _sort_stop(self, query):
        EStopRequest.from_dict(self._estop_payload(query, "stop"))
        return LaneName.STOP, lambda q: self._estop(Leaf.STOP, True)

    def _sort_release(self, query):
        ReleaseRequest.from_dict(self._estop_payload(query, "release"))
        return LaneName.RELEASE, lambda q: self._estop(Leaf.RELEASE, False)

    def _estop_payload(self, query, what: str) -> dict:
        """A `stop` or `release` payload; none reads as `{}` (a stop needs no words)."""
        payload = self._payload(query)
        return decode_object(payload, what) if len(payload) else {}

    def _sort_rename(self, query):
        message = RenameRequest.from_dict(decode_object(self._payload(query), "rename"))
        return LaneName.TEXT, lambda q: self._rename(message)

    def _sort_delete(self, query):
        message = DeleteRequest.from_dict(decode_object(self._payload(query), "delete"))
        return LaneName.TEXT, lambda q: self._delete(message)

    def _library(self, task: str, what: str):
        """The library, for changing the saved task `task`; AssistantError while it runs."""
        from graph.store import TaskLibrary, normalise_name

        library = TaskLibrary(self.assistant.library.root)
        path = library.find(task)  # an unknown task: the error lists the saved ones
        running = self.assistant.state in (State.RUNNING, State.CORRECTING)
        name = self.assistant.task_name()
        if running and name is not None and library.path(normalise_name(name)) == path:
            raise AssistantError(f"{what}: the task {name!r} is running; stop it first")
        return library

    def _rename(self, message: RenameRequest):
        from graph.store import normalise_name

        library = self._library(message.task, "rename")
        library.rename(message.task, message.to)
        return self.key[Leaf.RENAME], {"name": normalise_name(message.to),
                                       "tasks": library.names()}

    def _delete(self, message: DeleteRequest):
        from graph.store import normalise_name

        library = self._library(message.task, "delete")
        library.delete(message.task)
        return self.key[Leaf.DELETE], {"deleted": normalise_name(message.task),
                                       "tasks": library.names()}

    def _instruct(self, message: Instruct, source: str):
        reply = self.assistant.hear(message.text, source=source)
        return self.key[Leaf.INSTRUCT], reply.to_dict()

    def _estop(self, leaf: Leaf, latched: bool):
        return self.key[leaf], self.assistant.estop(latched)

    def _audio(self, query):
        payload = self._payload(query)
        if len(payload) > MAX_AUDIO_BYTES:
            raise AssistantError(f"audio: {len(payload)} bytes is too large (at most "
                                 f"{MAX_AUDIO_BYTES})")
        reply = self.assistant.hear_audio(payload, name="zenoh audio",
                                          source=source_of(self.session, query))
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
        task = key[len(base) + 1:]  # a name, looked up in the library only ("../x" included)
        data = self.assistant.task(task.replace("-", " "))
        return key, data
