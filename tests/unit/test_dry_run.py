"""The dry run (executor/dryrun.py): a task run in a private in-process copy of a world, faster
than real time, with what would happen said in words; goldens of Figure 5's task in the open and
the closed cafe, and the warnings of a move into a wall, a condition never met and a loop that
never ends."""

from __future__ import annotations

import json
import math

import pytest

from api.robot import Pose2D
from executor.dryrun import PrivateRobot, dry_run
from executor.runner import Budget
from executor.trace import TRACE_FORMAT, Outcome
from graph.builder import GraphBuilder
from graph.store import read_task
from graph.vertices import Condition, Move, Predicate, Say, degrees
from paths import GOLDEN
from sim.world import load_world

COFFEE = read_task(GOLDEN / "fig5_get_coffee.graph.json")
WORLDS = ("get_coffee", "get_coffee_closed")


def golden_view(result) -> dict:
    """What the golden files hold: the words, and the walk (vertex, type, result per step)."""
    return {"summary": result.summary, "warnings": result.warnings,
            "outcome": str(result.trace.outcome), "said": result.trace.said,
            "steps": [[s.vertex, s.type, str(s.result)] for s in result.trace.steps]}


@pytest.mark.parametrize("world", WORLDS)
def test_a_dry_run_of_get_coffee_is_as_its_golden_file_says(world):
    expected = json.loads((GOLDEN / f"fig5_get_coffee.dry_run.{world}.json").read_text())
    result = dry_run(COFFEE, world=world)
    assert golden_view(result) == expected
    counter = load_world(world).places["counter"]
    end = result.trace.final_pose
    assert math.hypot(end["x"] - counter.x, end["y"] - counter.y) < 0.25


def test_the_dry_run_trace_has_a_real_runs_format():
    trace = dry_run(COFFEE, world="get_coffee").trace.to_dict()
    assert trace["format"] == TRACE_FORMAT and trace["task"] == "get coffee"
    assert set(trace) == {"format", "version", "task", "robot", "outcome", "reason", "steps",
                          "final_pose", "said", "wavs", "revisions", "saved", "sim_time_s"}
    assert trace["steps"][0]["until"]["landmark"] == 1
    assert trace["steps"][4]["condition"]["predicate"] == "visible"


def test_it_starts_from_the_pose_it_is_given():
    pose = load_world("get_coffee").places["counter"]
    builder = GraphBuilder("look")
    builder.begin_if(Condition(3, Predicate.VISIBLE))
    builder.add_action(Say("open"))
    builder.end_if()
    result = dry_run(builder.build(), world="get_coffee", pose=pose)
    assert result.trace.said == ["open"]
    assert "find that Landmark 3 is seen, and say open" in result.summary


def test_a_move_into_a_wall_is_warned_about_and_ends_in_front_of_it():
    builder = GraphBuilder("bump")
    builder.add_action(Move(5.0))
    builder.add_action(Say("arrived"))
    result = dry_run(builder.build(), world="get_coffee")  # the corridor's far wall at 2.5 m
    assert result.trace.outcome is Outcome.ERROR and result.trace.said == []
    assert result.warnings[0].startswith("Step 1 (go forward for 5 meters) would hit an "
                                         "obstacle at x 2.2")
    assert "hit an obstacle" in result.summary and "in front of the obstacle" in result.summary


def test_a_closed_loop_move_against_a_wall_is_warned_about_once_and_ends_as_blocked():
    builder = GraphBuilder("press")
    builder.add_action(Move(5.0), until=Condition(1, Predicate.DISTANCE, 0.1))
    builder.add_action(Say("arrived"))
    # 1 m left of the start, facing the lab's wall beside the door (landmark 1 is not in sight)
    result = dry_run(builder.build(), world="get_coffee", pose=Pose2D(-1.0, 1.0, 0.0))
    assert result.trace.outcome is Outcome.ERROR and "blocked" in result.trace.reason
    assert [w for w in result.warnings if "hit an obstacle" in w] == [result.warnings[0]]
    assert "in front of the obstacle" in result.summary and result.trace.said == []


