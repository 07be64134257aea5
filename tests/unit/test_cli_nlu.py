"""`teachbot parse`, `teachbot teach` and `teachbot demo` through the real console entry point."""

import io
import json
import re
import shlex
import subprocess
import sys

import pytest

from cli.main import main
from cli.demo import GET_COFFEE
from graph.store import TaskLibrary

from paths import GOLDEN


def test_parse_prints_one_json_object_per_argument(capsys):
    assert main(["parse", "forward 5 meters", "it is 5 more meters away"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2
    first, second = map(json.loads, lines)
    assert first["understood"] and first["kind"] == "action"
    assert first["vertex"]["action"]["dx"] == 5.0
    assert first["reply"] == "I will go forward for 5 meters."
    assert second["understood"] is False and second["reason"].startswith("no action keyword")


def test_parse_reads_stdin_lines_skipping_blank_ones(capsys, monkeypatch):
    monkeypatch.setattr(sys, "stdin", io.StringIO("if landmark 3 is visible\n\nsave get coffee\n"))
    assert main(["parse"]) == 0
    objects = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(o["kind"], o.get("name")) for o in objects] == [("if", None), ("save", "get coffee")]
    assert objects[0]["condition"]["landmark"] == 3


def test_teach_with_text_and_save(tmp_path, capsys):
    texts = ["--text", "forward 2 meters", "--text", "turn right 30 degrees", "--text", "stop"]
    assert main(["teach", "--tasks", str(tmp_path), "--save", "jog", *texts]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "User: forward 2 meters"
    assert out[-1] == "Robot: OK, the instruction is finished, with 2 steps. I saved it as jog."
    graph = TaskLibrary(tmp_path).load("jog")
    assert [v.action.dtheta for v in graph.vertices] == [0.0, pytest.approx(-0.5235987755982988)]


def test_teach_reads_stdin_uses_the_env_library_and_saves_only_when_asked(tmp_path, capsys,
                                                                           monkeypatch):
    monkeypatch.setenv("TEACHBOT_TASKS", str(tmp_path))
    monkeypatch.setattr(sys, "stdin", io.StringIO("say hello\nstop\n"))
    assert main(["teach"]) == 0
    assert capsys.readouterr().out.splitlines()[-1].endswith("Say save NAME to keep it.")
    assert TaskLibrary(tmp_path).names() == []
    monkeypatch.setattr(sys, "stdin", io.StringIO("say hello\nstop\nsave greet\n"))
    assert main(["teach"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == "Robot: I saved the task as greet."
    assert TaskLibrary(tmp_path).names() == ["greet"]


def test_typed_demo_teaches_saves_and_draws_figure_5(tmp_path, capsys):
    # the spoken demo with the robot run is tests/test_daemon_demo.py
    golden = json.loads((GOLDEN / "fig5_get_coffee.graph.json").read_text())
    conversation = json.loads((GOLDEN / "fig5_get_coffee.json").read_text())
    assert len(GET_COFFEE) == len(conversation["turns"])
    assert main(["demo", "--typed", "--no-run", "--tasks", str(tmp_path / "tasks"),
                 "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    for turn in conversation["turns"]:
        assert f"Robot: {turn['reply']}" in out
    from graph.store import graph_to_dict
    assert graph_to_dict(TaskLibrary(tmp_path / "tasks").load("get coffee")) == golden
    svg = (tmp_path / "out" / "get-coffee.svg").read_text()
    assert svg.lstrip().startswith("<?xml") and "<svg" in svg and "COND" in svg
    assert "digraph" in (tmp_path / "out" / "get-coffee.dot").read_text()


def test_the_teach_help_gives_figure_5_as_a_command_that_teaches_it(tmp_path, capsys):
    from cli.parse import TEACH_HELP
    from graph.store import graph_to_dict

    example = TEACH_HELP.split("# Figure 5", 1)[1].split("\n", 1)[1]
    command = ""
    for line in example.splitlines():
        command += line.strip().removesuffix("\\") + " "
        if not line.rstrip().endswith("\\"):
            break
    argv = shlex.split(command)
    assert argv[:2] == ["teachbot", "teach"]
    assert main([*argv[1:], "--tasks", str(tmp_path)]) == 0
    golden = json.loads((GOLDEN / "fig5_get_coffee.graph.json").read_text())
    assert graph_to_dict(TaskLibrary(tmp_path).load("get coffee")) == golden
    assert capsys.readouterr().out.splitlines()[-1].endswith("I saved it as get coffee.")


def test_typed_demo_counts_the_reply_wavs_that_exist_when_it_reports(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["demo", "--typed", "--no-run", "--no-speaker", "--tasks", str(tmp_path / "t"),
                 "--out", str(out)]) == 0
    reported = re.search(r"replies as WAVs: (\d+) in ", capsys.readouterr().out)
    wavs = sorted((out / "speech").glob("*.wav"))
    assert wavs, "the demo's replies were not rendered to WAVs"
    assert int(reported.group(1)) == len(wavs)


def test_python_m_cli_runs_the_parse_command():
    result = subprocess.run([sys.executable, "-m", "cli", "parse", "turn left"],
                            capture_output=True, text=True, check=True, timeout=60)
    assert json.loads(result.stdout)["vertex"]["action"]["dtheta"] == pytest.approx(1.5707963)


@pytest.mark.parametrize("command", ["parse", "teach", "demo"])
def test_help_is_complete(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    assert f"usage: teachbot {command}" in text
    if command != "demo":
        assert "examples:" in text
    if command == "teach":
        assert "--save NAME" in text and "--tasks DIR" in text and "--text" in text
