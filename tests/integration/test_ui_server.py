"""`teachbot ui`'s server against a real sim and a real daemon: the bridge (ui/bridge.py) with
its own zenoh session, and the Starlette app on it (Starlette's TestClient speaks HTTP and
WebSocket to it in-process); one test runs `teachbot ui` as its own process.

What the page relies on: the targets come from the `alive` tokens, instructions and tasks go
through the daemon, events reach a /ws client, the graph's SVG highlights the vertex after a
step, the camera WebSocket gives JPEG frames that change while the robot turns, rename and
delete, the e-stop latches and releases, and the errors (no daemon, unknown task, bad JSON,
a recording over the limit) are JSON with the right status.
"""

from __future__ import annotations

import http.client
import json
import re
import subprocess
import time
import urllib.error
import urllib.request

import pytest

from api.session import open_session
from daemon_fixtures import DaemonProcess, daemons, teachbot  # noqa: F401 (fixture)
from paths import REPO
from sim_fixtures import SimProcess
from ui.app import create_app
from ui.bridge import Bridge
from ui_http import Served, free_port, receive_json, receive_until

pytestmark = pytest.mark.integration

TIMEOUT_S = 60.0  # generous: the machine is shared


def wait_until(predicate, timeout_s: float = TIMEOUT_S, what: str = "the condition"):
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} did not happen within {timeout_s:g} s")
        time.sleep(0.1)


@pytest.fixture
def sim():
    sim = SimProcess(world="empty")
    yield sim
    sim.close()


@pytest.fixture
def server(sim, daemons):  # noqa: F811 (fixture)
    daemon = daemons(sim.endpoint, extra=("--no-voice",))
    session = open_session(connect=[daemon.endpoint, sim.endpoint], listen=[])
    try:
        bridge = Bridge(session, daemon.name, sim.name).open()
        try:  # closed on every way out: the bridge's threads would keep the test process alive
            client = Served(create_app(bridge))
            try:
                wait_until(lambda: bridge.assistant_alive() and bridge.robot_alive(),
                           what="both alive")
                yield client, bridge, daemon, sim
            finally:
                client.close()
        finally:
            bridge.close()
    finally:
        session.close()


def test_targets_come_from_the_alive_tokens(server):
    client, bridge, daemon, sim = server
    targets = client.get("/api/targets").json()
    assert targets == {"assistants": ["teachbot"], "robots": ["cobot"],
                       "assistant": "teachbot", "robot": "cobot"}
    assert client.post("/api/select", {"robot": "nobody"}).json()["robot"] == "nobody"
    with client.websocket("/ws") as ws:
        status = receive_json(ws)
        assert status["type"] == "status"
        assert (status["assistant"], status["robot"]) == ("up", "down")
    assert client.post("/api/select", {"robot": "no/slash"}).status == 400
    assert client.post("/api/select", {"robot": "cobot"}).json()["robot"] == "cobot"
    with client.websocket("/ws") as ws:  # chosen again: its state is followed again
        assert receive_json(ws)["robot"] == "up"
        receive_until(ws, lambda m: m["type"] == "robot", "cobot's state")


