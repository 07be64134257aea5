"""The keyword parser (§3.2, §4): keywords, parameters next to them, unknown words dropped."""

import json
import math

import pytest
from hypothesis import given, settings, strategies as st

from graph.vertices import Condition, Move, Predicate, Say, Shutdown
from nlu import keywords, replies
from nlu.parser import Block, Command, CommandKind, ParseError, parse

FORWARD = (keywords.FORWARD_VT_MPS, keywords.FORWARD_VR_RADPS)
TURN = (keywords.TURN_VT_MPS, keywords.TURN_VR_RADPS)


def move(dx=0.0, dtheta=0.0, speeds=FORWARD):
    return Move(dx, 0.0, dtheta, *speeds)


def turn(dtheta):
    return Move(0.0, 0.0, dtheta, *TURN)


def action_of(text):
    command = parse(text)
    assert command.understood, command.reason
    assert command.kind == CommandKind.ACTION
    return command.action, command.until


# --- §4's paraphrases parse the same as the originals --------------------------------------

PARAPHRASES = [
    ("turn right for 60 degrees", ["turn to your right 60 degrees", "please turn right sixty degrees",
                                   "turn right 60°", "rotate to the right for sixty degrees"]),
    ("go forward 5 meters", ["forward 5 meters", "move forward five meters please",
                             "go forward 5 m", "drive forward 500 centimeters",
                             "go forward for five meters", "go 5 meters forward"]),
    ("Move Forward until you are 0.1 meters from Landmark 1 max 5 meters.",
     ["move forward until you are zero point one meters from landmark one max five meters",
      "go forward until 10 cm from landmark 1 at most 5 meters"]),
    ("Turn right until you are 30 degrees from Landmark 2.",
     ["turn to the right until you are thirty degrees from landmark two"]),
    ("Say ''I would like to order a cup of coffee''",
     ['Say "I would like to order a cup of coffee"', "Say I would like to order a cup of coffee",
      "talk: I would like to order a cup of coffee."]),
    ("While landmark 1 is visible", ["while you can see landmark one", "while the sign 1 is seen"]),
    ("Turn until landmark 1 is ahead", ["turn until you are facing landmark 1",
                                        "turn until landmark one is straight ahead"]),
]


@pytest.mark.parametrize("original,variant",
                         [(o, v) for o, vs in PARAPHRASES for v in vs],
                         ids=[v for _, vs in PARAPHRASES for v in vs])
def test_paraphrases_parse_the_same(original, variant):
    a, b = parse(original), parse(variant)
    assert a.understood and b.understood
    assert (a.kind, a.action, a.until, a.condition) == (b.kind, b.action, b.until, b.condition)


# --- the paper's figures -------------------------------------------------------------------

def test_figure_5_actions():
    assert action_of("Move Forward until you are 0.1 meters from Landmark 1 max 5 meters.") == (
        move(5.0), Condition(1, Predicate.DISTANCE, 0.1))
    assert action_of("Turn right until you are 30 degrees from Landmark 2.") == (
        turn(-4 * math.pi), Condition(2, Predicate.ANGLE, math.radians(30)))
    assert action_of("Forward 5 meters") == (move(5.0), None)
    assert action_of("Turn left") == (turn(math.pi / 2), None)
    assert action_of("Say ''I would like to order a cup of coffee''") == (
        Say("I would like to order a cup of coffee"), None)


def test_figure_4_actions():
    # A closed-loop turn with no side is a search turn to the left, bounded by two full turns.
    assert action_of("Turn until landmark 1 is ahead") == (
        turn(4 * math.pi), Condition(1, Predicate.FACING))
    assert action_of("Forward until 0.5 meters from Landmark 1 max 0.2 meters") == (
        move(0.2), Condition(1, Predicate.DISTANCE, 0.5))


def test_the_papers_limit_it_is_5_more_meters_away_is_not_understood():
    command = parse("it is 5 more meters away")
    assert not command.understood
    assert command.reply == replies.NOT_UNDERSTOOD
    assert "no action keyword" in command.reason


