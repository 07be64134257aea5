"""Continuation: a step's tail said on its own (a fragment) amends the step before it.

The parser reads the fragment as its own kind; the dialogue parses the previous utterance and
the fragment again as one and replaces the step; the window is measured on an injected clock;
the daemon's autosave replays an amended lesson to the same graph; correction mode continues a
replacement the same way.
"""

from __future__ import annotations

import ast
import json
import math
from pathlib import Path

import pytest

from daemon_fixtures import open_assistant
from executor_fixtures import KinematicRobot, RecordingSpeaker
from paper import taught
from voice_fixtures import manifest

from executor.answers import ScriptedAnswers
from executor.correction import Corrector
from executor.runner import Executor
from graph.store import TaskLibrary, graph_to_dict
from graph.vertices import Condition, DoUntil, Move, Predicate
from nlu.dialogue import AMEND_WINDOW_S, Dialogue
from nlu.parser import Amount, AmountKind, Command, CommandKind, Fragment, parse, read_fragment

HERE = Path(__file__).parent
DEG = math.pi / 180.0


# --- the parser ----------------------------------------------------------------------------

@pytest.mark.parametrize("text, parts", [
    ("max five meters", Fragment(bound=Amount(5.0, AmountKind.DISTANCE, 5.0))),
    ("at most 2 meters", Fragment(bound=Amount(2.0, AmountKind.DISTANCE, 2.0))),
    ("maximum ninety degrees", Fragment(bound=Amount(90 * DEG, AmountKind.ANGLE, 90.0))),
    ("max five", Fragment(bound=Amount(5.0, None, 5.0))),
    ("sixty degrees", Fragment(amount=Amount(60 * DEG, AmountKind.ANGLE, 60.0))),
    ("for sixty degrees", Fragment(amount=Amount(60 * DEG, AmountKind.ANGLE, 60.0))),
    ("by two meters please", Fragment(amount=Amount(2.0, AmountKind.DISTANCE, 2.0))),
    ("from landmark two", Fragment(landmark=2)),
    ("5 meters from landmark 1", Fragment(amount=Amount(5.0, AmountKind.DISTANCE, 5.0),
                                          landmark=1)),
    ("zero point five from landmark 3", Fragment(amount=Amount(0.5, None, 0.5), landmark=3)),
    ("and from landmark 2, max 3 meters", Fragment(landmark=2,
                                                   bound=Amount(3.0, AmountKind.DISTANCE, 3.0))),
    ("you see landmark 2", Fragment(condition=Condition(2, Predicate.VISIBLE))),
    ("landmark three is not visible", Fragment(condition=Condition(3, Predicate.VISIBLE,
                                                                   negate=True))),
    ("you are facing landmark 1, max 90 degrees",
     Fragment(condition=Condition(1, Predicate.FACING),
              bound=Amount(90 * DEG, AmountKind.ANGLE, 90.0))),
])
def test_a_steps_tail_alone_is_a_fragment_with_its_parts(text, parts):
    command = parse(text)
    assert command.understood and command.kind is CommandKind.FRAGMENT
    assert read_fragment(text) == parts
    assert command.reply.startswith("I heard only the end of a step: ")


@pytest.mark.parametrize("text", [
    "five", "sixty", "landmark 3", "it is 5 more meters away", "max", "from landmark",
    "from landmark 1.5", "5 meters 6 meters", "max five meters and then some", "meters",
    "from the landmark 2", "", "3 is visible", "landmark 3 is", "you see the robot",
])
def test_what_is_no_steps_tail_is_not_a_fragment(text):
    assert parse(text).kind is not CommandKind.FRAGMENT
    assert read_fragment(text) is None


def _literals(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    return {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant)
            and isinstance(n.value, str)}


def test_no_whole_command_of_the_parser_tests_or_the_fixtures_is_a_fragment():
    texts = _literals(HERE / "test_parser.py") | _literals(HERE / "test_dialogue.py")
    texts |= {e["transcript"] for e in manifest() if e["family"] not in ("fragments", "answers")}
    wholes = [t for t in texts if parse(t).understood and parse(t).kind is not CommandKind.FRAGMENT]
    assert len(wholes) > 200
    fragments = sorted(t for t in texts if parse(t).kind is CommandKind.FRAGMENT)
    assert fragments == []
    # and every fragment the fixtures speak is one
    spoken = [e["transcript"] for e in manifest() if e["family"] == "fragments"]
    assert spoken and all(parse(t).kind is CommandKind.FRAGMENT for t in spoken)


