"""The teaching dialogue: the paper's conversations (Figures 4, 5) give the paper's replies and
the graphs of Figures 4b and 5b (golden files, compared whole); block closing, undo, save/load."""

import dataclasses
import json
import math

import pytest

from graph.store import TaskLibrary, graph_to_dict, read_task
from graph.validate import problems
from graph.vertices import Condition, Conditional, Do, DoUntil, GoTo, Graph, Move, Predicate, Say, Shutdown
from nlu import replies
from nlu.dialogue import Dialogue, teach
from nlu.parser import CommandKind, parse

from paths import GOLDEN
# A conversation is NAME.json; NAME.graph.json, NAME.dry_run.WORLD.json are its other goldens.
CONVERSATIONS = sorted(p for p in GOLDEN.glob("*.json") if "." not in p.stem)


def converse(dialogue, *utterances):
    return [dialogue.hear(u).reply for u in utterances]


@pytest.mark.parametrize("path", CONVERSATIONS, ids=[p.stem for p in CONVERSATIONS])
def test_golden_conversation_gives_its_replies_and_graph(path):
    golden = json.loads(path.read_text())
    dialogue = Dialogue()
    for turn in golden["turns"]:
        heard = dialogue.hear(turn["user"])
        if turn["paper"] is not None:  # the paper's prompt, exactly, ends the reply
            assert heard.reply.endswith(turn["paper"]), turn["user"]
        assert (heard.reply, heard.done) == (turn["reply"], turn["done"]), turn["user"]
    graph = dataclasses.replace(dialogue.graph, name=golden["task"])
    assert problems(graph) == []
    assert graph_to_dict(graph) == json.loads((GOLDEN / golden["graph"]).read_text())


def test_the_paper_figures_are_among_the_goldens():
    assert {p.stem for p in CONVERSATIONS} >= {"fig4_follow_the_sign", "fig5_get_coffee"}


# The graphs of Figures 4b and 5b, written out by hand (the goldens must agree with these).
FIG_5B = Graph((
    DoUntil(0, Move(5.0, 0.0, 0.0, 0.5, 0.5), Condition(1, Predicate.DISTANCE, 0.1), (1,)),
    DoUntil(1, Move(0.0, 0.0, -4 * math.pi, 0.2, 0.2),
            Condition(2, Predicate.ANGLE, math.radians(30)), (2,)),
    Do(2, Move(5.0, 0.0, 0.0, 0.5, 0.5), (3,)),
    Do(3, Move(0.0, 0.0, math.pi / 2, 0.2, 0.2), (4,)),  # left is +pi/2 (REP-103)
    Conditional(4, Condition(3, Predicate.VISIBLE), (5, 6)),
    Do(5, Say("I would like to order a cup of coffee"), (None,)),
    Do(6, Shutdown(), (None,)),
), 0, "get coffee")

FIG_4B = Graph((
    Conditional(0, Condition(1, Predicate.VISIBLE), (1, None)),
    DoUntil(1, Move(0.0, 0.0, 4 * math.pi, 0.2, 0.2), Condition(1, Predicate.FACING), (2,)),
    DoUntil(2, Move(0.2, 0.0, 0.0, 0.5, 0.5), Condition(1, Predicate.DISTANCE, 0.5), (3,)),
    GoTo(3, (0,)),
), 0, "follow the sign")


@pytest.mark.parametrize("stem,expected", [("fig5_get_coffee", FIG_5B),
                                           ("fig4_follow_the_sign", FIG_4B)])
def test_figure_graphs_match_the_hand_written_ones(stem, expected):
    golden = json.loads((GOLDEN / f"{stem}.json").read_text())
    dialogue = Dialogue(name=golden["task"])
    for turn in golden["turns"]:
        dialogue.hear(turn["user"])
    assert dialogue.graph == expected