def test_figure_7_descriptions():
    assert replies.sentence(replies.describe(move(5.0))) == "Go forward for 5 meters."
    assert parse("Revert.").kind == CommandKind.REVERT
    assert parse("Confirm").kind == CommandKind.CONFIRM
    assert ("Action revised. The new action is " + replies.describe(action_of("Forward 6 meters")[0])
            + ".") == "Action revised. The new action is go forward for 6 meters."


# --- motion keywords, directions, units, defaults ------------------------------------------

@pytest.mark.parametrize("text,expected", [
    ("forward 2 meters", move(2.0)),
    ("forwards 2 meter", move(2.0)),
    ("go straight 2 metres", move(2.0)),
    ("move 2 meters", move(2.0)),  # go / move alone mean forward
    ("go 2 meters", move(2.0)),
    ("backward 2 meters", move(-2.0)),
    ("go back 30 cm", move(-0.3)),
    ("move backwards one and a half meters", move(-1.5)),
    ("forward half a meter", move(0.5)),
    ("forward 5", move(5.0)),  # meters are the default unit
    ("forward 25 centimeters", move(0.25)),
    ("turn left", turn(math.pi / 2)),  # a turn without an angle turns 90 degrees
    ("turn right", turn(-math.pi / 2)),
    ("turn", turn(math.pi / 2)),
    ("turn left 45 degrees", turn(math.radians(45))),
    ("turn 45 degrees to the left", turn(math.radians(45))),
    ("turn right one hundred and twenty degrees", turn(-math.radians(120))),
    ("turn left 1.5 radians", turn(1.5)),
    ("turn right 1 radian", turn(-1.0)),
    ("turn left forty five", turn(math.radians(45))),  # degrees are the default
    ("turn around", turn(math.pi)),
], ids=lambda v: v if isinstance(v, str) else "")
def test_open_loop_motions(text, expected):
    assert action_of(text) == (expected, None)


def test_closed_loop_bounds_default_to_the_documented_constants():
    assert keywords.CLOSED_LOOP_MOVE_BOUND_M == 10.0
    assert keywords.CLOSED_LOOP_TURN_BOUND_RAD == 4 * math.pi
    assert action_of("forward until you see landmark 1")[0] == move(10.0)
    assert action_of("go back until you see landmark 1")[0] == move(-10.0)
    assert action_of("turn right until you see landmark 1")[0] == turn(-4 * math.pi)
    assert action_of("turn left until you see landmark 1 max 180 degrees")[0] == turn(math.pi)
    assert action_of("forward until you see landmark 1 maximum 300 cm")[0] == move(3.0)


@pytest.mark.parametrize("text,reason", [
    ("forward", "forward needs a distance"),
    ("go backward", "backward needs a distance"),
    ("forward 0 meters", "above zero"),
    ("forward 5 degrees", "meters, not degrees"),
    ("turn left 2 meters", "not meters"),
    ("move left 2 meters", "turn left or turn right"),
    ("forward until landmark", "a landmark needs its number"),
    ("forward until you are close", "which landmark"),
    ("turn until", "which landmark"),
    ("say", "say needs the text"),
    ("say ''", "say needs the text"),
    ("if", "if needs a condition"),
    ("while it is dark", "while needs a condition"),
    ("do while", "do while needs a condition"),
    ("save", "save needs a task name"),
    ("load the task", "load needs a task name"),
    ("run", "run needs a task name"),
    ("load their", "load needs a task name"),  # "hello there" heard as "the load their"
    ("run those please", "run needs a task name"),
    ("", "no action keyword"),
    ("hello robot", "no action keyword"),
])
def test_not_understood_says_what_is_missing(text, reason):
    command = parse(text)
    assert not command.understood
    assert reason in command.reason
    assert command.to_dict() == {"understood": False, "reply": replies.NOT_UNDERSTOOD,
                                 "reason": command.reason, "text": text}


# --- conditions ----------------------------------------------------------------------------

