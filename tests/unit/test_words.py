"""The words people use beyond the paper's keywords: direction words, motion verbs, units that
are converted, and the words that would change a command, which are asked about, never dropped."""

import math

import pytest

from graph.vertices import Move
from nlu import keywords, replies
from nlu.parser import CommandKind, parse
from voice import fsg

FORWARD = (keywords.FORWARD_VT_MPS, keywords.FORWARD_VR_RADPS)
TURN = (keywords.TURN_VT_MPS, keywords.TURN_VR_RADPS)


def forward(dx):
    return Move(dx, 0.0, 0.0, *FORWARD)


def turn(degrees):
    return Move(0.0, 0.0, math.radians(degrees), *TURN)


def action(text):
    command = parse(text)
    assert command.understood and command.kind == CommandKind.ACTION, command
    return command.action


@pytest.mark.parametrize("text, expected", [
    ("turn 90 degrees clockwise", turn(-90)),  # was taught as a left turn
    ("turn clockwise", turn(-90)),
    ("rotate 45 degrees counterclockwise", turn(45)),
    ("turn counter-clockwise 45 degrees", turn(45)),
    ("turn anticlockwise", turn(90)),
    ("turn anti-clockwise 30 degrees", turn(30)),
    ("spin around", turn(180)),
    ("spin right 60 degrees", turn(-60)),
    ("pivot to your left", turn(90)),
    ("head forward 3 meters", forward(3.0)),
    ("drive 2 meters", forward(2.0)),
    ("back up 2 meters", forward(-2.0)),
    ("reverse 1 meter", forward(-1.0)),
    ("retreat half a meter", forward(-0.5)),
    ("advance 4 meters", forward(4.0)),
    ("walk forward 1 meter", forward(1.0)),
    ("go ahead 2 meters", forward(2.0)),
])
def test_direction_words_and_motion_verbs(text, expected):
    assert action(text) == expected


def test_turn_90_degrees_clockwise_is_a_right_turn():
    command = parse("turn 90 degrees clockwise")
    assert command.action.dtheta < 0
    assert command.reply == "I will turn right for 90 degrees."


@pytest.mark.parametrize("text, dx", [
    ("forward 3 feet", 3 * 0.3048), ("move forward 10 feet", 10 * 0.3048),
    ("forward one foot", 0.3048), ("forward 20 inches", 20 * 0.0254),
    ("forward 2 yards", 2 * 0.9144), ("backward 500 millimeters", -0.5),
])
def test_units_are_converted_and_the_robot_says_meters(text, dx):
    command = parse(text)
    assert command.action.dx == pytest.approx(dx)
    assert command.reply == f"I will go {'forward' if dx > 0 else 'backward'} for " \
                            f"{replies.meters(dx)}."


def test_turns_in_revolutions():
    assert action("turn left 1 revolution").dtheta == pytest.approx(2 * math.pi)


@pytest.mark.parametrize("text, reply", [
    ("don't turn left", replies.negation("don't")),
    ("do not stop", replies.negation("do not")),
    ("never say hello", replies.negation("never")),
    ("please don't go forward 2 meters", replies.negation("don't")),
    ("forward 5 seconds", replies.unsupported_unit("seconds", "meters", "forward 2 meters")),
    ("forward 10 steps", replies.unsupported_unit("steps", "meters", "forward 2 meters")),
    ("turn left 2 times", replies.unsupported_unit("times", "degrees", "turn left 90 degrees")),
    ("turn left 90 degrees clockwise", replies.which_way_to_turn(["left", "clockwise"])),
    ("turn right and left", replies.which_way_to_turn(["right", "left"])),
    ("forward 2 meters to the left", replies.straight_only("left")),
    ("go forward 2 meters and come back", replies.WHICH_WAY_TO_GO),
    ("if landmark 1 is visible and landmark 2 is visible", replies.ONE_LANDMARK),
])
def test_a_word_that_would_change_the_command_is_asked_about(text, reply):
    command = parse(text)
    assert not command.understood
    assert command.reply == reply
    assert command.reason


def test_a_negation_inside_a_condition_or_a_say_text_is_kept():
    assert parse("if landmark 3 is not visible").condition.negate
    assert parse("turn until you no longer see landmark 2").until.negate
    assert parse("say don't worry").action.text == "don't worry"


@pytest.mark.parametrize("sentence", [
    "turn ninety degrees clockwise", "turn counter clockwise forty five degrees",
    "rotate left thirty degrees", "spin around", "back up two meters", "forward three feet",
    "head forward two meters",
])
def test_the_grammar_hears_the_new_words(sentence):
    strict = fsg.command_continuations().fsa
    assert strict.accepts(sentence) is not None
    assert parse(sentence).understood


def test_every_new_word_is_in_the_grammar_from_the_one_table():
    words = fsg.compile_grammar(fsg.command_grammar()).words()
    for word in ("clockwise", "counterclockwise", "anticlockwise", "spin", "head", "feet",
                 "inches", "then", "after", "describe", "try", "step", "delete", "change"):
        assert word in words, word
    phrases = keywords.grammar_phrases()
    assert "and then" in phrases and "after that" in phrases


@pytest.mark.parametrize("sentence", [
    "don't turn left", "never say hello", "do not go forward two meters",
    "forward five seconds", "turn left ten steps",
])
def test_the_grammar_hears_what_is_asked_about_so_speech_never_drops_it(sentence):
    # heard as said, the parser asks; a grammar without them would force "forward five meters"
    strict = fsg.command_continuations().fsa
    assert strict.accepts(sentence) is not None
    assert not parse(sentence).understood
