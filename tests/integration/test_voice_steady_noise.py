"""Steady noise suppressed in front of the recognisers, through `teachbot hear` and the real
Vosk model: a command in white noise at 10 dB is heard whole with the noise suppressed, its clean
copy passes unchanged, and --no-denoise turns the suppression off."""

from __future__ import annotations

import json
import subprocess
import sys

from voice_fixtures import FIXTURES, REPO, command_key, entries

TEACHBOT = [sys.executable, "-m", "cli"]


def hear_cli(*args) -> list[dict]:
    result = subprocess.run([*TEACHBOT, "hear", *map(str, args)], cwd=REPO, capture_output=True,
                            text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    return [json.loads(line) for line in result.stdout.splitlines()]


def backwards(snr_db):
    return next(e for e in entries(snr_db) if e["id"] == "kw_backwards_cm" and e["voice"] == "en")


def test_a_command_in_white_noise_is_heard_whole_with_the_noise_suppressed():
    noisy, clean = backwards(10), backwards("clean")
    heard_noisy, heard_clean = hear_cli(FIXTURES / noisy["file"], FIXTURES / clean["file"])
    assert heard_noisy["audio"]["front_end"] == "steady noise"
    assert command_key(heard_noisy["command"]) == command_key(noisy["expected"]), \
        heard_noisy["transcript"]
    assert heard_clean["audio"]["front_end"] is None  # a quiet room: the audio as it is
    assert command_key(heard_clean["command"]) == command_key(clean["expected"])


def test_no_denoise_leaves_the_noise_in():
    noisy = backwards(10)
    line, = hear_cli("--no-denoise", FIXTURES / noisy["file"])
    assert line["audio"]["front_end"] is None
    assert line["audio"]["noise_floor_dbfs"] > -50  # the noise was there to suppress
