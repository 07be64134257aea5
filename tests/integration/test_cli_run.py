"""`teachbot run` and `teachbot remote --reset` against the real sim, as a user types them."""

from __future__ import annotations

import json
import math
import shlex
import subprocess
import sys

from paper import GET_COFFEE, taught

from cli.run import EPILOG
from graph.store import TaskLibrary
from paths import REPO

POSE_TOLERANCE_M = 0.05  # closed-loop stops hold 3 cm; two runs from one start agree within this


def teachbot(*args: str, timeout_s: float = 240.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cli", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout_s)


def help_example(flag: str) -> list[str]:
    """The `teachbot run ...` example of `run --help` that uses `flag`, as argv after `teachbot`."""
    commands, command = [], ""
    for line in EPILOG.splitlines():
        if line.strip().startswith("teachbot ") or command:
            command += line.strip().removesuffix("\\") + " "
            if not line.rstrip().endswith("\\"):
                commands.append(shlex.split(command))
                command = ""
    chosen = [words for words in commands if words[:2] == ["teachbot", "run"] and flag in words]
    assert len(chosen) == 1, commands
    return chosen[0][1:]


def test_the_help_correction_example_corrects_figure_7_after_a_plain_run(sim_factory, tmp_path):
    library = TaskLibrary(tmp_path / "tasks")
    library.save("get coffee", taught(GET_COFFEE))
    taught_task = library.load("get coffee")
    sim = sim_factory(world="get_coffee", speed=3)
    flags = ("--tasks", library.root, "--connect", sim.endpoint, "--no-speaker")
    first = teachbot("run", "get coffee", *flags, "--trace", tmp_path / "first.json")
    assert first.returncode == 0, first.stdout + first.stderr
    corrected = teachbot(*help_example("--correct"), *flags, "--trace", tmp_path / "second.json")
    assert corrected.returncode == 0, corrected.stdout + corrected.stderr
    trace = json.loads((tmp_path / "second.json").read_text())
    assert trace["outcome"] in ("completed", "shutdown"), trace["reason"]
    saved = library.load("get coffee")
    assert saved[2].action.dx == 6.0 and taught_task[2].action.dx == 5.0
    assert [v for i, v in enumerate(saved.vertices) if i != 2] == \
        [v for i, v in enumerate(taught_task.vertices) if i != 2]
    assert library.load("get coffee", version=1) == taught_task
    before = json.loads((tmp_path / "first.json").read_text())["steps"][0]["pose"]
    after = trace["steps"][0]["pose"]  # from the start again (--reset), not from the counter
    assert math.hypot(after["x"] - before["x"], after["y"] - before["y"]) <= POSE_TOLERANCE_M


def test_remote_reset_puts_the_robot_back_at_its_start(sim_factory):
    sim = sim_factory(speed=3)
    sim.wait_for(lambda: sim.state is not None)
    start = sim.state.pose
    assert sim.move(dx=1.0).status == "done"
    sim.wait_for(lambda: math.dist((sim.state.pose.x, sim.state.pose.y), (start.x, start.y)) > 0.9)
    result = teachbot("remote", "--connect", sim.endpoint, "--reset")
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.startswith("robot cobot: reset to its start: x=")
    sim.wait_for(lambda: math.dist((sim.state.pose.x, sim.state.pose.y), (start.x, start.y))
                 <= 1e-3)
