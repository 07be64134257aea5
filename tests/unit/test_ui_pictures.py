"""The graph as the page shows it: graph/render.py's SVG ids and classes, a 50-vertex graph
drawn at a readable size, and ui/pictures.py following a lesson and a run through the daemon's
events (the path taken stays marked); and the camera's boxes (ui/camera.py) where the detector
saw the marker."""

from __future__ import annotations

import re

import cv2
import numpy as np

from api.events import GraphEvent, StateEvent, StepEvent
from graph.render import to_svg
from graph.store import graph_to_dict
from paper import FIGURE_5B as GET_COFFEE
from paper import taught
from sim.camera import CameraModel
from sim.perception import LandmarkDetector, marker_image
from ui.camera import Annotator, marker_corners
from ui.pictures import GraphView


def node_classes(svg: str) -> dict[str, str]:
    return dict(re.findall(r'<g id="(v\d+)" class="([^"]*)"', svg))


def test_every_vertex_has_its_id_and_the_marks_their_classes():
    svg = to_svg(GET_COFFEE, current=2, visited=[0, 1])
    classes = node_classes(svg)
    assert sorted(classes, key=lambda v: int(v[1:])) == [f"v{n}" for n in range(7)]
    assert classes["v2"] == "node current"
    assert classes["v0"] == classes["v1"] == "node visited"
    assert classes["v3"] == "node"
    taken = re.findall(r'<g id="[^"]+" class="edge visited">\s*<title>([^<]+)</title>', svg)
    assert [t.replace("&#45;&gt;", "->") for t in taken] == ["v0->v1"]
    assert 'id="start"' in svg and 'id="end"' in svg


def test_a_vertex_visited_again_is_current():
    classes = node_classes(to_svg(GET_COFFEE, current=1, visited=[0, 1, 99]))
    assert classes["v1"] == "node current" and classes["v0"] == "node visited"


def test_a_graph_of_50_vertices_stays_readable():
    lines = []
    for _ in range(6):
        lines += ["forward 2 meters", "turn left 30 degrees", "if you see landmark 2",
                  "say hello there", "otherwise", "turn right 90 degrees", "end if",
                  "while landmark 1 is not visible", "turn left", "end while"]
    graph = taught(lines + ["forward 1 meter", "say done"])
    assert len(graph.vertices) == 50
    svg = to_svg(graph, current=20, visited=list(range(20)))
    assert len(node_classes(svg)) == 50
    width, height = (float(v) for v in re.search(r'<svg width="([\d.]+)pt" height="([\d.]+)pt"',
                                                 svg).groups())
    # drawn at natural size: 11 pt text, every node label whole, about one column wide
    assert 'font-size="11.00"' in svg and "hello there" in svg
    assert width < 1200 and height < 60 * 50


def _events(*events):
    view = GraphView()
    changed = [view.follow(e) for e in events]
    return view, changed


def test_the_view_follows_a_lesson_then_a_run():
    task = graph_to_dict(GET_COFFEE)
    lesson = GraphEvent(state="teaching", task=None, source="lesson", graph=task, current=6,
                        depth=0, finished=False)
    start = StateEvent(state="running", task="get coffee", graph=task, correct=False)
    record = {"vertex": 0, "next": 1}
    view, changed = _events(lesson, start, StepEvent(task="get coffee", record=record,
                                                     current=1))
    assert changed == [True, True, True]
    picture = view.picture()
    assert picture["graph"]["current"] == 1 and view.path == [0]
    classes = node_classes(picture["svg"])
    assert classes["v1"] == "node current" and classes["v0"] == "node visited"
    assert view.picture() is picture  # drawn once per change
    # the run ends: the path stays, nothing is current
    assert view.follow(StateEvent(state="idle", task=None))
    classes = node_classes(view.picture()["svg"])
    assert classes["v0"] == "node visited" and "current" not in " ".join(classes.values())
    # a new lesson's graph clears the path
    view.follow(lesson)
    assert view.path == [] and node_classes(view.picture()["svg"])["v6"] == "node current"


