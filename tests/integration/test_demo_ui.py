"""`teachbot demo --ui` as a user runs it: its own process, which starts the sim and `teachbot ui`
as children and serves its assistant's API; headless Chromium on the page it prints sees the
spoken Figure 5 conversation, the graph growing, and the highlighted vertex moving during the
run; Ctrl-C then ends the demo, with every child stopped. Without --ui no page's server starts."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from daemon_fixtures import REPO
from ui_fixtures import artifacts, browsers, free_port  # noqa: F401 - fixtures

WAIT_S = 600.0  # the whole spoken demo, on a loaded machine
OPEN_S = 60  # --ui-wait: time for the browser to open the page before teaching starts
FIRST_REPLY = "I will go forward until I am 0.1 meters from Landmark 1"
SAVED = "I saved the task as get coffee."
COFFEE = "I would like to order a cup of coffee"


def gone(pid: int) -> bool:
    """The process has exited (or is a zombie its parent has not reaped yet)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z"
    except FileNotFoundError:
        return True


def child_pid(log: str, what: str) -> int:
    return int(log.split(f"(started {what}, pid ")[1].split(",")[0])


class Demo:
    """`python -m cli demo --ui ...` with its output in a file."""

    def __init__(self, folder: Path, *args: str):
        self.log_path = folder / "demo.log"
        self._log = open(self.log_path, "wb")
        self.process = subprocess.Popen(
            [sys.executable, "-m", "cli", "demo", "--tasks", str(folder / "t"), "--out",
             str(folder / "out"), "--no-speaker", *args], cwd=REPO, stdout=self._log,
            stderr=subprocess.STDOUT, env=dict(os.environ, PYTHONUNBUFFERED="1"))

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def wait_for(self, text: str, timeout_s: float = WAIT_S) -> None:
        deadline = time.monotonic() + timeout_s
        while text not in self.log():
            assert self.process.poll() is None, f"the demo exited:\n{self.log()}"
            assert time.monotonic() < deadline, f"no {text!r} in {timeout_s} s:\n{self.log()}"
            time.sleep(0.2)

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(30)
        self._log.close()


def test_demo_ui_shows_the_paper_in_the_browser_and_stops_on_ctrl_c(tmp_path, browsers):
    port = free_port()
    url = f"http://127.0.0.1:{port}/"
    demo = Demo(tmp_path, "--ui", "--ui-port", str(port), "--ui-wait", str(OPEN_S))
    try:
        demo.wait_for(f"Open {url} to watch")
        # the camera stays off in the test: its frames cost the loaded machine CPU the run needs
        browser = browsers(url + "?camera=off")
        browser.wait(lambda: browser.js("return document.body.dataset.assistant === 'up' && "
                                        "document.body.dataset.robot === 'up'"),
                     what="the assistant and the robot up")
        counts, currents = [], []
        while "press Ctrl-C to stop" not in demo.log():
            assert demo.process.poll() is None, f"the demo exited:\n{demo.log()}"
            counts.append(len(browser.vertices()))
            if "== Running" in demo.log():
                current = browser.current()
                if current and (not currents or currents[-1] != current):
                    currents.append(current)
            time.sleep(0.1)
        browser.wait(lambda: any(COFFEE in text for kind, text in browser.conversation()
                                 if kind == "said"), what="the coffee sentence")
        browser.screenshot("demo-ui")
        conversation = browser.conversation()
        replies = browser.replies()
        assert any(FIRST_REPLY in r for r in replies), browser.state()  # all of it, from the start
        assert SAVED in replies, browser.state()
        assert any(kind == "heard" and text.lower() == "save as get coffee"
                   for kind, text in conversation), browser.state()
        assert counts[0] < max(counts) and max(counts) >= 7, counts  # the graph grew
        assert len(currents) >= 3, currents  # the highlighted vertex moved during the run
        log = demo.log()
        assert "Run: completed" in log, log
        sim, ui = child_pid(log, "the sim"), child_pid(log, "the page's server")

        demo.process.send_signal(signal.SIGINT)
        assert demo.process.wait(120) == 0, demo.log()
        log = demo.log()
        assert f"(stopped the page's server, pid {ui})" in log and \
            f"(stopped the sim, pid {sim})" in log, log
        assert gone(sim) and gone(ui)
    finally:
        demo.close()


def test_demo_without_ui_starts_no_page_server(tmp_path):
    """The plain demo (teach, save and draw only, for speed) serves no page."""
    result = subprocess.run([sys.executable, "-m", "cli", "demo", "--tasks", str(tmp_path / "t"),
                             "--out", str(tmp_path / "out"), "--no-speaker", "--no-run",
                             "--typed"], cwd=REPO, capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Robot: I saved the task as get coffee." in result.stdout
    assert "page's server" not in result.stdout and "Open http" not in result.stdout
    assert not (tmp_path / "out" / "ui.log").exists()


def test_demo_ui_refuses_no_run(tmp_path):
    result = subprocess.run([sys.executable, "-m", "cli", "demo", "--ui", "--no-run", "--tasks",
                             str(tmp_path / "t"), "--out", str(tmp_path / "out")], cwd=REPO,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode != 0 and "drop --no-run" in result.stderr, result.stderr
