"""Several steps, the new words and the saved-task commands by voice: espeak-ng says them into WAV
files (made here, in the test's folder), `teachbot hear` replays them through the same VAD and
recognisers as the microphone, and each comes out as the command its words parse to."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import soundfile as sf

from nlu.parser import parse
from voice_fixtures import REPO

SENTENCES = [
    "forward two meters then turn left",
    "go forward two meters and turn right thirty degrees",
    "say hello and then stop",
    "turn ninety degrees clockwise",
    "what does get coffee do",
    "in get coffee after step three add turn left",
    "in get coffee delete step two",
    "try get coffee",
]


def meaning(data: dict) -> dict:
    """A command's wire dict without the words it was said in (nor its steps')."""
    out = {k: v for k, v in data.items() if k not in ("text", "reply")}
    if "commands" in out:
        out["commands"] = [meaning(c) for c in out["commands"]]
    if "edit" in out and "command" in out["edit"]:
        out["edit"] = {**out["edit"], "command": meaning(out["edit"]["command"])}
    return out


# A recording has quiet before and after the speech (espeak-ng's file starts with it): 0.8 s
# before, 1 s after, with a -60 dBFS noise floor, as a quiet room's microphone gives.
LEAD_S, TAIL_S, FLOOR_DBFS = 0.8, 1.0, -60.0


def recorded(path):
    speech, rate = sf.read(path, dtype="float32")
    quiet = lambda seconds: np.zeros(int(seconds * rate), np.float32)  # noqa: E731
    audio = np.concatenate([quiet(LEAD_S), speech, quiet(TAIL_S)])
    noise = np.random.default_rng(0).normal(0.0, 10 ** (FLOOR_DBFS / 20), audio.shape)
    sf.write(path, (audio + noise).astype(np.float32), rate)


@pytest.fixture(scope="module")
def heard(tmp_path_factory):
    folder = tmp_path_factory.mktemp("said")
    files = []
    for k, sentence in enumerate(SENTENCES):
        path = folder / f"{k}.wav"
        subprocess.run(["espeak-ng", "-v", "en-us", "-s", "150", "-w", str(path), sentence],
                       check=True, timeout=60)
        recorded(path)
        files.append(str(path))
    result = subprocess.run([sys.executable, "-m", "cli", "hear", *files], cwd=REPO,
                            capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr
    lines = [json.loads(line) for line in result.stdout.splitlines()]
    assert [line["file"] for line in lines] == files
    return lines


@pytest.mark.parametrize("k", range(len(SENTENCES)), ids=SENTENCES)
def test_each_utterance_is_heard_as_its_command(heard, k):
    line = heard[k]
    assert line["decoder"].startswith("grammar"), line
    assert meaning(line["command"]) == meaning(parse(SENTENCES[k]).to_dict()), line["transcript"]


def test_the_steps_and_the_right_turn_come_through(heard):
    kinds = [line["command"]["kind"] for line in heard]
    assert kinds == ["sequence", "sequence", "sequence", "action", "describe", "edit", "edit",
                     "dry_run"]
    assert heard[3]["command"]["vertex"]["action"]["dtheta"] < 0  # clockwise is right
