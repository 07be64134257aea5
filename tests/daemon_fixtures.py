"""Test helpers for the daemon: `teachbot daemon` and `teachbot remote` as real processes.

`DaemonProcess` starts the daemon on its own free loopback port, connected to a sim process's
endpoint (tests/conftest.py's `sim_factory`), with its own task library, autosave dir and WAV
dir; `client()` is a zenoh session of the test's connected to it. `remote(...)` runs one
`teachbot remote` process. Every process is stopped at `close()` by its pid.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# `teachbot` with the daemon's commands, whether or not executor/cli.py lists them yet.
ENTRY = ("import sys; from executor.cli import main, COMMAND_MODULES; "
         "sys.exit(main(modules=tuple(dict.fromkeys(COMMAND_MODULES + ('executor.daemon_cli',)))))")


def teachbot(*args: str) -> list[str]:
    return [sys.executable, "-c", ENTRY, *map(str, args)]


class DaemonProcess:
    def __init__(self, root: Path, robot_endpoint: str | None = None, extra: tuple = (),
                 name: str = "teachbot", env: dict | None = None, stdin=None,
                 speaker: bool = False):
        from sim.fabric import free_endpoint

        self.root = Path(root)
        self.tasks, self.state, self.say_to = self.root / "tasks", self.root / "state", self.root / "say"
        self.name = name
        self.endpoint = free_endpoint()
        self.robot_endpoint = robot_endpoint
        self.extra = tuple(extra)
        self.env = dict(env or os.environ, PYTHONUNBUFFERED="1")
        self.stdin = stdin
        self.speaker = speaker
        self.logs: list[Path] = []
        self.process = None
        self.start()

    def start(self) -> None:
        args = ["daemon", "--name", self.name, "--tasks", self.tasks, "--state", self.state,
                *(() if self.speaker else ("--no-speaker",)), "--say-to", self.say_to,
                "--listen", self.endpoint, *self.extra]
        if self.robot_endpoint:
            args += ["--connect", self.robot_endpoint]
        log = Path(tempfile.mkstemp(prefix="teachbot-daemon-", suffix=".log")[1])
        self.logs.append(log)
        self._log = open(log, "wb")
        self.process = subprocess.Popen(teachbot(*args), cwd=REPO, stdout=self._log,
                                        stderr=subprocess.STDOUT, env=self.env,
                                        stdin=subprocess.PIPE if self.stdin else subprocess.DEVNULL)
        self.wait_ready()

    def log(self) -> str:
        return "".join(p.read_text(errors="replace") for p in self.logs)

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while "ready:" not in self.logs[-1].read_text(errors="replace"):
            if self.process.poll() is not None:
                raise RuntimeError(f"daemon exited with {self.process.returncode}:\n{self.log()}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"daemon not ready in {timeout_s} s:\n{self.log()}")
            time.sleep(0.05)

    def wait_log(self, text: str, timeout_s: float = 30.0, count: int = 1) -> None:
        deadline = time.monotonic() + timeout_s
        while self.log().count(text) < count:
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise TimeoutError(f"{text!r} not in the daemon log:\n{self.log()}")
            time.sleep(0.05)

    def kill(self) -> None:
        """SIGKILL: no clean-up at all (the crash test)."""
        self.process.kill()
        self.process.wait(10)
        self._log.close()

    def close(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(15)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(10)
        self._log.close()
        for log in self.logs:
            log.unlink(missing_ok=True)

    def session(self):
        from sim.fabric import open_session

        return open_session(connect=[self.endpoint], listen=[])

    def remote(self, *args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess:
        return subprocess.run(teachbot("remote", "--assistant", self.name, "--connect",
                                       self.endpoint, *args),
                              cwd=REPO, capture_output=True, text=True, timeout=timeout_s)

    def follower(self, *args: str) -> subprocess.Popen:
        """`teachbot remote --events ...` as its own process (stdout: one JSON line per event)."""
        return subprocess.Popen(teachbot("remote", "--assistant", self.name, "--connect",
                                         self.endpoint, "--events", *args),
                                cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


class Events:
    """Collects the daemon's events in the test process (a zenoh subscriber)."""

    def __init__(self, session, name: str = "teachbot"):
        from executor.assistant import AssistantClient

        self.items: list = []
        self._lock = threading.Lock()
        self._sub = AssistantClient(session, name).follow(self._on)

    def _on(self, event) -> None:
        with self._lock:
            self.items.append(event)

    def of(self, kind: str) -> list:
        with self._lock:
            return [e for e in self.items if str(e.kind) == kind]

    def wait(self, kind: str, timeout_s: float = 60.0, count: int = 1):
        deadline = time.monotonic() + timeout_s
        while len(self.of(kind)) < count:
            if time.monotonic() > deadline:
                raise TimeoutError(f"no {kind!r} event in {timeout_s} s; got "
                                   f"{[str(e.kind) for e in self.items]}")
            time.sleep(0.02)
        return self.of(kind)[count - 1]

    def close(self) -> None:
        self._sub.undeclare()


def json_lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.startswith("{")]
