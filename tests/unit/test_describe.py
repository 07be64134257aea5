"""`describe()`: the paper's tasks said in plain English, read off their graphs, nested as the
graphs are, numbered as the edits by voice number them; goldens compared whole."""

from __future__ import annotations

import math

import pytest
from hypothesis import given

from graph.blocks import blocks, build
from graph.builder import GraphBuilder
from graph.describe import describe
from graph.store import read_task
from graph.vertices import (Condition, Conditional, Do, GoTo, Graph, Move, Predicate, Say,
                            Shutdown, degrees)
from nlu import replies
from paper import FOLLOW_THE_SIGN, GET_COFFEE, taught
from paths import GOLDEN
from test_graph_properties import SETTINGS, build as build_program, programs

GOLDEN_GRAPHS = sorted(GOLDEN.glob("*.graph.json"))


@pytest.mark.parametrize("path", GOLDEN_GRAPHS, ids=lambda p: p.name.split(".")[0])
def test_each_golden_task_is_described_as_its_golden_file_says(path):
    expected = (GOLDEN / path.name.replace(".graph.json", ".describe.txt")).read_text()
    assert describe(read_task(path)).printed() == expected


def test_get_coffee_taught_as_in_figure_5_is_described_step_by_step():
    description = describe(taught(GET_COFFEE), name="get coffee")
    assert description.text == (
        "In get coffee, first I go forward until I am 0.1 meters from Landmark 1, at most 5 "
        "meters. Then I turn right until I am 30 degrees from Landmark 2. Then I go forward for "
        "5 meters. Then I turn left for 90 degrees. Then, if Landmark 3 is seen, I say I would "
        "like to order a cup of coffee. Otherwise, I shut down.")
    assert [(s.number, s.vertex, s.depth) for s in description.steps] == [
        (1, 0, 0), (2, 1, 0), (3, 2, 0), (4, 3, 0), (5, 4, 0), (6, 5, 1), (7, 6, 1)]
    assert description.step(5).text == "if Landmark 3 is seen"
    assert description.step(8) is None and description.step(0) is None


def test_follow_the_sign_is_a_while_loop_around_two_closed_loop_actions():
    description = describe(taught(FOLLOW_THE_SIGN))
    assert description.text.startswith("While Landmark 1 is seen, I turn until I am facing "
                                       "Landmark 1, then I go forward until")
    assert [s.depth for s in description.steps] == [0, 1, 1]


def test_no_vertex_ids_and_no_goto_are_said():
    for path in GOLDEN_GRAPHS:
        text = describe(read_task(path)).printed().lower()
        assert "vertex" not in text and "goto" not in text and "go to" not in text


def test_a_do_while_says_its_body_first_and_numbers_its_check_after_it():
    builder = GraphBuilder("patrol")
    builder.begin_do()
    builder.add_action(Move(1.0))
    builder.end_do_while(Condition(4, Predicate.VISIBLE, negate=True))
    builder.add_action(Say("done"))
    description = describe(builder.build())
    assert description.text == ("In patrol, first I do this: I go forward for 1 meter; and I do "
                                "it again as long as Landmark 4 is not seen. Then I say done.")
    assert [s.text for s in description.steps] == [
        "go forward for 1 meter", "do it again as long as Landmark 4 is not seen", "say done"]


def test_an_if_without_the_other_case_and_an_empty_branch():
    builder = GraphBuilder()
    builder.begin_if(Condition(2, Predicate.FACING))
    builder.end_if()
    builder.add_action(Shutdown())
    assert describe(builder.build()).text == ("First, if I am facing Landmark 2, I do nothing. "
                                              "Then I shut down.")


def test_an_empty_task_has_no_steps():
    assert describe(Graph(), name="nothing").text == "nothing has no steps."
    assert describe(Graph()).steps == []


def test_a_loaded_task_is_said_by_its_name_and_its_steps_still_numbered():
    sign = taught(FOLLOW_THE_SIGN)
    builder = GraphBuilder("tour")
    builder.add_action(Say("hello"))
    builder.append(sign)
    builder.add_action(Say("bye"))
    tour = builder.build()
    description = describe(tour, load={"follow the sign": sign, "tour": tour})
    assert description.text == (
        "In tour, first I say hello. Then I do follow the sign: while Landmark 1 is seen, I "
        "turn until I am facing Landmark 1, then I go forward until I am 0.5 meters from "
        "Landmark 1, at most 0.2 meters. Then I say bye.")
    assert [s.depth for s in description.steps] == [0, 1, 2, 2, 0]
    assert "follow the sign:" in "\n".join(description.outline)
    # a callable library works too, and without one the steps are said one by one
    assert describe(tour, load=lambda: [("follow the sign", sign)]).text == description.text
    assert "follow the sign" not in describe(tour).text
    # a copy saved under another name is not said as doing that task
    assert describe(sign, name="sign copy", load={"follow the sign": sign}).text.startswith(
        "In sign copy, while Landmark 1 is seen")


# A hand-written task file: a GoTo from below jumps into the middle of an if branch.
HAND_WRITTEN = Graph(name="odd", start=0, vertices=(
    Conditional(0, Condition(1, Predicate.VISIBLE), (1, 2)),
    Do(1, Say("a"), (2,)),
    Do(2, Say("b"), (3,)),
    Conditional(3, Condition(2, Predicate.VISIBLE), (4, None)),
    GoTo(4, (1,)),
))


def test_a_hand_written_jump_is_said_as_going_on_from_a_step():
    description = describe(HAND_WRITTEN)
    assert "I go on from step" in description.text
    assert {s.vertex for s in description.steps} == {0, 1, 2, 3}


@pytest.mark.parametrize("action, until", [
    (Move(5.0), None), (Move(-0.2), None), (Move(dtheta=degrees(90), vt=0.2, vr=0.2), None),
    (Move(dtheta=-degrees(45)), None), (Move(5.0), Condition(1, Predicate.DISTANCE, 0.1)),
    (Move(dtheta=4 * math.pi), Condition(1, Predicate.FACING)),
    (Move(dtheta=-4 * math.pi), Condition(2, Predicate.ANGLE, degrees(30))),
    (Move(dtheta=degrees(180)), Condition(2, Predicate.VISIBLE, negate=True)),
    (Move(1.0, 1.0, 0.5), None), (Move(), None), (Move(), Condition(3, Predicate.VISIBLE)),
    (Say("I would like to order a cup of coffee"), None), (Shutdown(), None),
])
def test_an_action_is_said_as_the_dialogue_confirms_it(action, until):
    from graph.describe import action_phrase

    assert action_phrase(action, until) == replies.describe(action, until)


@given(programs())
@SETTINGS
def test_every_taught_graph_reads_back_into_blocks_that_rebuild_it(ops):
    graph = build_program(ops, name="random")
    assert build(blocks(graph), "random") == graph
    steps = describe(graph).steps
    assert sorted(s.vertex for s in steps) == [v.id for v in graph.vertices
                                               if not isinstance(v, GoTo)]
    assert [s.number for s in steps] == list(range(1, len(steps) + 1))
