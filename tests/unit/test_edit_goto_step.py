"""Correction mode's "go to step N" (executor/correction.py, executor/runner.py): the walk moves
to a step of the task's description; the action asked about does not run; a step that does not
exist is said and the question asked again."""

from __future__ import annotations

from executor.answers import ScriptedAnswers
from executor.correction import Corrector
from executor.runner import Executor
from executor.trace import Outcome
from executor_fixtures import KinematicRobot
from test_executor_stepper import RecordingSpeaker

from paper import taught

TASK = ["forward 1 meter", "say one", "say two", "say three", "stop"]


def correcting(answers):
    graph = taught(TASK)
    speaker = RecordingSpeaker()
    corrector = Corrector(ScriptedAnswers(answers), speaker, graph=graph)
    return Executor(graph, KinematicRobot({}), speaker, corrector=corrector), speaker


def test_go_to_step_3_skips_to_it_and_asks_about_it():
    executor, speaker = correcting(["go to step 3", "confirm", "confirm"])
    trace = executor.run()
    assert trace.said == ["two", "three"]
    assert trace.outcome is Outcome.COMPLETED
    assert "Going to step 3: say two." in speaker.sentences
    assert [s.vertex for s in trace.steps] == [2, 3]


def test_go_back_to_step_1_runs_it_again():
    executor, speaker = correcting(["confirm", "confirm", "go to step 1", "confirm", "confirm",
                                    "confirm", "confirm"])
    trace = executor.run()
    assert [s.vertex for s in trace.steps] == [0, 1, 0, 1, 2, 3]
    assert trace.said == ["one", "one", "two", "three"]


def test_a_step_that_does_not_exist_is_said_and_asked_again():
    executor, speaker = correcting(["go to step 9", "go to step 4", "confirm"])
    trace = executor.run()
    assert "There is no step 9; the task has steps 1 to 4." in speaker.sentences
    assert trace.said == ["three"]


def test_go_to_a_step_at_the_replacement_question_too():
    executor, speaker = correcting(["revert", "go to step 4", "confirm"])
    assert executor.run().said == ["three"]


def test_go_to_a_check_judges_it_next():
    graph = taught(["say one", "if landmark 3 is visible", "say seen", "end if", "say other",
                    "end if", "stop"])
    speaker = RecordingSpeaker()
    corrector = Corrector(ScriptedAnswers(["go to step 2", "confirm"]), speaker, graph=graph)
    trace = Executor(graph, KinematicRobot({}), speaker, corrector=corrector).run()
    assert "Going to step 2: if Landmark 3 is seen." in speaker.sentences
    assert [s.type for s in trace.steps] == ["Conditional", "Do"]
    assert trace.said == ["other"]


def test_a_step_revised_after_going_to_it_is_saved_as_that_step():
    executor, speaker = correcting(["go to step 2", "revert", "say deux"])
    trace = executor.run()
    assert trace.said == ["deux"] and trace.outcome is Outcome.STOPPED  # no more answers
    assert trace.revisions[0]["vertex"] == 1
    assert trace.revisions[0]["old"]["action"]["text"] == "one"
    assert executor.graph[1].action.text == "deux" and executor.graph[0].action.dx == 1.0
