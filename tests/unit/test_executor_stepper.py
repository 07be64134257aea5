"""Narrow unit tests of the executor's stepper with a scripted kinematic robot double.

The real proof is tests/integration/test_executor_sim.py (the sim in its own process, over zenoh); these
pin down Algorithm 3's traversal, budgets, stops, correction mode and the controllers' logic.
"""

from __future__ import annotations

import math
import threading

import pytest

from api.errors import TeachbotError
from api.robot import LandmarkObservation, Landmarks, Pose3D, Twist
from executor.answers import ScriptedAnswers
from executor.correction import Corrector
from executor.perception import Perception, holds
from executor.runner import Budget, Executor
from executor.trace import Outcome, StepStatus
from graph import codec
from graph.vertices import Condition, Do, DoUntil, Graph, Move, Predicate

from executor_fixtures import KinematicRobot, RecordingSpeaker
from paper import COFFEE, GET_COFFEE, taught


def coffee_world(open_: bool = True) -> dict:
    """Landmark 1 ahead at 3 m; landmark 2 to the right; landmark 3 where the robot ends up."""
    marks = {1: (3.0, 0.0), 2: (2.0, -2.0)}
    if open_:
        marks[3] = (5.0, 2.5)  # seen after the corridor and the left turn in the double's world
    return marks


def test_get_coffee_traversal_open_and_closed():
    graph = taught(GET_COFFEE)
    # Where the robot is after the first three actions depends on geometry; put landmark 3 in
    # front of it after "turn left" by placing it from a dry run.
    dry = KinematicRobot(coffee_world(open_=False))
    trace = Executor(graph, dry, RecordingSpeaker()).run()
    assert trace.outcome is Outcome.SHUTDOWN and trace.said == []
    assert [s.result for s in trace.steps][:2] == [StepStatus.HELD, StepStatus.HELD]
    assert trace.steps[4].result is StepStatus.FALSE
    x, y, th = dry.x, dry.y, dry.theta
    marks = coffee_world(open_=False) | {3: (x + 2 * math.cos(th), y + 2 * math.sin(th))}
    robot, speaker = KinematicRobot(marks), RecordingSpeaker()
    trace = Executor(graph, robot, speaker).run()
    assert trace.outcome is Outcome.COMPLETED
    assert speaker.sentences == [COFFEE] and trace.said == [COFFEE]
    assert [s.vertex for s in trace.steps] == [0, 1, 2, 3, 4, 5]
    assert trace.final_pose == trace.steps[-1].pose
    assert robot.at_rest


def test_distance_controller_stops_at_value_and_slows_down():
    robot = KinematicRobot({1: (3.0, 0.0)})
    graph = taught(["forward until you are 0.5 meters from landmark 1", "stop"])
    trace = Executor(graph, robot).run()
    assert trace.steps[0].result is StepStatus.HELD
    assert robot.observe(1).distance == pytest.approx(0.5, abs=0.01)
    speeds = [c.vx for c in robot.commands if c.vx > 0]
    assert max(speeds) == pytest.approx(0.5) and min(speeds) < 0.1  # slowed near the goal


def test_bound_is_a_real_stop_and_the_run_goes_on():
    robot = KinematicRobot({})  # landmark 1 never seen
    graph = taught(["forward until you are 0.5 meters from landmark 1 max 1 meter", "say done", "stop"])
    trace = Executor(graph, robot, RecordingSpeaker()).run()
    assert [s.result for s in trace.steps] == [StepStatus.BOUND, StepStatus.SAID]
    assert robot.x == pytest.approx(1.0, abs=0.02) and robot.x <= 1.0 + 0.005
    assert trace.outcome is Outcome.COMPLETED


def wall_at(x_m: float):
    """An on_tick script: a wall across the robot's way at x = x_m, which it cannot drive into
    (like the sim's base, the step into it is not taken and the velocity drops to zero)."""
    def hold(robot: KinematicRobot) -> None:
        if robot.x > x_m:
            robot.x, robot.vel = x_m, Twist(0.0, robot.vel.vy, robot.vel.wz)
    return hold