def test_the_daemons_reply_keeps_the_path_of_the_same_run_only():
    task = graph_to_dict(GET_COFFEE)
    view, _ = _events(StateEvent(state="running", task="get coffee", graph=task, correct=False),
                      StepEvent(task="get coffee", record={"vertex": 0}, current=1))
    view.replace({"state": "running", "task": "get coffee", "source": "run", "graph": task,
                  "current": 1, "run_state": "running"})
    assert view.path == [0]
    view.replace({"state": "idle", "task": None, "source": "lesson", "graph": task,
                  "current": None, "depth": 0, "finished": True})
    assert view.path == []
    view.clear()
    assert view.picture() is None


def test_only_the_steps_and_end_of_the_run_shown_count_with_two_runs_at_once():
    task = graph_to_dict(GET_COFFEE)
    far = StateEvent(state="running", task="far", graph=task, correct=False, robot="cobot2")
    near = StateEvent(state="running", task="near", graph=task, correct=False, robot="cobot")
    view, changed = _events(
        far, StepEvent(task="far", record={"vertex": 0}, current=1, robot="cobot2"),
        near,  # started last: the one shown, as the daemon's graph query answers
        StepEvent(task="far", record={"vertex": 1}, current=2, robot="cobot2"),
        StepEvent(task="near", record={"vertex": 0}, current=1, robot="cobot"),
        StateEvent(state="running", task="near", robot="cobot2"))  # far ended
    assert changed == [True, True, True, False, True, False]
    picture = view.picture()
    assert view.path == [0] and picture["graph"]["robot"] == "cobot"
    assert picture["graph"]["current"] == 1 and picture["graph"]["run_state"] == "starting"
    # the daemon's reply of the same task on the other robot is another run: a new path
    view.replace({"state": "running", "task": "near", "source": "run", "graph": task,
                  "current": 1, "run_state": "running", "robot": "cobot2"})
    assert view.path == []
    assert not view.follow(StepEvent(task="near", record={"vertex": 0}, current=1,
                                     robot="cobot"))
    assert view.follow(StepEvent(task="near", record={"vertex": 1}, current=2, robot="cobot2"))
    assert view.follow(StateEvent(state="idle", task=None, robot="cobot2"))
    assert view.path == [1] and view.picture()["graph"]["run_state"] == "ended"
    # events without a robot are on the default robot: not on cobot2's run
    view.follow(StateEvent(state="running", task="far", graph=task, correct=False,
                           robot="cobot2"))
    assert not view.follow(StepEvent(task="far", record={"vertex": 0}, current=1))
    assert not view.follow(StateEvent(state="idle", task=None))
    assert view.path == [] and view.picture()["graph"]["run_state"] == "starting"


def test_a_graph_that_is_no_graph_gets_an_error_not_a_crash():
    view = GraphView()
    view.replace({"source": "lesson", "graph": {"format": "nope"}})
    picture = view.picture()
    assert picture["svg"] == "" and picture["error"]


def test_the_box_is_where_the_marker_is():
    """A marker pasted face-on into a frame: the detector finds it, and the box drawn from its
    pose falls on its corners within a pixel or two."""
    camera = CameraModel(width=320, height=240)
    frame = np.full((240, 320, 3), 128, np.uint8)
    panel = cv2.resize(marker_image(7, cell_px=10), (80, 80), interpolation=cv2.INTER_AREA)
    frame[60:140, 100:180] = panel[..., None]
    found = LandmarkDetector(camera).detect(frame)
    assert [f.id for f in found] == [7]
    corners = marker_corners(camera, found[0])
    inner = 80 * 1 / 8  # the white quiet border is one cell of eight
    expected = np.array([[100 + inner, 60 + inner], [180 - inner, 60 + inner],
                         [180 - inner, 140 - inner], [100 + inner, 140 - inner]])
    assert np.max(np.abs(corners - expected)) < 2.0
    ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    annotated, ids = Annotator().annotate(jpeg.tobytes())
    assert ids == [7]
    drawn = cv2.imdecode(np.frombuffer(annotated, np.uint8), cv2.IMREAD_COLOR)
    green = (drawn[..., 1] > 180) & (drawn[..., 0] < 120) & (drawn[..., 2] < 120)
    assert green.sum() > 100  # the box and the label's tag