def test_teach_and_run_through_the_server(server):
    client, bridge, daemon, sim = server
    with client.websocket("/ws") as ws:
        assert receive_json(ws)["type"] == "status"
        reply = client.post("/api/instruct", {"text": "turn left 90 degrees"})
        assert reply.status == 200, reply.body
        assert reply.json()["state"] == "teaching"
        assert "turn left" in reply.json()["reply"].lower()
        heard = receive_until(ws, lambda m: m["type"] == "event"
                              and m["event"]["kind"] == "heard", "heard event")
        assert heard["event"]["text"] == "turn left 90 degrees"
        picture = receive_until(ws, lambda m: m["type"] == "graph"
                                and len(m["graph"]["graph"]["vertices"]) == 1, "graph")
        assert re.search(r'<g id="v0" class="node current"', picture["svg"])
        for text in ("forward 0.2 meters", "stop", "save spin"):
            assert client.post("/api/instruct", {"text": text}).status == 200
        assert client.get("/api/tasks").json()["tasks"] == ["spin"]
        shown = client.get("/api/tasks/spin").json()
        assert shown["name"] == "spin" and len(shown["task"]["vertices"]) == 2
        assert 'id="v1"' in shown["svg"]
        assert client.post("/api/tasks/spin/run").json()["reply"].startswith("Running")
        # after the first step, vertex 1 is about to run and vertex 0 was visited
        stepped = receive_until(ws, lambda m: m["type"] == "graph"
                                and m["graph"].get("source") == "run"
                                and m["graph"].get("current") == 1, "graph after a step")
        assert re.search(r'<g id="v1" class="node current"', stepped["svg"])
        assert re.search(r'<g id="v0" class="node visited"', stepped["svg"])
        receive_until(ws, lambda m: m["type"] == "event"
                      and m["event"]["kind"] == "outcome", "outcome")
        robot = receive_until(ws, lambda m: m["type"] == "robot", "robot")
        assert set(robot["state"]["pose"]) == {"x", "y", "theta"}
        assert isinstance(robot["landmarks"], list)
    graph = client.get("/api/graph").json()
    assert graph["graph"]["graph"]["vertices"] and 'id="v0"' in graph["svg"]


def test_rename_and_delete(server):
    client, bridge, daemon, sim = server
    for text in ("forward 0.1 meters", "stop", "save little"):
        assert client.post("/api/instruct", {"text": text}).status == 200
    renamed = client.post("/api/tasks/little/rename", {"to": "Tiny Step"})
    assert renamed.status == 200, renamed.body
    assert renamed.json() == {"name": "tiny step", "tasks": ["tiny step"]}
    missing = client.get("/api/tasks/little")
    assert missing.status == 404
    assert missing.json()["error"].startswith("no task named 'little'; saved tasks: 'tiny step'")
    assert client.post("/api/tasks/nothing/rename", {"to": "x"}).status == 404
    deleted = client.delete("/api/tasks/tiny step")
    assert deleted.json() == {"deleted": "tiny step", "tasks": []}
    assert client.delete("/api/tasks/tiny step").status == 404


def test_the_estop_latches_and_releases(server):
    client, bridge, daemon, sim = server
    latched = client.post("/api/stop")
    assert latched.status == 200, latched.body
    assert latched.json()["estop"] is True
    sim.wait_for(lambda: sim.state is not None and sim.state.estop, TIMEOUT_S)
    released = client.post("/api/release")
    assert released.json()["estop"] is False
    sim.wait_for(lambda: not sim.state.estop, TIMEOUT_S)


def test_errors_are_json_with_a_status(server):
    client, bridge, daemon, sim = server
    bad = client.request("POST", "/api/instruct", b"{nope", "application/json")
    assert bad.status == 400 and "not JSON" in bad.json()["error"]
    plain = client.request("POST", "/api/instruct", b'{"text": "x"}', "text/plain")
    assert plain.status == 415
    assert client.post("/api/instruct", {"text": 3}).status == 400
    long = client.post("/api/instruct", {"text": "x" * 1001})
    assert long.status == 400 and "at most 1000" in long.json()["error"]
    big = client.request("POST", "/api/audio", b"\0" * (16 * 1024 * 1024 + 1), "audio/wav")
    assert big.status == 413 and "at most" in big.json()["error"]
    refused = client.request("POST", "/api/audio", b"RIFF....", "audio/wav")
    assert refused.status == 400 and refused.json()["error"]
    assert client.get("/api/tasks/nope").status == 404
    assert client.get("/api/speech?text=" + "x" * 1001).status == 400
    wav = client.get("/api/speech?text=I%20will%20turn%20left.")
    assert wav.status == 200 and wav.headers.get("content-type") == "audio/wav"
    assert wav.body[:4] == b"RIFF" and len(wav.body) > 10_000