def test_figure_5_with_plain_say_text_builds_the_same_graph():
    dialogue = Dialogue(name="get coffee")
    converse(dialogue, "Move Forward until you are 0.1 meters from Landmark 1 max 5 meters.",
             "Turn right until you are 30 degrees from Landmark 2.", "Forward 5 meters",
             "Turn left", "If Landmark 3 is visible", "Say I would like to order a cup of coffee",
             "End If", "Shutdown", "Stop")
    assert dialogue.graph == FIG_5B


# --- closing blocks ------------------------------------------------------------------------

def test_else_and_otherwise_open_the_other_case_and_end_if_closes_it():
    for opener in ("else", "otherwise", "end if"):
        dialogue = Dialogue()
        assert converse(dialogue, "if landmark 1 is visible", "say yes", opener, "say no",
                        "end if", "say after")[2:] == [
            replies.OTHER_CASE, f"I will say no. {replies.NEXT}", f"If ended. {replies.NEXT}",
            f"I will say after. {replies.NEXT}"]
        assert [v.children for v in dialogue.graph.vertices] == [(1, 2), (3,), (3,), (None,)]


@pytest.mark.parametrize("closer", ["end if", "nothing", "end else", "end"])
def test_an_immediate_closer_gives_an_empty_else(closer):
    dialogue = Dialogue()
    converse(dialogue, "if landmark 1 is visible", "say yes", "end if", closer, "say after")
    assert dialogue.graph.vertices == (Conditional(0, Condition(1, Predicate.VISIBLE), (1, 2)),
                                       Do(1, Say("yes"), (2,)), Do(2, Say("after"), (None,)))


def test_do_while_body_runs_first_and_nests_a_plain_while():
    dialogue = Dialogue()
    assert converse(dialogue, "do", "forward 1 meter", "while landmark 2 is visible",
                    "turn left", "end loop", "do while landmark 1 is not visible", "stop")[:-1] == [
        replies.IN_LOOP, f"I will go forward for 1 meter. {replies.NEXT}", replies.IN_LOOP,
        f"I will turn left for 90 degrees. {replies.NEXT}", replies.LOOP_ENDED, replies.LOOP_ENDED]
    graph = dialogue.graph
    assert [(v.type.value, v.children) for v in graph.vertices] == [
        ("Do", (1,)), ("Conditional", (2, 4)), ("Do", (3,)), ("GoTo", (1,)),
        ("Conditional", (5, None)), ("GoTo", (0,))]
    assert graph[4].condition == Condition(1, Predicate.VISIBLE, None, True)


def test_mismatched_and_missing_closers_are_answered_and_change_nothing():
    dialogue = Dialogue()
    assert converse(dialogue, "end if")[0] == f"There is no open if or loop to end. {replies.NEXT}"
    assert converse(dialogue, "else")[0].startswith("There is no if")
    assert converse(dialogue, "do while landmark 1 is visible")[0].startswith("There is no do loop")
    converse(dialogue, "while landmark 1 is visible", "say hi")
    before = dialogue.graph
    assert converse(dialogue, "end if")[0] == "I am still in a while loop; say end loop to close it first."
    converse(dialogue, "do")
    assert "do while CONDITION" in converse(dialogue, "end loop")[0]
    converse(dialogue, "undo", "if landmark 2 is visible")
    assert converse(dialogue, "end loop")[0] == "I am still in the if branch; say end if to close it first."
    converse(dialogue, "undo")
    assert dialogue.graph == before


def test_stop_closes_every_open_block():
    dialogue = Dialogue()
    converse(dialogue, "while landmark 1 is visible", "if landmark 2 is visible", "say hi")
    turn = dialogue.hear("stop")
    assert turn.done and turn.reply.startswith("OK, the instruction is finished, with 3 steps.")
    assert [v.children for v in dialogue.graph.vertices] == [(1, None), (2, 3), (3,), (0,)]
    assert problems(dialogue.graph) == []


# --- undo, not understood, correction words, run -------------------------------------------

