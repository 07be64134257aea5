"""Push-to-talk end to end through a virtual microphone (a PulseAudio null sink): a key
press in the daemon's terminal, a recording played into the microphone, the command recognised,
the robot's reply rendered by TTS to a WAV. Also: audio recorded while the robot speaks is
dropped."""

from __future__ import annotations

import subprocess
import time
import wave

import numpy as np
import pytest
from daemon_fixtures import DaemonProcess
from voice_fixtures import FIXTURES, pulseaudio_available, virtual_microphone

from cli.daemon import muted


@pytest.mark.skipif(pulseaudio_available() is not None, reason=str(pulseaudio_available()))
def test_push_to_talk_speech_in_reply_out(tmp_path):
    recording = FIXTURES / "clean" / "fig5_03__en-f3_160.flac"  # "Forward 5 meters"
    with virtual_microphone() as env:
        daemon = DaemonProcess(tmp_path, None, extra=("--push-to-talk", "--device", "pulse"),
                               env=env, stdin=True)
        try:
            daemon.wait_log("press Enter or Space and speak")
            daemon.process.stdin.write(b"\n")  # the push-to-talk key (stdin is not a terminal)
            daemon.process.stdin.flush()
            time.sleep(0.5)
            subprocess.run(["paplay", "--device=vmic", str(recording)], env=env, check=True,
                           timeout=30)
            daemon.wait_log("robot: I will go forward for 5 meters. What should I do next?")
            assert "heard (push-to-talk)" in daemon.log()
            deadline = time.monotonic() + 20
            while not (wavs := sorted(daemon.say_to.glob("*i-will-go-forward-for-5*.wav"))):
                assert time.monotonic() < deadline, daemon.log()
                time.sleep(0.1)
            daemon.wait_log("press Enter or Space and speak", count=2)  # ready for the next one
        finally:
            daemon.process.stdin.close()
            daemon.close()
    with wave.open(str(wavs[0])) as reply:  # the reply out: real speech, of the right length
        seconds = reply.getnframes() / reply.getframerate()
    assert 1.5 < seconds < 10
    from voice.transcriber import Transcriber

    with Transcriber() as ears:
        heard = ears.hear_file(wavs[0])
    assert "forward" in heard.transcript.lower(), heard.transcript


class _Mouth:
    def __init__(self, busy_pattern):
        self.pattern = iter(busy_pattern)

    @property
    def busy(self):
        return next(self.pattern)


def test_audio_recorded_while_the_robot_speaks_is_dropped():
    loud = [np.full(480, 8000, dtype=np.int16) for _ in range(4)]
    out = list(muted(loud, _Mouth([False, True, True, False])))
    assert [int(np.abs(c).max()) for c in out] == [8000, 0, 0, 8000]


@pytest.mark.skipif(pulseaudio_available() is not None, reason=str(pulseaudio_available()))
def test_the_robots_own_voice_in_the_microphone_is_not_a_command(tmp_path):
    """The robot speaks into the same PulseAudio server the microphone records (its reply "I
    will go forward for 5 meters ..." would parse as a command). The key is pressed again while
    it speaks; only the user's next command, played after, is heard."""
    first = FIXTURES / "clean" / "fig5_03__en-f3_160.flac"  # "Forward 5 meters"
    second = FIXTURES / "clean" / "fig5_04__en-us_180.flac"  # "Turn left"
    with virtual_microphone() as env:
        daemon = DaemonProcess(tmp_path, None, env=env, stdin=True, speaker=True,
                               extra=("--push-to-talk", "--device", "pulse"))
        try:
            daemon.wait_log("press Enter or Space and speak")
            daemon.process.stdin.write(b"\n")
            daemon.process.stdin.flush()
            time.sleep(0.5)
            subprocess.run(["paplay", "--device=vmic", str(first)], env=env, check=True, timeout=30)
            daemon.wait_log("robot: I will go forward for 5 meters.")
            daemon.process.stdin.write(b"\n")  # pressed again while the robot answers aloud
            daemon.process.stdin.flush()
            wait_until_quiet = time.monotonic() + 8.0  # the reply is ~3.5 s of speech
            while time.monotonic() < wait_until_quiet:
                time.sleep(0.1)
            subprocess.run(["paplay", "--device=vmic", str(second)], env=env, check=True, timeout=30)
            daemon.wait_log("robot: I will turn left for 90 degrees.")
            log = daemon.log()
        finally:
            daemon.process.stdin.close()
            daemon.close()
    assert "no audio device for speech" not in log  # the robot really spoke into the server
    heard = [line.split(": ", 1)[1] for line in log.splitlines() if line.startswith("heard (")]
    assert heard == ["forward five meters", "turn left"], log
    assert log.count("robot: I will go forward for 5 meters.") == 1
