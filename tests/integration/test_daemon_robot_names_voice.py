"""By voice, through the running daemon's zenoh `audio` leaf (Vosk with the real model, espeak-ng
saying the command): "run get coffee on bravo" with two robots, alpha (the daemon's default) and
bravo, named with words the speech model knows. The daemon's grammar learns bravo's name from
its alive token, and the run goes to bravo only."""

from __future__ import annotations

import subprocess

import numpy as np
import soundfile as sf
from daemon_fixtures import connected, daemons  # noqa: F401  (fixtures)

LEAD_S, TAIL_S, FLOOR_DBFS = 0.8, 1.0, -60.0  # a quiet room's recording (test_multi_step_voice)


def spoken(tmp_path, sentence: str) -> bytes:
    path = tmp_path / "said.wav"
    subprocess.run(["espeak-ng", "-v", "en-us", "-s", "150", "-w", str(path), sentence],
                   check=True, timeout=60)
    speech, rate = sf.read(path, dtype="float32")
    quiet = lambda seconds: np.zeros(int(seconds * rate), np.float32)  # noqa: E731
    audio = np.concatenate([quiet(LEAD_S), speech, quiet(TAIL_S)])
    noise = np.random.default_rng(0).normal(0.0, 10 ** (FLOOR_DBFS / 20), audio.shape)
    sf.write(path, (audio + noise).astype(np.float32), rate)
    return path.read_bytes()


def test_run_on_a_robot_named_by_voice_moves_that_robot_only(sim_factory, daemons, tmp_path):
    alpha = sim_factory(world="empty", name="alpha", speed=2)
    bravo = sim_factory(world="empty", name="bravo", speed=2)
    daemon = daemons(alpha.endpoint, extra=("--robot", "alpha", "--connect", bravo.endpoint))
    with connected(daemon, timeout_s=180) as (client, events):
        for line in ("forward 1 meter", "stop", "save get coffee"):
            client.instruct(line)
        # bravo's alive token names it; the grammar is rebuilt with it in the background
        daemon.wait_log("the speech grammar hears the robot names alpha, bravo", timeout_s=300)
        start_alpha, start_bravo = alpha.truth.robot, bravo.truth.robot
        reply = client.audio(spoken(tmp_path, "run get coffee on bravo"), timeout_s=180)
        assert reply.command["kind"] == "run" and reply.command["robot"] == "bravo", reply
        assert reply.reply == "Running get coffee on bravo."
        assert events.wait("outcome", timeout_s=120).data["outcome"] == "completed"
        bravo.wait_for(lambda: abs(bravo.truth.robot.x - start_bravo.x - 1.0) < 0.05, 30)
        assert abs(alpha.truth.robot.x - start_alpha.x) < 0.01
