"""Editing a saved task by step number (graph/edit.py): the steps the description numbers, each
edit a new valid graph the user could have taught, the old one untouched, clear refusals."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from graph import edit
from graph.builder import GraphBuilder
from graph.describe import describe
from graph.edit import EditError
from graph.store import read_task
from graph.validate import problems
from graph.vertices import Condition, Move, Predicate, Say, degrees
from paths import GOLDEN
from test_describe import HAND_WRITTEN
from test_graph_properties import SETTINGS, build as build_program, programs

COFFEE = read_task(GOLDEN / "fig5_get_coffee.graph.json")
PATROL = read_task(GOLDEN / "patrol_do_while_else.graph.json")


def fragment(action=None, until=None, condition=None):
    builder = GraphBuilder()
    if condition is not None:
        builder.begin_if(condition)
    else:
        builder.add_action(action, until)
    return builder.build()


TURN_LEFT = fragment(Move(dtheta=degrees(90), vt=0.2, vr=0.2))
FORWARD_6 = fragment(Move(6.0))
IF_2 = fragment(condition=Condition(2, Predicate.VISIBLE))


def texts(graph):
    return [s.text for s in describe(graph).steps]


def test_after_step_3_add_turn_left():
    edited = edit.insert_after(COFFEE, 3, TURN_LEFT)
    assert texts(edited)[2:5] == ["go forward for 5 meters", "turn left for 90 degrees",
                                  "turn left for 90 degrees"]
    assert len(edited) == len(COFFEE) + 1 and not problems(edited)
    assert edited.name == "get coffee"
    assert len(read_task(GOLDEN / "fig5_get_coffee.graph.json")) == len(COFFEE)  # untouched


def test_delete_step_2():
    edited = edit.delete(COFFEE, 2)
    assert texts(edited) == [t for i, t in enumerate(texts(COFFEE)) if i != 1]


def test_change_step_3_to_forward_6_meters():
    edited = edit.replace(COFFEE, 3, FORWARD_6)
    assert texts(edited)[2] == "go forward for 6 meters"
    assert edited.vertices[2].action == Move(6.0)
    assert [v.children for v in edited.vertices] == [v.children for v in COFFEE.vertices]


def test_before_step_2_add():
    assert texts(edit.insert_before(COFFEE, 2, TURN_LEFT))[1] == "turn left for 90 degrees"


def test_after_an_if_is_the_first_step_of_its_branch_and_before_it_is_before_the_block():
    after = describe(edit.insert_after(COFFEE, 5, TURN_LEFT)).steps
    assert (after[5].text, after[5].depth) == ("turn left for 90 degrees", 1)
    before = describe(edit.insert_before(COFFEE, 5, TURN_LEFT)).steps
    assert (before[4].text, before[4].depth) == ("turn left for 90 degrees", 0)
    assert before[5].text == "if Landmark 3 is seen"


def test_the_other_case_can_be_edited():
    edited = edit.insert_before(COFFEE, 7, fragment(Say("closed")))
    assert "Otherwise, I say closed, then I shut down." in describe(edited).text


def test_a_do_while_check_before_is_in_the_loop_after_is_after_it():
    inside = describe(edit.insert_before(PATROL, 3, TURN_LEFT)).steps
    assert [(s.text, s.depth) for s in inside[:4]] == [
        ("go forward for 1 meter", 1), ("turn left for 45 degrees", 1),
        ("turn left for 90 degrees", 1), ("do it again as long as Landmark 4 is not seen", 0)]
    outside = describe(edit.insert_after(PATROL, 3, TURN_LEFT)).steps
    assert (outside[3].text, outside[3].depth) == ("turn left for 90 degrees", 0)
    first = describe(edit.insert_before(PATROL, 1, TURN_LEFT)).steps
    assert (first[0].text, first[0].depth) == ("turn left for 90 degrees", 1)  # in the loop


def test_a_check_is_changed_to_another_check_and_keeps_its_steps():
    edited = edit.replace(COFFEE, 5, IF_2)
    assert texts(edited)[4:] == ["if Landmark 2 is seen", "say I would like to order a cup "
                                 "of coffee", "shut down"]


def test_deleting_a_check_deletes_its_block():
    assert texts(edit.delete(COFFEE, 5)) == texts(COFFEE)[:4]
    assert texts(edit.delete(PATROL, 3)) == texts(PATROL)[3:]


@pytest.mark.parametrize("call, message", [
    (lambda: edit.delete(COFFEE, 8), "get coffee has no step 8; it has steps 1 to 7"),
    (lambda: edit.delete(COFFEE, 0), "get coffee has no step 0; it has steps 1 to 7"),
    (lambda: edit.insert_after(COFFEE, -1, TURN_LEFT), "has no step -1"),
    (lambda: edit.replace(COFFEE, 5, TURN_LEFT), "step 5 is a check (if Landmark 3 is seen); "
                                                 "it can only be changed to another check"),
    (lambda: edit.replace(COFFEE, 3, IF_2), "step 3 is an action; it can be changed to another "
                                            "action"),
    (lambda: edit.delete(fragment(Say("hi")), 1), "would leave the task with no steps"),
    (lambda: edit.insert_after(HAND_WRITTEN, 1, TURN_LEFT), "is not made of blocks"),
    (lambda: edit.insert_after(COFFEE, 1, GraphBuilder().build()), "the new step is empty"),
])
def test_an_edit_that_cannot_be_made_says_why(call, message):
    with pytest.raises(EditError, match=message.replace("(", r"\(").replace(")", r"\)")):
        call()


@given(programs(), st.data())
@SETTINGS
def test_every_edit_of_every_taught_graph_is_a_valid_graph(ops, data):
    graph = build_program(ops, name="random")
    steps = describe(graph).steps
    if not steps:
        return
    number = data.draw(st.integers(1, len(steps)))
    new = data.draw(st.sampled_from([TURN_LEFT, FORWARD_6, IF_2]))
    for how in ("insert_after", "insert_before"):
        edited = getattr(edit, how)(graph, number, new)
        assert not problems(edited)
        assert len(describe(edited).steps) == len(steps) + 1
    try:
        edited = edit.delete(graph, number)
    except EditError:
        assert len(steps) == 1 or steps[number - 1].depth == 0
    else:
        assert not problems(edited) and len(describe(edited).steps) < len(steps)
