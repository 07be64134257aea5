"""The saved-task commands: "what does NAME do", "try NAME", "in NAME, after step 3, add ...",
"go to step 5", "run NAME on ROBOT": their parse, wire format and grammar, the dialogue that
answers them (describe, edit saved as a new version, the dry-run and robot callbacks), and the
same typed through `teachbot parse` / `teachbot teach`."""

import json
import math

import pytest

from cli.demo import GET_COFFEE
from cli.main import main
from graph.describe import describe
from graph.store import TaskLibrary
from graph.vertices import Condition, Move, Predicate, Say
from nlu import keywords, replies
from nlu.dialogue import Dialogue
from nlu.parser import Command, CommandKind, EditOp, parse, robot_name
from voice import fsg

ROBOTS = ("cobot1", "cobot2")
TURN = (keywords.TURN_VT_MPS, keywords.TURN_VR_RADPS)


@pytest.fixture
def library(tmp_path):
    library = TaskLibrary(tmp_path)
    dialogue = Dialogue(library, name="get coffee")
    for text in GET_COFFEE:
        dialogue.hear(text)
    assert library.names() == ["get coffee"]
    return library


# --- the parse -----------------------------------------------------------------------------

@pytest.mark.parametrize("text", [
    "what does get coffee do", "What does get coffee do?", "describe get coffee",
    "what is get coffee", "describe the task get coffee", "explain get coffee please",
    "tell me about get coffee",
])
def test_describe_phrasings(text):
    command = parse(text)
    assert (command.kind, command.name) == (CommandKind.DESCRIBE, "get coffee")


@pytest.mark.parametrize("text, robot", [
    ("try get coffee", None), ("dry run get coffee", None), ("what would get coffee do", None),
    ("try get coffee on cobot two", "cobot2"), ("dry run get coffee on Cobot 1", "cobot1"),
])
def test_dry_run_phrasings_and_the_robot(text, robot):
    command = parse(text, robots=ROBOTS)
    assert (command.kind, command.name, command.robot) == (CommandKind.DRY_RUN, "get coffee",
                                                           robot)


def test_try_before_a_command_is_the_command():
    assert parse("try to go forward 2 meters").kind == CommandKind.ACTION


def test_run_on_a_known_robot_and_on_an_unknown_one():
    command = parse("run get coffee on cobot 2", robots=ROBOTS)
    assert (command.kind, command.name, command.robot) == (CommandKind.RUN, "get coffee",
                                                           "cobot2")
    assert command.reply == "I will run get coffee on cobot2."
    unknown = parse("run get coffee on cobot 7", robots=ROBOTS)
    assert (unknown.name, unknown.robot) == ("get coffee on cobot 7", None)
    assert parse("run get coffee on cobot 2").robot is None  # no robot names given


@pytest.mark.parametrize("spoken, robot", [
    (["cobot", "two"], "cobot2"), (["cobot", "2"], "cobot2"), (["cobot2"], "cobot2"),
    (["cobot", "one"], "cobot1"), (["cobot", "three"], None), (["two"], None),
])
def test_robot_names_are_matched_with_number_words_as_digits(spoken, robot):
    assert robot_name(spoken, ("cobot1", "Cobot-2".lower().replace("-", ""))) == robot


@pytest.mark.parametrize("text, op, step, new", [
    ("in get coffee, after step 3, add turn left", EditOp.INSERT_AFTER, 3,
     Move(0.0, 0.0, math.radians(90), *TURN)),
    ("in get coffee after step three add say hello", EditOp.INSERT_AFTER, 3, Say("hello")),
    ("in get coffee, before step 2, add say hi", EditOp.INSERT_BEFORE, 2, Say("hi")),
    ("in get coffee, add say hi before step 2", EditOp.INSERT_BEFORE, 2, Say("hi")),
    ("in get coffee, delete step 2", EditOp.DELETE, 2, None),
    ("in get coffee remove step two", EditOp.DELETE, 2, None),
    ("in get coffee, change step 3 to forward 6 meters", EditOp.REPLACE, 3,
     Move(6.0, 0.0, 0.0, keywords.FORWARD_VT_MPS, keywords.FORWARD_VR_RADPS)),
])
def test_edit_phrasings(text, op, step, new):
    command = parse(text)
    assert (command.kind, command.name) == (CommandKind.EDIT, "get coffee")
    assert (command.edit.op, command.edit.step) == (op, step)
    assert (command.edit.command.action if command.edit.command else None) == new
    assert Command.from_dict(json.loads(json.dumps(command.to_dict()))) == command


