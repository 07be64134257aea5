"""The web page's zenoh side: a client of a running daemon and robot through their public APIs
(docs/assistant-api.md, docs/robot-api.md), the same keys `teachbot remote` uses.

`Bridge` keeps:
- the names of the assistants and robots whose `alive` liveliness tokens are there (the page's
  choices), and a `status` message on every change: a daemon that goes away and comes back is
  noticed here, and the page's WebSocket stays up meanwhile;
- the chosen assistant's `events`, each fanned out to the page (`events` hub) as it comes, and
  the graph picture (ui/pictures.py) redrawn after each graph, run or step event;
- the chosen robot's `state` and `landmarks`, sent on at most ROBOT_RATE_HZ;
- the chosen robot's camera (ui/camera.py), to the `frames` hub.
Its calls (`instruct`, `audio`, `estop`, `tasks`, ...) go to the daemon through
assistant/client.py and raise UiError, which carries the HTTP status the page gets.
"""

from __future__ import annotations

import threading
import time

from api import robot as api
from api.assistant import (AUDIO_ENCODING, DEFAULT_ASSISTANT, JSON_ENCODING, Instruct, Leaf,
                           assistant_key, encode)
from api.errors import AssistantError, RobotError, TeachbotError
from api.events import EventKind
from assistant.client import AssistantClient
from ui.camera import RATE_HZ, CameraFeed
from ui.hub import Hub
from ui.pictures import GraphView, svg_of

ASSISTANTS_ALIVE = "teachbot/assistant/*/alive"
ROBOTS_ALIVE = f"{api.PREFIX}/*/alive"
ROBOT_RATE_HZ = 10.0  # robot messages to the page per second, at most
ESTOP_TIMEOUT_S = 5.0
ESTOP_CHECK_S = 1.0  # how long the chosen robot may take to show a change the daemon made


class UiError(TeachbotError):
    """A request the server cannot do, with the HTTP status the page gets."""

    def __init__(self, message: str, status: int = 400):
        super().__init__(message)
        self.status = status


def status_of(message: str) -> int:
    """The HTTP status for a daemon's refusal: 404 for an unknown task, 409 for a name that is
    taken, 503 when busy, 504 when no answer came, else 400 (the input was refused)."""
    if message.startswith("no task named"):
        return 404
    if "already exists" in message:
        return 409
    if message.startswith("busy:"):
        return 503
    if message.startswith("no answer on"):
        return 504
    return 400