def test_daemon_gone_and_back(server):
    client, bridge, daemon, sim = server
    with client.websocket("/ws") as ws:
        assert receive_json(ws)["assistant"] == "up"
        daemon.close()
        down = receive_until(ws, lambda m: m["type"] == "status" and m["assistant"] == "down",
                             "status down")
        assert down["assistants"] == []
        gone = client.post("/api/instruct", {"text": "forward 1 meter"})
        assert gone.status == 503 and "no teachbot daemon named 'teachbot'" in \
            gone.json()["error"]
        assert client.get("/api/tasks").status == 503
        # with no daemon the e-stop goes to the robot itself
        latched = client.post("/api/stop")
        assert latched.status == 200 and latched.json()["estop"] is True
        assert "directly" in latched.json()["reply"]
        assert client.post("/api/release").json()["estop"] is False
        daemon.start()
        receive_until(ws, lambda m: m["type"] == "status" and m["assistant"] == "up",
                      "status up again")
    assert client.post("/api/instruct", {"text": "forward 1 meter"}).status == 200


def test_camera_frames_change_while_the_robot_turns(server):
    import math

    import cv2
    import numpy as np

    client, bridge, daemon, sim = server
    start = sim.state.pose.theta

    def turned() -> float:
        return abs(math.remainder(sim.state.pose.theta - start, math.tau))

    with client.websocket("/ws/camera") as ws:
        first = ws.recv(timeout=TIMEOUT_S)
        assert first[:2] == b"\xff\xd8"  # JPEG
        frames = []
        deadline = time.monotonic() + TIMEOUT_S
        while turned() < 0.6 and time.monotonic() < deadline:
            sim.cmd_vel(wz=0.8)  # sent again and again: the watchdog stops a stale velocity
            frames.append(ws.recv(timeout=TIMEOUT_S))
        sim.cmd_vel()
        assert turned() >= 0.6, "the robot did not turn"
        last = ws.recv(timeout=TIMEOUT_S)  # asked for once it had turned
    images = [cv2.imdecode(np.frombuffer(f, np.uint8), cv2.IMREAD_GRAYSCALE)
              for f in [first, *frames, last]]
    assert all(image is not None for image in images) and len(images) >= 3
    change = float(np.mean(cv2.absdiff(images[0], images[-1])))
    assert change > 2.0, f"the frame hardly changed while the robot turned ({change:.2f})"


def test_landmarks_are_boxed_and_numbered_on_the_frame():
    """The annotator on a real sim frame facing landmark 1 (2 m ahead in the empty world)."""
    from ui.camera import Annotator

    sim = SimProcess(world="empty", endpoint=None)
    try:
        jpeg = sim.camera_jpeg()
    finally:
        sim.close()
    annotated, ids = Annotator().annotate(jpeg)
    assert ids == [1]
    assert annotated[:2] == b"\xff\xd8" and annotated != jpeg


