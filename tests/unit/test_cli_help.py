"""`--help` says what the code does: the defaults as the code resolves them, every command kind."""

from __future__ import annotations

import re

import pytest

from cli.main import build_parser
from nlu.parser import Block, CommandKind

STATE_RULE = "$TEACHBOT_STATE, else ${XDG_STATE_HOME:-~/.local/state}/teachbot"
MODEL_RULE = "$VOSK_MODEL_PATH, else ${XDG_CACHE_HOME:-~/.cache}/teachbot"


def help_text(*argv: str, capsys) -> str:
    with pytest.raises(SystemExit):
        build_parser().parse_args([*argv, "--help"])
    text = re.sub(r"-\n\s+", "-", capsys.readouterr().out)  # argparse also wraps after a '-'
    return " ".join(text.split())


def test_the_state_default_is_the_xdg_rule_the_lesson_follows(capsys, monkeypatch, tmp_path):
    from assistant.lesson import default_state_dir

    monkeypatch.delenv("TEACHBOT_STATE", raising=False)
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path))
    assert default_state_dir() == tmp_path / "teachbot"
    text = help_text("daemon", capsys=capsys)
    assert f"--state DIR where the lesson autosave lives (default: {STATE_RULE})" in text
    assert f"STATE: --state, else {STATE_RULE})" in text


@pytest.mark.parametrize("command", [("daemon",), ("hear",), ("listen",), ("model", "fetch"),
                                     ("model", "where")])
def test_the_model_default_is_the_lookup_voice_model_follows(command, capsys, monkeypatch,
                                                             tmp_path):
    from voice.model import MODEL_NAME, project_model_dir

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert project_model_dir() == tmp_path / "teachbot" / MODEL_NAME
    text = help_text(*command, capsys=capsys)
    assert f"{MODEL_RULE}/{MODEL_NAME}" in text
    assert "TEACHBOT_VOSK_MODEL" not in text


def test_model_help_names_the_variable_the_lookup_reads(capsys):
    text = help_text("model", capsys=capsys)
    assert "$VOSK_MODEL_PATH" in text and "TEACHBOT_VOSK_MODEL" not in text


def test_parse_help_lists_every_command_kind_and_block(capsys):
    text = help_text("parse", capsys=capsys)
    kinds = text.split("kind is one of ", 1)[1].split(".", 1)[0]
    assert [k.strip() for k in kinds.replace(" and ", ", ").split(",")] == \
        [str(kind) for kind in CommandKind]
    assert '"block": BLOCK' in text
    blocks = text.split("block (kind end) is one of ", 1)[1].split(".", 1)[0]
    assert [b.strip() for b in blocks.replace(" or ", ", ").split(",")] == [str(b) for b in Block]


@pytest.mark.parametrize("command, finds", [("remote", "Where to find the daemon"),
                                            ("run", "Where to find the robot"),
                                            ("sim", "`daemon` and `remote` find this robot"),
                                            ("daemon", "`teachbot remote` finds this daemon")])
def test_the_zenoh_group_says_what_its_endpoints_find(command, finds, capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args([command, "--help"])
    group = capsys.readouterr().out.split("\nzenoh:\n", 1)[1].split("\n\n", 1)[0]
    group = " ".join(group.split())
    assert finds in group
    assert "With only --connect, this process also listens on a free loopback port" in group