def test_a_closed_loop_action_against_a_wall_fails_as_blocked_instead_of_pushing_for_ever():
    robot = KinematicRobot({})  # landmark 1 is behind the wall: never seen
    robot.on_tick = wall_at(0.8)
    graph = taught(["forward until you are 0.1 meters from landmark 1 max 5 meters", "say never",
                    "stop"])
    trace = Executor(graph, robot, RecordingSpeaker()).run()
    assert trace.outcome is Outcome.ERROR and "blocked" in trace.reason and trace.said == []
    assert robot.x == pytest.approx(0.8) and robot.t < 0.8 / 0.5 + 3.0  # gave up, not at 5 m
    assert robot.at_rest


def test_a_slow_approach_and_a_turn_on_the_spot_are_not_taken_for_blocked():
    robot = KinematicRobot({1: (0.6, 0.0)})  # the last part of the approach crawls near 0.04 m/s
    trace = Executor(taught(["forward until you are 0.5 meters from landmark 1", "stop"]), robot).run()
    assert trace.steps[0].result is StepStatus.HELD
    robot = KinematicRobot({})  # a full turn searching for a landmark never there: no translation
    trace = Executor(taught(["turn left until you are facing landmark 4", "stop"]), robot).run()
    assert trace.steps[0].result is StepStatus.BOUND


def test_facing_searches_in_the_action_direction_then_faces():
    robot = KinematicRobot({1: (-1.0, -2.0)})  # behind, to the right: turning right is shorter
    graph = taught(["turn right until landmark 1 is ahead", "stop"])
    trace = Executor(graph, robot).run()
    assert trace.steps[0].result is StepStatus.HELD
    assert abs(robot.observe(1).bearing) <= math.radians(1.0)
    assert all(c.wz <= 0 for c in robot.commands[:5])  # searched to the right first


def test_angle_turning_right_stops_with_the_landmark_to_the_right():
    robot = KinematicRobot({2: (2.0, -3.0)})
    graph = taught(["turn right until you are 30 degrees from landmark 2", "stop"])
    Executor(graph, robot).run()
    assert robot.observe(2).bearing == pytest.approx(math.radians(-30), abs=math.radians(1.0))


def test_while_true_ends_at_the_step_budget():
    graph = taught(["while landmark 1 is visible", "say hello", "end loop", "stop"])
    trace = Executor(graph, KinematicRobot({1: (2.0, 0.0)}), RecordingSpeaker(),
                     budget=Budget(max_steps=30)).run()
    assert trace.outcome is Outcome.BUDGET and len(trace.steps) == 30
    assert "step budget" in trace.reason


def test_sim_time_budget_stops_a_wait_that_never_ends():
    graph = taught(["while landmark 1 is visible", "turn until landmark 2 is ahead", "end loop", "stop"])
    robot = KinematicRobot({1: (2.0, 0.0)})  # no landmark 2: the turn never ends by itself
    trace = Executor(graph, robot, budget=Budget(max_sim_time_s=20.0)).run()
    assert trace.outcome is Outcome.BUDGET and "sim-time" in trace.reason
    assert 20.0 <= robot.t <= 21.0 and robot.at_rest


def test_stop_from_another_thread_halts_at_once():
    robot = KinematicRobot({})
    graph = taught(["forward until you see landmark 4 max 9 meters", "stop"])
    executor = Executor(graph, robot)

    stopped_at = []

    def stop_at_one_second(r):
        if r.t >= 1.0 and not stopped_at:
            # the double's time waits for the other thread, so the check is of ticks, not of
            # how soon the thread is scheduled
            stopper = threading.Thread(target=executor.stop, args=("user said stop",))
            stopper.start()
            stopper.join()
            stopped_at.append(r.t)
    robot.on_tick = stop_at_one_second
    trace = executor.run()
    assert trace.outcome is Outcome.STOPPED and trace.reason == "user said stop"
    assert robot.t <= stopped_at[0] + robot.dt and robot.at_rest


