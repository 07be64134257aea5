"""The executor against the real sim: `python -m cli sim` in its own process, over zenoh.

Ground truth (`truth`) is read by these tests only, to check where the robot really is; the
executor itself never subscribes to it. The sim runs at --speed 2-3 (sim time drives every
controller, so results hold at any speed the machine keeps up with).

Tolerances checked here:
- get coffee ends within COUNTER_TOLERANCE_M (position) and COUNTER_TOLERANCE_DEG (heading)
  of the world's "counter" place;
- "forward until you are 0.5 meters from landmark 1" stops within 3 cm of 0.5 m;
  "turn until landmark 1 is ahead" within 2 degrees of facing it.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import threading
import wave

import pytest
from paths import REPO
from executor_fixtures import RecordingSpeaker
from paper import COFFEE, FOLLOW_THE_SIGN, GET_COFFEE, taught

from executor.answers import ScriptedAnswers
from executor.correction import Corrector
from executor.robot import (MAX_MOVE_TIMEOUT_S, MOVE_TIMEOUT_MARGIN_S, ZenohRobot, move_timeout_s,
                            reset_robot)
from executor.runner import Budget, Executor
from executor.trace import Outcome, StepStatus
from graph.store import TaskLibrary
from graph.vertices import DoUntil
from api.robot import MoveRequest, MoveStatus, Pose2D, RobotError, wrap_angle
from sim.world import load_world

COUNTER_TOLERANCE_M = 0.35
COUNTER_TOLERANCE_DEG = 10.0


def teachbot_run(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "cli", "run", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


def transcribe(path) -> str:
    import vosk

    from voice.model import load_model

    with wave.open(str(path)) as wav:
        recogniser = vosk.KaldiRecognizer(load_model(), wav.getframerate())
        recogniser.AcceptWaveform(wav.readframes(wav.getnframes()))
    return json.loads(recogniser.FinalResult())["text"]


@pytest.fixture
def library(tmp_path):
    library = TaskLibrary(tmp_path / "tasks")
    library.save("get coffee", taught(GET_COFFEE))
    return library


def test_get_coffee_reaches_the_counter_and_asks_for_coffee(tmp_path, library, sim_factory):
    counter = load_world("get_coffee").places["counter"]
    sim = sim_factory(world="get_coffee", speed=3)
    result = teachbot_run("get coffee", "--tasks", str(library.root), "--connect", sim.endpoint,
                          "--no-speaker", "--say-to", str(tmp_path / "said"),
                          "--trace", str(tmp_path / "trace.json"))
    end = sim.settled_truth()
    assert result.returncode == 0, result.stdout + result.stderr
    trace = json.loads((tmp_path / "trace.json").read_text())
    assert trace["outcome"] == "completed", trace["reason"]
    assert trace["said"] == [COFFEE]
    assert [s["result"] for s in trace["steps"]][4] == "true"
    assert math.hypot(end.robot.x - counter.x, end.robot.y - counter.y) <= COUNTER_TOLERANCE_M
    assert abs(math.degrees(wrap_angle(end.robot.theta - counter.theta))) <= COUNTER_TOLERANCE_DEG
    wavs = list((tmp_path / "said").glob("*.wav"))
    assert [str(w) for w in wavs] == trace["wavs"]
    words = transcribe(wavs[0]).split()
    assert {"order", "cup", "coffee"} <= set(words), words


def test_get_coffee_closed_shuts_down_and_says_nothing(tmp_path, library, sim_factory):
    sim = sim_factory(world="get_coffee_closed", speed=3)
    result = teachbot_run("get coffee", "--tasks", str(library.root), "--connect", sim.endpoint,
                          "--no-speaker", "--say-to", str(tmp_path / "said"),
                          "--trace", str(tmp_path / "trace.json"))
    assert result.returncode == 0, result.stdout + result.stderr
    trace = json.loads((tmp_path / "trace.json").read_text())
    assert trace["outcome"] == "shutdown"
    assert trace["said"] == [] and list((tmp_path / "said").glob("*.wav")) == []
    assert trace["steps"][4]["result"] == "false" and trace["steps"][-1]["result"] == "shutdown"


def test_get_coffee_facing_a_wall_fails_as_blocked_and_leaves_the_robot_at_rest(tmp_path, library,
                                                                              sim_factory):
    # 1 m to the left of the start the robot faces the lab's wall beside the door: the first
    # closed-loop action ("forward until ... landmark 1 max 5 meters") can reach neither its
    # condition nor its bound.
    sim = sim_factory(world="get_coffee", speed=3)
    reset_robot(sim.session, pose=Pose2D(-1.0, 1.0, 0.0), timeout_s=60)
    result = teachbot_run("get coffee", "--tasks", str(library.root), "--connect", sim.endpoint,
                          "--no-speaker", "--trace", str(tmp_path / "trace.json"), timeout=300)
    trace = json.loads((tmp_path / "trace.json").read_text())
    assert trace["outcome"] == "error" and "blocked" in trace["reason"], result.stdout + result.stderr
    assert result.returncode != 0 and trace["said"] == []
    state = sim.states_since(0.0)[-1]
    assert abs(state.vel.vx) < 0.01 and abs(state.vel.vy) < 0.01
    assert -1.0 < sim.settled_truth().robot.x < 0.0  # drove up to the wall, not through it


def test_figure_7_revert_5_to_6_meters_moves_6_and_saves_6(tmp_path, library, sim_factory):
    answers = ["confirm", "confirm", "Revert.", "Forward 6 meters", "confirm", "confirm", "confirm"]
    sim = sim_factory(world="get_coffee", speed=3)
    result = teachbot_run("get coffee", "--tasks", str(library.root), "--connect", sim.endpoint,
                          "--no-speaker", "--correct", "--answers", *answers,
                          "--trace", str(tmp_path / "trace.json"))
    assert result.returncode == 0, result.stdout + result.stderr
    out = result.stdout
    figure_7 = ["robot: Go forward for 5 meters.",
                "robot: Should I confirm this action or revert it?",
                "robot: Please give me a new command to replace this with.",
                "robot: Action revised. The new action is go forward for 6 meters."]
    lines = [line for line in out.splitlines() if line.startswith("robot: ")]
    start = lines.index(figure_7[0])
    assert lines[start:start + 4] == figure_7
    trace = json.loads((tmp_path / "trace.json").read_text())
    before, after = trace["steps"][1]["pose"], trace["steps"][2]["pose"]
    assert trace["steps"][2]["action"]["dx"] == 6.0
    assert math.hypot(after["x"] - before["x"], after["y"] - before["y"]) == pytest.approx(6.0, abs=0.03)
    saved = library.load("get coffee")
    assert saved[2].action.dx == 6.0 and saved[2].children == (3,)
    assert len(library.versions("get coffee")) == 1
    assert library.load("get coffee", version=1)[2].action.dx == 5.0


def test_follow_the_sign_keeps_the_sign_between_0_3_and_1_0_m(sim_factory):
    graph = taught(FOLLOW_THE_SIGN)
    sim = sim_factory(world="follow_sign", speed=2)
    with ZenohRobot(sim.session) as robot:
        reset_robot(sim.session, sim.name)  # the person waits at the start, however late we are
        t0 = robot.latest().state.t
        # while the person stands still every condition holds at once and the loop goes round
        # once a camera frame (4 steps, 30 Hz): the default step budget must not end the minute
        trace = Executor(graph, robot, budget=Budget(max_sim_time_s=60.0)).run()
        # on a loaded machine the truth stream may lag the run's end: wait for its last minute
        sim.wait_for(lambda: sim.truth is not None and sim.truth.t >= t0 + 60.0, 60.0)
        samples = [s for s in sim.truth_since(t0) if s.t <= t0 + 60.0]
    assert trace.outcome is Outcome.BUDGET, trace.reason  # the loop follows until the budget
    assert "sim-time" in trace.reason, trace.reason
    distances = [s.landmark(1).distance for s in samples]
    inside = sum(0.3 <= d <= 1.0 for d in distances) / len(distances)
    assert samples[-1].t - samples[0].t >= 55.0
    assert inside >= 0.9, f"{inside:.0%} of {len(distances)} samples in [0.3, 1.0] m"


def test_closed_loop_precision_and_an_open_to_closed_switch(sim_factory):
    graph_face = taught(["Turn until landmark 1 is ahead", "Stop"])
    sim = sim_factory(world="empty", speed=2)
    with ZenohRobot(sim.session) as robot:
        # Correction mode switches "forward 5 meters" to closed loop (§3.5's second reason).
        graph = taught(["Forward 5 meters", "Stop"])
        speaker = RecordingSpeaker()
        answers = ScriptedAnswers(["revert", "forward until you are 0.5 meters from landmark 1"])
        executor = Executor(graph, robot, speaker, corrector=Corrector(answers, speaker))
        trace = executor.run()
        assert isinstance(executor.graph[0], DoUntil) and trace.outcome is Outcome.COMPLETED
        assert trace.steps[0].result is StepStatus.HELD
        assert sim.settled_truth().landmark(1).distance == pytest.approx(0.5, abs=0.03)
        # Turn away, then face it again.
        robot.move(MoveRequest(dtheta=math.radians(50)), lambda: False)
        trace = Executor(graph_face, robot).run()
        assert trace.steps[0].result is StepStatus.HELD
        assert abs(math.degrees(sim.settled_truth().landmark(1).bearing)) <= 2.0


def test_while_true_stops_at_the_budget(sim_factory):
    graph = taught(["While landmark 1 is visible", "Turn until landmark 1 is ahead", "End Loop", "Stop"])
    sim = sim_factory(world="empty", speed=3)
    with ZenohRobot(sim.session) as robot:
        trace = Executor(graph, robot, budget=Budget(max_steps=40)).run()
    assert trace.outcome is Outcome.BUDGET and len(trace.steps) == 40


def test_estop_mid_run_stops_with_the_robot_at_rest(sim_factory):
    graph = taught(["Forward 20 meters", "Say too far", "Stop"])
    sim = sim_factory(world="empty", speed=2)
    with ZenohRobot(sim.session) as robot:
        start = sim.truth.robot
        executor = Executor(graph, robot)
        runner = threading.Thread(target=executor.run)
        runner.start()
        sim.wait_for(lambda: math.hypot(sim.truth.robot.x - start.x, sim.truth.robot.y - start.y) >= 0.5)
        pressed_at = sim.state.t
        sim.estop(True)
        runner.join(20)
        stop = sim.stop_since(pressed_at)
        state = robot.latest().state
        sim.estop(False)
    assert executor.trace.outcome is Outcome.STOPPED and "e-stop" in executor.trace.reason
    assert executor.trace.said == []
    assert abs(state.vel.vx) < 1e-3 and abs(state.vel.wz) < 1e-3
    assert stop.distance_m <= stop.brake_budget_m, stop


def test_killing_the_sim_mid_run_ends_the_run_with_an_error(sim_factory):
    # how soon: bench/executor_bench.py's "robot lost" row (wall time depends on the machine)
    graph = taught(["Turn until landmark 9 is ahead", "Stop"])  # no landmark 9: turns on and on
    sim = sim_factory(world="empty", speed=1)
    with ZenohRobot(sim.session) as robot:
        executor = Executor(graph, robot)
        runner = threading.Thread(target=executor.run)
        runner.start()
        sim.wait_for(lambda: abs(sim.state.vel.wz) > 0.1)
        sim.terminate(signal.SIGKILL)
        runner.join(30)
    assert not runner.is_alive(), "the run did not end when its robot died"
    assert executor.trace.outcome is Outcome.ERROR and "went away" in executor.trace.reason


@pytest.mark.parametrize("request_", [MoveRequest(dx=1e20), MoveRequest(dx=100.0, vt=1e-300),
                                      MoveRequest(dtheta=1e300, vr=1e-9)], ids=repr)
def test_a_huge_move_waits_at_most_the_timeout_cap(request_):
    assert move_timeout_s(request_) == MAX_MOVE_TIMEOUT_S


def test_an_ordinary_move_waits_twice_its_duration_and_the_margin():
    # 1 m at 0.5 m/s, then a quarter turn at 0.5 rad/s: 2 s + pi s of sim time
    request = MoveRequest(dx=1.0, dtheta=math.pi / 2, vt=0.5, vr=0.5)
    assert move_timeout_s(request) == pytest.approx(2 * (2.0 + math.pi) + MOVE_TIMEOUT_MARGIN_S)


@pytest.mark.parametrize("request_", [MoveRequest(dx=math.nan), MoveRequest(dy=math.inf),
                                      MoveRequest(dtheta=-math.inf), MoveRequest(dx=1.0, vt=math.nan)],
                         ids=repr)
def test_a_move_of_no_finite_duration_is_refused(request_):
    with pytest.raises(RobotError, match="finite"):
        move_timeout_s(request_)


@pytest.mark.integration
def test_a_move_of_1e20_meters_is_refused_by_the_robot_not_by_a_timeout(sim):
    with ZenohRobot(sim.session) as robot:
        start = sim.truth.robot
        reply = robot.move(MoveRequest(dx=1e20), lambda: False)
    assert reply.status is MoveStatus.REJECTED and "'dx' must be in" in reply.error, reply
    assert sim.truth.robot == start
