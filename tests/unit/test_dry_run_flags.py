"""`teachbot run TASK --dry-run` with the options a dry run cannot honour: each is refused as
argparse refuses a bad option (exit status 2, the option named, and why), before any task is
read or any robot is looked for; --reset is honoured (the dry run starts at the world's start)."""

from __future__ import annotations

import pytest

from cli.main import build_parser, main
from cli.run import refused_combination

REFUSED = {
    "correct": (["--dry-run", "--correct"], "--correct cannot be used with --dry-run"),
    "correct-answers": (["--dry-run", "--correct", "--answers", "confirm"],
                        "--correct cannot be used with --dry-run"),
    "answers": (["--dry-run", "--answers", "confirm"], "--answers is only for --correct"),
    "answers-real-run": (["--answers", "confirm"], "--answers is only for --correct"),
    "say-to": (["--dry-run", "--say-to", "out"], "--say-to cannot be used with --dry-run"),
}


@pytest.mark.parametrize("flags, said", REFUSED.values(), ids=REFUSED.keys())
def test_a_combination_a_dry_run_cannot_honour_is_a_usage_error(flags, said, capsys, tmp_path):
    # no such task and nothing listening: the refusal comes first
    with pytest.raises(SystemExit) as exited:
        main(["run", "no such task", *flags, "--tasks", str(tmp_path / "none")], ("cli.run",))
    assert exited.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: teachbot run ")
    assert f"teachbot run: error: {said}" in err


@pytest.mark.parametrize("flags", [["--dry-run"], ["--dry-run", "--reset"], ["--reset"],
                                   ["--correct"], ["--correct", "--answers", "confirm"],
                                   ["--say-to", "out"], ["--dry-run", "--no-speaker"]])
def test_the_combinations_that_make_sense_are_accepted(flags):
    args = build_parser(("cli.run",)).parse_args(["run", "get coffee", *flags])
    assert refused_combination(args) is None


def test_the_help_says_which_options_a_dry_run_refuses(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"], ("cli.run",))
    text = " ".join(capsys.readouterr().out.split())
    assert "not with --correct, --answers or --say-to" in text
    assert "with --reset, always the world's start" in text