def test_undo_removes_the_last_step_and_says_which():
    dialogue = Dialogue()
    converse(dialogue, "forward 5 meters", "if landmark 3 is visible", "say hello")
    assert converse(dialogue, "cancel")[0] == \
        "I removed the last step: say hello. What should I do if Landmark 3 is seen?"
    assert converse(dialogue, "undo")[0] == "I removed the last step: if Landmark 3 is seen. " \
                                            "What should I do next?"
    assert converse(dialogue, "undo")[0] == "I removed the last step: go forward for 5 meters. " \
                                            "What should I do next?"
    assert converse(dialogue, "undo")[0] == "There is no step to remove. What should I do next?"
    assert dialogue.graph == Graph()


def test_undo_of_a_closer_reopens_the_block():
    dialogue = Dialogue()
    converse(dialogue, "while landmark 1 is visible", "say hi", "end loop")
    assert converse(dialogue, "undo")[0] == "I removed the last step: the end of the loop. " \
                                            "What should I do next?"
    converse(dialogue, "say more", "end loop")
    assert [v.type.value for v in dialogue.graph.vertices] == ["Conditional", "Do", "Do", "GoTo"]


def test_not_understood_asks_to_repeat_and_changes_nothing():
    dialogue = Dialogue()
    converse(dialogue, "forward 1 meter")
    turn = dialogue.hear("it is 5 more meters away")
    assert turn.reply == replies.NOT_UNDERSTOOD and not turn.changed
    assert len(dialogue.graph) == 1


def test_a_command_parsed_already_is_taken_as_it_is(monkeypatch):
    """The voice path parses its transcript once: the dialogue uses that command."""
    heard = parse("turn left")
    monkeypatch.setattr("nlu.dialogue.parse", lambda text: pytest.fail(f"parsed {text!r} again"))
    dialogue = Dialogue()
    turn = dialogue.hear("turn left", command=heard)
    assert turn.command is heard and turn.changed
    assert dialogue.graph.vertices[0].action == heard.action

def test_run_it_while_being_taught_says_how_to_run_the_task():
    dialogue = Dialogue()
    converse(dialogue, "forward 1 meter")
    turn = dialogue.hear("run it")
    assert turn.command.kind == CommandKind.RUN_IT and not turn.changed and turn.run is None
    assert "Say stop to finish it, then run it" in turn.reply and len(dialogue.graph) == 1

def test_confirm_revert_and_run_are_answered_outside_their_modes():
    dialogue = Dialogue()
    for word in ("confirm", "revert"):
        assert "correction mode" in dialogue.hear(word).reply
    turn = dialogue.hear("run get coffee")
    assert turn.run == "get coffee" and 'teachbot run "get coffee"' in turn.reply
    ran = []
    dialogue = Dialogue(runner=lambda name: ran.append(name) or f"Running {name}.")
    assert dialogue.hear("run get coffee").reply == "Running get coffee."
    assert ran == ["get coffee"]
    assert dialogue.graph == Graph()
    turn = dialogue.hear("correct get coffee")  # correction mode is the daemon's, after teaching
    assert "cannot correct a task while I am being taught" in turn.reply and turn.run is None
    assert not parse("correct").understood  # it needs a name


# --- save and load -------------------------------------------------------------------------

def test_save_mid_dialogue_saves_a_closed_copy_and_stop_saves_the_final_task(tmp_path):
    library = TaskLibrary(tmp_path)
    dialogue = Dialogue(library)
    converse(dialogue, "while landmark 1 is visible", "say hi")
    turn = dialogue.hear("save the task as greeter")
    assert turn.reply == f"I saved the task as greeter. {replies.NEXT}"
    assert turn.saved == library.path("greeter")
    saved = library.load("greeter")
    assert saved.name == "greeter" and [v.type.value for v in saved.vertices] == [
        "Conditional", "Do", "GoTo"]
    assert dialogue.builder.depth == 1  # the live task is still open
    converse(dialogue, "turn left", "end loop")
    turn = dialogue.hear("stop")
    assert turn.reply.endswith("I saved it as greeter.")
    assert library.load("greeter") == dialogue.graph and len(dialogue.graph) == 4
    assert len(library.versions("greeter")) == 1  # the mid-dialogue save is kept as a version