def test_a_command_cut_anywhere_before_a_fragment_is_continued_to_itself_or_refused():
    """Every fixture command cut at every word where the rest is a fragment: heard as the two
    parts, the lesson is the whole command's, or the fragment is refused (a cut inside a number,
    "forty | five degrees"), never another step."""
    texts = sorted({e["transcript"] for e in manifest()
                    if e["family"] not in ("fragments", "answers")})
    continued, refused = [], []
    for text in texts:
        whole = parse(text)
        if not whole.understood or whole.kind is CommandKind.FRAGMENT:
            continue
        words = text.split()
        for cut in range(1, len(words)):
            head, tail = " ".join(words[:cut]), " ".join(words[cut:])
            if read_fragment(tail) is None:
                continue
            dialogue, turns = talk(head, tail)
            if dialogue.graph == talk(text)[0].graph:
                continued.append((head, tail))
            else:
                assert not turns[1].changed, (head, tail)
                refused.append((head, tail))
    assert ("move forward until you are 0.1 meters from landmark 1", "max 5 meters") in continued
    assert ("move forward until you are 0.1 meters from landmark 1 max", "5 meters") in continued
    assert len(continued) > 50
    assert all(any(n in head.split()[-1:] for n in ("one", "point", "forty", "hundred", "and",
                                                      "a")) for head, _ in refused), refused


def test_the_wire_format_of_a_fragment_is_its_kind_and_its_text():
    command = parse("max five meters")
    wire = command.to_dict()
    assert wire == {"understood": True, "kind": "fragment", "reply": command.reply,
                    "text": "max five meters"}
    assert Command.from_dict(json.loads(json.dumps(wire))) == command


# --- the dialogue --------------------------------------------------------------------------

class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def talk(*lines: str, clock: Clock | None = None, gap_s: float = 1.0) -> tuple[Dialogue, list]:
    clock = clock or Clock()
    dialogue = Dialogue(clock=clock)
    turns = []
    for line in lines:
        turns.append(dialogue.hear(line))
        clock.now += gap_s
    return dialogue, turns


@pytest.mark.parametrize("cut, tail, whole", [
    ("move forward until you are 0.1 meters from landmark 1", "max five meters",
     "move forward until you are 0.1 meters from landmark 1 max 5 meters"),
    ("forward until 0.5 meters from landmark 1", "at most 2 meters",
     "forward until 0.5 meters from landmark 1 at most 2 meters"),
    ("turn to your right", "sixty degrees", "turn right 60 degrees"),
    ("turn left", "for 45 degrees", "turn left 45 degrees"),
    ("turn until you are facing landmark 2", "max 180 degrees",
     "turn until you are facing landmark 2 max 180 degrees"),
    ("forward until you see landmark 2", "max 3 meters", "forward until you see landmark 2 max 3"),
])
def test_a_fragment_amends_the_step_before_it_and_the_robot_confirms_the_amended_step(
        cut, tail, whole):
    dialogue, turns = talk("say hello", cut, tail)
    expected, _ = talk("say hello", whole)
    assert turns[2].amended and turns[2].changed
    assert turns[2].reply == expected.turns[-1].reply
    assert turns[2].reply.endswith(". What should I do next?")
    assert dialogue.graph == expected.graph
    assert dialogue._steps == expected._steps  # the step descriptions too


def test_the_issues_example_is_confirmed_in_the_papers_words():
    _, turns = talk("Move forward until you are 0.1 meters from landmark 1", "max 5 meters")
    assert turns[0].reply == ("I will go forward until I am 0.1 meters from Landmark 1, at most "
                              "10 meters. What should I do next?")
    assert turns[1].reply == ("I will go forward until I am 0.1 meters from Landmark 1, at most "
                              "5 meters. What should I do next?")


def test_undo_after_an_amendment_removes_the_amended_step():
    dialogue, turns = talk("forward 2 meters", "turn to your right", "sixty degrees", "undo")
    assert turns[3].reply == ("I removed the last step: turn right for 60 degrees. What should I "
                              "do next?")
    assert dialogue.graph == taught(["forward 2 meters"])