def test_an_edit_without_a_task_and_with_a_check_or_several_steps():
    command = parse("delete step 4")
    assert (command.kind, command.name, command.edit.op) == (CommandKind.EDIT, None,
                                                             EditOp.DELETE)
    check = parse("in get coffee, change step 5 to if landmark 2 is visible").edit.command
    assert (check.kind, check.condition) == (CommandKind.IF, Condition(2, Predicate.VISIBLE))
    several = parse("in get coffee, after step 1, add turn left then say hi").edit.command
    assert several.kind == CommandKind.SEQUENCE and len(several.steps) == 2


@pytest.mark.parametrize("text, reply", [
    ("in get coffee, after step 0, add turn left", replies.STEP_NUMBER),
    ("in get coffee, after step 3, add blah", replies.edit_step_unknown("blah")),
    ("in get coffee, after step 3, add run get coffee", replies.edit_step_unknown(
        "run get coffee")),
    ("in get coffee, change step 1 to forward 500 meters", replies.too_far("forward")),
])
def test_an_edit_that_cannot_be_done_is_not_understood(text, reply):
    command = parse(text)
    assert not command.understood and command.reply == reply


def test_go_to_step():
    for text in ("go to step 5", "go back to step five", "jump to step 5 please"):
        command = parse(text)
        assert (command.kind, command.step) == (CommandKind.GOTO_STEP, 5), text
    assert parse("go to step 5").to_dict()["step"] == 5
    assert not parse("go to step 0").understood


@pytest.mark.parametrize("sentence", [
    "what does get coffee do", "describe get coffee", "try get coffee",
    "what would get coffee do", "in get coffee after step three add turn left",
    "in get coffee delete step two", "change step three to forward six meters",
    "go to step five", "run get coffee on cobot two", "try get coffee on cobot one",
])
def test_the_grammar_hears_the_task_commands(sentence):
    grammar = fsg.compile_grammar(fsg.command_grammar(commands_only=True, robots=ROBOTS))
    assert grammar.accepts(sentence) is not None
    assert parse(sentence, robots=ROBOTS).understood


def test_spoken_robot_names():
    assert fsg.spoken_robot("cobot2") == "cobot two"
    assert fsg.spoken_robot("arm_12") == "arm twelve"


# --- the dialogue --------------------------------------------------------------------------

def test_describe_replies_with_the_saved_tasks_description(library):
    dialogue = Dialogue(library)
    expected = describe(library.load("get coffee"), name="get coffee").text
    assert dialogue.hear("what does get coffee do").reply == f"{expected} {replies.NEXT}"
    assert dialogue.hear("describe make tea").reply.startswith("I could not find the task "
                                                               "make tea")
    assert not dialogue.turns[-1].changed


def test_an_edit_is_saved_as_a_new_version_and_confirmed_with_the_step(library):
    dialogue = Dialogue(library)
    turn = dialogue.hear("in get coffee, after step 3, add turn left")
    assert turn.reply == (f"I added to get coffee: now step 4 is turn left for 90 degrees. "
                          f"{replies.EDIT_SAVED} {replies.NEXT}")
    assert len(library.versions("get coffee")) >= 1  # the old one is kept
    steps = describe(library.load("get coffee")).steps
    assert [s.text for s in steps[2:5]] == ["go forward for 5 meters", "turn left for 90 degrees",
                                            "turn left for 90 degrees"]
    turn = dialogue.hear("in get coffee, change step 3 to forward 6 meters")
    assert turn.reply.startswith("I changed get coffee: now step 3 is go forward for 6 meters.")
    turn = dialogue.hear("in get coffee, delete step 4")
    assert turn.reply.startswith("I deleted step 4 of get coffee: turn left for 90 degrees.")
    assert len(describe(library.load("get coffee")).steps) == len(steps) - 1
    assert dialogue.graph.vertices == ()  # the task being taught is untouched