def test_teachbot_ui_serves_the_page_and_the_targets(sim):
    port = free_port()
    process = subprocess.Popen(teachbot("ui", "--port", port, "--connect", sim.endpoint),
                               cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        url = f"http://127.0.0.1:{port}"

        def targets():
            try:
                with urllib.request.urlopen(f"{url}/api/targets", timeout=5) as answer:
                    data = json.loads(answer.read())
            except OSError:
                return None
            return data if data["robots"] == ["cobot"] else None

        assert wait_until(targets, what="the targets")["assistant"] == "teachbot"
        with urllib.request.urlopen(f"{url}/", timeout=5) as page:
            assert b"<html" in page.read().lower()
        request = urllib.request.Request(f"{url}/api/tasks")
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(request, timeout=10)
        assert refused.value.code == 503
        assert "no teachbot daemon" in json.loads(refused.value.read())["error"]
    finally:
        process.terminate()
        process.wait(15)
        process.stderr.close()


def test_a_remote_bind_needs_allow_remote_and_secure():
    for extra, said in ((), "not a loopback address"), (("--allow-remote",), "needs --secure"):
        result = subprocess.run(teachbot("ui", "--host", "0.0.0.0", *extra), cwd=REPO,
                                capture_output=True, text=True, timeout=60)
        assert result.returncode == 2 and said in result.stderr


def test_a_secure_ui_asks_browsers_for_a_certificate_of_the_set_up(tmp_path):
    """With --secure the page is served over HTTPS and only to a client that shows a
    certificate of the same set-up (as remote control does); its zenoh session is the
    operator's."""
    import ssl

    from api.security import Role
    from api.session import free_endpoint

    setup = tmp_path / "secure"
    subprocess.run(teachbot("secure", "init", setup), cwd=REPO, check=True,
                   capture_output=True, timeout=120)
    endpoint = free_endpoint().replace("tcp/", "tls/")
    robot = open_session(connect=[], listen=[endpoint], secure=setup, role=Role.ROBOT)
    token = robot.liveliness().declare_token("teachbot/robot/cobot/alive")
    port = free_port()
    process = subprocess.Popen(teachbot("ui", "--secure", setup, "--connect", endpoint,
                                        "--port", port),
                               cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        url = f"https://127.0.0.1:{port}/api/targets"
        operator = ssl.create_default_context(cafile=str(setup / "ca.pem"))
        operator.load_cert_chain(setup / "operator.pem", setup / "operator-key.pem")

        def targets():
            try:
                with urllib.request.urlopen(url, timeout=5, context=operator) as answer:
                    data = json.loads(answer.read())
            except OSError:
                return None
            return data if data["robots"] == ["cobot"] else None

        assert wait_until(targets, what="the targets over HTTPS")["robot"] == "cobot"
        stranger = ssl.create_default_context(cafile=str(setup / "ca.pem"))
        with pytest.raises((ssl.SSLError, ConnectionError, urllib.error.URLError)):
            with urllib.request.urlopen(url, timeout=10, context=stranger) as answer:
                answer.read()
        with pytest.raises((ConnectionError, urllib.error.URLError, http.client.HTTPException)):
            urllib.request.urlopen(f"http://127.0.0.1:{port}/api/targets", timeout=10).read()
    finally:
        process.terminate()
        process.wait(15)
        process.stderr.close()
        token.undeclare()
        robot.close()


def browser_wav(path, rate_hz: int = 48_000) -> bytes:
    """A fixture recording as the page sends one: mono 16-bit WAV at the browser's rate."""
    import io

    import numpy as np
    import soundfile

    data, rate = soundfile.read(path, dtype="float32", always_2d=True)
    mono = data.mean(axis=1)
    times = np.arange(int(len(mono) * rate_hz / rate)) / rate_hz
    resampled = np.interp(times, np.arange(len(mono)) / rate, mono)
    out = io.BytesIO()
    soundfile.write(out, resampled, rate_hz, subtype="PCM_16", format="WAV")
    return out.getvalue()


def test_a_recording_at_the_browsers_rate_is_heard_through_the_server(sim, daemons):  # noqa: F811
    from paths import AUDIO_FIXTURES

    daemon = daemons(sim.endpoint)  # with its ears: the same audio path as WAV replay
    session = open_session(connect=[daemon.endpoint, sim.endpoint], listen=[])
    bridge = Bridge(session, daemon.name, sim.name).open()
    client = Served(create_app(bridge))
    try:
        wait_until(bridge.assistant_alive, what="the daemon alive")
        wav = browser_wav(AUDIO_FIXTURES / "clean" / "fig5_03__en-f3_160.flac")
        with client.websocket("/ws") as ws:
            answer = client.request("POST", "/api/audio", wav, "audio/wav")
            assert answer.status == 200, answer.body
            reply = answer.json()
            assert reply["transcript"] == "forward five meters"
            assert reply["decoder"] and isinstance(reply["confidence"], (float, type(None)))
            assert reply["reply"].startswith("I will go forward for 5 meters")
            heard = receive_until(ws, lambda m: m["type"] == "event"
                                  and m["event"]["kind"] == "heard", "heard event")
            assert heard["event"]["transcript"] == "forward five meters"
            receive_until(ws, lambda m: m["type"] == "graph"
                          and len(m["graph"]["graph"]["vertices"]) == 1, "the graph grown")
    finally:
        client.close()
        bridge.close()
        session.close()


class SecureDaemon(DaemonProcess):
    """The daemon with --secure (assistant credentials, a TLS listener)."""

    def __init__(self, root, robot_endpoint: str, secure, **kw):
        self.secure = secure
        super().__init__(root, robot_endpoint, extra=("--secure", secure, "--no-voice"), **kw)

    def start(self) -> None:
        self.endpoint = self.endpoint.replace("tcp/", "tls/", 1)
        super().start()


def role_session(setup, role, connect: list[str]):
    """A session with `role`'s credentials to peers that may still be starting."""
    from api.errors import RobotError

    deadline = time.monotonic() + TIMEOUT_S
    while True:
        try:
            return open_session(connect=connect, listen=[], secure=setup, role=role)
        except RobotError as error:
            if "nothing listens there" not in str(error) or time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def test_a_secure_ui_does_what_its_role_may(tmp_path):
    """Through a secure daemon and robot: the operator's server renames a task; a viewer's
    follows and reads the library, may latch the e-stop, but is refused (403) an instruction,
    a release, a rename, and the camera."""
    from api.security import Role
    from api.session import free_endpoint

    setup = tmp_path / "secure"
    subprocess.run(teachbot("secure", "init", setup), cwd=REPO, check=True,
                   capture_output=True, timeout=120)
    sim = SimProcess(args=("--secure", setup), endpoint=free_endpoint().replace("tcp/", "tls/"),
                     open_session=lambda connect, listen: role_session(setup, Role.OPERATOR,
                                                                       connect))
    daemon = SecureDaemon(tmp_path / "d", sim.endpoint, setup)
    opened = []
    try:
        def serve(role):
            session = role_session(setup, role, [daemon.endpoint, sim.endpoint])
            bridge = Bridge(session, daemon.name, sim.name).open()
            client = Served(create_app(bridge))
            opened.append((client, bridge, session))
            wait_until(lambda: bridge.assistant_alive() and bridge.robot_alive(),
                       what=f"the {role}'s targets")
            return client

        operator = serve(Role.OPERATOR)
        for text in ("forward 0.1 meters", "stop", "save little"):
            assert operator.post("/api/instruct", {"text": text}).status == 200
        viewer = serve(Role.VIEWER)
        assert viewer.get("/api/tasks").json() == {"tasks": ["little"]}
        assert viewer.get("/api/tasks/little").json()["name"] == "little"
        assert viewer.get("/api/graph").status == 200
        for refused in (viewer.post("/api/instruct", {"text": "run little"}),
                        viewer.post("/api/release"),
                        viewer.post("/api/tasks/little/rename", {"to": "big"}),
                        viewer.delete("/api/tasks/little")):
            assert refused.status == 403, refused.body
            assert "viewer" in refused.json()["error"]
        assert viewer.post("/api/stop").json()["estop"] is True
        with viewer.websocket("/ws/camera") as ws:
            said = json.loads(ws.recv(timeout=TIMEOUT_S))
            assert said["type"] == "error" and "viewer" in said["error"]
        assert operator.post("/api/release").json()["estop"] is False
        assert operator.post("/api/tasks/little/rename", {"to": "big"}).json()["name"] == "big"
    finally:
        for client, bridge, session in reversed(opened):
            client.close()
            bridge.close()
            session.close()
        daemon.close()
        sim.close()


def test_the_estop_stops_the_robot_the_page_shows(server):
    """The daemon drives cobot; the page watches cobot2: the button latches both (cobot2 on
    its own key) and releases both."""
    client, bridge, daemon, sim = server
    other = SimProcess(world="empty", name="cobot2")
    session = open_session(connect=[daemon.endpoint, sim.endpoint, other.endpoint], listen=[])
    watching = Bridge(session, daemon.name, "cobot2").open()
    served = Served(create_app(watching))
    try:
        wait_until(lambda: watching.assistant_alive() and watching.robot_alive()
                   and watching.targets()["robots"] == ["cobot", "cobot2"],
                   what="daemon, cobot and cobot2")
        wait_until(lambda: watching.greeting()[-1]["type"] == "robot", what="cobot2's state")
        latched = served.post("/api/stop")
        assert latched.status == 200, latched.body
        assert "cobot2" in latched.json()["reply"]
        sim.wait_for(lambda: sim.state.estop, TIMEOUT_S)
        other.wait_for(lambda: other.state.estop, TIMEOUT_S)
        assert served.post("/api/release").status == 200
        sim.wait_for(lambda: not sim.state.estop, TIMEOUT_S)
        other.wait_for(lambda: not other.state.estop, TIMEOUT_S)
    finally:
        served.close()
        watching.close()
        session.close()
        other.close()
