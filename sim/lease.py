"""Commander leases as the robot sees them: which commanders are alive, and the move waiting for one.

A commander (executor.robot.ZenohRobot) holds the liveliness token `commander/<id>` of the robot
(`api.robot.commander_key`) for as long as its process lives, and names `<id>` in its `move` and
`cmd_vel` messages. The robot loop feeds this module the liveliness samples it drained and acts
on what comes back: a commander that went away, or a move whose commander is now known (or
whose wait is over). zenoh drops a dead peer's tokens as soon as its link closes (a few ms after
kill -9 on loopback) and not because the peer is slow, so the lease needs no heartbeat.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from api import robot as api
from api.robot import MoveRequest


@dataclass(frozen=True)
class Waiting:
    """A move that names a commander whose token has not reached the robot yet."""

    query: object
    request: MoveRequest
    deadline: float  # time.monotonic() after which it is refused


class Commanders:
    """The commander ids whose tokens are present now, for one robot name."""

    def __init__(self, robot_name: str):
        self.robot_name = robot_name
        self.key = f"{api.robot_key(robot_name, api.COMMANDER)}/*"
        self._alive: set[str] = set()
        self.waiting: Waiting | None = None

    def __contains__(self, commander: str | None) -> bool:
        return commander in self._alive

    def __len__(self) -> int:
        return len(self._alive)

    def update(self, key: str, present: bool) -> str | None:
        """Record one liveliness sample; returns the commander id that went away, if any."""
        commander = api.commander_from_key(self.robot_name, key)
        if commander is None:
            return None
        if present:
            self._alive.add(commander)
            return None
        if commander in self._alive:
            self._alive.discard(commander)
            return commander
        return None

    def wait_for(self, query: object, request: MoveRequest) -> Waiting | None:
        """Hold a move until its commander's token arrives; returns the move it replaces."""
        replaced = self.waiting
        self.waiting = Waiting(query, request, time.monotonic() + api.COMMANDER_WAIT_S)
        return replaced

    def admit(self) -> tuple[Waiting | None, Waiting | None]:
        """(the waiting move, if its commander is alive now; the waiting move, if its wait is over)."""
        waiting = self.waiting
        if waiting is None:
            return None, None
        if waiting.request.commander in self._alive:
            self.waiting = None
            return waiting, None
        if time.monotonic() > waiting.deadline:
            self.waiting = None
            return None, waiting
        return None, None

    def drop_waiting(self) -> Waiting | None:
        """Take the waiting move away (a newer command, the e-stop or shutdown ends it)."""
        waiting, self.waiting = self.waiting, None
        return waiting