def test_an_utterance_not_understood_for_a_missing_slot_is_completed_by_the_fragment():
    dialogue, turns = talk("forward until you are 0.5 meters", "from landmark two")
    assert not turns[0].command.understood
    assert not turns[1].amended and turns[1].changed
    assert turns[1].reply == ("I will go forward until I am 0.5 meters from Landmark 2, at most "
                              "10 meters. What should I do next?")
    assert dialogue.graph == taught(["forward until you are 0.5 meters from landmark 2"])
    _, turns = talk("if you are 0.5 meters", "from landmark 2")
    assert turns[1].reply == "What should I do if I am 0.5 meters from Landmark 2?"
    _, turns = talk("forward", "five meters")
    assert turns[1].reply == "I will go forward for 5 meters. What should I do next?"


@pytest.mark.parametrize("cut, tail, whole", [
    ("forward until", "you see landmark 2", "forward until you see landmark 2"),
    ("if", "landmark 3 is visible", "if landmark 3 is visible"),
    ("while", "landmark 4 is not visible", "while landmark 4 is not visible"),
    ("turn until", "you are facing landmark 1", "turn until you are facing landmark 1"),
])
def test_a_condition_said_after_a_pause_completes_its_until_if_or_while(cut, tail, whole):
    dialogue, turns = talk(cut, tail)
    assert not turns[0].command.understood and turns[1].changed
    assert turns[1].reply == talk(whole)[1][0].reply
    assert dialogue.graph == taught([whole])


def test_a_conditionals_landmark_and_a_loops_bound_are_amended_only_where_they_were_missing():
    dialogue, turns = talk("if landmark 1 is visible", "from landmark 2")
    assert "does not fit the last step (if Landmark 1 is seen)" in turns[1].reply
    assert dialogue.graph == taught(["if landmark 1 is visible"])
    dialogue, turns = talk("do", "say hi", "do while you are 0.5 meters", "from landmark 3")
    assert turns[3].reply == "Loop Ended. What should I do next?"
    assert dialogue.graph == taught(["do", "say hi", "do while you are 0.5 meters from landmark 3"])


def test_the_window_is_measured_on_the_injected_clock():
    clock = Clock()
    dialogue, turns = talk("turn to your right", clock=clock, gap_s=AMEND_WINDOW_S)
    assert dialogue.hear("sixty degrees").amended  # exactly at the window: still in it
    clock = Clock()
    dialogue, _ = talk("turn to your right", clock=clock, gap_s=AMEND_WINDOW_S + 0.01)
    late = dialogue.hear("sixty degrees")
    assert not late.changed and not late.amended
    assert late.reply == ("I heard only the end of a step, 60 degrees, too long after the last "
                          "step to add it there. Say the whole step, for example: turn right 60 "
                          "degrees.")
    assert dialogue.graph == taught(["turn to your right"])
    # `now` given to hear() wins over the clock
    dialogue = Dialogue(clock=lambda: 0.0)
    dialogue.hear("turn left", now=50.0)
    assert not dialogue.hear("sixty degrees", now=50.0 + AMEND_WINDOW_S + 1).changed
    assert dialogue.hear("turn left", now=100.0).changed
    assert dialogue.hear("sixty degrees", now=101.0).amended


@pytest.mark.parametrize("lines, reply", [
    (["max five meters"],
     "I heard only the end of a step, at most 5 meters, and there is no step before it to add it "
     "to. Say the whole step, for example: forward until you are 0.5 meters from landmark 1, max "
     "5 meters."),
    (["say hello", "sixty degrees"],
     "I heard only the end of a step, 60 degrees, and it does not fit the last step (say hello). "
     "Say the whole step, for example: turn right 60 degrees."),
    (["forward 5 meters", "from landmark 2"],
     "I heard only the end of a step, from Landmark 2, and it does not fit the last step (go "
     "forward for 5 meters). Say the whole step, for example: forward until you are 0.5 meters "
     "from landmark 2."),
    (["turn right", "5 meters"],
     "I heard only the end of a step, 5 meters, and it does not fit the last step (turn right for "
     "90 degrees). Say the whole step, for example: forward 5 meters."),
    (["turn right 30 degrees", "sixty degrees"],
     "I heard only the end of a step, 60 degrees, and it does not fit the last step (turn right "
     "for 30 degrees). Say the whole step, for example: turn right 60 degrees."),
    (["forward 1 meter", "undo", "max 2 meters"],
     "I heard only the end of a step, at most 2 meters, and there is no step before it to add it "
     "to. Say the whole step, for example: forward until you are 0.5 meters from landmark 1, max "
     "2 meters."),
    (["what time is it", "max 2 meters"],
     "I heard only the end of a step, at most 2 meters, and it does not complete what you said "
     "before it (\"what time is it\"). Say the whole step, for example: forward until you are 0.5 "
     "meters from landmark 1, max 2 meters."),
])
def test_a_fragment_with_nothing_to_amend_says_what_is_missing_and_changes_nothing(lines, reply):
    dialogue, turns = talk(*lines)
    assert turns[-1].reply == reply
    assert not turns[-1].changed
    assert dialogue.graph == taught(lines[:-1])