@pytest.mark.parametrize("text,condition", [
    ("if landmark 3 is visible", Condition(3, Predicate.VISIBLE)),
    ("if landmark 3 is seen", Condition(3, Predicate.VISIBLE)),
    ("if you see landmark three", Condition(3, Predicate.VISIBLE)),
    ("if landmark 3", Condition(3, Predicate.VISIBLE)),  # visibility is the default
    ("if landmark 3 is not visible", Condition(3, Predicate.VISIBLE, None, True)),
    ("if landmark 3 isn't visible", Condition(3, Predicate.VISIBLE, None, True)),
    ("if you cannot see landmark 3", Condition(3, Predicate.VISIBLE, None, True)),
    ("if landmark 3 is invisible", Condition(3, Predicate.VISIBLE, None, True)),
    ("if you are 2 meters from landmark 12", Condition(12, Predicate.DISTANCE, 2.0)),
    ("if you are 50 cm from landmark 1", Condition(1, Predicate.DISTANCE, 0.5)),
    ("if you are 30 degrees from landmark 2", Condition(2, Predicate.ANGLE, math.radians(30))),
    ("if landmark 2 is ahead", Condition(2, Predicate.FACING)),
    ("if you are facing landmark number 2", Condition(2, Predicate.FACING)),
    ("if landmark 2 is in front", Condition(2, Predicate.FACING)),
    ("while marker 7 is visible", Condition(7, Predicate.VISIBLE)),
    ("while tag seven is no longer seen", Condition(7, Predicate.VISIBLE, None, True)),
])
def test_conditions(text, condition):
    command = parse(text)
    assert command.understood, command.reason
    assert command.condition == condition


def test_closed_loop_conditions():
    assert action_of("forward until you see landmark 4")[1] == Condition(4, Predicate.VISIBLE)
    assert action_of("turn until you see landmark 4")[1] == Condition(4, Predicate.VISIBLE)
    assert action_of("back up until landmark 4 is not visible")[1] == Condition(
        4, Predicate.VISIBLE, None, True)
    # In a turn, a bare number in the condition is an angle (degrees).
    assert action_of("turn right until you are 30 from landmark 2")[1] == Condition(
        2, Predicate.ANGLE, math.radians(30))
    assert action_of("turn until you are facing landmark 1")[1] == Condition(1, Predicate.FACING)


# --- block, task and correction keywords ---------------------------------------------------

@pytest.mark.parametrize("text,kind,block", [
    ("End If", CommandKind.END, Block.IF),
    ("end else", CommandKind.END, Block.ELSE),
    ("End Loop", CommandKind.END, Block.LOOP),
    ("end while", CommandKind.END, Block.LOOP),
    ("end the loop", CommandKind.END, Block.LOOP),
    ("end do", CommandKind.END, Block.DO),
    ("end", CommandKind.END, None),
    ("nothing", CommandKind.END, None),
    ("else", CommandKind.ELSE, None),
    ("otherwise", CommandKind.ELSE, None),
    ("do", CommandKind.DO, None),
    ("do the following", CommandKind.DO, None),
    ("repeat", CommandKind.DO, None),
    ("Shutdown", CommandKind.SHUTDOWN, None),
    ("shut down", CommandKind.SHUTDOWN, None),
    ("Stop", CommandKind.STOP, None),
    ("confirm", CommandKind.CONFIRM, None),
    ("confirmed", CommandKind.CONFIRM, None),
    ("revert", CommandKind.REVERT, None),
    ("cancel", CommandKind.CANCEL, None),
    ("undo that", CommandKind.CANCEL, None),
])
def test_keyword_commands(text, kind, block):
    command = parse(text)
    assert (command.understood, command.kind, command.block) == (True, kind, block)


def test_do_while_and_repeat_while_carry_their_condition():
    for text in ("do while landmark 2 is visible", "repeat while landmark two is seen"):
        command = parse(text)
        assert command.kind == CommandKind.DO_WHILE
        assert command.condition == Condition(2, Predicate.VISIBLE)


def test_shutdown_is_an_action():
    assert parse("shutdown").action == Shutdown()


