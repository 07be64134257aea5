"""Two robots in one world, one process (`teachbot sim --robots cobot1,cobot2`): each has its own
API under its own name, its own e-stop and its own start, and each is an obstacle to the
other."""

from __future__ import annotations

import json
import threading

import pytest
from sim_fixtures import SimProcess

from api import robot as api

# Two robots render in one process: on a loaded machine sim time runs far behind wall time, so
# a short move may take minutes of wall time (this catches a hung robot, nothing else).
MOVE_TIMEOUT_S = 300.0


class Other:
    """The second robot of the process, seen through the first one's test session."""

    def __init__(self, sim: SimProcess, name: str):
        self.sim, self.name = sim, name
        self.states: list[dict] = []
        self._lock = threading.Lock()
        self._sub = sim.session.declare_subscriber(api.robot_key(name, api.STATE), self._on_state)
        self._token = sim.session.liveliness().declare_token(api.commander_key(name, sim.commander))

    def _on_state(self, sample) -> None:
        with self._lock:
            self.states.append(json.loads(sample.payload.to_bytes()))

    @property
    def state(self) -> dict | None:
        with self._lock:
            return self.states[-1] if self.states else None

    def ask(self, leaf: str, payload: bytes, timeout_s: float = MOVE_TIMEOUT_S) -> dict:
        for reply in self.sim.session.get(api.robot_key(self.name, leaf), payload=payload,
                                          timeout=timeout_s):
            return json.loads(reply.ok.payload.to_bytes())
        raise TimeoutError(f"no {leaf} reply from {self.name}:\n{self.sim.log()}")

    def move(self, **motion) -> dict:
        request = api.MoveRequest(**motion, commander=self.sim.commander)
        return self.ask(api.MOVE, api.encode(request))

    def close(self) -> None:
        self._sub.undeclare()
        self._token.undeclare()


@pytest.fixture
def fleet():
    sim = SimProcess("get_coffee", name="cobot1", args=["--robots", "cobot1,cobot2"])
    other = Other(sim, "cobot2")
    try:
        sim.wait_for(lambda: other.state is not None, timeout_s=30)
        yield sim, other
    finally:
        other.close()
        sim.close()


def test_each_robot_serves_its_own_api_from_its_own_start(fleet):
    sim, cobot2 = fleet
    alive = sorted(str(r.ok.key_expr) for r in
                   sim.session.liveliness().get("teachbot/robot/*/alive", timeout=5.0)
                   if r.ok is not None)
    assert alive == ["teachbot/robot/cobot1/alive", "teachbot/robot/cobot2/alive"]
    assert (sim.state.pose.x, sim.state.pose.y) == (-1.0, 0.0)  # the world's start
    assert cobot2.state["pose"] == {"x": -1.0, "y": 1.0, "theta": 0.0}  # 1 m to its left
    # landmark 1 (global to the world) is in both cameras' view
    sim.wait_for(lambda: any(m.id == 1 for m in sim.landmarks.landmarks), timeout_s=60)


def test_one_robot_is_an_obstacle_to_the_other(fleet):
    sim, cobot2 = fleet
    reply = sim.move(dy=1.0, timeout_s=MOVE_TIMEOUT_S)  # into cobot2, 1 m to the left
    assert reply.status is api.MoveStatus.BLOCKED, reply
    assert reply.pose.y < 1.0 - 2 * api.ROBOT_RADIUS_M + 0.01


def test_one_robots_e_stop_leaves_the_other_moving(fleet):
    sim, cobot2 = fleet
    leaf, message = api.estop_message(True)
    sim.session.put(api.robot_key("cobot2", leaf), api.encode(message))
    sim.wait_for(lambda: cobot2.state["estop"], timeout_s=60)
    reply = sim.move(dx=0.5, timeout_s=MOVE_TIMEOUT_S)
    assert reply.status is api.MoveStatus.DONE, reply
    assert not sim.state.estop
    refused = cobot2.move(dx=0.5)
    assert refused["status"] == "estopped", refused
    reset = cobot2.ask(api.RESET, b"{}")
    assert reset["ok"] and reset["state"]["pose"] == {"x": -1.0, "y": 1.0, "theta": 0.0}, reset
