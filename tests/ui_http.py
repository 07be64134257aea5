"""Test helpers for the web server of `teachbot ui`: the Starlette app served by uvicorn in a
thread of the test on a free loopback port (`Served`), with a small HTTP client (urllib) and
WebSocket clients (the `websockets` package), so the tests speak real HTTP to it."""

from __future__ import annotations

import json
import socket
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
from dataclasses import dataclass

import uvicorn
from websockets.sync.client import connect


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@dataclass
class Answer:
    status: int
    headers: dict
    body: bytes

    def json(self):
        return json.loads(self.body)


class Served:
    """`app` served on 127.0.0.1:<free port> until `close()`."""

    def __init__(self, app, timeout_s: float = 30.0):
        # the socket is bound here and handed to uvicorn, so no other process can take the port
        # between choosing it and listening on it
        self._socket = socket.socket()
        self._socket.bind(("127.0.0.1", 0))
        self.port = self._socket.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}"
        config = uvicorn.Config(app, host="127.0.0.1", port=self.port, log_level="warning",
                                ws="websockets-sansio", lifespan="off")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self._socket]},
                                       daemon=True)
        self.thread.start()
        deadline = time.monotonic() + timeout_s
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.02)

    def close(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=15)
        self._socket.close()

    def request(self, method: str, path: str, body: bytes | None = None,
                content_type: str | None = None, headers: dict | None = None,
                timeout_s: float = 120.0) -> Answer:
        request = urllib.request.Request(self.url + urllib.parse.quote(path, safe="/?=&"),
                                         data=body, method=method, headers=dict(headers or {}))
        if content_type is not None:
            request.add_header("Content-Type", content_type)
        try:
            with urllib.request.urlopen(request, timeout=timeout_s) as answer:
                return Answer(answer.status, dict(answer.headers), answer.read())
        except urllib.error.HTTPError as error:
            return Answer(error.code, dict(error.headers), error.read())

    def get(self, path: str, **kw) -> Answer:
        return self.request("GET", path, **kw)

    def post(self, path: str, data=None, **kw) -> Answer:
        """POST `data` as JSON (`{}` when None)."""
        return self.request("POST", path, json.dumps({} if data is None else data).encode(),
                            "application/json", **kw)

    def delete(self, path: str, **kw) -> Answer:
        return self.request("DELETE", path, **kw)

    def websocket(self, path: str, **kw):
        return connect(f"ws://127.0.0.1:{self.port}{path}", open_timeout=30, **kw)


def receive_json(websocket, timeout_s: float = 60.0) -> dict:
    return json.loads(websocket.recv(timeout=timeout_s))


def receive_until(websocket, predicate, what: str, timeout_s: float = 120.0) -> dict:
    """/ws messages until one satisfies `predicate` (each must have `type` and `sent`)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        message = receive_json(websocket, max(0.1, deadline - time.monotonic()))
        assert "sent" in message and "type" in message, message
        if predicate(message):
            return message
    raise AssertionError(f"no {what} within {timeout_s:g} s")
