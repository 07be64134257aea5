"""The instruction graph as the web page shows it: the daemon's `graph` reply drawn as SVG by
graph/render.py, the vertex about to run (or the last one taught) highlighted and, while a task
runs, the path taken so far marked.

`GraphView` follows the daemon's events: a `graph` event replaces the graph (a lesson's new
step, a correction during a run), a run's `state` event starts a new path, each `step` event
adds the vertex just executed to it and moves the highlight to the next one. Pictures are drawn
only when something changed (`picture()` caches the last one).

The daemon may run tasks on several robots at once; the picture is of one run, the one started
last (as the daemon's `graph` query answers), and only the steps and the end of that run count:
those whose `robot` is the run's. An event or graph without `robot` (a daemon that names none)
is on the daemon's default robot.
"""

from __future__ import annotations

import threading

from api.errors import TeachbotError
from api.events import Event, EventKind
from graph.render import to_svg
from graph.store import graph_from_dict


def svg_of(task_json: dict, current: int | None = None, visited: list[int] = ()) -> str:
    """The SVG of a TASK_JSON graph, marked; TeachbotError when the graph is not one."""
    return to_svg(graph_from_dict(task_json, "the daemon's graph"), current, visited)


class GraphView:
    """The graph the page shows: the daemon's latest graph reply and the path taken in it."""

    def __init__(self):
        self._lock = threading.Lock()
        self._reply: dict | None = None
        self._path: list[int] = []
        self._version = 0  # bumped on every change
        self._drawn: tuple[int, dict] | None = None  # (version, message) last drawn

    def clear(self) -> None:
        """Nothing known (the daemon is gone, or another one was chosen)."""
        with self._lock:
            self._reply, self._path = None, []
            self._version += 1

    def replace(self, reply: dict) -> None:
        """The daemon's `graph` reply, asked for (GET /api/graph, a daemon come back): the path
        is kept only while the same run goes on."""
        with self._lock:
            if not self._same_run(reply):
                self._path = []
            self._reply = dict(reply)
            self._version += 1

    def follow(self, event: Event) -> bool:
        """Take in one daemon event; True when the picture changed."""
        data = event.data
        with self._lock:
            if event.kind is EventKind.GRAPH:
                if not self._same_run(data):
                    self._path = []
                self._reply = dict(data)
            elif event.kind is EventKind.STATE and data.get("graph") is not None:  # a run starts
                graph = data["graph"]
                self._path = []
                self._reply = {"state": data["state"], "task": data.get("task"), "source": "run",
                               "graph": graph, "current": graph.get("start"),
                               "run_state": "starting"}
                if data.get("robot") is not None:
                    self._reply["robot"] = data["robot"]
            elif event.kind is EventKind.STATE:  # a run ended: the path stays visible
                if self._reply is None or self._reply.get("source") != "run" \
                        or not self._on_shown_run(data):
                    return False
                self._reply = dict(self._reply, state=data["state"], current=None,
                                   run_state="ended")
            elif event.kind is EventKind.STEP:
                if not self._on_shown_run(data):
                    return False
                record = data.get("record") or {}
                if isinstance(record.get("vertex"), int):
                    self._path.append(record["vertex"])
                if self._reply is not None:
                    self._reply = dict(self._reply, current=data.get("current"))
            else:
                return False
            self._version += 1
            return True

    def _same_run(self, reply: dict) -> bool:
        return (self._reply is not None and reply.get("source") == "run"
                and self._reply.get("source") == "run"
                and reply.get("task") == self._reply.get("task")
                and self._on_shown_run(reply))

    def _on_shown_run(self, data: dict) -> bool:
        """True when a run's event (or graph) is on the robot of the run shown; no `robot` on
        either side is the daemon's default robot."""
        shown = self._reply.get("robot") if self._reply is not None else None
        return data.get("robot") == shown

    @property
    def path(self) -> list[int]:
        with self._lock:
            return list(self._path)

    def picture(self) -> dict | None:
        """`{"graph": reply, "svg": "<svg..."}` for the page (None before any graph is known);
        a graph Graphviz cannot draw gets an empty svg and an `error`."""
        with self._lock:
            version, reply, path = self._version, self._reply, list(self._path)
            if self._drawn is not None and self._drawn[0] == version:
                return self._drawn[1]
        if reply is None:
            return None
        message = {"graph": reply}
        try:
            message["svg"] = svg_of(reply.get("graph") or {}, reply.get("current"), path)
        except TeachbotError as error:
            message.update(svg="", error=str(error))
        with self._lock:
            if self._version == version:
                self._drawn = (version, message)
        return message
