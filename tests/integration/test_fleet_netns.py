"""A fleet across hosts: a router, two robot hosts and an operator host (four network namespaces
the test makes, tests/netns.py), every process a client of the router.

    host "router":    teachbot router --listen tcp/ROUTER:7447
    host "robot1":    teachbot sim --world get_coffee --name cobot1 --mode client
                                   --connect tcp/ROUTER:7447
    host "robot2":    teachbot sim --world get_coffee --name cobot2 --mode client ...
    host "operator":  teachbot daemon --robot cobot1 --mode client ...
                      teachbot remote --events --mode client ...
                      teachbot remote "run get coffee" --mode client ...
                      teachbot remote "run get coffee on cobot 2" --mode client ...

The two robots run Figure 5's task at the same time from one assistant on the operator host:
the daemon, asked through `teachbot remote`, runs it on cobot1 (its default robot) and on cobot2
beside it; its events name the robot of each run. The robot hosts run a sim each, so each robot
has the world to itself (robots of separate processes do not see each other: a world shared by
several robots is one `teachbot sim --robots` process). Once cobot2 has reached landmark 1 and
turns, its host's link goes down: cobot2 stops on its own (its cmd_vel watchdog trips, or its
commander's lease runs out) and the daemon's run on it ends without completing, while cobot1
reaches the counter and says the coffee sentence. The link comes back up, and cobot2's `alive`
token reappears at the operator.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest
from daemon_fixtures import json_lines, teachbot
from netns import Host, Network, namespaces
from paper import COFFEE, GET_COFFEE, taught
from paths import REPO

from graph.store import TaskLibrary

ROUTER_PORT = 7447
START_TIMEOUT_S = 120.0  # a loaded machine is slow to start pybullet and zenoh
RUN_TIMEOUT_S = 300.0  # "get coffee" to its outcome
STOP_TIMEOUT_S = 60.0  # zenoh's transport lease (10 s) and a loaded machine
FOUND_TIMEOUT_S = 120.0  # the robot's session reconnects to the router on its own

# Run in the operator host: print the robots' alive tokens and their latest state, as JSON.
WATCH = """
import json, sys, time
from api.session import open_session
from api import robot as api
session = open_session(connect=[sys.argv[1]], mode="client")
names, deadline, found = sys.argv[3:], time.monotonic() + float(sys.argv[2]), []
while time.monotonic() < deadline:
    found = sorted(str(r.ok.key_expr).split("/")[2] for r in
                   session.liveliness().get("teachbot/robot/*/alive", timeout=2.0)
                   if r.ok is not None)
    if set(names) <= set(found):
        break
    time.sleep(0.5)
states = {}
for name in names:
    sub = session.declare_subscriber(api.robot_key(name, api.STATE))
    sample = sub.recv() if name in found else None
    states[name] = json.loads(sample.payload.to_bytes()) if sample is not None else None
print(json.dumps({"alive": found, "states": states}), flush=True)
session.close()
"""


def remote(operator: Host, router: str, *args: str) -> str:
    """`teachbot remote ARGS` in the operator host, to its end: its output."""
    result = operator.run(teachbot("remote", *args, "--timeout", "120", "--mode", "client",
                                   "--connect", router), 300, cwd=REPO)
    assert result.returncode == 0, result.stdout + result.stderr
    return result.stdout


def events_of(follower, kind: str, robot: str) -> list[dict]:
    """The events of `kind` about `robot`'s run that the follower has printed so far."""
    return [e for e in json_lines(follower.log())
            if e.get("kind") == kind and e.get("robot") == robot]


def wait_event(follower, kind: str, robot: str, timeout_s: float, where=lambda e: True) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        found = [e for e in events_of(follower, kind, robot) if where(e)]
        if found:
            return found[0]
        assert time.monotonic() < deadline, (kind, robot, follower.log()[-4000:])
        time.sleep(0.2)


