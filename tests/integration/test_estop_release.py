"""The e-stop's two keys, on the robot and on the daemon: `stop` only latches and `release` only
releases, so a flood of `{"estop": false}` sent to `stop` never releases a latch; and the daemon
names who spoke, whatever an `instruct` payload says."""

from __future__ import annotations

import subprocess
import threading
import time

import pytest
import zenoh
from daemon_fixtures import ScriptedRobot, teachbot
from paths import REPO

from api import robot as api
from api.assistant import AssistantError, Leaf, assistant_key
from api.events import ErrorEvent, HeardEvent
from api.session import free_endpoint, open_session
from assistant.client import AssistantClient
from assistant.conversation import Assistant
from assistant.server import AssistantServer
from graph.store import TaskLibrary

FLOOD_RATE_HZ = 1000.0
FLOOD_COUNT = 2000  # two seconds of it
RELEASE_ON_STOP = b'{"estop": false}'


def _flood(put, count: int = FLOOD_COUNT, rate_hz: float = FLOOD_RATE_HZ) -> int:
    """Call `put()` `count` times at about `rate_hz` (slower when the machine is busy)."""
    start = time.monotonic()
    for sent in range(1, count + 1):
        put()
        ahead = start + sent / rate_hz - time.monotonic()
        if ahead > 0:
            time.sleep(ahead)
    return count


# -- the robot ----------------------------------------------------------------------------------

@pytest.fixture
def hostile(sim):
    """Another client's session on the sim's link (not the fixture's own)."""
    session = open_session(connect=[sim.endpoint], listen=[])
    yield session
    session.close()


def _drained(sim, hostile, marker: str) -> None:
    """Wait until the robot has read everything `hostile` sent before now: a refused cmd_vel
    with `marker` comes after them on the same link, and is drained after `stop` in its step."""
    hostile.put(sim.key(api.CMD_VEL), f'{{"vx": "{marker}"}}'.encode(),
                congestion_control=zenoh.CongestionControl.BLOCK)
    sim.wait_for(lambda: marker in sim.log(), timeout_s=60)
    sim.wait_sim_time(0.1)


def test_a_flood_of_releases_on_the_stop_key_never_releases_the_latch(sim, hostile):
    sim.estop(True)
    sim.wait_for(lambda: sim.state.estop)
    t0 = sim.state.t
    publisher = hostile.declare_publisher(sim.key(api.STOP),
                                          congestion_control=zenoh.CongestionControl.BLOCK)
    sent = _flood(lambda: publisher.put(RELEASE_ON_STOP))
    _drained(sim, hostile, "after-the-flood")
    states = sim.states_since(t0)
    assert states and all(s.estop for s in states), "a release on the stop key released the latch"
    assert sim.state.estop
    log = sim.log()
    assert "publish {} on the robot's release key to release it" in log
    assert "e-stop released" not in log
    refusals = log.count("rejected stop message")
    assert 1 <= refusals < sent / 20, f"{refusals} lines for {sent} refused releases: not limited"
    sim.estop(False)  # on the release key
    sim.wait_for(lambda: not sim.state.estop)
    assert "e-stop released" in sim.log()


def test_stop_latches_with_an_empty_object_and_release_refuses_a_latch(sim, hostile):
    sim.put(api.STOP, b"{}")
    sim.wait_for(lambda: sim.state.estop)
    sim.put(api.RELEASE, b'{"estop": true}')  # refused: the release key only releases
    _drained(sim, hostile, "after-a-latch-on-release")
    assert sim.state.estop
    assert "'estop' must be false (or absent)" in sim.log()
    sim.put(api.RELEASE, b"{}")
    sim.wait_for(lambda: not sim.state.estop)
    sim.put(api.STOP, b'{"estop": true}')
    sim.wait_for(lambda: sim.state.estop)
    sim.put(api.RELEASE, b'{"estop": false}')
    sim.wait_for(lambda: not sim.state.estop)
    sim.wait_sim_time(0.3)
    assert not sim.state.estop and sim.state.vel == api.Twist()  # a release restarts nothing


# -- the daemon ---------------------------------------------------------------------------------

