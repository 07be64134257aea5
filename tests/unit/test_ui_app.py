"""The web server's routes and error paths (ui/app.py) over real HTTP and WebSocket (uvicorn in
a thread), in front of a scripted bridge: what each route calls, the JSON errors and their
status, the content types a cross-site form cannot send, the other-origin WebSocket refused,
and the `sent` stamp and greeting of /ws. The real bridge is tested against a real daemon and
sim in tests/integration/test_ui_server.py."""

from __future__ import annotations

import json

import pytest
from websockets.exceptions import InvalidStatus

from api.errors import SpeechError
from ui.app import create_app
from ui.bridge import UiError, status_of
from ui.hub import Hub
from ui_http import Served, receive_json


class _Camera:
    error = "no robot named 'cobot' is running"


class ScriptedBridge:
    """The methods of ui.bridge.Bridge the app calls, recording them."""

    def __init__(self):
        self.calls: list = []
        self.events = Hub()
        self.frames = Hub(depth=2)
        self.camera = _Camera()

    def _record(self, *call):
        self.calls.append(call)

    def targets(self):
        return {"assistants": ["teachbot"], "robots": [], "assistant": "teachbot",
                "robot": "cobot"}

    def select(self, **names):
        self._record("select", names)
        if "/" in names.get("robot", ""):
            raise UiError("robot name 'a/b' must be one key chunk")
        return self.targets()

    def instruct(self, text):
        self._record("instruct", text)
        return {"reply": f"heard {text}", "state": "idle", "extra": 1}

    def audio(self, data):
        self._record("audio", len(data))
        return {"reply": "ok", "state": "idle"}

    def estop(self, latched):
        self._record("estop", latched)
        return {"estop": latched, "reply": "done"}

    def graph(self):
        return {"graph": {"state": "idle"}, "svg": "<svg/>"}

    def tasks(self):
        return {"tasks": ["get coffee"]}

    def task(self, name):
        self._record("task", name)
        if name != "get coffee":
            raise UiError(f"no task named {name!r}; saved tasks: 'get coffee'", 404)
        return {"name": name, "task": {}, "svg": "<svg/>", "description": None}

    def run(self, name):
        self._record("run", name)
        return {"reply": f"Running {name}.", "state": "running"}

    def correct(self, name):
        self._record("correct", name)
        return {"reply": "ok", "state": "correcting"}

    def rename(self, name, to):
        self._record("rename", name, to)
        return {"name": to, "tasks": [to]}

    def delete(self, name):
        self._record("delete", name)
        raise UiError("no daemon", 503)

    def greeting(self):
        return [{"type": "status", "assistant": "up", "robot": "down", "assistants": [],
                 "robots": []}]


def _speech(text):
    if text == "fail":
        raise SpeechError("espeak broke")
    return b"RIFF-wav-" + text.encode()


@pytest.fixture
def served(tmp_path):
    (tmp_path / "index.html").write_text("<html>page</html>")
    (tmp_path / "app.js").write_text("export {};")
    bridge = ScriptedBridge()
    server = Served(create_app(bridge, static_dir=tmp_path, speech=_speech))
    yield server, bridge
    server.close()


def test_the_page_and_its_files(served):
    server, _ = served
    assert server.get("/").body == b"<html>page</html>"
    script = server.get("/static/app.js")
    assert script.status == 200 and "javascript" in script.headers["content-type"]
    assert server.get("/static/nothing.js").status == 404
    assert server.get("/favicon.ico").status == 204  # none shipped: no error in the console


def test_each_route_calls_the_bridge(served):
    server, bridge = served
    assert server.get("/api/targets").json()["assistant"] == "teachbot"
    assert server.post("/api/instruct", {"text": "forward 1 meter"}).json() == \
        {"reply": "heard forward 1 meter", "state": "idle", "extra": 1}  # unchanged
    assert server.request("POST", "/api/audio", b"RIFF1234", "audio/wav").json()["reply"] == "ok"
    assert server.post("/api/stop").json()["estop"] is True
    assert server.post("/api/release").json()["estop"] is False
    assert server.get("/api/tasks").json() == {"tasks": ["get coffee"]}
    assert server.get("/api/tasks/get coffee").json()["name"] == "get coffee"
    assert server.post("/api/tasks/get coffee/run").json()["state"] == "running"
    assert server.post("/api/tasks/get coffee/correct").status == 200
    assert server.post("/api/tasks/get coffee/rename", {"to": "tea"}).json()["name"] == "tea"
    assert server.post("/api/select", {"robot": "cobot2"}).status == 200
    assert bridge.calls == [("instruct", "forward 1 meter"), ("audio", 8), ("estop", True),
                            ("estop", False), ("task", "get coffee"), ("run", "get coffee"),
                            ("correct", "get coffee"), ("rename", "get coffee", "tea"),
                            ("select", {"robot": "cobot2"})]