def test_an_edit_that_breaks_or_misses_the_task_changes_nothing(library):
    before = library.load("get coffee")
    dialogue = Dialogue(library)
    reply = dialogue.hear("in get coffee, delete step 99").reply
    assert reply.startswith("I could not change get coffee:") and reply.endswith(replies.NEXT)
    assert dialogue.hear("delete step 2").reply == f"{replies.EDIT_WHICH_TASK} {replies.NEXT}"
    assert library.load("get coffee") == before


def test_the_task_being_taught_is_edited_once_it_is_finished(library):
    dialogue = Dialogue(library, name="get coffee")
    dialogue.hear("forward 1 meter")
    assert dialogue.hear("in get coffee, delete step 1").reply.startswith(
        "I am still being taught get coffee.")
    dialogue.hear("stop")  # saves the one-step task
    turn = dialogue.hear("in get coffee, after step 1, add say done")
    assert turn.reply == (f"I added to get coffee: now step 2 is say done. "
                          f"{replies.EDIT_SAVED}")
    assert turn.done


def test_dry_run_and_run_on_a_robot_go_to_the_assistants_callbacks(library):
    calls = []
    dialogue = Dialogue(library, robots=ROBOTS,
                        dry_runner=lambda name, robot: calls.append(("try", name, robot))
                        or "I would go forward.",
                        robot_runner=lambda name, robot: calls.append(("run", name, robot))
                        or "Running.")
    assert dialogue.hear("try get coffee").reply == "I would go forward."
    assert dialogue.hear("try get coffee on cobot two").reply == "I would go forward."
    assert dialogue.hear("run get coffee on cobot 1").reply == "Running."
    assert calls == [("try", "get coffee", None), ("try", "get coffee", "cobot2"),
                     ("run", "get coffee", "cobot1")]


def test_without_callbacks_the_robot_says_how(library):
    dialogue = Dialogue(library, robots=ROBOTS)
    assert dialogue.hear("try get coffee").reply == \
        f"{replies.cannot_dry_run('get coffee')} {replies.NEXT}"
    assert dialogue.hear("run get coffee on cobot2").reply == \
        f"{replies.cannot_run_on('get coffee', 'cobot2')} {replies.NEXT}"
    assert dialogue.hear("go to step 3").reply == f"{replies.GOTO_ONLY_CORRECTING} {replies.NEXT}"


# --- typed -----------------------------------------------------------------------------------

def test_parse_prints_the_new_kinds(capsys):
    assert main(["parse", "--robot", "cobot2", "forward 2 meters then turn left",
                 "what does get coffee do", "in get coffee, delete step 2",
                 "run get coffee on cobot two", "turn 90 degrees clockwise"]) == 0
    sequence, question, edit, run, turn = map(json.loads, capsys.readouterr().out.splitlines())
    assert [c["kind"] for c in sequence["commands"]] == ["action", "action"]
    assert (question["kind"], question["name"]) == ("describe", "get coffee")
    assert edit["edit"] == {"op": "delete", "step": 2}
    assert (run["name"], run["robot"]) == ("get coffee", "cobot2")
    assert turn["vertex"]["action"]["dtheta"] < 0


def test_teach_typed_does_sequences_descriptions_edits_and_dry_runs(library, capsys):
    root = str(library.root)
    texts = ["forward 2 meters then turn left", "undo", "what does get coffee do",
             "in get coffee, after step 3, add say hi", "try get coffee", "stop"]
    args = ["teach", "--tasks", root, "--world", "get_coffee"]
    for text in texts:
        args += ["--text", text]
    assert main(args) == 0
    robot = [line for line in capsys.readouterr().out.splitlines() if line.startswith("Robot:")]
    assert robot[0] == ("Robot: I will go forward for 2 meters, then turn left for 90 degrees. "
                        "What should I do next?")
    assert robot[1].startswith("Robot: I removed the last 2 steps:")
    assert robot[2].startswith("Robot: In get coffee, first I go forward until I am 0.1 meters")
    assert robot[3].startswith("Robot: I added to get coffee: now step 4 is say hi.")
    assert robot[4].startswith("Robot: If I did get coffee now, I would go forward")
    assert "say hi" in robot[4]
    assert robot[5] == "Robot: OK, the instruction is finished, with no steps."