def _serve(tmp_path, server_session, client_session):
    """An Assistant over a scripted robot behind the real AssistantServer on `server_session`,
    its events, and a client on `client_session`; closes them all after."""
    robot = ScriptedRobot()
    events: list = []
    a = Assistant(TaskLibrary(tmp_path / "tasks"), robot=robot, listeners=[events.append]).open()
    server = AssistantServer(server_session, a).open()
    client = AssistantClient(client_session, timeout_s=30)
    client.wait_alive()
    try:
        yield robot, events, client, client_session
    finally:
        server.close()
        a.close()
        robot.release()
        client_session.close()
        server_session.close()


@pytest.fixture
def served(tmp_path):
    """`_serve` on a free loopback port, without security."""
    endpoint = free_endpoint()
    server_session = open_session(connect=[], listen=[endpoint])
    yield from _serve(tmp_path, server_session, open_session(connect=[endpoint], listen=[]))


@pytest.fixture
def served_securely(tmp_path):
    """`_serve` over mutual TLS (`teachbot secure init`): the server has the assistant's
    credentials, the client the operator's."""
    secure = tmp_path / "secure"
    made = subprocess.run(teachbot("secure", "init", secure), cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    assert made.returncode == 0, made.stdout + made.stderr
    endpoint = free_endpoint().replace("tcp/", "tls/", 1)
    server_session = open_session(connect=[], listen=[endpoint], secure=secure, role="assistant")
    client_session = open_session(connect=[endpoint], listen=[], secure=secure, role="operator")
    yield from _serve(tmp_path, server_session, client_session)


def test_a_flood_of_releases_on_the_daemons_stop_never_releases_the_latch(served):
    robot, events, client, session = served
    assert client.estop(True) == {"estop": True, "reply": "The e-stop is latched."}
    refused: list = []
    answered = threading.Semaphore(0)

    def on_reply(reply):
        if reply.err is not None:
            refused.append(reply.err.payload.to_bytes())
        answered.release()

    key = assistant_key("teachbot", Leaf.STOP)
    sent = _flood(lambda: session.get(key, on_reply, payload=RELEASE_ON_STOP, timeout=30))
    for _ in range(sent):
        assert answered.acquire(timeout=60), "a refused release was never answered"
    assert len(refused) == sent
    assert all(b"the release leaf releases the e-stop" in r for r in refused)
    assert robot.latched and "estop False" not in robot.calls
    # every refusal is reported, several to an event: the last report comes within a second
    errors = lambda: [e for e in events if isinstance(e, ErrorEvent)]  # noqa: E731
    deadline = time.monotonic() + 60
    while sum(e.count or 1 for e in errors()) < sent and time.monotonic() < deadline:
        time.sleep(0.05)
    assert sum(e.count or 1 for e in errors()) == sent
    assert all(e.key == key and "the release leaf releases the e-stop" in e.error for e in errors())
    assert len(errors()) < sent  # the flood is counted, not printed line by line
    # a stop is still never refused, and the release leaf releases
    assert client.query(key)["estop"] is True  # no payload: a latch
    assert client.release() == {"estop": False, "reply": "The e-stop is released."}
    assert not robot.latched
    with pytest.raises(AssistantError, match="'estop' must be false"):
        client.query(assistant_key("teachbot", Leaf.RELEASE), b'{"estop": true}')
    assert not robot.latched


def test_the_daemon_names_who_spoke_whatever_the_payload_says(served):
    _, events, client, _ = served
    client.query(assistant_key("teachbot", Leaf.INSTRUCT),
                 b'{"text": "forward 1 meter", "source": "push-to-talk"}')
    client.instruct("turn left")
    heard = [e for e in events if isinstance(e, HeardEvent)]
    assert [(e.text, e.source) for e in heard] == [("forward 1 meter", "remote"),
                                                   ("turn left", "remote")]
    with pytest.raises(AssistantError, match="duplicate key 'source'"):
        client.query(assistant_key("teachbot", Leaf.INSTRUCT),
                     b'{"text": "turn right", "source": "a", "source": "b"}')


def test_with_security_the_daemon_names_the_querier_by_its_certificate(served_securely):
    _, events, client, _ = served_securely
    client.query(assistant_key("teachbot", Leaf.INSTRUCT),
                 b'{"text": "forward 1 meter", "source": "push-to-talk"}')
    client.instruct("stop")  # the stop lane names it too
    heard = [e for e in events if isinstance(e, HeardEvent)]
    assert [(e.text, e.source) for e in heard] == [("forward 1 meter", "operator"),
                                                   ("stop", "operator")]