def test_a_condition_never_met_is_warned_about():
    builder = GraphBuilder("seek")
    builder.add_action(Move(2.0), Condition(9, Predicate.DISTANCE, 0.1))
    result = dry_run(builder.build(), world="empty")
    assert result.warnings == ["Step 1 (go forward until I am 0.1 meters from Landmark 9, at "
                               "most 2 meters) would never find its condition met: it would "
                               "stop at the end of its move."]
    assert "never finding that I am 0.1 meters from Landmark 9" in result.summary


def test_a_loop_that_never_ends_stops_at_the_budget_and_says_so():
    builder = GraphBuilder("spin")
    builder.begin_while(Condition(9, Predicate.VISIBLE, negate=True))
    builder.add_action(Move(dtheta=degrees(90), vt=0.2, vr=0.5))
    builder.end_while()
    result = dry_run(builder.build(), world="empty", budget=Budget(max_steps=60))
    assert result.trace.outcome is Outcome.BUDGET
    assert result.warnings[0].startswith("The run would not end within the budget (60 steps")
    assert "Step 1 (while Landmark 9 is not seen) would be checked 20 times: a loop that " \
           "never ends?" in result.warnings[0]
    assert "and " in result.summary and "more steps" in result.summary


def test_the_private_robot_is_faster_than_real_time_and_needs_no_zenoh():
    result = dry_run(COFFEE, world="get_coffee")
    assert result.sim_seconds > 20 and result.wall_seconds > 0
    assert result.trace.robot == "dry run"


def test_camera_perception_sees_the_first_landmark_as_the_sim_does():
    world = load_world("get_coffee")
    with PrivateRobot(world, perception="camera") as robot:
        seen = robot.latest().perception.latest.get(1)
    with PrivateRobot(world) as robot:
        guessed = robot.latest().perception.latest.get(1)
    assert seen is not None and guessed is not None
    assert abs(seen.distance - guessed.distance) < 0.15
    assert abs(seen.bearing - guessed.bearing) < math.radians(2)


def test_an_unknown_perception_is_refused():
    with pytest.raises(ValueError, match="geometry, camera"):
        PrivateRobot(load_world("empty"), Pose2D(0, 0, 0), perception="lidar")


def test_a_cancelled_dry_run_ends_stopped():
    builder = GraphBuilder("spin")
    builder.begin_while(Condition(9, Predicate.VISIBLE, negate=True))
    builder.add_action(Move(dtheta=degrees(90), vt=0.2, vr=0.5))
    builder.end_while()
    asked = []
    result = dry_run(builder.build(), world="empty",
                     cancel=lambda: asked.append(1) or len(asked) > 600)
    assert result.trace.outcome is Outcome.STOPPED
    assert result.summary.endswith("There the dry run was stopped.")
    assert result.sim_seconds < 10


def test_the_assistant_tries_a_task_from_its_robots_pose_and_the_robot_does_not_move(tmp_path):
    from daemon_fixtures import ScriptedRobot, open_assistant
    from graph.store import TaskLibrary

    library = TaskLibrary(tmp_path / "tasks")
    library.save("get coffee", COFFEE)
    robot = ScriptedRobot()
    assistant, events = open_assistant(library, tmp_path / "state", robot=robot,
                                       dry_world="get_coffee_closed")
    try:
        before = robot.latest().state.pose
        reply = assistant.hear("try get coffee")
        assert reply.command["kind"] == "dry_run"
        assert "find that Landmark 3 is not seen" in reply.reply
        assert robot.latest().state.pose == before
        assert assistant.runs.last_dry_run.trace.outcome is Outcome.SHUTDOWN
        assert not [e for e in events if str(e.kind) in ("outcome", "step")]
        assert assistant.lesson.steps == []  # a dry run is no step of a lesson
    finally:
        assistant.close()