def test_save_after_stop_and_nothing_else(tmp_path):
    library = TaskLibrary(tmp_path)
    dialogue = Dialogue(library)
    converse(dialogue, "forward 1 meter")
    assert dialogue.hear("stop").reply.endswith("Say save NAME to keep it.")
    assert dialogue.hear("forward 2 meters").reply == \
        "The instruction is finished. Say save NAME to keep it."
    assert dialogue.hear("save step").reply == "I saved the task as step."
    assert read_task(library.path("step")).vertices == (Do(0, Move(1.0, 0, 0, 0.5, 0.5), (None,)),)


def test_nothing_to_save_and_no_library():
    assert Dialogue(TaskLibrary()).hear("save x").reply.startswith("There is nothing to save")
    dialogue = Dialogue()
    converse(dialogue, "say hi")
    assert "no task library" in dialogue.hear("save x").reply
    assert "no task library" in dialogue.hear("load x").reply


def test_load_appends_a_saved_task_and_composes(tmp_path):
    library = TaskLibrary(tmp_path)
    first = Dialogue(library)
    converse(first, "if landmark 3 is visible", "say coffee please", "end if", "shutdown", "stop",
             "save order")
    second = Dialogue(library)
    second.hear("forward 2 meters")
    assert second.hear("load order").reply == f"I loaded order, 3 steps. {replies.NEXT}"
    converse(second, "say bye", "stop", "save errand")
    graph = library.load("errand")
    assert graph.vertices == (
        Do(0, Move(2.0, 0, 0, 0.5, 0.5), (1,)),
        Conditional(1, Condition(3, Predicate.VISIBLE), (2, 3)),  # ids renumbered by one
        Do(2, Say("coffee please"), (4,)), Do(3, Shutdown(), (4,)), Do(4, Say("bye"), (None,)))
    third = Dialogue(library)
    converse(third, "load errand", "load order", "stop")
    assert len(third.graph) == 8 and problems(third.graph) == []
    assert converse(third, "undo")[0].startswith("The instruction is finished")


def test_load_of_an_unknown_task_says_so(tmp_path):
    library = TaskLibrary(tmp_path)
    dialogue = Dialogue(library)
    reply = dialogue.hear("load nowhere").reply
    assert reply.startswith("I could not load nowhere:") and reply.endswith(replies.NEXT)
    assert dialogue.graph == Graph()


def test_load_then_undo_removes_the_loaded_task(tmp_path):
    library = TaskLibrary(tmp_path)
    library.save("sub", FIG_4B)
    dialogue = Dialogue(library)
    converse(dialogue, "say start", "load sub")
    assert len(dialogue.graph) == 5
    assert converse(dialogue, "undo")[0] == "I removed the last step: load sub. What should I do next?"
    assert len(dialogue.graph) == 1


# --- teach(): the loop the CLI runs ---------------------------------------------------------

def test_teach_prints_the_exchange_and_ends_at_the_end_of_input(tmp_path, capsys):
    import io
    out = io.StringIO()
    dialogue = Dialogue(TaskLibrary(tmp_path), name="walk")
    turns = teach(dialogue, ["forward 1 meter", "", "turn left"], out=out)
    assert out.getvalue().splitlines() == [
        "User: forward 1 meter", f"Robot: I will go forward for 1 meter. {replies.NEXT}",
        "User: turn left", f"Robot: I will turn left for 90 degrees. {replies.NEXT}",
        "Robot: OK, the instruction is finished, with 2 steps. I saved it as walk."]
    assert turns[-1].done and TaskLibrary(tmp_path).names() == ["walk"]