def test_errors_are_json_with_their_status(served):
    server, bridge = served
    unknown = server.get("/api/tasks/tea")
    assert unknown.status == 404 and unknown.json()["error"].startswith("no task named 'tea'")
    assert server.delete("/api/tasks/get coffee").status == 503
    assert server.post("/api/select", {"robot": "a/b"}).status == 400
    bad = server.request("POST", "/api/instruct", b'{"text": ', "application/json")
    assert bad.status == 400 and "not JSON" in bad.json()["error"]
    duplicate = server.request("POST", "/api/instruct", b'{"text": "a", "text": "b"}',
                               "application/json")
    assert duplicate.status == 400 and "duplicate" in duplicate.json()["error"]
    for body, said in (({"text": 3}, "must be a string"), ({"words": "x"}, "unknown key"),
                       ([], None)):
        answer = server.request("POST", "/api/instruct", json.dumps(body).encode(),
                                "application/json")
        assert answer.status == 400 and (said is None or said in answer.json()["error"])
    assert server.post("/api/tasks/x/rename", {}).status == 400  # no "to"
    assert server.get("/api/nothing").status == 404
    assert server.get("/api/nothing").json()["error"]
    assert server.request("PUT", "/api/stop", b"{}", "application/json").status == 405
    assert len([c for c in bridge.calls if c[0] == "instruct"]) == 0


def test_a_cross_site_form_cannot_post(served):
    server, bridge = served
    for path in ("/api/instruct", "/api/stop", "/api/release", "/api/tasks/get coffee/run"):
        answer = server.request("POST", path, b'{"text": "run get coffee"}', "text/plain")
        assert answer.status == 415 and "application/json" in answer.json()["error"]
    form = server.request("POST", "/api/audio", b"RIFF", "application/x-www-form-urlencoded")
    assert form.status == 415
    assert server.get("/api/targets", headers={"Host": "evil.example:8765"}).status == 400
    assert bridge.calls == []


def test_a_recording_over_16_mib_is_413(served):
    server, bridge = served
    big = server.request("POST", "/api/audio", b"\0" * (16 * 1024 * 1024 + 1), "audio/wav")
    assert big.status == 413 and "at most 16777216" in big.json()["error"]
    assert server.request("POST", "/api/audio", b"", "audio/wav").status == 400
    assert bridge.calls == []


def test_speech(served):
    server, _ = served
    wav = server.get("/api/speech?text=hello")
    assert wav.status == 200 and wav.headers["content-type"] == "audio/wav"
    assert wav.body == b"RIFF-wav-hello"
    assert server.get("/api/speech").status == 400
    failed = server.get("/api/speech?text=fail")
    assert failed.status == 500 and "espeak broke" in failed.json()["error"]


def test_the_event_socket_greets_stamps_and_fans_out(served):
    server, bridge = served
    with server.websocket("/ws") as first, server.websocket("/ws") as second:
        for ws in (first, second):
            greeting = receive_json(ws)
            assert greeting["type"] == "status" and isinstance(greeting["sent"], float)
        bridge.events.publish({"type": "event", "event": {"kind": "heard", "text": "hi"}})
        for ws in (first, second):
            message = receive_json(ws)
            assert message["event"]["text"] == "hi" and "sent" in message
    assert _wait(lambda: bridge.events.clients == 0)


def test_the_camera_socket_says_why_there_is_no_picture_and_sends_frames(served):
    server, bridge = served
    with server.websocket("/ws/camera") as ws:
        said = receive_json(ws)
        assert (said["type"], said["error"]) == ("error", _Camera.error)
        assert _wait(lambda: bridge.frames.clients == 1)
        bridge.frames.publish(b"\xff\xd8jpeg")
        assert ws.recv(timeout=30) == b"\xff\xd8jpeg"


def test_a_websocket_from_another_origin_is_refused(served):
    server, _ = served
    with pytest.raises(InvalidStatus):
        with server.websocket("/ws", origin="http://evil.example") as ws:
            ws.recv(timeout=10)
    with server.websocket("/ws", origin=f"http://127.0.0.1:{server.port}") as ws:
        assert receive_json(ws)["type"] == "status"


def test_daemon_refusals_get_their_status():
    assert status_of("no task named 'x'; saved tasks: none yet") == 404
    assert status_of("a task named 'x' already exists; delete it first") == 409
    assert status_of("busy: 16 text queries are waiting") == 503
    assert status_of("no answer on teachbot/assistant/teachbot/instruct within 60 s") == 504
    assert status_of("instruct: the text is 1001 characters long") == 400


def _wait(predicate, timeout_s: float = 30.0) -> bool:
    import time

    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True
