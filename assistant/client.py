"""The caller's side of the assistant API over zenoh (what `teachbot remote` and the tests use).

Replies and events are read with the project's strict JSON reader (`api.jsonio`: no duplicate
keys, NaN or Infinity), like every payload a teachbot process reads.
"""

from __future__ import annotations

import time

from api.assistant import (AUDIO_ENCODING, DEFAULT_ASSISTANT, JSON_ENCODING, DeleteRequest,
                           EStopRequest, Instruct, Leaf, ReleaseRequest, RenameRequest, Reply,
                           assistant_key, encode, task_key)
from api import jsonio
from api.errors import AssistantError
from api.events import Event
from graph.store import slug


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
                try:
                    return jsonio.loads(reply.ok.payload.to_bytes())
                except jsonio.JSONFormatError as error:
                    raise AssistantError(f"{key}: the reply is not JSON ({error})") from None
            raw = reply.err.payload.to_bytes()
            try:
                message = jsonio.loads(raw).get("error", raw.decode(errors="replace"))
            except (jsonio.JSONFormatError, AttributeError):
                message = raw.decode(errors="replace")
            raise AssistantError(message)
        raise AssistantError(f"no answer on {key} within {timeout:g} s")

    def instruct(self, text: str, timeout_s: float | None = None) -> Reply:
        """Send one utterance; the daemon labels its events with who sent it (not the client)."""
        payload = encode(Instruct(text))
        return Reply.from_dict(self.query(assistant_key(self.name, Leaf.INSTRUCT), payload,
                                          JSON_ENCODING, timeout_s))

    def estop(self, latched: bool = True, timeout_s: float | None = None) -> dict:
        """Latch the robot's e-stop through the daemon's `stop` leaf (its stop lane), or
        release it through its `release` leaf (latched False)."""
        leaf, request = (Leaf.STOP, EStopRequest()) if latched else \
            (Leaf.RELEASE, ReleaseRequest())
        return self.query(assistant_key(self.name, leaf), encode(request), JSON_ENCODING,
                          timeout_s)

    def release(self, timeout_s: float | None = None) -> dict:
        """Release the robot's e-stop through the daemon's `release` leaf."""
        return self.estop(False, timeout_s)

    def audio(self, data: bytes, timeout_s: float | None = None) -> Reply:
        return Reply.from_dict(self.query(assistant_key(self.name, Leaf.AUDIO), data,
                                          AUDIO_ENCODING, timeout_s))

    def graph(self) -> dict:
        return self.query(assistant_key(self.name, Leaf.GRAPH))

    def tasks(self) -> list[str]:
        return self.query(assistant_key(self.name, Leaf.TASKS))["tasks"]

    def task(self, task: str) -> dict:
        return self.query(task_key(self.name, slug(task)))

    def rename(self, task: str, to: str) -> dict:
        """Rename the saved task `task` to `to`: `{"name": the new name, "tasks": [...]}`."""
        return self.query(assistant_key(self.name, Leaf.RENAME), encode(RenameRequest(task, to)),
                          JSON_ENCODING)

    def delete(self, task: str) -> dict:
        """Delete the saved task `task` and its kept versions: `{"deleted", "tasks": [...]}`."""
        return self.query(assistant_key(self.name, Leaf.DELETE), encode(DeleteRequest(task)),
                          JSON_ENCODING)

    def follow(self, callback) -> object:
        """Subscribe to `events`: callback(Event) for each; returns the subscriber (undeclare it)."""
        def on_sample(sample):
            try:
                callback(Event.from_dict(jsonio.loads(sample.payload.to_bytes())))
            except (ValueError, AssistantError, jsonio.JSONFormatError):
                pass  # not an event (someone else published garbage): ignored

        return self.session.declare_subscriber(assistant_key(self.name, Leaf.EVENTS), on_sample)