def test_estop_mid_move_gives_stopped():
    robot = KinematicRobot({})
    robot.estop_at = 0.5
    trace = Executor(taught(["forward 3 meters", "say never", "stop"]), robot, RecordingSpeaker()).run()
    assert trace.outcome is Outcome.STOPPED and "e-stop" in trace.reason and trace.said == []


def test_robot_lost_gives_error_with_zero_velocity_attempted():
    robot = KinematicRobot({1: (9.0, 0.0)})
    robot.lost_at = 0.7
    trace = Executor(taught(["forward until you are 0.5 meters from landmark 1", "stop"]), robot).run()
    assert trace.outcome is Outcome.ERROR and "went away" in trace.reason


def correcting(graph: Graph, robot: KinematicRobot,
               answers: list[str]) -> tuple[Executor, RecordingSpeaker]:
    """An executor in correction mode whose user gives `answers`, and the speaker it talks to."""
    speaker = RecordingSpeaker()
    corrector = Corrector(ScriptedAnswers(answers), speaker)
    return Executor(graph, robot, speaker, corrector=corrector), speaker


def test_correction_figure_7_revert_5_to_6_meters():
    graph = taught(["forward 5 meters", "say done", "stop"])
    robot = KinematicRobot({})
    executor, speaker = correcting(graph, robot, ["Revert.", "Forward 6 meters", "confirm"])
    trace = executor.run()
    assert speaker.sentences[:4] == [
        "Go forward for 5 meters.",
        "Should I confirm this action or revert it?",
        "Please give me a new command to replace this with.",
        "Action revised. The new action is go forward for 6 meters.",
    ]
    assert robot.x == pytest.approx(6.0, abs=1e-6)
    assert executor.graph[0] == Do(0, Move(dx=6.0), (1,))
    assert trace.revisions[0]["old"]["action"]["dx"] == 5.0
    assert trace.outcome is Outcome.COMPLETED
    # the trace holds the task file's JSON: its vertices and actions decode back
    revision = trace.revisions[0]
    assert codec.decode_vertex(revision["old"], 0) == graph[0]
    assert codec.decode_vertex(revision["new"], 0) == executor.graph[0]
    assert codec.decode_action(trace.steps[0].action) == Move(dx=6.0)


def test_correction_not_understood_is_asked_again_and_switches_to_closed_loop():
    graph = taught(["forward 5 meters", "say done", "stop"])
    robot = KinematicRobot({1: (3.0, 0.0)})
    executor, speaker = correcting(graph, robot, [
        "what?", "revert", "banana", "forward until you are 0.5 meters from landmark 1",
        "confirm"])
    trace = executor.run()
    assert speaker.sentences.count("Should I confirm this action or revert it?") == 3  # 2 + say done
    assert speaker.sentences.count("Please give me a new command to replace this with.") == 2
    revised = executor.graph[0]
    assert isinstance(revised, DoUntil) and revised.children == (1,)
    assert revised.until == Condition(1, Predicate.DISTANCE, 0.5)
    assert robot.observe(1).distance == pytest.approx(0.5, abs=0.01)
    assert trace.outcome is Outcome.COMPLETED


@pytest.mark.parametrize("answers", [["stop"], ["cancel"], ["revert", "stop"],
                                     ["revert", "cancel"]])
def test_stop_or_cancel_at_either_question_ends_the_run_before_the_action(answers):
    robot = KinematicRobot({})
    executor, speaker = correcting(taught(["forward 1 meters", "stop"]), robot, answers)
    trace = executor.run()
    assert trace.outcome is Outcome.STOPPED and trace.steps == []
    assert trace.reason == f"the user said {answers[-1]!r} in correction mode"
    assert speaker.sentences[-1] == "Ending the run."
    assert robot.x == 0.0 and robot.at_rest


