"""`teachbot run TASK --dry-run` as a user types it: from the sim robot's own pose, in the world
its sim names (or --world), the trace in a real run's format; the sim's robot never moves."""

from __future__ import annotations

import json
import math
import subprocess
import sys

from graph.store import TaskLibrary, read_task
from paths import GOLDEN, REPO
from test_cli_run import help_example

COFFEE = read_task(GOLDEN / "fig5_get_coffee.graph.json")


def teachbot(*args, timeout_s: float = 240.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cli", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout_s)


def test_a_dry_run_starts_from_the_robots_pose_in_its_sims_world(sim_factory, tmp_path):
    library = TaskLibrary(tmp_path / "tasks")
    library.save("get coffee", COFFEE)
    sim = sim_factory(world="get_coffee", speed=2)
    assert sim.move(dx=0.5).status == "done"  # the robot is no longer at the world's start
    before = sim.truth.robot
    done = teachbot("run", "get coffee", "--dry-run", "--tasks", library.root, "--connect",
                    sim.endpoint, "--trace", tmp_path / "dry.json")
    assert done.returncode == 0, done.stdout + done.stderr
    assert "dry run of 'get coffee' in world 'get_coffee' from the robot's pose" in done.stdout
    assert "I would go forward 2.6 meters until I am 0.1 meters from Landmark 1" in done.stdout
    assert "find that Landmark 3 is seen, and say I would like to order a cup of coffee" \
        in done.stdout
    trace = json.loads((tmp_path / "dry.json").read_text())
    assert trace["format"] == "teachbot-trace" and trace["outcome"] == "completed"
    assert trace["said"] == ["I would like to order a cup of coffee"]
    after = sim.truth.robot
    assert math.hypot(after.x - before.x, after.y - before.y) < 0.01  # it did not move


def test_the_help_dry_run_example_tries_the_closed_cafe_with_no_robot(tmp_path):
    library = TaskLibrary(tmp_path / "tasks")
    library.save("get coffee", COFFEE)
    done = teachbot(*help_example("--dry-run"), "--tasks", library.root, "--listen",
                    "tcp/127.0.0.1:0")
    assert done.returncode == 0, done.stdout + done.stderr
    assert "in world 'get_coffee_closed' from the world's start" in done.stdout
    assert "find that Landmark 3 is not seen" in done.stdout
    assert "There I would shut down." in done.stdout


def test_tasks_describe_prints_the_golden_description(tmp_path):
    library = TaskLibrary(tmp_path / "tasks")
    library.save("get coffee", COFFEE)
    done = teachbot("tasks", "describe", "get coffee", "--tasks", library.root)
    assert done.returncode == 0, done.stderr
    assert done.stdout == (GOLDEN / "fig5_get_coffee.describe.txt").read_text()


def test_a_dry_run_with_reset_starts_from_the_worlds_start_and_leaves_the_robot(sim_factory,
                                                                                 tmp_path):
    library = TaskLibrary(tmp_path / "tasks")
    library.save("get coffee", COFFEE)
    sim = sim_factory(world="get_coffee", speed=2)
    assert sim.move(dx=0.5).status == "done"  # a real --reset would put it back
    before = sim.truth.robot
    done = teachbot("run", "get coffee", "--dry-run", "--reset", "--tasks", library.root,
                    "--connect", sim.endpoint)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "in world 'get_coffee' from the world's start (--reset)" in done.stdout
    assert "I would go forward 3.1 meters until I am 0.1 meters from Landmark 1" in done.stdout
    after = sim.truth.robot
    assert math.hypot(after.x - before.x, after.y - before.y) < 0.01  # it was not reset


def test_a_dry_run_refuses_to_correct_as_a_usage_error(tmp_path):
    library = TaskLibrary(tmp_path / "tasks")
    library.save("get coffee", COFFEE)
    done = teachbot("run", "get coffee", "--dry-run", "--correct", "--answers", "confirm",
                    "--tasks", library.root, "--listen", "tcp/127.0.0.1:0")
    assert done.returncode == 2, done.stdout + done.stderr
    assert "teachbot run: error: --correct cannot be used with --dry-run" in done.stderr
    assert done.stdout == ""