def test_a_fragment_after_stop_changes_nothing():
    dialogue, turns = talk("turn right", "stop", "sixty degrees")
    assert turns[-1].done and not turns[-1].changed
    assert dialogue.graph.vertices[0].action.dtheta == pytest.approx(-90 * DEG)


def test_teach_goes_through_the_same_continuation(capsys):
    import io

    from nlu.dialogue import teach

    out = io.StringIO()
    clock = Clock()
    dialogue = Dialogue(clock=clock)
    teach(dialogue, ["turn to your right", "sixty degrees"], out)
    assert "Robot: I will turn right for 60 degrees. What should I do next?" in out.getvalue()
    assert dialogue.graph == taught(["turn right 60 degrees"])


# --- the daemon's autosave --------------------------------------------------------------------

def test_the_autosave_records_the_amended_step_and_a_restart_replays_the_same_graph(tmp_path):
    library = TaskLibrary(tmp_path / "tasks")
    clock = Clock()
    a, _ = open_assistant(library, tmp_path / "state", clock=clock)
    for text in ("forward until you are 0.1 meters from landmark 1", "max five meters",
                 "turn to your right", "sixty degrees", "forward 3 meters", "undo",
                 "forward", "two meters"):
        reply = a.hear(text)
        clock.now += 1.0
    assert reply.command["kind"] == "action"  # the whole step, not the fragment
    graph = a.graph()["graph"]
    a.close()
    saved = json.loads((tmp_path / "state" / "lessons" / "unit.json").read_text())["steps"]
    assert [s["text"] for s in saved] == [
        "forward until you are 0.1 meters from landmark 1 max five meters",
        "turn to your right sixty degrees", "forward 3 meters", "undo", "forward two meters"]
    b, events = open_assistant(library, tmp_path / "state")
    assert b.graph()["graph"] == graph
    assert graph == graph_to_dict(taught([
        "forward until you are 0.1 meters from landmark 1 max 5 meters", "turn right 60 degrees",
        "forward 2 meters"]))
    b.close()


def test_the_daemon_amends_typed_steps_and_its_reply_names_the_whole_command(tmp_path):
    library = TaskLibrary(tmp_path / "tasks")
    clock = Clock()
    a, events = open_assistant(library, tmp_path / "state", clock=clock)
    a.hear("turn to your right")
    clock.now += AMEND_WINDOW_S / 2
    reply = a.hear("sixty degrees", source="remote")
    assert reply.reply == "I will turn right for 60 degrees. What should I do next?"
    assert reply.command["vertex"]["action"]["dtheta"] == pytest.approx(-60 * DEG)
    assert reply.choices == []
    a.close()


# --- correction mode -----------------------------------------------------------------------

def correct(lines: list[str], answers) -> tuple[Executor, RecordingSpeaker]:
    speaker = RecordingSpeaker()
    executor = Executor(taught(lines), KinematicRobot({1: (3.0, 0.0)}), speaker,
                        corrector=Corrector(answers, speaker))
    executor.run()
    return executor, speaker


def test_correction_mode_a_fragment_right_after_a_replacement_revises_it_again():
    executor, speaker = correct(["forward 2 meters", "say done"],
                                ScriptedAnswers(["revert", "turn to your right", "sixty degrees",
                                             "confirm"]))
    assert executor.graph[0].action.dtheta == pytest.approx(-60 * DEG)
    assert speaker.sentences[speaker.sentences.index(
        "Action revised. The new action is turn right for 90 degrees.") + 1] == \
        "Action revised. The new action is turn right for 60 degrees."
    executor, _ = correct(["forward 2 meters", "say done"],
                          ScriptedAnswers(["revert", "forward until you are 0.5 meters from landmark 1",
                                       "max 2 meters", "confirm"]))
    assert executor.graph[0] == DoUntil(0, Move(2.0, 0.0, 0.0, 0.5, 0.5),
                                        Condition(1, Predicate.DISTANCE, 0.5), (1,))


