"""The dialogue fixtures (audio_fixtures/dialogue/: several steps in one utterance, "turn ninety
degrees clockwise", "what does get coffee do", "try get coffee", edits by voice) through `teachbot
hear`, the real VAD, Vosk recognisers and parser: each file comes out as its expected command
(the manifest's, `nlu.parser.parse` of its transcript), sequences step by step."""

from __future__ import annotations

import json
import subprocess
import sys

from voice_fixtures import FIXTURES, REPO, command_key, family_entries

DIALOGUE = family_entries("dialogue")


def test_every_dialogue_utterance_is_heard_as_its_command():
    run = subprocess.run([sys.executable, "-m", "cli", "hear",
                          *[str(FIXTURES / e["file"]) for e in DIALOGUE]],
                         cwd=REPO, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    lines = [json.loads(line) for line in run.stdout.splitlines() if line.strip()]
    assert len(lines) == len(DIALOGUE)
    wrong = [(e["transcript"], line["transcript"]) for e, line in zip(DIALOGUE, lines)
             if command_key(line["command"]) != command_key(e["expected"])]
    assert not wrong, wrong


def test_the_family_holds_what_the_dialogue_needs():
    kinds = {e["expected"].get("kind") for e in DIALOGUE}
    assert {"sequence", "describe", "dry_run", "edit", "action"} <= kinds
    assert all(e["expected"]["understood"] for e in DIALOGUE)
