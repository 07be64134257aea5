"""`teachbot show` and `teachbot tasks`: drawing tasks and managing the task library."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from paths import REPO

from cli.main import main
from graph.store import TaskLibrary, read_task, write_task
from test_store import FOLLOW, GET_COFFEE

from paths import BAD_TASKS as BAD
needs_dot = pytest.mark.usefixtures("graphviz")


def run(*argv: str) -> int:
    return main(list(argv), modules=("cli.tasks",))


@pytest.fixture
def library(tmp_path, monkeypatch):
    monkeypatch.delenv("TEACHBOT_TASKS", raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))  # never the user's real library
    lib = TaskLibrary(tmp_path / "lib")
    lib.save("get coffee", GET_COFFEE)
    lib.save("follow the sign", FOLLOW)
    return lib


@needs_dot
def test_show_draws_svg_from_a_library_name(library, tmp_path, capsys):
    out = tmp_path / "coffee.svg"
    assert run("show", "Get Coffee", "--out", str(out), "--tasks", str(library.root)) == 0
    assert "COND: landmark[3].visible" in out.read_text()
    assert f"to {out}" in capsys.readouterr().out


@needs_dot
def test_show_draws_png_from_a_path(tmp_path):
    path = write_task(tmp_path / "follow.json", FOLLOW)
    out = tmp_path / "follow.png"
    assert run("show", str(path), "--out", str(out)) == 0
    assert out.read_bytes().startswith(b"\x89PNG")


def test_show_without_out_prints_dot(library, capsys, monkeypatch):
    monkeypatch.setenv("TEACHBOT_TASKS", str(library.root))  # the env var instead of --tasks
    assert run("show", "follow the sign") == 0
    out = capsys.readouterr().out
    assert out.startswith("digraph") and 'v0 -> end [label="false"];' in out


def test_show_missing_task_lists_tasks(library, capsys):
    assert run("show", "get tea", "--out", "x.svg", "--tasks", str(library.root)) == 2
    err = capsys.readouterr().err
    assert err.startswith("teachbot: error: no task named 'get tea'")
    assert "saved tasks: 'follow the sign', 'get coffee'" in err


def test_show_bad_file_names_the_place(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert run("show", str(BAD / "code-string-in-action.json"), "--out", "x.svg") == 2
    assert "vertices[3].action: unknown key(s) 'code'" in capsys.readouterr().err
    assert not (tmp_path / "x.svg").exists()
    assert not (tmp_path / "teachbot-pwned-marker").exists()


def test_show_without_graphviz_says_so(library, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path / "empty-bin"))
    assert run("show", "get coffee", "--out", str(tmp_path / "x.png"),
               "--tasks", str(library.root)) == 2
    assert "Graphviz program 'dot' is not installed" in capsys.readouterr().err


def test_tasks_lists_names(library, capsys):
    assert run("tasks", "--tasks", str(library.root)) == 0
    assert capsys.readouterr().out == "follow the sign\nget coffee\n"
    assert run("tasks", "list", "--tasks", str(library.root)) == 0
    assert capsys.readouterr().out == "follow the sign\nget coffee\n"
    assert run("tasks", "--tasks", str(library.root), "list") == 0  # flag before the action
    assert capsys.readouterr().out == "follow the sign\nget coffee\n"


def test_tasks_empty_library(tmp_path, capsys):
    assert run("tasks", "list", "--tasks", str(tmp_path / "none")) == 0
    captured = capsys.readouterr()
    assert captured.out == "" and "no saved tasks in" in captured.err


def test_tasks_default_library_is_xdg(library, tmp_path, capsys):
    assert run("tasks", "where") == 0
    assert capsys.readouterr().out.strip() == str(tmp_path / "xdg" / "teachbot" / "tasks")


def test_tasks_show_outline_and_json(library, capsys):
    assert run("tasks", "show", "get coffee", "--tasks", str(library.root)) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("get coffee: 7 vertices, start 0 (")
    assert lines[1] == ("  0  ACT: move(5, 0, 0, 0.5, 0.5) STOP landmark[1].distance <= 0.1  -> 1")
    assert lines[5] == "  4  COND: landmark[3].visible  true -> 5, false -> 6"
    assert lines[7] == "  6  ACT: shutdown  -> END"
    assert run("tasks", "show", "get coffee", "--json", "--tasks", str(library.root)) == 0
    assert json.loads(capsys.readouterr().out)["format"] == "teachbot-task"


def test_tasks_versions_show_version_delete_rename(library, capsys):
    root = str(library.root)
    library.save("get coffee", FOLLOW)
    assert run("tasks", "versions", "get coffee", "--tasks", root) == 0
    assert capsys.readouterr().out.startswith("1\t")
    assert run("tasks", "show", "get coffee", "--version", "1", "--tasks", root) == 0
    assert "COND: landmark[3].visible" in capsys.readouterr().out
    assert run("tasks", "rename", "get coffee", "fetch coffee", "--tasks", root) == 0
    assert library.names() == ["fetch coffee", "follow the sign"]
    assert run("tasks", "rename", "fetch coffee", "Follow The Sign", "--tasks", root) == 2
    assert "a task named 'follow the sign' already exists" in capsys.readouterr().err
    assert run("tasks", "delete", "fetch coffee", "--tasks", root) == 0
    assert library.names() == ["follow the sign"]
    assert run("tasks", "delete", "fetch coffee", "--tasks", root) == 2
    assert "no task named 'fetch coffee'" in capsys.readouterr().err


def test_tasks_restore_makes_a_kept_version_current_and_keeps_the_replaced_one(library, capsys):
    root = str(library.root)
    library.save("get coffee", FOLLOW)  # a correction gone wrong: version 1 is the good one
    assert run("tasks", "restore", "Get Coffee", "1", "--tasks", root) == 0
    assert capsys.readouterr().out == (f"restored version 1 of 'get coffee' to "
                                       f"{library.path('get coffee')} (the replaced one is kept "
                                       "as version 2)\n")
    assert library.load("get coffee") == dataclasses.replace(GET_COFFEE, name="get coffee")
    assert library.load("get coffee", version=2) == dataclasses.replace(FOLLOW, name="get coffee")
    assert run("tasks", "versions", "get coffee", "--tasks", root) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split("\t")[0] for line in lines] == ["1", "2"]
    assert lines[1].split("\t")[2:] == [f"{len(FOLLOW)} vertices",
                                        str(library.version_path("get coffee", 2))]
    assert run("tasks", "restore", "get coffee", "7", "--tasks", root) == 2
    assert "task 'get coffee' has no version 7; kept versions: 1, 2" in capsys.readouterr().err


def test_tasks_check(library, capsys):
    good = str(library.path("get coffee"))
    assert run("tasks", "check", good) == 0
    assert capsys.readouterr().out == f"{good}: ok (7 vertices)\n"
    assert run("tasks", "check", good, str(BAD / "truncated.json")) == 1
    assert "truncated.json: truncated JSON" in capsys.readouterr().out


def test_console_script_help_lists_graph_commands():
    script = Path(sys.executable).with_name("teachbot")
    result = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=60,
                            env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"})
    assert result.returncode == 0
    assert "show" in result.stdout and "tasks" in result.stdout


def test_python_m_cli_runs_the_tasks_command(library):
    result = subprocess.run([sys.executable, "-m", "cli", "tasks", "--tasks", str(library.root)],
                            capture_output=True, text=True, timeout=60,
                            cwd=REPO)
    assert result.returncode == 0, result.stderr
    assert result.stdout == "follow the sign\nget coffee\n"
    assert read_task(library.path("follow the sign")).name == "follow the sign"
