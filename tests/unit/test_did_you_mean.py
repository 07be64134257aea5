"""Did you mean: the dialogue asks when the recogniser's options differ in a number, a landmark
or say/save, and the next utterance answers; the daemon's Reply and reply event carry the
choices."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest

from daemon_fixtures import open_assistant
from paper import taught

from api.assistant import AssistantError, Reply, State
from api.events import Event, EventKind, ReplyEvent
from graph.store import TaskLibrary
from nlu.dialogue import Dialogue
from nlu.parser import parse

SIXTY = ("turn right sixty degrees", "turn right sixteen degrees")


def asked(*texts: str, dialogue: Dialogue | None = None):
    """A dialogue that has just asked about the options `texts` (most likely first)."""
    dialogue = dialogue or Dialogue()
    options = tuple(parse(t) for t in texts)
    turn = dialogue.hear(texts[0], options[0], options=options)
    return dialogue, turn


@pytest.mark.parametrize("texts, question, choices", [
    (SIXTY, "Did you say 60 or 16 degrees?", ("60 degrees", "16 degrees")),
    (("if landmark three is visible", "if landmark eight is visible"),
     "Did you say landmark 3 or landmark 8?", ("landmark 3", "landmark 8")),
    (("say hello", "save hello"), "Should I say hello, or save the task as hello?",
     ("say hello", "save the task as hello")),
    (("save hello", "say hello"), "Should I save the task as hello, or say hello?",
     ("save the task as hello", "say hello")),
    (("go forward five meters", "go forward nine meters", "go forward one meter"),
     "Did you say 5, 9 or 1 meters?", ("5 meters", "9 meters", "1 meter")),
    (("forward until you are 0.5 meters from landmark 1", "forward until you are 0.5 meters "
      "from landmark 7"), "Did you say landmark 1 or landmark 7?", ("landmark 1", "landmark 7")),
    (("forward 2 meters", "turn left"), "Did you say forward 2 meters, or turn left?",
     ("forward 2 meters", "turn left")),
])
def test_the_question_is_worded_from_the_slot_that_differs_and_changes_nothing(
        texts, question, choices):
    dialogue, turn = asked(*texts)
    assert turn.reply == question
    assert turn.choices == choices
    assert not turn.changed and not len(dialogue.graph)
    assert dialogue.question is not None


@pytest.mark.parametrize("answer, chosen", [
    ("sixty", 0), ("sixty degrees", 0), ("60", 0), ("16", 1), ("sixteen degrees", 1),
    ("the first one", 0), ("the second one", 1), ("first", 0), ("second", 1),
    ("the second one please", 1), ("yes", 0), ("turn right sixteen degrees", 1),
    ("I said sixteen", 1),
])
def test_each_answer_picks_its_option_and_teaches_it(answer, chosen):
    dialogue, _ = asked(*SIXTY)
    turn = dialogue.hear(answer)
    assert turn.changed and dialogue.question is None
    assert turn.reply == parse(SIXTY[chosen]).reply + " What should I do next?"
    assert turn.taught_text == SIXTY[chosen]
    assert dialogue.graph == taught([SIXTY[chosen]])


def test_a_centimeter_question_is_asked_and_answered_in_centimeters():
    # a rival rounder as spoken (nlu/ranking.py: thirty centimeters, not 0.3 meters)
    said = "forward until you are {} centimeters from landmark two max three meters"
    fifty, thirty = said.format("fifty"), said.format("thirty")
    dialogue, turn = asked(fifty, thirty)
    assert turn.reply == "Did you say 50 or 30 centimeters?"
    turn = dialogue.hear("thirty")
    assert turn.changed and turn.taught_text == thirty
    assert dialogue.graph == taught([thirty])


def test_no_teaches_neither_and_asks_for_the_step_again():
    dialogue, _ = asked(*SIXTY)
    turn = dialogue.hear("no")
    assert turn.reply == "OK, neither. Please say the step again."
    assert not turn.changed and not len(dialogue.graph) and dialogue.question is None


@pytest.mark.parametrize("answer, chosen", [
    ("landmark eight", 1), ("landmark 3", 0), ("eight", 1), ("the second one", 1), ("yes", 0)])
def test_a_landmark_is_answered_by_its_number(answer, chosen):
    texts = ("if landmark three is visible", "if landmark eight is visible")
    dialogue, _ = asked(*texts)
    assert dialogue.hear(answer).reply == parse(texts[chosen]).reply
    assert dialogue.graph == taught([texts[chosen]])


@pytest.mark.parametrize("answer, kind", [("say", "action"), ("say it", "action"),
                                          ("say hello", "action"), ("save", "save"),
                                          ("save it", "save"), ("second", "save")])
def test_say_or_save_is_answered_by_the_keyword(tmp_path, answer, kind):
    dialogue = Dialogue(TaskLibrary(tmp_path))
    dialogue.hear("forward 1 meter")
    _, turn = asked("say hello", "save hello", dialogue=dialogue)
    turn = dialogue.hear(answer)
    assert str(turn.command.kind) == kind
    if kind == "save":
        assert turn.reply == "I saved the task as hello. What should I do next?"
        assert dialogue.name == "hello"
    else:
        assert turn.reply == "I will say hello. What should I do next?"


def test_another_full_command_drops_the_question_and_is_handled_as_usual():
    dialogue, _ = asked(*SIXTY)
    turn = dialogue.hear("forward 2 meters")
    assert turn.reply == "I will go forward for 2 meters. What should I do next?"
    assert dialogue.question is None
    assert not dialogue.hear("sixty").changed  # no question any more: not understood
    assert dialogue.graph == taught(["forward 2 meters"])


def test_a_one_word_command_is_no_say_or_save_answer():
    dialogue, _ = asked("say hello", "save hello")
    turn = dialogue.hear("turn")
    assert turn.reply == "I will turn left for 90 degrees. What should I do next?"
    assert dialogue.question is None


def test_stop_always_works_while_a_question_waits():
    dialogue, _ = asked(*SIXTY, dialogue=Dialogue())
    turn = dialogue.hear("stop")
    assert turn.done and dialogue.done and dialogue.question is None


@pytest.mark.parametrize("answer", ["banana", "the third one", "six", "forty degrees"])
def test_an_answer_that_picks_nothing_asks_again(answer):
    dialogue, _ = asked(*SIXTY)
    turn = dialogue.hear(answer)
    assert turn.reply == "Sorry, I did not catch which one. Did you say 60 or 16 degrees?"
    assert turn.choices == ("60 degrees", "16 degrees") and dialogue.question is not None
    assert dialogue.hear("sixty").changed


def test_one_option_or_a_stop_is_never_asked_about():
    dialogue = Dialogue()
    turn = dialogue.hear("turn right", options=(parse("turn right"),))
    assert turn.changed and not turn.choices
    turn = dialogue.hear("stop", options=(parse("stop"), parse("start")))
    assert turn.done


# --- the daemon ------------------------------------------------------------------------------

def heard(text: str, *options: str):
    """What the voice path hands the daemon (voice.Heard's fields the daemon reads)."""
    return SimpleNamespace(
        compute_s=0.01, hangover_s=0.3, utterance=SimpleNamespace(heard_speech=True),
        transcript=text, decoder="grammar", confidence=0.9, command=parse(text),
        alternatives=[], options=tuple(parse(o) for o in options))


def test_the_daemon_asks_with_choices_and_a_typed_answer_settles_it(tmp_path):
    library = TaskLibrary(tmp_path / "tasks")
    a, events = open_assistant(library, tmp_path / "state")
    reply = a.hear_heard(heard(*SIXTY[:1], *SIXTY), source="audio")
    assert reply.reply == "Did you say 60 or 16 degrees?"
    assert reply.choices == ["60 degrees", "16 degrees"]
    said = [e for e in events if e.kind is EventKind.REPLY][-1]
    assert said.choices == ["60 degrees", "16 degrees"]
    assert said.to_dict()["choices"] == ["60 degrees", "16 degrees"]
    assert not len(a.dialogue.graph)
    answer = a.hear("sixty")
    assert answer.reply == "I will turn right for 60 degrees. What should I do next?"
    assert answer.choices == [] and answer.command["kind"] == "action"
    assert "choices" not in [e for e in events if e.kind is EventKind.REPLY][-1].to_dict()
    steps = json.loads((tmp_path / "state" / "lessons" / "unit.json").read_text())["steps"]
    assert [s["text"] for s in steps] == ["turn right sixty degrees"]
    a.close()


def test_a_heard_without_options_is_taught_at_once(tmp_path):
    a, _ = open_assistant(TaskLibrary(tmp_path / "tasks"), tmp_path / "state")
    plain = heard("turn left")  # the recognisers were sure: no options
    assert a.hear_heard(plain, source="audio").reply.startswith("I will turn left")
    a.close()


def test_reply_and_reply_event_carry_choices_strictly_and_read_older_messages():
    reply = Reply(reply="Did you say 60 or 16 degrees?", state=State.TEACHING,
                  choices=["60 degrees", "16 degrees"])
    assert Reply.from_dict(json.loads(json.dumps(reply.to_dict()))) == reply
    older = {k: v for k, v in reply.to_dict().items() if k != "choices"}
    assert Reply.from_dict(older).choices == []
    with pytest.raises(AssistantError, match="'choices' must be a list of strings"):
        Reply.from_dict({**reply.to_dict(), "choices": "60 degrees"})
    with pytest.raises(AssistantError, match="'choices' must be a list of strings"):
        Reply.from_dict({**reply.to_dict(), "choices": [60]})
    event = ReplyEvent(text="Did you say 60 or 16 degrees?", state=State.TEACHING, time=1.5,
                       choices=["60 degrees", "16 degrees"])
    assert Event.from_dict(json.loads(json.dumps(event.to_dict()))) == event
    plain = {"kind": "reply", "seq": 3, "time": 1.0, "text": "OK.", "state": "idle"}
    assert Event.from_dict(plain).choices == []
    assert Event.from_dict(plain).to_dict() == plain  # an ordinary reply's JSON is unchanged
    with pytest.raises(AssistantError, match="'choices' must be list"):
        Event.from_dict({**plain, "choices": ["a", 2]})
    with pytest.raises(AssistantError, match="'choices' must be list"):
        Event.from_dict({**plain, "choices": None})
    with pytest.raises(AssistantError, match="unknown field"):
        Event.from_dict({**plain, "options": []})
