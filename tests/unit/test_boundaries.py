"""Every number and text crossing a boundary of the task language: task files, the parser, the
dialogue, the run budget and the executor. Out-of-range numbers, lone surrogates and control
characters are refused with a clear error that names the limit; nothing crashes.

The property tests throw huge integers, NaN, infinities, negative zero, booleans and strings at
each boundary; the limits themselves live in graph/limits.py.
"""

from __future__ import annotations

import copy
import json
import math
import os
import subprocess
import sys
import threading
from pathlib import Path

import unicodedata

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from api.errors import GraphFormatError, TaskNotFoundError, TeachbotError
from api.robot import MoveReply, MoveStatus, Pose2D
from cli.main import main
from executor.runner import Budget, Executor
from executor.trace import Outcome
from graph import limits, store
from graph.store import (TaskLibrary, TaskNameError, dumps, graph_from_dict, loads, read_task,
                         temp_name, write_task)
from graph.vertices import Do, Graph, Move, Say
from nlu.dialogue import Dialogue
from nlu.parser import parse

from executor_fixtures import KinematicRobot
from paths import BAD_TASKS as BAD
from paths import REPO

CONTROL = json.loads((BAD / "_control-valid.json").read_text())
HUGE = int("1" * 400)  # a 400-digit integer: too large for a float
HI = Graph((Do(0, Say("hi")),), start=0)  # the smallest task: say "hi"
SETTINGS = settings(max_examples=150, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])

