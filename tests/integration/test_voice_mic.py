"""The microphone path for real: a PulseAudio null sink of the test's own is the
virtual microphone; paplay plays a fixture into it; the sounddevice (PortAudio) recorder records
from the `pulse` device, the VAD ends the recording, and Vosk recognises the right command.
The test stops only the sound server it started (by pid), and the virtual microphone leaves
nothing behind in the temporary folder or HOME."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from voice_fixtures import FIXTURES, REPO, command_key, entries, virtual_microphone

pytestmark = pytest.mark.usefixtures("pulseaudio")


def fixture(uid: str) -> dict:
    return next(e for e in entries() if e["id"] == uid)


@pytest.fixture(scope="module")
def vmic():
    with virtual_microphone() as env:
        yield env


def played_and_heard(vmic, e: dict):
    """Play fixture `e` into the virtual mic while the recorder, VAD and Vosk hear it."""
    from voice.endpointer import EndReason, VadConfig
    from voice.recorder import Microphone
    from voice_fixtures import transcriber

    with Microphone("pulse") as mic:
        player = subprocess.Popen(["paplay", "--device=vmic", str(FIXTURES / e["file"])], env=vmic)
        try:
            heard = transcriber().hear_chunks(mic.chunks(), vad=VadConfig(no_speech_timeout_s=10))
        finally:
            player.wait(timeout=30)
    assert heard.utterance.reason == EndReason.SILENCE  # the VAD ended it, not the timeout
    assert command_key(heard.command.to_dict()) == command_key(e["expected"]), heard.transcript
    return heard


@pytest.mark.parametrize("uid", ["fig5_02", "fig5_06", "fig7_02"])
def test_recorder_vad_and_vosk_hear_a_fixture_played_into_the_virtual_mic(vmic, uid):
    played_and_heard(vmic, fixture(uid))


def test_listen_once_through_the_cli(vmic):
    e = fixture("fig5_03")
    listen = subprocess.Popen(
        [sys.executable, "-m", "cli", "listen", "--device", "pulse", "--once", "--json",
         "--timeout", "15"], cwd=REPO, env=vmic, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    try:
        listen.stdin.write("\n")  # "press Enter"
        listen.stdin.flush()
        # wait until it is recording (it says so on stderr) before playing
        line = ""
        while "press Enter" not in line:
            line += listen.stderr.read(1)
            assert listen.poll() is None, line
        subprocess.run(["paplay", "--device=vmic", str(FIXTURES / e["file"])], env=vmic, timeout=30)
        out, err = listen.communicate(timeout=60)
    finally:
        if listen.poll() is None:
            listen.kill()
            listen.wait()
    assert listen.returncode == 0, err
    import json

    result = json.loads(out.strip().splitlines()[-1])
    assert command_key(result["command"]) == command_key(e["expected"]), result["transcript"]
    assert result["file"].startswith("mic:")


def test_a_command_with_a_one_second_pause_is_heard_whole_through_the_virtual_mic(vmic):
    from voice_fixtures import family_entries

    e = next(f for f in family_entries("pauses", "sox 1.0 s") if f["id"] == "pause_turn_degrees")
    heard = played_and_heard(vmic, e)
    assert heard.utterance.speech_end_s - heard.utterance.start_s > e["pause_s"][1] - e["pause_s"][0]


USE_THE_VIRTUAL_MIC = """
import subprocess, sys
sys.path.insert(0, "tests")
from voice_fixtures import FIXTURES, virtual_microphone
from voice.recorder import Microphone
with virtual_microphone() as env:
    with Microphone("pulse") as mic:
        subprocess.run(["paplay", "--device=vmic", str(FIXTURES / sys.argv[1])], env=env, check=True)
        next(iter(mic.chunks()))
"""


def test_the_virtual_mic_leaves_nothing_in_the_temporary_folder_or_home(tmp_path):
    """The sound server, pactl, paplay and the recorder (PortAudio's pulse plugin, in this
    process) all use the fixture's runtime folder: no `pulse-*` runtime folder is made in the
    temporary folder (libpulse's fallback without one) and nothing is written to HOME."""
    scratch, home = tmp_path / "tmp", tmp_path / "home"
    scratch.mkdir()
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PULSE_", "XDG_RUNTIME"))}
    done = subprocess.run([sys.executable, "-c", USE_THE_VIRTUAL_MIC, fixture("fig5_02")["file"]],
                          cwd=REPO, env=dict(env, TMPDIR=str(scratch), HOME=str(home)),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in scratch.iterdir()) == []
    assert sorted(str(p.relative_to(home)) for p in home.rglob("*")) == []
