"""Several steps in one utterance: the parser's split, the wire format, the dialogue that teaches
and confirms them in order (undo takes back the whole utterance), and the speech grammar."""

import json
import math

import pytest

from graph.vertices import Condition, Move, Predicate, Say
from nlu import keywords, replies
from nlu.dialogue import Dialogue
from nlu.parser import Block, Command, CommandKind, parse
from voice import fsg

FORWARD = (keywords.FORWARD_VT_MPS, keywords.FORWARD_VR_RADPS)
TURN = (keywords.TURN_VT_MPS, keywords.TURN_VR_RADPS)


def forward(dx):
    return Move(dx, 0.0, 0.0, *FORWARD)


def turn(degrees):
    return Move(0.0, 0.0, math.radians(degrees), *TURN)


def steps_of(text):
    command = parse(text)
    assert command.understood and command.kind == CommandKind.SEQUENCE, command
    return [(s.kind, s.action) if s.action is not None else (s.kind, s.condition or s.block
                                                             or s.name)
            for s in command.steps]


# --- the split -----------------------------------------------------------------------------

@pytest.mark.parametrize("text, expected", [
    ("forward 2 meters then turn left", [forward(2.0), turn(90)]),
    ("Go forward 2 meters and turn right 30 degrees", [forward(2.0), turn(-30)]),
    ("forward 2 meters and then turn left after that forward 1 meter",
     [forward(2.0), turn(90), forward(1.0)]),
    ("turn left one hundred and twenty degrees and forward 2 meters", [turn(120), forward(2.0)]),
    ("please go forward 2 meters, and then can you turn around", [forward(2.0), turn(180)]),
    ("turn left and say hello", [turn(90), Say("hello")]),
])
def test_an_utterance_is_split_at_then_and_at_and_between_whole_commands(text, expected):
    assert [action for _, action in steps_of(text)] == expected


def test_each_step_keeps_its_own_words():
    command = parse("Forward 2 meters, then turn left.")
    assert [s.text for s in command.steps] == ["Forward 2 meters", "turn left."]
    assert command.text == "Forward 2 meters, then turn left."


@pytest.mark.parametrize("text, action", [
    ("turn right one hundred and twenty degrees", turn(-120)),  # "and" inside a number
    ("go forward one and a half meters", forward(1.5)),
    ("move forward until you see landmark 1 and stop", None),  # "and stop" ends no step
])
def test_and_inside_one_command_splits_nothing(text, action):
    command = parse(text)
    assert command.understood and command.kind == CommandKind.ACTION
    if action is not None:
        assert command.action == action
    else:
        assert command.until == Condition(1, Predicate.VISIBLE)


def test_a_say_text_ends_only_before_then_and_a_whole_command():
    assert steps_of("say hello and then stop") == [(CommandKind.ACTION, Say("hello")),
                                                   (CommandKind.STOP, None)]
    assert steps_of("say hello, then turn left") == [(CommandKind.ACTION, Say("hello")),
                                                     (CommandKind.ACTION, turn(90))]
    # a plain "and", or "then" before words that are no command, is part of the text
    assert parse("say salt and pepper").action == Say("salt and pepper")
    assert parse("say hello and turn left").action == Say("hello and turn left")
    assert parse("say first this then that").action == Say("first this then that")
    assert parse("say I will come then").action == Say("I will come then")


def test_blocks_are_steps_of_a_sequence():
    assert steps_of("if landmark 3 is visible then say hello") == [
        (CommandKind.IF, Condition(3, Predicate.VISIBLE)), (CommandKind.ACTION, Say("hello"))]
    assert steps_of("say hello then end if") == [(CommandKind.ACTION, Say("hello")),
                                                 (CommandKind.END, Block.IF)]
    assert parse("if landmark 3 is visible then say hello").reply == \
        "If Landmark 3 is seen, I will say hello."


@pytest.mark.parametrize("text, reply", [
    ("forward 2 meters then blah blah", replies.part_not_understood("blah blah")),
    ("turn left and go forward", replies.part_not_understood("go forward")),
    ("forward 2 meters then forward 500 meters", replies.too_far("forward")),
    ("forward 2 meters then run get coffee", replies.on_its_own("run get coffee")),
    ("forward 2 meters then undo", replies.on_its_own("undo")),
    ("stop then forward 2 meters", replies.STOP_LAST),
])
def test_a_part_that_is_not_a_step_makes_the_whole_utterance_not_understood(text, reply):
    command = parse(text)
    assert not command.understood
    assert command.reply == reply
    assert command.reason


def test_the_wire_format_lists_the_commands_and_a_single_command_keeps_its_own():
    data = parse("forward 2 meters then turn left").to_dict()
    assert data["kind"] == "sequence" and data["understood"] is True
    assert [c["kind"] for c in data["commands"]] == ["action", "action"]
    assert data["commands"][0] == parse("forward 2 meters").to_dict()
    assert data["reply"] == "I will go forward for 2 meters, then turn left for 90 degrees."
    assert data["text"] == "forward 2 meters then turn left"
    assert set(data) == {"understood", "kind", "commands", "reply", "text"}
    assert "commands" not in parse("forward 2 meters").to_dict()
    for text in ("forward 2 meters then turn left", "say hello and then stop",
                 "if landmark 3 is visible then say hello and then end if"):
        command = parse(text)
        assert Command.from_dict(json.loads(json.dumps(command.to_dict()))) == command