class Bridge:
    """The zenoh side of `teachbot ui` (see the module docstring). `open()` declares it all,
    `close()` undeclares it; the session is the caller's."""

    def __init__(self, session, assistant: str = DEFAULT_ASSISTANT,
                 robot: str = api.DEFAULT_ROBOT, timeout_s: float = 60.0,
                 camera_rate_hz: float = RATE_HZ):
        assistant_key(assistant, Leaf.ALIVE), api.robot_key(robot, api.ALIVE)  # valid names
        self.session = session
        self.timeout_s = timeout_s
        self.events = Hub()  # JSON messages for /ws
        self.frames = Hub(depth=2)  # JPEG frames for /ws/camera: only the newest matter
        self.view = GraphView()
        self.camera = CameraFeed(session, self.frames, lambda: self._robot, self.robot_alive,
                                 camera_rate_hz)
        self._assistant, self._robot = assistant, robot
        self._alive: dict[str, set[str]] = {"assistant": set(), "robot": set()}
        self._lock = threading.RLock()
        self._choosing = threading.Lock()
        self._handles: list = []
        self._followers: list = []  # the chosen targets' subscribers
        self._state: dict | None = None
        self._landmarks: list = []
        self._robot_sent_s = 0.0
        self._redraw = threading.Event()
        self._refresh = threading.Event()  # ask the daemon for its graph before redrawing
        self._closed = threading.Event()
        self._painter: threading.Thread | None = None

    # -- lifecycle ----------------------------------------------------------------------------
    def open(self) -> "Bridge":
        liveliness = self.session.liveliness()
        self._handles = [
            liveliness.declare_subscriber(ASSISTANTS_ALIVE, self._on_alive, history=True),
            liveliness.declare_subscriber(ROBOTS_ALIVE, self._on_alive, history=True)]
        self._followers = self._follow(self._assistant, self._robot)
        self._painter = threading.Thread(target=self._paint, name="teachbot-ui-graph",
                                         daemon=True)
        self._painter.start()
        self.camera.open()
        self._refresh.set()
        self._redraw.set()
        return self

    def close(self) -> None:
        self._closed.set()
        self._redraw.set()
        self.camera.close()
        with self._lock:
            handles, self._followers, self._handles = self._followers + self._handles, [], []
        for handle in handles:
            _undeclare(handle)
        if self._painter is not None:
            self._painter.join(timeout=5.0)

    def __enter__(self) -> "Bridge":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- targets ------------------------------------------------------------------------------
    def assistant_alive(self, name: str | None = None) -> bool:
        with self._lock:
            return (name or self._assistant) in self._alive["assistant"]

    def robot_alive(self, name: str | None = None) -> bool:
        with self._lock:
            return (name or self._robot) in self._alive["robot"]

    def targets(self) -> dict:
        with self._lock:
            return {"assistants": sorted(self._alive["assistant"]),
                    "robots": sorted(self._alive["robot"]),
                    "assistant": self._assistant, "robot": self._robot}

    def status(self) -> dict:
        with self._lock:
            return {"type": "status",
                    "assistant": "up" if self._assistant in self._alive["assistant"] else "down",
                    "robot": "up" if self._robot in self._alive["robot"] else "down",
                    "assistants": sorted(self._alive["assistant"]),
                    "robots": sorted(self._alive["robot"])}

    def select(self, assistant: str | None = None, robot: str | None = None) -> dict:
        """Talk to another assistant and/or robot (by name); the targets as `targets()`."""
        try:
            if assistant is not None:
                assistant_key(assistant, Leaf.ALIVE)
            if robot is not None:
                api.robot_key(robot, api.ALIVE)
        except TeachbotError as error:
            raise UiError(str(error)) from None
        with self._choosing:  # one choice at a time
            with self._lock:
                changed = (assistant is not None and assistant != self._assistant,
                           robot is not None and robot != self._robot)
                if not any(changed):
                    return self.targets()
                self._assistant = assistant or self._assistant
                self._robot = robot or self._robot
                old, self._followers = self._followers, []
                if changed[1]:
                    self._state, self._landmarks = None, []
            # outside the lock: undeclaring waits for a callback that may be waiting for it
            for handle in old:
                _undeclare(handle)
            followers = self._follow(self._assistant, self._robot)
            with self._lock:
                self._followers = followers
        if changed[0]:
            self.view.clear()
            self._refresh.set()
            self._redraw.set()
        self.events.publish(self.status())
        return self.targets()

    def greeting(self) -> list[dict]:
        """What a new /ws client gets first: the status, the graph and the robot, as known."""
        messages = [self.status()]
        picture = self.view.picture()
        if picture is not None and self.assistant_alive():
            messages.append({"type": "graph", **picture})
        robot = self._robot_message()
        if robot is not None:
            messages.append(robot)
        return messages

    # -- the daemon's API ---------------------------------------------------------------------
    def _client(self) -> AssistantClient:
        with self._lock:
            name = self._assistant
            alive = name in self._alive["assistant"]
        if not alive:
            raise UiError(f"no teachbot daemon named {name!r} is running (its alive token is "
                          "absent): start `teachbot daemon`, or choose another assistant", 503)
        return AssistantClient(self.session, name, self.timeout_s)

    def _ask(self, call):
        from api.security import AccessDenied

        client = self._client()
        try:
            return call(client)
        except AssistantError as error:
            raise UiError(str(error), status_of(str(error))) from None
        except AccessDenied as error:  # this server's --role may not do it
            raise UiError(str(error), 403) from None

    def instruct(self, text: str) -> dict:
        """The daemon's Reply JSON to one typed utterance, unchanged."""
        return self._ask(lambda c: c.query(assistant_key(c.name, Leaf.INSTRUCT),
                                           encode(Instruct(text)), JSON_ENCODING))

    def audio(self, data: bytes) -> dict:
        """The daemon's Reply JSON to one recording (any rate soundfile reads), unchanged."""
        return self._ask(lambda c: c.query(assistant_key(c.name, Leaf.AUDIO), data,
                                           AUDIO_ENCODING))

    def estop(self, latched: bool) -> dict:
        """Latch (or release) the e-stop through the daemon's `stop` (`release`) leaf, then make
        sure the robot the page shows is as asked: the daemon drives its own robot, which
        need not be the one chosen here, so a chosen robot whose state does not show the change
        within ESTOP_CHECK_S is changed on its own key too (with no daemon running, at once).
        The button so never depends on the daemon."""
        robot = self._robot
        if self.assistant_alive():
            answer = self._ask(lambda c: c.estop(latched))
            if self.robot_alive(robot) and not self._robot_shows(latched, ESTOP_CHECK_S):
                self._set_estop(robot, latched)
                word = "latched" if latched else "released"
                answer = dict(answer, reply=f"{answer.get('reply', '')} Robot {robot}'s e-stop "
                                            f"is {word} on its own key too.".strip())
            return answer
        if not self.robot_alive(robot):
            raise UiError(f"neither the daemon {self._assistant!r} nor the robot {robot!r} is "
                          "running", 503)
        self._set_estop(robot, latched)
        word = "latched" if latched else "released"
        return {"estop": latched,
                "reply": f"The e-stop is {word} (on robot {robot} directly: no daemon runs)."}

    def _robot_shows(self, latched: bool, timeout_s: float) -> bool:
        """True once the chosen robot's state shows the e-stop `latched` (within timeout_s)."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                state = self._state
            if state is not None and state.get("estop") is latched:
                return True
            if time.monotonic() > deadline:
                return False
            time.sleep(0.05)

    def _set_estop(self, robot: str, latched: bool) -> None:
        from api.security import AccessDenied
        from assistant.estop import set_estop

        try:
            confirmed = set_estop(self.session, robot, latched, ESTOP_TIMEOUT_S)
        except AccessDenied as error:
            raise UiError(str(error), 403) from None
        if not confirmed:
            raise UiError(f"robot {robot!r} did not confirm the e-stop change within "
                          f"{ESTOP_TIMEOUT_S:g} s", 504)

    def graph(self) -> dict:
        """`{"graph": the daemon's graph reply, "svg"}`, marked as the page shows it."""
        reply = self._ask(lambda c: c.graph())
        self.view.replace(reply)
        return self.view.picture()

    def tasks(self) -> dict:
        return self._ask(lambda c: {"tasks": c.tasks()})

    def task(self, name: str) -> dict:
        """One saved task: `{"name", "task", "svg", "description"}`."""
        data = self._ask(lambda c: c.task(name))
        try:
            svg = svg_of(data["task"])
        except TeachbotError as error:
            raise UiError(f"task {name!r}: {error}", 502) from None
        return {"name": data.get("name", name), "task": data["task"], "svg": svg,
                "description": _description(data["task"], data.get("name"))}

    def run(self, name: str) -> dict:
        return self.instruct(f"run {name}")

    def correct(self, name: str) -> dict:
        return self.instruct(f"correct {name}")

    def rename(self, name: str, to: str) -> dict:
        return self._ask(lambda c: c.rename(name, to))

    def delete(self, name: str) -> dict:
        return self._ask(lambda c: c.delete(name))

    # -- zenoh's side -------------------------------------------------------------------------
    def _follow(self, assistant: str, robot: str) -> list:
        """Subscribe to `assistant`'s events and `robot`'s state and landmarks; the
        subscribers. A sample of a robot no longer chosen is dropped."""
        client = AssistantClient(self.session, assistant, self.timeout_s)
        return [
            client.follow(lambda event: self._on_event(event, assistant)),
            self.session.declare_subscriber(api.robot_key(robot, api.STATE),
                                            lambda sample: self._on_state(sample, robot)),
            self.session.declare_subscriber(api.robot_key(robot, api.LANDMARKS),
                                            lambda sample: self._on_landmarks(sample, robot))]

    def _on_alive(self, sample) -> None:
        import zenoh

        parts = str(sample.key_expr).split("/")
        if len(parts) != 4:
            return
        kind = "assistant" if parts[1] == "assistant" else "robot"
        name = parts[2]
        with self._lock:
            names = self._alive[kind]
            before = name in names
            if sample.kind == zenoh.SampleKind.PUT:
                names.add(name)
            else:
                names.discard(name)
            if before == (name in names):
                return
            came_back = kind == "assistant" and name == self._assistant and name in names
        if came_back:
            self._refresh.set()
            self._redraw.set()
        self.events.publish(self.status())

    def _on_event(self, event, assistant: str) -> None:
        if assistant != self._assistant:
            return
        self.events.publish({"type": "event", "event": event.to_dict()})
        if event.kind is EventKind.RESUMED:  # a restarted daemon's lesson: asked again, since
            self._refresh.set()              # the graph asked for when it came back may be older
            self._redraw.set()
        elif self.view.follow(event):
            self._redraw.set()

    def _on_state(self, sample, robot: str) -> None:
        try:
            payload = api.decode_json(sample.payload.to_bytes(), "state")
            api.RobotState.from_dict(payload)
        except RobotError:
            return  # not a robot's state: ignored
        now = time.monotonic()
        with self._lock:
            if robot != self._robot:
                return
            self._state = payload
            due = now - self._robot_sent_s >= 1.0 / ROBOT_RATE_HZ
            if due:
                self._robot_sent_s = now
        if due:
            self.events.publish(self._robot_message())

    def _on_landmarks(self, sample, robot: str) -> None:
        try:
            payload = api.decode_json(sample.payload.to_bytes(), "landmarks")
            api.Landmarks.from_dict(payload)
        except RobotError:
            return
        with self._lock:
            if robot == self._robot:
                self._landmarks = list(payload.get("landmarks") or [])

    def _robot_message(self) -> dict | None:
        with self._lock:
            if self._state is None:
                return None
            return {"type": "robot", "state": self._state, "landmarks": list(self._landmarks)}

    def _paint(self) -> None:
        """Redraw the graph (asking the daemon for it first when it came back or was chosen)
        whenever it changed, and send it to the page; drawing takes Graphviz a moment, so
        changes that come meanwhile make one picture."""
        while True:
            self._redraw.wait()
            if self._closed.is_set():
                return
            self._redraw.clear()
            try:
                if self._refresh.is_set() and self.assistant_alive():
                    self._refresh.clear()
                    self.view.replace(self._ask(lambda c: c.graph()))
                picture = self.view.picture()
            except Exception as error:  # noqa: BLE001 - said to the page; the painter goes on
                self.events.publish({"type": "error", "error": f"the graph: {error}"})
                continue
            if picture is not None:
                self.events.publish({"type": "graph", **picture})


def _description(task: dict, name: str | None) -> str | None:
    """The task in plain English (graph/describe.py), when that module is there."""
    try:
        from graph.describe import describe
        from graph.store import graph_from_dict
    except ImportError:
        return None
    try:
        return describe(graph_from_dict(task), name=name).text
    except Exception:  # noqa: BLE001 - the picture is shown without its words
        return None


def _undeclare(handle) -> None:
    try:
        handle.undeclare()
    except Exception:  # noqa: BLE001 - the session may be closing
        pass