def watch(operator: Host, router: str, *names: str, timeout_s: float) -> dict:
    """The robots' alive tokens seen at the operator (waiting up to timeout_s for `names`),
    and each found robot's latest state."""
    result = operator.run([sys.executable, "-c", WATCH, router, timeout_s, *names],
                          timeout_s + 60, cwd=REPO)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    root = tmp_path_factory.mktemp("fleet")
    tasks = root / "tasks"
    TaskLibrary(tasks).save("get coffee", taught(GET_COFFEE))
    with Network("router", "robot1", "robot2", "operator") as net:
        endpoint = f"tcp/{net['router'].address}:{ROUTER_PORT}"
        router = net["router"].start(teachbot("router", "--listen", endpoint), "router",
                                     cwd=REPO)
        router.wait_log("router ready", START_TIMEOUT_S)
        sims = {name: net[host].start(teachbot("sim", "--world", "get_coffee", "--name", name,
                                               "--mode", "client", "--connect", endpoint),
                                     name, cwd=REPO)
                for name, host in (("cobot1", "robot1"), ("cobot2", "robot2"))}
        for sim in sims.values():
            sim.wait_log("ready in world", START_TIMEOUT_S)
        daemon = net["operator"].start(teachbot(
            "daemon", "--robot", "cobot1", "--tasks", tasks, "--state", root / "state",
            "--no-speaker", "--say-to", root / "say", "--mode", "client", "--connect", endpoint),
            "daemon", cwd=REPO)
        daemon.wait_log("ready:", START_TIMEOUT_S)
        yield net, endpoint, router, sims, daemon, root, tasks
    assert not [n for n in namespaces() if n in net.namespaces]


def test_two_robots_run_figure_5_and_a_cut_off_robot_stops_and_is_found_again(fleet):
    net, endpoint, router, sims, daemon, _, _ = fleet
    operator = net["operator"]
    seen = watch(operator, endpoint, "cobot1", "cobot2", timeout_s=FOUND_TIMEOUT_S)
    assert seen["alive"] == ["cobot1", "cobot2"], seen

    follower = operator.start(teachbot("remote", "--events", "--mode", "client", "--connect",
                                       endpoint), "events", cwd=REPO)
    follower.wait_log('"following"', START_TIMEOUT_S)
    assert "Running get coffee." in remote(operator, endpoint, "run get coffee")
    deadline = time.monotonic() + FOUND_TIMEOUT_S
    while True:  # the daemon learns cobot2's name from its alive token
        second = remote(operator, endpoint, "run get coffee on cobot 2")
        if "Running get coffee on cobot2." in second or time.monotonic() > deadline:
            break
        time.sleep(1.0)
    assert "Running get coffee on cobot2." in second, (second, daemon.log())
    # cobot2 turns at landmark 1: the step event of its first vertex, the DoUntil
    wait_event(follower, "step", "cobot2", RUN_TIMEOUT_S,
               lambda e: e["record"]["vertex"] == 0 and e["record"]["type"] == "DoUntil")
    subprocess.run(["ip", "-n", net["robot2"].name, "link", "set", "eth0", "down"], check=True,
                   timeout=30)
    # on its own, with no one to tell it: a lost lease or a silent cmd_vel stops it
    deadline = time.monotonic() + STOP_TIMEOUT_S
    stopped = ("went away", "commander_lost", "cmd_vel watchdog")
    while not any(text in sims["cobot2"].log() for text in stopped):
        assert time.monotonic() < deadline, sims["cobot2"].log()
        time.sleep(0.2)

    outcome = wait_event(follower, "outcome", "cobot1", RUN_TIMEOUT_S)
    trail = follower.log() + daemon.log() + sims["cobot1"].log()
    assert outcome["outcome"] == "completed" and outcome["said"] == [COFFEE], (outcome, trail)
    lost = wait_event(follower, "outcome", "cobot2", RUN_TIMEOUT_S)  # its run ends on its own
    assert lost["outcome"] != "completed" and COFFEE not in lost["said"], lost

    subprocess.run(["ip", "-n", net["robot2"].name, "link", "set", "eth0", "up"], check=True,
                   timeout=30)
    seen = watch(operator, endpoint, "cobot1", "cobot2", timeout_s=FOUND_TIMEOUT_S)
    assert seen["alive"] == ["cobot1", "cobot2"], (seen, sims["cobot2"].log())
    cobot2 = seen["states"]["cobot2"]
    assert cobot2["vel"] == {"vx": 0.0, "vy": 0.0, "wz": 0.0} and not cobot2["moving"], cobot2
    # it stopped where it was cut off, short of the counter (places.counter, x=2.15 y=-5)
    assert cobot2["pose"]["y"] > -4.0, cobot2
    follower.process.terminate()
    follower.process.wait(30)
    assert router.process.poll() is None
    assert all(sim.process.poll() is None for sim in sims.values())
    assert daemon.process.poll() is None