def test_the_wire_format_refuses_a_sequence_of_one_or_of_what_cannot_be_a_step():
    one = parse("forward 2 meters then turn left").to_dict()
    one["commands"] = one["commands"][:1]
    with pytest.raises(Exception, match="two or more"):
        Command.from_dict(one)
    bad = parse("forward 2 meters then turn left").to_dict()
    bad["commands"][1] = parse("run get coffee").to_dict()
    with pytest.raises(Exception, match="a sequence holds only"):
        Command.from_dict(bad)


# --- the dialogue --------------------------------------------------------------------------

def test_the_dialogue_confirms_every_step_in_order():
    dialogue = Dialogue()
    turn_ = dialogue.hear("forward 2 meters then turn left")
    assert turn_.reply == ("I will go forward for 2 meters, then turn left for 90 degrees. "
                           "What should I do next?")
    assert turn_.changed
    assert [v.action for v in dialogue.graph.vertices] == [forward(2.0), turn(90)]


def test_undo_takes_back_the_whole_utterance():
    dialogue = Dialogue()
    dialogue.hear("say hi")
    dialogue.hear("go forward 2 meters and turn right 30 degrees")
    reply = dialogue.hear("undo").reply
    assert reply == ("I removed the last 2 steps: go forward for 2 meters, turn right for 30 "
                     "degrees. What should I do next?")
    assert [v.action for v in dialogue.graph.vertices] == [Say("hi")]
    assert dialogue.hear("undo").reply.startswith("I removed the last step: say hi.")


def test_a_block_opened_last_is_asked_about_and_closed_later():
    dialogue = Dialogue()
    assert dialogue.hear("forward 5 meters and turn left, then if landmark 3 is visible").reply \
        == ("I will go forward for 5 meters, then turn left for 90 degrees. "
            "What should I do if Landmark 3 is seen?")
    assert dialogue.hear("say hello and then end if").reply == \
        "I will say hello. What should I do in the other case?"
    assert dialogue.hear("shutdown and then stop").reply == \
        "I will shut down. OK, the instruction is finished, with 5 steps. Say save NAME to keep it."
    assert dialogue.done


def test_a_refused_step_takes_back_the_steps_before_it():
    dialogue = Dialogue()
    dialogue.hear("say hi")
    turn_ = dialogue.hear("forward 2 meters then end if")
    assert not turn_.changed
    assert turn_.reply.startswith(replies.SEQUENCE_REFUSED + " There is no open if")
    assert [v.action for v in dialogue.graph.vertices] == [Say("hi")]
    assert dialogue.hear("undo").reply.startswith("I removed the last step: say hi.")


def test_save_in_a_sequence_saves_the_steps_before_it(tmp_path):
    from graph.store import TaskLibrary

    library = TaskLibrary(tmp_path)
    dialogue = Dialogue(library)
    turn_ = dialogue.hear("forward 2 meters then save it as jog")
    assert turn_.reply == ("I will go forward for 2 meters. I saved the task as jog. "
                           "What should I do next?")
    assert turn_.saved is not None
    assert [v.action for v in library.load("jog").vertices] == [forward(2.0)]


# --- the speech grammar --------------------------------------------------------------------

@pytest.fixture(scope="module")
def strict():
    return fsg.compile_grammar(fsg.command_grammar(commands_only=True))


@pytest.mark.parametrize("sentence", [
    "forward two meters then turn left", "go forward two meters and turn right thirty degrees",
    "say hello and then stop", "if landmark three is visible then say hello",
    "forward five meters and then turn left after that forward one meter",
])
def test_the_grammar_hears_several_steps(strict, sentence):
    assert strict.accepts(sentence) is not None
    assert parse(sentence).kind == CommandKind.SEQUENCE


def test_a_step_is_likelier_alone_than_followed_by_another(strict):
    assert strict.accepts("forward two meters") < strict.accepts("forward two meters then turn left")


def test_a_finished_command_waits_for_a_next_step_only_once_a_separator_is_said():
    assert not fsg.command_continues("forward five meters")
    assert fsg.command_finished("forward five meters")
    for text in ("forward five meters then", "forward five meters and then",
                 "forward five meters and", "turn left after"):
        assert fsg.command_continues(text), text


def test_sequences_that_differ_in_a_number_are_asked_about():
    from nlu.ranking import askable

    two, three = parse("forward two meters then turn left"), parse("forward three meters then "
                                                                    "turn left")
    assert askable(two, three)
    assert not askable(two, parse("forward two meters then turn right"))
    dialogue = Dialogue()
    turn_ = dialogue.hear(two.text, two, options=[two, three])
    assert (turn_.reply, turn_.choices) == ("Did you say 2 or 3 meters?", ("2 meters", "3 meters"))
    assert dialogue.hear("three").reply == ("I will go forward for 3 meters, then turn left for "
                                            "90 degrees. What should I do next?")


def test_a_fragment_after_a_sequence_amends_its_last_step():
    dialogue = Dialogue(clock=lambda: 0.0)
    dialogue.hear("forward 2 meters then turn right")
    turn_ = dialogue.hear("sixty degrees")
    assert turn_.amended
    assert turn_.reply == ("I will go forward for 2 meters, then turn right for 60 degrees. "
                           "What should I do next?")
    assert [v.action for v in dialogue.graph.vertices] == [forward(2.0), turn(-60)]
    assert dialogue.hear("undo").reply.startswith("I removed the last 2 steps:")
    assert dialogue.graph.vertices == ()
