"""The task language's one codec (graph/codec.py): the task file, the parser's wire format and
the run's trace read and write actions, conditions and vertices under the same rules."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from api.errors import GraphFormatError, ParseError
from graph import codec
from graph.store import graph_from_dict, loads
from graph.vertices import (Condition, Conditional, Do, DoUntil, GoTo, Graph, Move, Predicate,
                            Say, Shutdown)
from nlu.parser import Command, CommandKind, parse

MOVE = {"primitive": "move", "dx": 1.0, "dy": 0.0, "dtheta": 0.0, "vt": 0.5, "vr": 0.5}
VISIBLE = {"landmark": 3, "predicate": "visible", "value": None, "negate": False}

ACTIONS = [Move(5.0, 0.0, 0.0, 0.5, 0.5), Move(0.0, 0.0, -math.pi / 2, 0.2, 0.2),
           Say("I would like to order a cup of coffee"), Say(""), Shutdown()]
CONDITIONS = [Condition(1, Predicate.DISTANCE, 0.1), Condition(2, Predicate.ANGLE, 0.5, True),
              Condition(3, Predicate.VISIBLE), Condition(0, Predicate.FACING, None, True)]
VERTICES = [Do(0, Say("hi"), (1,)), DoUntil(1, ACTIONS[0], CONDITIONS[0], (2,)),
            Conditional(2, CONDITIONS[2], (3, None)), GoTo(3, (1,))]


@pytest.mark.parametrize("action", ACTIONS, ids=repr)
def test_every_action_round_trips(action):
    data = json.loads(json.dumps(codec.encode_action(action)))
    assert codec.decode_action(data) == action


@pytest.mark.parametrize("condition", CONDITIONS, ids=repr)
def test_every_condition_round_trips(condition):
    assert codec.decode_condition(json.loads(json.dumps(codec.encode_condition(condition)))) \
        == condition


@pytest.mark.parametrize("vertex", VERTICES, ids=lambda v: str(v.type))
def test_every_vertex_round_trips(vertex):
    assert codec.decode_vertex(codec.encode_vertex(vertex), vertex.id) == vertex


def test_a_graph_round_trips_and_its_file_is_the_codec_s_json():
    graph = Graph(tuple(VERTICES), start=0, name="loop")
    data = codec.encode_graph(graph)
    assert codec.decode_graph(data) == graph
    assert data["vertices"] == [codec.encode_vertex(v) for v in VERTICES]
    assert graph_from_dict(data) == graph


def test_errors_name_the_source_and_the_place():
    with pytest.raises(GraphFormatError, match=r"^t\.json: vertices\[0\]\.action\.vt: -0\.5 is "
                                               r"out of range; allowed: 0 to 2 m/s$"):
        codec.decode_vertex({"id": 0, "type": "Do", "children": [None],
                             "action": {**MOVE, "vt": -0.5}}, 0, "t.json")
    with pytest.raises(GraphFormatError, match=r"^until\.landmark: 1000 is out of range; "
                                               r"allowed: 0 to 999$"):
        codec.decode_condition({**VISIBLE, "landmark": 1000}, "until")


def test_the_first_problem_in_key_order_is_named():
    # a bad value before a missing key is what the user fixes first
    with pytest.raises(GraphFormatError, match="landmark: 1000 is out of range"):
        codec.decode_condition({"landmark": 1000, "predicate": "visible"})
    with pytest.raises(GraphFormatError, match=r"missing key\(s\) 'value', 'negate'"):
        codec.decode_condition({"landmark": 1, "predicate": "visible"})
    with pytest.raises(GraphFormatError, match=r"unknown key\(s\) 'code'"):
        codec.decode_action({"primitive": "move", "dx": "1", "code": "eval"})


# --- the parser's wire format decodes actions and conditions by the codec's rules -------------

def _wire_action(action: dict) -> dict:
    return {"understood": True, "kind": "action", "reply": "", "text": "",
            "vertex": {"type": "Do", "action": action}}


def _wire_condition(condition: dict) -> dict:
    return {"understood": True, "kind": "if", "reply": "", "text": "", "condition": condition}


BAD_ACTIONS = [
    ({**MOVE, "vt": -0.5}, r"action\.vt: -0\.5 is out of range; allowed: 0 to 2 m/s"),
    ({**MOVE, "code": "__import__('os')"}, r"action: unknown key\(s\) 'code'"),
    ({"primitive": "move", "dx": 1.0}, r"action: missing key\(s\) 'dy', 'dtheta', 'vt', 'vr'"),
    ({"primitive": "say", "text": "hi", "voice": "loud"}, r"action: unknown key\(s\) 'voice'"),
    ({"primitive": "shutdown", "now": True}, r"action: unknown key\(s\) 'now'"),
]
BAD_CONDITIONS = [
    ({**VISIBLE, "value": 0.5}, r"condition\.value: a visible condition has no value; use null"),
    ({"landmark": 3, "predicate": "visible", "value": None}, r"missing key\(s\) 'negate'"),
    ({**VISIBLE, "landmark": 1.5}, r"landmark: must be an integer, not 1\.5; allowed: 0 to 999"),
    ({**VISIBLE, "within": 2}, r"unknown key\(s\) 'within'"),
]


@pytest.mark.parametrize("action,message", BAD_ACTIONS)
def test_the_wire_format_refuses_what_the_task_file_refuses_in_an_action(action, message):
    vertex = {"id": 0, "type": "Do", "children": [None], "action": action}
    with pytest.raises(GraphFormatError, match=message):
        codec.decode_vertex(vertex, 0, "t.json")
    with pytest.raises(ParseError, match="command.vertex." + message):
        Command.from_dict(_wire_action(action))


@pytest.mark.parametrize("condition,message", BAD_CONDITIONS)
def test_the_wire_format_refuses_what_the_task_file_refuses_in_a_condition(condition, message):
    vertex = {"id": 0, "type": "Conditional", "children": [None, None], "condition": condition}
    with pytest.raises(GraphFormatError, match=message):
        codec.decode_vertex(vertex, 0, "t.json")
    with pytest.raises(ParseError, match=message):
        Command.from_dict(_wire_condition(condition))


def test_the_wire_format_s_actions_and_conditions_are_the_codec_s_json():
    command = parse("turn right until you are 30 degrees from landmark 2")
    data = command.to_dict()
    assert data["vertex"]["action"] == codec.encode_action(command.action)
    assert data["vertex"]["until"] == codec.encode_condition(command.until)
    condition = parse("if landmark 3 is visible")
    assert condition.to_dict()["condition"] == codec.encode_condition(condition.condition)


NUMBERS = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 10 ** 3),
                    st.sampled_from([0, 0.5, -0.5, 1e20, 3, 100.0, 2.5]), st.booleans(),
                    st.none(), st.text(max_size=3))
NEAR_ACTIONS = st.one_of(
    st.fixed_dictionaries({"primitive": st.just("move")},
                          optional={key: NUMBERS for key in ("dx", "dy", "dtheta", "vt", "vr",
                                                             "code")}),
    st.fixed_dictionaries({"primitive": st.sampled_from(["say", "shutdown", "eval"])},
                          optional={"text": st.one_of(st.text(max_size=5), NUMBERS)}))
NEAR_CONDITIONS = st.fixed_dictionaries(
    {}, optional={"landmark": NUMBERS, "value": NUMBERS,
                  "negate": st.one_of(st.booleans(), NUMBERS),
                  "predicate": st.sampled_from(["visible", "distance", "angle", "facing", "near"]),
                  "x": NUMBERS})


def _outcome(decode, prefix: str):
    """What `decode()` returns, or the refusal's text after `prefix` (the place's start)."""
    try:
        return decode()
    except (GraphFormatError, ParseError) as error:
        assert str(error).startswith(prefix), error
        return "refused", str(error).removeprefix(prefix)


@settings(max_examples=300, deadline=None)
@given(NEAR_ACTIONS)
def test_the_wire_format_and_the_task_file_agree_on_every_action(action):
    in_file = _outcome(lambda: codec.decode_vertex(
        {"id": 0, "type": "Do", "children": [None], "action": action}, 0, "t.json").action,
        "t.json: vertices[0].")
    on_wire = _outcome(lambda: Command.from_dict(_wire_action(action)).action, "command.vertex.")
    assert in_file == on_wire


@settings(max_examples=300, deadline=None)
@given(NEAR_CONDITIONS)
def test_the_wire_format_and_the_task_file_agree_on_every_condition(condition):
    in_file = _outcome(lambda: codec.decode_vertex(
        {"id": 0, "type": "Conditional", "children": [None, None], "condition": condition}, 0,
        "t.json").condition, "t.json: vertices[0].")
    on_wire = _outcome(lambda: Command.from_dict(_wire_condition(condition)).condition,
                       "command.")
    assert in_file == on_wire


def test_a_parsed_command_decodes_to_the_same_action_in_a_task_file():
    command = parse("forward 5 meters")
    assert command.kind is CommandKind.ACTION
    text = json.dumps({"format": "teachbot-task", "version": 1, "name": None, "start": 0,
                       "vertices": [{"id": 0, "type": "Do", "children": [None],
                                     "action": command.to_dict()["vertex"]["action"]}]})
    assert loads(text)[0].action == command.action


def test_the_wire_format_s_vertex_holds_only_its_type_action_and_until():
    wire = _wire_action(MOVE)
    wire["vertex"]["code"] = "__import__('os')"
    with pytest.raises(ParseError, match=r"command\.vertex: unknown key\(s\) 'code'; allowed "
                                         r"keys are action, type, until"):
        Command.from_dict(wire)


def test_an_unknown_block_is_refused_with_the_allowed_ones():
    wire = {"understood": True, "kind": "end", "reply": "", "text": "", "block": "fi"}
    with pytest.raises(ParseError, match="unknown block 'fi'; allowed are if, else, loop, do"):
        Command.from_dict(wire)
