"""The assistant's connections to its robots: each opened for a run, released when idle, and the
brake and e-stop a user's stop and the `stop` and `release` leaves use; the names of the robots
that are up (their `alive` tokens), which the parser matches "run get coffee on cobot 2" with;
and where a robot is, for a dry run."""

from __future__ import annotations

import threading
import time

from api.errors import AssistantError, RobotLostError, TeachbotError
from assistant.estop import set_estop
from assistant.log import warn

ESTOP_CONFIRM_S = 5.0  # wall s the daemon waits for the robot to show an e-stop change
# wall s a run waits for the robot's liveliness token: a sim started with the daemon, or a
# session that has just connected, shows it within a few seconds
ROBOT_FIND_S = 5.0
FIND_QUERY_S = 0.5  # wall s one liveliness query of the search waits for its answers


class RobotLink:
    """A ZenohRobot named `name` on `session`, opened by `open()` for each run; or `robot`, a
    ready `executor.robot.Robot` used as it is (unit tests). An idle assistant does not follow
    the robot's 90 messages a second: `release()` closes the connection, and the next run
    opens it again (a few ms: the robot is already there)."""

    def __init__(self, session, name: str, robot=None):
        self.session = session
        self.name = name
        self.robot = robot  # the robot open now (None: none)
        self._own = robot is None

    def open(self):
        """The robot, ready; AssistantError after ROBOT_FIND_S when no robot answers."""
        from executor.robot import ZenohRobot

        if not self._own:
            return self.robot
        if self.robot is not None:
            try:
                self.robot.latest()
                return self.robot
            except TeachbotError:
                self.robot.close()
                self.robot = None
        if self.session is None:
            raise AssistantError("this assistant has no robot connection")
        from api import robot as api

        key = api.robot_key(self.name, api.ALIVE)
        if not robot_answers(self.session, self.name, ROBOT_FIND_S):
            # fail after a few seconds rather than hold the conversation for ZenohRobot's
            # ready timeout
            raise AssistantError(f"no robot named {self.name!r} answers on {key} (is "
                                 "`teachbot sim` running, and are --connect/--listen right?)")
        self.robot = ZenohRobot(self.session, self.name).open()
        return self.robot

    def release(self) -> None:
        if self._own and self.robot is not None:
            robot, self.robot = self.robot, None
            try:
                robot.__exit__(None, None, None)
            except Exception as error:  # noqa: BLE001 - the session may be closing
                warn(f"closing the robot connection failed: {error!r}")

    def close(self) -> None:
        if self.robot is not None and self._own:
            self.robot.__exit__(None, None, None)
            self.robot = None

    def estop(self, latched: bool) -> None:
        """Latch the e-stop (on the robot's `stop` key) or release it (on its `release` key)
        and wait until the robot shows it; AssistantError when there is no robot or it does not
        confirm within ESTOP_CONFIRM_S."""
        if self.session is not None:
            confirmed = set_estop(self.session, self.name, latched, ESTOP_CONFIRM_S)
        elif callable(getattr(self.robot, "estop", None)):
            self.robot.estop(latched)
            confirmed = self.robot.latest().state.estop == latched
        else:
            raise AssistantError("this assistant has no robot connection")
        if not confirmed:
            raise AssistantError(f"robot {self.name!r} did not confirm the e-stop change "
                                 f"within {ESTOP_CONFIRM_S:g} s (is `teachbot sim` running?)")


class RobotNames:
    """The names of the robots whose `alive` token is up, followed by a liveliness subscriber
    (with history) from `open()` to `close()`; `names()` always holds the default robot."""

    def __init__(self, session, default: str):
        self.session = session
        self.default = default
        self._up: set[str] = set()
        self._handle = None
        self._lock = threading.Lock()

    def open(self) -> "RobotNames":
        if self.session is not None and self._handle is None:
            from api import robot as api

            key = f"{api.PREFIX}/*/{api.ALIVE}"
            self._handle = self.session.liveliness().declare_subscriber(key, self._on_alive,
                                                                        history=True)
        return self

    def _on_alive(self, sample) -> None:
        import zenoh

        parts = str(sample.key_expr).split("/")
        if len(parts) < 2:
            return
        name = parts[-2]
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._up.add(name)
            else:
                self._up.discard(name)

    def names(self) -> tuple[str, ...]:
        with self._lock:
            return tuple(sorted(self._up | {self.default}))

    def close(self) -> None:
        if self._handle is not None:
            try:
                self._handle.undeclare()
            except Exception:  # noqa: BLE001 - the session may be closing
                pass
            self._handle = None


def robot_answers(session, name: str, within_s: float = ROBOT_FIND_S) -> bool:
    """True once a liveliness query finds robot `name`'s `alive` token, asked again until
    `within_s` wall seconds have passed."""
    from api import robot as api

    key = api.robot_key(name, api.ALIVE)
    deadline = time.monotonic() + within_s
    while True:
        replies = session.liveliness().get(key, timeout=FIND_QUERY_S)
        if any(r.ok is not None for r in replies):
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.1)


def brake(robot) -> None:
    """Bring the robot to rest now without touching its e-stop: the robot's own brake when it
    has one (which also renews its lease), then zero velocity (which also cancels a move)."""
    if robot is None:
        return
    try:
        stop_hard = getattr(robot, "brake", None)
        if callable(stop_hard):
            stop_hard()  # first, so the move is answered "cancelled by a brake command"
        robot.halt()
    except Exception:  # noqa: BLE001 - the robot is gone or its connection is closing: a stop
        pass  # is never refused for it (a closed connection moves nothing)


def estopped_or_gone(robot) -> bool:
    """True when `robot` (None: not reached yet) has its e-stop latched or is gone."""
    if robot is None:
        return False
    try:
        return robot.latest().state.estop
    except TeachbotError:
        return True


def lost(robot) -> bool:
    """True when the robot has gone away (its token vanished, its state stopped)."""
    if robot is None:
        return False
    try:
        robot.latest()
    except RobotLostError:
        return True
    except TeachbotError:
        return False
    return False


def whereabouts(session, name: str, timeout_s: float = 2.0):
    """Where robot `name` is, for a dry run: (its odometry pose, the name of the world its sim
    says it is in), each None when it does not say within `timeout_s` wall seconds. The world's
    name comes from a sim's ground truth, which a real robot does not publish; a dry run then
    needs its world named."""
    from api import robot as api

    if session is None:
        return None, None
    found: dict = {}
    ready = threading.Event()

    def keep(leaf: str, read):
        def listener(sample) -> None:
            if leaf in found:
                return
            try:
                found[leaf] = read(api.decode_json(sample.payload.to_bytes(), leaf))
            except TeachbotError:
                return
            if len(found) == 2:
                ready.set()
        return listener

    handles = [session.declare_subscriber(api.robot_key(name, api.STATE),
                                          keep(api.STATE, api.RobotState.from_dict)),
               session.declare_subscriber(api.robot_key(name, api.TRUTH),
                                          keep(api.TRUTH, api.Truth.from_dict))]
    try:
        ready.wait(timeout_s)
    finally:
        for handle in handles:
            try:
                handle.undeclare()
            except Exception:  # noqa: BLE001 - the session may be closing
                pass
    state, truth = found.get(api.STATE), found.get(api.TRUTH)
    return (state.pose if state is not None else None,
            truth.world if truth is not None and truth.world else None)