def test_correction_mode_a_fragment_completes_a_replacement_that_missed_a_slot():
    executor, speaker = correct(["forward 2 meters", "say done"],
                                ScriptedAnswers(["revert", "forward", "five meters", "confirm"]))
    assert "Sorry, I did not understand. Could you repeat that?" in speaker.sentences
    assert "Action revised. The new action is go forward for 5 meters." in speaker.sentences
    assert executor.graph[0].action.dx == 5.0


def test_correction_mode_a_fragment_with_nothing_before_it_is_answered_and_asked_again():
    executor, speaker = correct(["forward 2 meters"], ScriptedAnswers(["sixty degrees", "confirm"]))
    assert ("I heard only the end of a step, 60 degrees, and there is no command before it to add "
            "it to. Say the whole step, for example: turn right 60 degrees.") in speaker.sentences
    assert speaker.sentences.count("Should I confirm this action or revert it?") == 2
    assert executor.graph[0].action.dx == 2.0
    # a source that cannot hand a waiting answer over: the revision runs as it was said
    executor, _ = correct(["forward 2 meters", "say done"],
                          ScriptedAnswers(["revert", "turn to your right", "confirm"]))
    assert executor.graph[0].action.dtheta == pytest.approx(-90 * DEG)


def test_the_daemons_correction_mode_completes_a_replacement_with_a_fragment(tmp_path):
    from api.assistant import State

    library = TaskLibrary(tmp_path / "tasks")
    library.save("fetch", taught(["forward 2 meters"]))
    robot = KinematicRobot()
    a, _ = open_assistant(library, tmp_path / "state", robot=robot)
    assert a.hear("correct fetch").state is State.CORRECTING
    assert a.hear("revert").reply == "Please give me a new command to replace this with."
    assert a.hear("forward").reply == ("Sorry, I did not understand. Could you repeat that? "
                                       "Please give me a new command to replace this with.")
    revised = a.hear("five meters")
    assert revised.reply.startswith("Action revised. The new action is go forward for 5 meters.")
    assert a.wait_idle(30)
    assert library.load("fetch").vertices[0].action.dx == 5.0
    a.close()


def test_the_daemons_correction_mode_continues_a_replacement_while_the_robot_says_it(tmp_path):
    """'revert', 'turn to your right' (the robot says "Action revised. ... 90 degrees." and is
    held there), 'sixty degrees' heard meanwhile: the replacement is revised before it runs."""
    import threading
    import time

    from daemon_fixtures import GatedSpeaker

    library = TaskLibrary(tmp_path / "tasks")
    library.save("fetch", taught(["forward 2 meters"]))
    speaker = GatedSpeaker()
    a, _ = open_assistant(library, tmp_path / "state", robot=KinematicRobot(), speaker=speaker)
    a.hear("correct fetch")
    a.hear("revert")
    assert speaker.wait_for("Please give me a new command to replace this with.")
    speaker.gate.clear()  # the next sentence, the revision, is being said until the gate opens
    replies: dict = {}
    first = threading.Thread(target=lambda: replies.update(cut=a.hear("turn to your right")))
    first.start()
    corrector = a.runs.current().executor.corrector.inner

    def until(condition) -> None:
        deadline = time.monotonic() + 30
        while not condition():
            assert time.monotonic() < deadline
            time.sleep(0.01)

    until(lambda: corrector.revising and speaker.speaking.is_set())
    tail = threading.Thread(target=lambda: replies.update(tail=a.hear("sixty degrees")))
    tail.start()
    until(lambda: corrector.offered == ("sixty degrees",))
    speaker.gate.set()
    first.join(30)
    tail.join(30)
    assert replies["tail"].reply == "Action revised. The new action is turn right for 60 degrees."
    assert replies["cut"].reply.startswith(
        "Action revised. The new action is turn right for 90 degrees.")
    assert a.wait_idle(30)
    assert library.load("fetch").vertices[0].action.dtheta == pytest.approx(-60 * DEG)
    a.close()