@pytest.mark.parametrize("text,kind,name", [
    ("save get coffee", CommandKind.SAVE, "get coffee"),
    ("Save Get Coffee.", CommandKind.SAVE, "get coffee"),
    ("save as get coffee", CommandKind.SAVE, "get coffee"),
    ("save the task as get coffee", CommandKind.SAVE, "get coffee"),
    ("please save this task as follow the sign", CommandKind.SAVE, "follow the sign"),
    ("load get coffee", CommandKind.LOAD, "get coffee"),
    ("load the get coffee task", CommandKind.LOAD, "get coffee"),
    ("run follow the sign", CommandKind.RUN, "follow the sign"),
    ("run task 2", CommandKind.RUN, "2"),
    ("correct get coffee", CommandKind.CORRECT, "get coffee"),
    ("please correct the task follow the sign", CommandKind.CORRECT, "follow the sign"),
])
def test_task_names_are_the_rest_of_the_utterance(text, kind, name):
    command = parse(text)
    assert (command.kind, command.name) == (kind, name)


RUN_IT = ["run it", "do it", "start", "run this task now", "please run it", "Run it!",
          "do that", "start the task now", "please start this task", "start now"]


@pytest.mark.parametrize("text", RUN_IT)
def test_run_it_runs_the_task_just_taught(text):
    command = parse(text)
    assert (command.understood, command.kind, command.name) == (True, CommandKind.RUN_IT, None)


@pytest.mark.parametrize("text,kind", [
    ("do", CommandKind.DO), ("do the following", CommandKind.DO), ("do now", CommandKind.DO),
    ("run get coffee", CommandKind.RUN), ("start get coffee", CommandKind.RUN),
    ("run this task called get coffee", CommandKind.RUN),
])
def test_a_run_verb_with_a_name_or_a_do_loop_is_not_run_it(text, kind):
    assert parse(text).kind == kind


@pytest.mark.parametrize("text", ["run", "run now", "run their", "run the", "correct",
                                  "correction mode"])
def test_a_task_word_without_a_name_is_not_understood(text):
    assert not parse(text).understood


CORRECT = ["correct get coffee", "please correct get coffee", "correction mode for get coffee",
           "correction of get coffee", "correction get coffee", "correction mode get coffee",
           "Correct mode for get coffee.", "please correct the task get coffee"]


@pytest.mark.parametrize("text", CORRECT)
def test_every_correction_phrasing_names_the_task(text):
    command = parse(text)
    assert (command.kind, command.name) == (CommandKind.CORRECT, "get coffee")
    assert Command.from_dict(command.to_dict()) == command

def test_say_keeps_the_free_text_even_with_keywords_in_it():
    assert action_of("say turn left until you stop")[0] == Say("turn left until you stop")
    assert action_of("Say: Hello, World!")[0] == Say("Hello, World!")


def test_the_first_command_keyword_decides():
    assert parse("move forward until you see landmark 1 and stop").until == Condition(
        1, Predicate.VISIBLE)


# --- wire format ---------------------------------------------------------------------------

def test_wire_format_of_an_action():
    data = parse("Forward 5 meters").to_dict()
    assert data == {"understood": True, "kind": "action",
                    "vertex": {"type": "Do", "action": {"primitive": "move", "dx": 5.0, "dy": 0.0,
                                                        "dtheta": 0.0, "vt": 0.5, "vr": 0.5}},
                    "reply": "I will go forward for 5 meters.", "text": "Forward 5 meters"}


def test_wire_format_of_a_closed_loop_action_and_a_condition():
    data = parse("Move Forward until you are 0.1 meters from Landmark 1 max 5 meters.").to_dict()
    assert data["vertex"]["type"] == "DoUntil"
    assert data["vertex"]["action"]["dx"] == 5.0  # the bound, as in Figure 5b
    assert data["vertex"]["until"] == {"landmark": 1, "predicate": "distance", "value": 0.1,
                                       "negate": False}
    data = parse("if landmark 3 is not visible").to_dict()
    assert data["condition"] == {"landmark": 3, "predicate": "visible", "value": None,
                                 "negate": True}
    assert data["reply"] == "What should I do if Landmark 3 is not seen?"