def test_shutdown_as_a_replacement_makes_the_vertex_a_shutdown():
    executor, _ = correcting(taught(["forward 1 meters", "say done"]), KinematicRobot({}),
                             ["revert", "shutdown"])
    trace = executor.run()
    assert trace.outcome is Outcome.SHUTDOWN and trace.said == []
    assert [s.result for s in trace.steps] == [StepStatus.SHUTDOWN]


def test_correction_without_more_answers_stops():
    executor, _ = correcting(taught(["forward 1 meters", "stop"]), KinematicRobot({}), [])
    trace = executor.run()
    assert trace.outcome is Outcome.STOPPED and trace.steps == []


def _window(*frames):
    p = Perception()
    for t, marks in frames:
        p.add(Landmarks(t, tuple(LandmarkObservation(i, d, b, Pose3D(1, 0, 0.8)) for i, d, b in marks)))
    return p


def test_conditional_tolerances():
    p = _window((0.0, [(1, 0.53, math.radians(33))]), (0.03, []), (0.06, []))
    assert holds(Condition(1, Predicate.VISIBLE), p)  # seen 2 frames ago: still visible
    assert holds(Condition(1, Predicate.DISTANCE, 0.5), p)  # 0.53 <= 0.5 + 0.05
    assert not holds(Condition(1, Predicate.DISTANCE, 0.45), p)
    assert holds(Condition(1, Predicate.ANGLE, math.radians(30)), p)
    assert not holds(Condition(1, Predicate.FACING), p)
    assert holds(Condition(2, Predicate.VISIBLE, negate=True), p)
    gone = _window(*[(0.03 * i, []) for i in range(5)])
    assert not holds(Condition(1, Predicate.VISIBLE), gone)


def test_budget_parse():
    assert Budget.parse("steps=20,time=5") == Budget(20, 5.0)
    assert Budget.parse("time=30") == Budget(100_000, 30.0)
    for bad in ("steps=x", "speed=3", "time=-1", "steps"):
        with pytest.raises(TeachbotError):
            Budget.parse(bad)


def test_a_stop_that_races_the_robots_error_answer_ends_the_run_stopped():
    """A stop requested while a move is under way decides the outcome: the robot answering the
    move with an error after it (commander_lost, when the brake's lease renewal reaches it
    first) ends the run stopped with the stop's reason, not as an error."""
    from api.robot import MoveStatus
    from daemon_fixtures import ScriptedRobot

    robot = ScriptedRobot()
    robot.brake_ends_move_as = MoveStatus.COMMANDER_LOST
    executor = Executor(taught(["forward 6 meters", "stop"]), robot)
    result = {}
    runner = threading.Thread(target=lambda: result.update(trace=executor.run()))
    runner.start()
    while "move" not in robot.calls and runner.is_alive():
        threading.Event().wait(0.01)
    executor.stop("user said stop")
    robot.brake()
    runner.join(30)
    trace = result["trace"]
    assert trace.outcome is Outcome.STOPPED and trace.reason == "user said stop", trace.reason


def test_a_step_is_described_alike_from_its_record_and_from_its_json():
    from executor.trace import step_line

    graph = taught(["forward until you are 0.5 meters from landmark 1 max 5 meters",
                    "if landmark 2 is visible", "say hello", "end if", "stop"])
    trace = Executor(graph, KinematicRobot({1: (2.0, 0.0)}), RecordingSpeaker()).run()
    lines = [step_line(s) for s in trace.steps]
    assert lines == [step_line(s.to_dict()) for s in trace.steps]
    assert " DoUntil move -> " in lines[0] and " Conditional visible -> " in lines[1], lines
    full = step_line(trace.steps[0], values=True)
    assert "dx=5.0" in full and "until landmark 1 distance 0.5" in full, full
