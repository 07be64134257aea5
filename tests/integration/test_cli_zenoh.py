"""The common zenoh topologies of the command line, as real processes on loopback.

`teachbot sim --listen E`, `teachbot daemon --connect E` and `teachbot remote --connect E` find
each other: a process given only --connect also listens (on a free loopback port), so the peers
it meets through E can reach it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from paths import REPO

READY_TIMEOUT_S = 90.0


def teachbot(*args: str) -> list[str]:
    return [sys.executable, "-m", "cli", *map(str, args)]


@pytest.fixture
def started():
    """Start `teachbot` processes (stderr and stdout to a log file); each is stopped by pid."""
    processes: list[tuple[subprocess.Popen, Path]] = []

    def start(*args: str) -> tuple[subprocess.Popen, Path]:
        log = Path(tempfile.mkstemp(prefix="teachbot-cli-", suffix=".log")[1])
        with open(log, "wb") as out:
            process = subprocess.Popen(teachbot(*args), cwd=REPO, stdout=out,
                                       stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                       env=dict(os.environ, PYTHONUNBUFFERED="1"))
        processes.append((process, log))
        return process, log

    yield start
    for process, log in processes:
        if process.poll() is None:
            process.terminate()
            try:
                process.wait(10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(10)
        log.unlink(missing_ok=True)


def wait_for_text(process: subprocess.Popen, log: Path, text: str) -> None:
    deadline = time.monotonic() + READY_TIMEOUT_S
    while text not in log.read_text(errors="replace"):
        assert process.poll() is None, log.read_text(errors="replace")
        assert time.monotonic() < deadline, log.read_text(errors="replace")
        time.sleep(0.1)


def test_daemon_and_remote_given_only_the_sims_endpoint_talk(sim_factory, started, tmp_path):
    sim = sim_factory()  # `teachbot sim --listen E` on a free loopback port E
    daemon, log = started("daemon", "--connect", sim.endpoint, "--no-voice", "--no-speaker",
                          "--tasks", tmp_path / "tasks", "--state", tmp_path / "state")
    wait_for_text(daemon, log, "ready:")
    remote = subprocess.run(teachbot("remote", "--connect", sim.endpoint, "--timeout", "60",
                                     "forward 1 meter"),
                            cwd=REPO, capture_output=True, text=True, timeout=120)
    assert remote.returncode == 0, remote.stderr + log.read_text(errors="replace")
    assert remote.stdout.startswith("I will go forward for 1 meter"), remote.stdout


def test_a_remote_that_finds_no_daemon_says_what_to_try(sim_factory):
    sim = sim_factory()
    remote = subprocess.run(teachbot("remote", "--connect", sim.endpoint, "--timeout", "2",
                                     "--assistant", "nobody", "forward 1 meter"),
                            cwd=REPO, capture_output=True, text=True, timeout=120)
    assert remote.returncode == 2
    assert "no teachbot daemon named 'nobody' answers" in remote.stderr
    assert "Try: `teachbot daemon --name nobody --connect E` and `teachbot remote --connect E`" \
        in remote.stderr, remote.stderr
