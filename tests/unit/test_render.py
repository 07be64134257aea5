"""Pictures like Figures 4b and 5b: labels, true/false edges, END and START, real Graphviz."""

from __future__ import annotations

import json
import math
import subprocess

import pytest

from api.errors import GraphFormatError
from graph.render import RenderError, describe_condition, label, number, render, to_dot
from graph.vertices import (Condition, Conditional, Do, Graph, Move, Predicate,
                            Say, Shutdown)
from paper import FIGURE_4B as FOLLOW
from paper import FIGURE_5B as GET_COFFEE

needs_dot = pytest.mark.usefixtures("graphviz")


def test_labels_follow_the_figures():
    assert label(GET_COFFEE[0]) == ("ACT: move(5, 0, 0, 0.5, 0.5)\n"
                                    "STOP landmark[1].distance <= 0.1")
    assert label(GET_COFFEE[1]) == ("ACT: move(0, 0, -12.5, 0.2, 0.2)\n"
                                    "STOP landmark[2].angle ~ 0.524 (30°)")
    assert label(GET_COFFEE[3]) == "ACT: move(0, 0, 1.571, 0.2, 0.2)"
    assert label(GET_COFFEE[4]) == "COND: landmark[3].visible"
    assert label(GET_COFFEE[5]) == 'ACT: say("I would like to order a cup of\ncoffee")'
    assert label(GET_COFFEE[6]) == "ACT: shutdown"
    assert label(FOLLOW[3]) == "GOTO 0"
    assert label(FOLLOW[1]) == "ACT: move(0, 0, 12.5, 0.2, 0.2)\nSTOP landmark[1].facing"


@pytest.mark.parametrize("condition, text", [
    (Condition(3, Predicate.VISIBLE, None, True), "not landmark[3].visible"),
    (Condition(1, Predicate.DISTANCE, 0.5, True), "landmark[1].distance > 0.5"),
    (Condition(2, Predicate.ANGLE, math.radians(45)), "landmark[2].angle ~ 0.785 (45°)"),
    (Condition(1, Predicate.FACING, None, True), "not landmark[1].facing"),
])
def test_conditions(condition, text):
    assert describe_condition(condition) == text


@pytest.mark.parametrize("value, text", [(5.0, "5"), (0.5, "0.5"), (-0.0, "0"),
                                         (-math.pi / 2, "-1.571"), (0.0001, "0")])
def test_numbers(value, text):
    assert number(value) == text


def test_dot_has_ids_edges_start_and_end():
    dot = to_dot(GET_COFFEE)
    assert 'v4 -> v5 [label="true"];' in dot and 'v4 -> v6 [label="false"];' in dot
    assert "start -> v0;" in dot
    assert "v5 -> end;" in dot and "v6 -> end;" in dot
    assert 'label="3\\nACT: move(0, 0, 1.571, 0.2, 0.2)"' in dot
    assert 'label="get coffee"' in dot
    loop = to_dot(FOLLOW)
    assert "v3 -> v0 [style=dashed, constraint=false];" in loop
    assert 'v0 -> end [label="false"];' in loop


def test_empty_graph_is_start_to_end():
    dot = to_dot(Graph())
    assert "start -> end;" in dot and "end [" in dot


def test_no_end_node_when_nothing_ends():
    graph = Graph((Conditional(0, Condition(1, Predicate.VISIBLE), (1, 2)), Do(1, Shutdown(), (0,)),
                   Do(2, Move(1.0), (0,))), start=0)
    with pytest.raises(GraphFormatError):  # never exits: not drawable either
        to_dot(graph)


@needs_dot
def test_quotes_and_backslashes_cannot_break_out_of_a_label():
    nasty = 'a"]; evil [label="x\\" \\n'
    dot = to_dot(Graph((Do(0, Say(nasty), (None,)),), start=0))
    result = subprocess.run(["dot", "-Tjson"], input=dot, capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
    objects = json.loads(result.stdout)["objects"]
    assert sorted(o["name"] for o in objects) == ["end", "start", "v0"]  # no node "evil"
    (v0,) = [o for o in objects if o["name"] == "v0"]
    assert nasty in v0["label"].replace("\\\\", "\\")


@needs_dot
def test_quoted_text_survives_graphviz(tmp_path):
    graph = Graph((Do(0, Say('say "hi" \\ now'), (None,)),), start=0)
    out = render(graph, tmp_path / "q.svg")
    svg = out.read_text()
    assert "say(&quot;say &quot;hi&quot; \\ now&quot;)" in svg


@needs_dot
@pytest.mark.parametrize("suffix, magic", [(".svg", b"<?xml"), (".png", b"\x89PNG")])
def test_render_with_graphviz(tmp_path, suffix, magic):
    out = render(GET_COFFEE, tmp_path / f"coffee{suffix}")
    assert out.read_bytes().startswith(magic)
    if suffix == ".svg":
        text = out.read_text()
        for fragment in ("COND: landmark[3].visible", "STOP landmark[1].distance &lt;= 0.1",
                         ">true<", ">false<", ">END<", ">START<", "ACT: shutdown"):
            assert fragment in text


def test_dot_output_is_the_source(tmp_path):
    out = render(FOLLOW, tmp_path / "sub" / "follow.dot")
    assert out.read_text() == to_dot(FOLLOW)


@needs_dot
def test_dot_source_is_accepted_by_graphviz():
    result = subprocess.run(["dot", "-Tcanon"], input=to_dot(FOLLOW), capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr


def test_missing_graphviz_is_a_clear_error(tmp_path):
    with pytest.raises(RenderError, match="Graphviz program 'no-such-dot' is not installed"):
        render(GET_COFFEE, tmp_path / "x.svg", dot_program="no-such-dot")
    assert not (tmp_path / "x.svg").exists()


def test_unknown_suffix(tmp_path):
    with pytest.raises(RenderError, match=r"cannot draw a \.jpg file; use one of .svg, .png, .dot"):
        render(GET_COFFEE, tmp_path / "x.jpg")
