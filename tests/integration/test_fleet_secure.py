"""A secure fleet through a router, on loopback: `teachbot router --secure DIR` with the set-up's
router identity, one `teachbot sim --secure DIR --robots cobot1,cobot2 --mode client` process
serving two robots, each with its own identity, and the test as the operator (a client of the
router).

Through the router the operator drives either robot; the router's ACL checks every message
against its sender's certificate on the sender's own link, so a hostile client holding
cobot1's credentials (a raw zenoh session, none of teachbot's checks) gets nothing onto
cobot2's keys while its puts on cobot1's own keys go through; and a client with no credentials
is refused by the router at once.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import pytest
from daemon_fixtures import teachbot
from paths import REPO

from api import robot as api
from api.errors import RobotError
from api.security import Role, role_config_file
from api.session import free_endpoint, open_session
from cli.secure import init

START_TIMEOUT_S = 120.0
WAIT_S = 30.0  # for a route through the router, on a loaded machine
MOVE_TIMEOUT_S = 300.0


def tls_endpoint() -> str:
    return free_endpoint().replace("tcp/", "tls/", 1)


def wait_log(process: subprocess.Popen, log, text: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while text not in log.read_text(errors="replace"):
        assert process.poll() is None, log.read_text(errors="replace")
        assert time.monotonic() < deadline, log.read_text(errors="replace")
        time.sleep(0.1)


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    root = tmp_path_factory.mktemp("fleet-secure")
    secure = init(root / "set-up", robots=["cobot1", "cobot2"])
    endpoint = tls_endpoint()
    processes = []
    try:
        for label, args, ready in (
                ("router", ("router", "--secure", secure, "--listen", endpoint), "router ready"),
                ("sim", ("sim", "--secure", secure, "--robots", "cobot1,cobot2", "--mode",
                         "client", "--connect", endpoint), "robot 'cobot2' ready")):
            log = root / f"{label}.log"
            with open(log, "wb") as out:
                process = subprocess.Popen(teachbot(*args), cwd=REPO, stdout=out,
                                           stderr=subprocess.STDOUT)
            processes.append(process)
            wait_log(process, log, ready, START_TIMEOUT_S)
        operator = open_session(connect=[endpoint], mode="client", secure=secure,
                                role=Role.OPERATOR)
        yield secure, endpoint, operator
        operator.close()
    finally:
        for process in processes:
            process.terminate()
        for process in processes:
            try:
                process.wait(20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


def alive(session) -> list[str]:
    deadline = time.monotonic() + WAIT_S
    found = []
    while time.monotonic() < deadline and len(found) < 2:
        found = sorted(str(r.ok.key_expr) for r in
                       session.liveliness().get("teachbot/robot/*/alive", timeout=2.0)
                       if r.ok is not None)
    return found


def test_the_operator_drives_each_robot_through_the_secure_router(fleet):
    secure, endpoint, operator = fleet
    assert alive(operator) == ["teachbot/robot/cobot1/alive", "teachbot/robot/cobot2/alive"]
    token = operator.liveliness().declare_token(api.commander_key("cobot2", "test"))
    try:
        time.sleep(0.5)
        request = api.encode(api.MoveRequest(dx=0.3, commander="test"))
        replies = [json.loads(r.ok.payload.to_bytes()) for r in
                   operator.get(api.robot_key("cobot2", api.MOVE), payload=request,
                                timeout=MOVE_TIMEOUT_S) if r.ok is not None]
        assert [r["status"] for r in replies] == ["done"], replies
    finally:
        token.undeclare()


def test_a_robot_cannot_publish_as_another_through_the_router(fleet):
    import zenoh

    secure, endpoint, operator = fleet
    got: dict[str, list[str]] = {"cobot1": [], "cobot2": []}
    lock = threading.Lock()

    def listener(name):
        def on_sample(sample):
            text = sample.payload.to_string()
            if text.startswith("forged"):
                with lock:
                    got[name].append(text)
        return on_sample

    subs = [operator.declare_subscriber(api.robot_key(name, api.LANDMARKS), listener(name))
            for name in got]
    config = json.loads(role_config_file(secure, Role.ROBOT, "cobot1").read_text())
    config.pop("access_control")  # a hostile client: cobot1's credentials, no checks of its own
    config.update(mode="client", connect={"endpoints": [endpoint]}, listen={"endpoints": []})
    raw = zenoh.open(zenoh.Config.from_json5(json.dumps(config)))
    try:
        deadline = time.monotonic() + WAIT_S
        while True:  # cobot1's own key arrives: the route exists, so a refusal below is real
            raw.put(api.robot_key("cobot1", api.LANDMARKS), "forged by cobot1")
            raw.put(api.robot_key("cobot2", api.LANDMARKS), "forged as cobot2")
            time.sleep(0.05)
            with lock:
                if got["cobot1"]:
                    break
            assert time.monotonic() < deadline, "cobot1's own put never arrived"
        time.sleep(1.0)
        with lock:
            assert got["cobot2"] == [], got["cobot2"]
    finally:
        raw.close()
        for sub in subs:
            sub.undeclare()


def test_a_client_without_credentials_is_refused_by_the_router(fleet):
    secure, endpoint, operator = fleet
    with pytest.raises(RobotError, match="cannot open the zenoh session"):
        open_session(connect=[endpoint.replace("tls/", "tcp/", 1)], mode="client",
                     fail_fast=True)
    result = subprocess.run([sys.executable, "-m", "cli", "remote", "--mode", "client",
                             "--connect", endpoint, "--timeout", "10", "--tasks"], cwd=REPO,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "cannot open the zenoh session" in result.stderr, \
        result.stdout + result.stderr