ROUND_TRIP = ["Forward 5 meters", "turn right until you are 30 degrees from landmark 2",
              "say hello", "if landmark 3 is visible", "while landmark 1 is seen", "do",
              "do while landmark 2 is not visible", "else", "end if", "end loop", "nothing",
              "save get coffee", "load get coffee", "run get coffee", "shutdown", "stop",
              "confirm", "revert", "undo", "gibberish"]


@pytest.mark.parametrize("text", ROUND_TRIP)
def test_wire_format_round_trips(text):
    command = parse(text)
    assert Command.from_dict(json.loads(json.dumps(command.to_dict()))) == command


@pytest.mark.parametrize("data,message", [
    ([], "JSON object"),
    ({"understood": "yes"}, "understood"),
    ({"understood": True, "kind": "dance"}, "unknown kind"),
    ({"understood": True, "kind": "action"}, "vertex"),
    ({"understood": True, "kind": "action",
      "vertex": {"type": "Do", "action": {"primitive": "eval", "code": "__import__('os')"}}},
     "primitive"),
    ({"understood": True, "kind": "action",
      "vertex": {"type": "Do", "action": {"primitive": "move", "dx": "1"}}}, "dx"),
    ({"understood": True, "kind": "if"}, "condition"),
    ({"understood": True, "kind": "if",
      "condition": {"landmark": 1, "predicate": "visible", "negate": "no"}}, "negate"),
    ({"understood": True, "kind": "save"}, "name"),
    # out of the task language's ranges (graph/limits.py), and text that is not printable
    ({"understood": True, "kind": "action",
      "vertex": {"type": "Do", "action": {"primitive": "move", "dx": 1e20, "dy": 0, "dtheta": 0,
                                          "vt": 0.5, "vr": 0.5}}},
     r"action\.dx: 1e\+20 is out of range; allowed: -100 to 100 m"),
    ({"understood": True, "kind": "action",
      "vertex": {"type": "Do", "action": {"primitive": "move", "dx": 1, "dy": 0, "dtheta": 0,
                                          "vt": 0, "vr": 0.5}}}, r"action\.vt: is 0 m/s"),
    ({"understood": True, "kind": "if",
      "condition": {"landmark": 10 ** 400, "predicate": "visible"}},
     r"landmark: 100000\.\.\.000 \(401 digits\) is out of range; allowed: 0 to 999"),
    ({"understood": True, "kind": "if",
      "condition": {"landmark": 1, "predicate": "distance", "value": float("nan")}},
     "value: nan is out of range"),
    ({"understood": True, "kind": "action",
      "vertex": {"type": "Do", "action": {"primitive": "say", "text": "hi \ud800"}}},
     "text: holds a lone surrogate U\\+D800"),
    ({"understood": True, "kind": "save", "name": "get\x1b[2Jcoffee"}, "control character"),
])
def test_bad_wire_commands_are_rejected_with_a_reason(data, message):
    with pytest.raises(ParseError, match=message):
        Command.from_dict(data)


# --- robustness and the vocabulary table ----------------------------------------------------

@settings(max_examples=400, deadline=None)
@given(st.text())
def test_random_strings_never_raise(text):
    command = parse(text)
    assert isinstance(command.understood, bool)
    json.dumps(command.to_dict())


@settings(max_examples=400, deadline=None)
@given(st.lists(st.sampled_from(keywords.grammar_phrases() + ["0.1", "5", "'", "°", "-3", "."]),
                max_size=14))
def test_random_keyword_salads_never_raise(words):
    command = parse(" ".join(words))
    assert Command.from_dict(command.to_dict()) == command


def test_grammar_phrases_cover_the_vocabulary_table():
    phrases = set(keywords.grammar_phrases())
    assert set(keywords.WORDS) <= phrases
    assert {" ".join(p) for p in keywords.PHRASES} <= phrases
    assert set(keywords.DISTANCE_UNITS_M) | set(keywords.ANGLE_UNITS_RAD) <= phrases
    assert {"forty", "hundred", "point", "until you are", "end if", "do while"} <= phrases
    assert phrases == set(sorted(phrases))  # no duplicates come back