# Anything a hostile file or user could put where a number goes.
hostile_numbers = st.one_of(
    st.integers(min_value=-(10 ** 400), max_value=10 ** 400),
    st.sampled_from([HUGE, -HUGE, 10 ** 309, 2 ** 1024, 0, 1, -1, 999, 1000]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([float("nan"), float("inf"), float("-inf"), -0.0, 0.0, 1e308, -1e308,
                     5e-324, 100.0, 100.00000000000001, 8 * math.pi]),
    st.booleans(),
    st.text(max_size=10),
    st.none(),
)


@pytest.fixture
def library(tmp_path) -> TaskLibrary:
    """A task library in the test's own folder, holding the task "get coffee" (HI)."""
    library = TaskLibrary(tmp_path)
    library.save("get coffee", HI)
    return library


def control_with(place: tuple, value) -> dict:
    """The valid control task with one value replaced (place: a path of keys and indices)."""
    data = copy.deepcopy(CONTROL)
    target = data
    for key in place[:-1]:
        target = target[key]
    target[place[-1]] = value
    return data


def task_text(place: tuple, literal: str) -> str:
    """The control task's JSON text with `literal` (raw JSON) at `place`."""
    marker = "__LITERAL__"
    return json.dumps(control_with(place, marker)).replace(f'"{marker}"', literal)


# --- task files: a 400-digit integer anywhere a number goes ---------------------------------

NUMBER_PLACES = {
    "dx": ("vertices", 2, "action", "dx"),
    "dy": ("vertices", 2, "action", "dy"),
    "dtheta": ("vertices", 3, "action", "dtheta"),
    "vt": ("vertices", 0, "action", "vt"),
    "vr": ("vertices", 1, "action", "vr"),
    "distance": ("vertices", 0, "until", "value"),
    "angle": ("vertices", 1, "until", "value"),
    "landmark": ("vertices", 4, "condition", "landmark"),
    "id": ("vertices", 3, "id"),
    "child": ("vertices", 3, "children", 0),
    "start": ("start",),
    "version": ("version",),
}


def _place_text(place: tuple) -> str:
    text = ""
    for key in place:
        text += f"[{key}]" if isinstance(key, int) else (f".{key}" if text else key)
    return text


@pytest.mark.parametrize("key", sorted(NUMBER_PLACES))
def test_a_400_digit_integer_is_refused_naming_file_key_and_range(key, tmp_path):
    place = NUMBER_PLACES[key]
    path = tmp_path / "big.json"
    path.write_text(task_text(place, str(HUGE)))
    with pytest.raises(GraphFormatError) as caught:
        read_task(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: {_place_text(place)}: "), message
    assert "allowed" in message, message
    assert len(message) < 400, message  # the number is shortened, not printed whole
    with pytest.raises(GraphFormatError, match="allowed"):  # the same from a decoded dict
        graph_from_dict(control_with(place, HUGE), "big.json")


@pytest.mark.parametrize("argv", [("tasks", "check", "{path}"), ("tasks", "show", "{path}"),
                                  ("show", "{path}"), ("run", "{path}")],
                         ids=["tasks check", "tasks show", "show", "run"])
def test_cli_reports_a_400_digit_integer_without_a_traceback(argv, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("TEACHBOT_TASKS", str(tmp_path / "lib"))
    path = tmp_path / "big.json"
    path.write_text(task_text(NUMBER_PLACES["dx"], str(HUGE)))
    status = main([a.format(path=path) for a in argv],
                  modules=("cli.tasks", "cli.run"))
    out = capsys.readouterr()
    assert status in (1, 2)
    assert "vertices[2].action.dx" in out.out + out.err
    assert "Traceback" not in out.out + out.err


@pytest.mark.integration
def test_tasks_check_on_a_400_digit_integer_in_a_process(tmp_path):
    path = tmp_path / "big.json"
    path.write_text(task_text(NUMBER_PLACES["dtheta"], str(HUGE)))
    result = subprocess.run([sys.executable, "-m", "cli", "tasks", "check", str(path)],
                            capture_output=True, text=True, timeout=120,
                            cwd=REPO)
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr
    assert "vertices[3].action.dtheta" in result.stdout


@SETTINGS
@given(key=st.sampled_from(sorted(NUMBER_PLACES)), value=hostile_numbers)
def test_task_reader_takes_only_finite_numbers_in_range(key, value):
    place = NUMBER_PLACES[key]
    data = control_with(place, value)
    try:
        graph = graph_from_dict(data, "t.json")
    except GraphFormatError as error:
        assert str(error).startswith("t.json: ")
        return
    # Accepted: it is the number given, as a finite float (or int for ids) within its range.
    assert not isinstance(value, (bool, str)) and value is not None
    vertex = graph[place[1]] if place[0] == "vertices" else None
    if key in ("dx", "dy", "dtheta", "vt", "vr"):
        got = getattr(vertex.action, key)
        assert isinstance(got, float) and math.isfinite(got) and got == value
        assert limits.move_problem(vertex.action) is None
    if key in ("distance", "angle"):
        got = vertex.until.value
        assert isinstance(got, float) and got == value
        assert got in (limits.LANDMARK_DISTANCE_M if key == "distance"
                       else limits.LANDMARK_ANGLE_RAD)
    if key == "landmark":
        assert vertex.condition.landmark == value and value in limits.LANDMARK_ID


@SETTINGS
@given(key=st.sampled_from(sorted(NUMBER_PLACES)),
       literal=st.one_of(st.integers(-(10 ** 4000), 10 ** 4000).map(str),
                         st.sampled_from(["1e400", "-1e400", "NaN", "Infinity", "-Infinity",
                                          "-0.0", "1e-400", "true", '"5"', "null",
                                          "9" * 5000, "0." + "0" * 400 + "1"])))
def test_task_text_with_any_number_literal_loads_or_is_a_format_error(key, literal):
    text = task_text(NUMBER_PLACES[key], literal)
    try:
        loads(text, "t.json")
    except GraphFormatError as error:
        assert str(error).startswith("t.json: ")


# --- the parser and the dialogue: numbers as said --------------------------------------------

@pytest.mark.parametrize("text, limit", [
    ("forward 99999999999999999999 meters", "I can only go forward up to 100 meters at a time."),
    ("backward 200 meters", "I can only go backward up to 100 meters at a time."),
    ("forward 1e308 meters", "I can only go forward up to 100 meters at a time."),
    ("go forward 1,000 meters", "I can only go forward up to 100 meters at a time."),
    ("forward 20000 centimeters", "I can only go forward up to 100 meters at a time."),
    ("turn left 1000000 degrees", "I can only turn up to 1440 degrees at a time."),
    ("turn right 100 radians", "I can only turn up to 1440 degrees at a time."),
    ("forward until landmark 1 is visible max 500 meters",
     "I can only go forward up to 100 meters at a time."),
    ("turn until you are facing landmark 1 max 2000 degrees",
     "I can only turn up to 1440 degrees at a time."),
    ("if landmark 5000 is visible", "I only know landmarks 0 to 999."),
    ("forward until you are 500 meters from landmark 1",
     "I can only see landmarks up to 100 meters away."),
    ("turn until you are 200 degrees from landmark 2",
     "A landmark is at most 180 degrees from where I am heading."),
])
def test_out_of_range_numbers_are_refused_when_taught_with_the_limit(text, limit):
    command = parse(text)
    assert not command.understood, command
    assert command.reply == limit
    dialogue = Dialogue()
    turn = dialogue.hear(text)
    assert turn.reply == limit and not turn.changed
    assert len(dialogue.graph) == 0


@pytest.mark.parametrize("text, hint", [
    ("forward -5 meters", "backward 5 meters"),
    ("backward -5 meters", "forward 5 meters"),
    ("turn left -90 degrees", "turn right 90 degrees"),
    ("turn right −90 degrees", "turn left 90 degrees"),  # U+2212 MINUS SIGN
    ("forward until you are -2 meters from landmark 1", "cannot be negative"),
    ("if landmark -3 is visible", "cannot be negative"),
])
def test_a_negative_number_is_refused_not_taken_as_its_size(text, hint):
    command = parse(text)
    assert not command.understood, command
    assert hint in command.reply, command.reply


@pytest.mark.parametrize("text, dx", [
    ("forward 1e1 meters", 10.0),
    ("forward 2.5E1 meters", 25.0),
    ("forward 5e-1 meters", 0.5),
    ("forward +5 meters", 5.0),
    ("forward 1,5 meters", None),  # a decimal comma or a thousands comma: asked again
    ("forward 5.5.5 meters", None),
    ("forward 0.001 meters", None),  # below what the replies can say (1 cm)
])
def test_written_numbers_are_read_as_written_or_refused(text, dx):
    command = parse(text)
    if dx is None:
        assert not command.understood, command
        assert command.reason
    else:
        assert command.understood, command.reason
        assert command.action.dx == dx


def test_a_refused_number_in_the_dialogue_changes_nothing_and_teaching_goes_on():
    dialogue = Dialogue()
    dialogue.hear("forward 2 meters")
    before = dialogue.graph
    assert dialogue.hear("turn left 1000000 degrees").reply == \
        "I can only turn up to 1440 degrees at a time."
    assert dialogue.graph == before
    assert dialogue.hear("turn left 90 degrees").changed


number_text = st.one_of(
    hostile_numbers.map(str),
    st.floats(allow_nan=False, allow_infinity=False).map(repr),
    st.integers(-(10 ** 30), 10 ** 30).map(lambda n: f"{n:,}"),
    st.from_regex(r"[+\-−]?[0-9]{1,400}(\.[0-9]{0,5})?([eE][+\-]?[0-9]{1,4})?", fullmatch=True),
)


@SETTINGS
@given(number=number_text, template=st.sampled_from([
    "forward {} meters", "backward {} m", "go forward {} centimeters", "turn left {} degrees",
    "turn right {} radians", "forward until landmark 1 is visible max {} meters",
    "turn until you are {} degrees from landmark 2", "if you are {} meters from landmark 1",
    "while landmark {} is visible", "turn around {}"]))
def test_parser_understands_only_numbers_within_the_limits(number, template):
    command = parse(template.format(number))
    json.dumps(command.to_dict(), ensure_ascii=False).encode("utf-8")
    if not command.understood:
        assert command.reply and command.reason
        return
    if command.action is not None:
        assert limits.move_problem(command.action) is None
    for condition in (command.until, command.condition):
        if condition is not None:
            assert limits.condition_problem(condition) is None


@SETTINGS
@given(value=st.floats(min_value=0.01, max_value=100.0))
def test_a_distance_written_in_range_is_taught_exactly(value):
    command = parse(f"forward {value!r} meters")
    assert command.understood, command.reason
    assert command.action.dx == value


@SETTINGS
@given(value=st.floats(min_value=100.0, exclude_min=True, allow_infinity=False))
def test_a_distance_written_beyond_the_limit_is_refused_with_it(value):
    command = parse(f"forward {value!r} meters")
    assert not command.understood
    assert command.reply == "I can only go forward up to 100 meters at a time."


# --- text: lone surrogates and control characters ---------------------------------------------

@pytest.mark.parametrize("text", ["say hello \ud800 world", "say hello \udfff", "say \ud83d",
                                  "say hello \x1b[31m world", "say hello\x00world",
                                  "say one\u2028two"])
def test_a_say_text_that_is_not_printable_text_is_refused_with_a_reason(text):
    command = parse(text)
    assert not command.understood
    assert "character" in command.reason
    encoded = json.dumps(command.to_dict(), ensure_ascii=False).encode("utf-8")
    assert b"\\ud8" not in encoded and "\ud800" not in command.text
    turn = Dialogue().hear(text)
    assert not turn.changed


def test_stop_with_a_stray_surrogate_still_stops():
    command = parse("stop \ud800")
    assert command.understood and command.kind == "stop"
    command.text.encode("utf-8")


@pytest.mark.parametrize("text", ["hello \ud800 world", "hello \x1b[2J", "one\ntwo", "\x7f"])
def test_a_say_text_that_is_not_printable_is_not_saved(text, tmp_path):
    graph = Graph((Do(0, Say(text)),), start=0)
    with pytest.raises(GraphFormatError, match=r"vertices\[0\]\.action\.text: .*character"):
        write_task(tmp_path / "t.json", graph)
    with pytest.raises(GraphFormatError):
        TaskLibrary(tmp_path / "lib").save("t", graph)
    assert not (tmp_path / "t.json").exists()


@pytest.mark.parametrize("name", ["get\x1b[31mcoffee", "get\ncoffee", "get \ud800 coffee"])
def test_a_task_name_with_control_characters_or_surrogates_is_refused(name, tmp_path):
    library = TaskLibrary(tmp_path)
    with pytest.raises(TaskNameError, match="character"):
        library.save(name, HI)
    assert list(tmp_path.glob("*.json")) == []


@SETTINGS
@given(text=st.text(alphabet=st.characters(blacklist_categories=()), max_size=30))
def test_any_say_text_is_saved_and_loaded_whole_or_refused_clearly(text):
    graph = Graph((Do(0, Say(text)),), start=0)
    try:
        data = dumps(graph)
    except GraphFormatError:
        return
    assert loads(data) == graph
    data.encode("utf-8")


@SETTINGS
@given(text=st.text(alphabet=st.characters(blacklist_categories=()), max_size=30))
def test_any_utterance_parses_to_a_command_that_encodes(text):
    command = parse(text)
    json.dumps(command.to_dict(), ensure_ascii=False).encode("utf-8")
    command.reply.encode("utf-8")
    if command.understood and isinstance(command.action, Say):
        dumps(Graph((Do(0, command.action),), start=0))


# --- files --------------------------------------------------------------------------------------

def _released(fifo: Path, writer: threading.Thread) -> None:
    """Unblock a writer thread stuck opening `fifo` (no reader came), then join it."""
    fd = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)
    try:
        writer.join(timeout=60)
    finally:
        os.close(fd)


def test_a_fifo_is_refused_not_read(tmp_path, capsys):
    fifo = tmp_path / "task.json"
    os.mkfifo(fifo)
    data = (BAD / "_control-valid.json").read_bytes()

    def feed():  # if the FIFO were read, it would get a valid task
        try:
            with open(fifo, "wb") as pipe:
                pipe.write(data)
        except BrokenPipeError:
            pass

    writer = threading.Thread(target=feed, daemon=True)
    writer.start()
    try:
        with pytest.raises(GraphFormatError, match=r"task\.json: .*not a regular file"):
            read_task(fifo)
        assert main(["tasks", "check", str(fifo)], modules=("cli.tasks",)) == 1
        assert "not a regular file" in capsys.readouterr().out
        for argv in (["tasks", "show", str(fifo)], ["show", str(fifo)]):
            assert main(argv, modules=("cli.tasks",)) == 2
            assert "is a FIFO (named pipe), not a regular file" in capsys.readouterr().err
    finally:
        _released(fifo, writer)


def test_a_fifo_in_the_library_is_reported_not_listed(library, tmp_path):
    os.mkfifo(tmp_path / "pipe.json")
    assert library.names() == ["get coffee"]
    assert [path.name for path, _ in library.broken()] == ["pipe.json"]


def _dead_pid() -> int:
    """A process id no process has now (searched down from the kernel's largest)."""
    pid = int(Path("/proc/sys/kernel/pid_max").read_text()) - 1
    while True:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return pid
        except PermissionError:
            pass
        pid -= 1


def _age(path: Path, seconds: float = 7200.0) -> None:
    stat = path.stat()
    os.utime(path, (stat.st_atime - seconds, stat.st_mtime - seconds))


def test_stale_temp_files_of_dead_writers_are_cleaned_on_list(library, tmp_path):
    dead, live = _dead_pid(), os.getpid()
    stale = tmp_path / temp_name("get-coffee.json", dead)
    versions = tmp_path / ".versions" / "get-coffee"
    versions.mkdir(parents=True)
    stale_version = versions / temp_name("1.json", dead)
    legacy = tmp_path / ".get-coffee.json.k2j3h4g5.tmp"  # a temp name without a writer's pid
    live_writer = tmp_path / temp_name("get-coffee.json", live)
    fresh_dead = tmp_path / temp_name("other.json", dead)  # the writer may be in another pid space
    forgotten = tmp_path / temp_name("old.json", live)  # no save takes an hour
    for path in (stale, stale_version, legacy, live_writer, fresh_dead, forgotten):
        path.write_bytes(b"{half")
    for path in (stale, stale_version, live_writer):
        _age(path, store.TEMP_GRACE_S + 60)
    for path in (legacy, forgotten):
        _age(path, store.STALE_TEMP_S + 60)
    assert library.names() == ["get coffee"]
    for path in (stale, stale_version, legacy, forgotten):
        assert not path.exists(), path
    assert live_writer.exists() and fresh_dead.exists()
    library.save("other", HI)  # saving cleans too
    _age(fresh_dead, store.TEMP_GRACE_S + 60)
    library.save("other", Graph((Do(0, Say("hello")),), start=0))
    assert not fresh_dead.exists() and live_writer.exists()


def test_names_list_only_tasks_that_load_once_each(library, tmp_path):
    good = json.loads((tmp_path / "get-coffee.json").read_text())
    for stem in ("truncated", "truncated-2", "truncated-3"):
        (tmp_path / f"{stem}.json").write_text('{"format": "teachbot-task", "name": "truncated", ')
    (tmp_path / "escape.json").write_text(json.dumps({**good, "name": "../../etc/passwd"}))
    (tmp_path / "dup.json").write_text(json.dumps(good)[:-1] + ', "name": "other"}')
    (tmp_path / "copy.json").write_text(json.dumps(good))  # a valid task under another file name
    names = library.names()
    assert len(names) == len(set(names))
    for name in names:
        assert library.resolve(name).parent == tmp_path
        library.load(name)
    assert "truncated" not in names and "../../etc/passwd" not in names
    assert names == ["copy", "escape", "get coffee"]  # valid files, listed by their file name
    broken = {path.name: reason for path, reason in library.broken()}
    assert set(broken) == {"truncated.json", "truncated-2.json", "truncated-3.json", "dup.json"}
    assert "duplicate key" in broken["dup.json"]


def test_tasks_lists_names_on_stdout_and_broken_files_on_stderr(library, tmp_path, capsys):
    (tmp_path / "half.json").write_text('{"format": "teachbot-task"')
    assert main(["tasks", "--tasks", str(tmp_path)], modules=("cli.tasks",)) == 0
    out = capsys.readouterr()
    assert out.out == "get coffee\n"
    assert "half.json" in out.err and "truncated" in out.err


@pytest.mark.parametrize("name", ["../outside", "../outside.json", "{outside}", "./../outside",
                                  "lib/../outside.json"])
def test_load_by_name_never_leaves_the_library(name, tmp_path, monkeypatch):
    outside = write_task(tmp_path / "outside.json", Graph((Do(0, Say("secret")),), start=0))
    library = TaskLibrary(tmp_path / "lib")
    library.save("get coffee", HI)
    monkeypatch.chdir(library.root)
    with pytest.raises((TaskNotFoundError, TaskNameError)):
        library.load(name.format(outside=outside))
    turn = Dialogue(library).hear("load " + name.format(outside=outside))
    assert not turn.changed


# --- the run budget and the executor ----------------------------------------------------------

@pytest.mark.parametrize("text", ["steps=" + "9" * 400, "time=1e308", "time=1e400",
                                  "steps=0", "time=-0.0", "time=nan", "steps=1e3",
                                  "steps=" + "9" * 5000])
def test_a_budget_out_of_range_is_refused_with_the_range(text):
    with pytest.raises(TeachbotError, match="allowed: .* to "):
        Budget.parse(text)


@SETTINGS
@given(steps=hostile_numbers, time_s=hostile_numbers)
def test_a_budget_is_finite_and_in_range_or_refused(steps, time_s):
    try:
        budget = Budget(steps, time_s)
    except TeachbotError:
        return
    assert budget.max_steps in limits.RUN_STEPS and budget.max_sim_time_s in limits.RUN_TIME_S


@pytest.mark.parametrize("move", [Move(1e20), Move(0.0, 0.0, 1e6), Move(-101.0), Move(70.0, 80.0),
                                  Move(5.0, vt=0.0), Move(0.0, 0.0, 1.0, vr=0.0),
                                  Move(float("inf")), Move(float("nan"))],
                         ids=["1e20 m", "1e6 rad", "-101 m", "106 m diagonal", "vt 0", "vr 0",
                              "inf", "nan"])
def test_a_move_out_of_range_ends_the_run_with_an_error_before_the_robot_moves(move):
    robot = KinematicRobot()
    trace = Executor(Graph((Do(0, move),), start=0), robot).run()
    assert trace.outcome is Outcome.ERROR
    assert trace.reason.startswith("vertex 0: ") and "allowed" in trace.reason, trace.reason
    assert robot.moves == [] and robot.at_rest


@pytest.mark.integration
def test_a_huge_move_on_the_sim_ends_the_run_with_an_error_and_the_robot_stays(sim_factory):
    from executor.robot import ZenohRobot

    sim = sim_factory(world="empty", speed=4)
    graph = Graph((Do(0, Move(1e20)),), start=0)
    with ZenohRobot(sim.session) as robot:
        before = robot.latest().state.pose
        trace = Executor(graph, robot).run()
        after = robot.latest().state.pose
    assert trace.outcome is Outcome.ERROR
    assert "allowed: -100 to 100 m" in trace.reason and trace.reason.startswith("vertex 0: ")
    assert math.hypot(after.x - before.x, after.y - before.y) < 0.01


class _InstantRobot(KinematicRobot):
    """A double whose move is done at once (the property below runs hundreds of moves)."""

    def move(self, request, interrupted):
        self.moves.append(request)
        return MoveReply(MoveStatus.DONE, Pose2D(self.x, self.y, self.theta), self.t)


@SETTINGS
@given(key=st.sampled_from(["dx", "dy", "dtheta", "vt", "vr"]), value=hostile_numbers)
def test_the_runner_sends_only_moves_within_the_limits(key, value):
    move = Move(**{"dx": 1.0, "dtheta": 0.5, key: value})
    robot = _InstantRobot()
    trace = Executor(Graph((Do(0, move),), start=0), robot).run()
    if limits.move_problem(move) is None:
        assert trace.outcome is Outcome.COMPLETED and len(robot.moves) == 1
        assert getattr(robot.moves[0], key) == value
    else:
        assert trace.outcome is Outcome.ERROR and robot.moves == []
        assert "allowed" in trace.reason
    assert robot.at_rest


@SETTINGS
@given(char=st.characters(blacklist_categories=()))
def test_the_unprintable_characters_are_exactly_the_refused_categories(char):
    refused = unicodedata.category(char) in limits.UNPRINTABLE_CATEGORIES
    assert (limits.text_problem(f"a{char}b") is not None) == refused
    assert limits.printable(f"a{char}b") == ("a\ufffdb" if refused else f"a{char}b")
