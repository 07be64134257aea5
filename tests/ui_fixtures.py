"""The web page in a real browser: `teachbot ui` as a process, and headless Chromium driving the
page through Selenium, for tests/integration/test_ui_browser.py and bench/ui_bench.py.

`UiProcess` starts `python -m cli ui` on a free loopback port, a zenoh client of the given
endpoints (the daemon's and the sim's, tests/daemon_fixtures.py and tests/sim_fixtures.py), and
waits until its `/api/targets` answers. `Browser` is Debian's Chromium, headless, driven by its
own chromedriver (`/usr/bin/chromedriver`: selenium-manager downloads nothing here), with small
helpers that read the page by the element ids the page keeps (ui/static/index.html).

A browser given `microphone=WAV` hears that file through its fake microphone
(`--use-file-for-fake-audio-capture`). Chromium loops the file unless its path ends with
`%noloop`; with it, each new microphone stream (the page opens one per push) plays the file once
from its start, then silence. `microphone_wav()` writes an audio fixture (FLAC) as the 16-bit WAV
Chromium reads.

`open_stack()` starts the whole system (sim, daemon, ui, browser) outside pytest, for the bench;
the tests use the pytest fixtures `ui_processes`, `browsers` and `artifacts` (screenshots go to
$TEACHBOT_ARTIFACTS, else a folder of pytest's tmp dir; never into the repository).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import shutil
import tempfile
import time
import urllib.error
import urllib.request
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Callable, NamedTuple

import pytest

from paths import AUDIO_FIXTURES, REPO
from sim_fixtures import PORT_ATTEMPTS, port_taken

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
START_TIMEOUT_S = 60.0
WAIT_S = 60.0  # a generous wait for the page: the machine may be loaded


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((host, 0))
        return probe.getsockname()[1]


LEAD_S = 1.5  # silence before the fixture's words: the user speaks a moment after pressing


def microphone_wav(fixture: str, folder: Path, lead_s: float = LEAD_S) -> Path:
    """The audio fixture `fixture` (a path below audio_fixtures/) as a 16-bit WAV in `folder`,
    after `lead_s` of silence. The fake microphone starts the file when the page opens its
    stream, and a loaded machine may take a second from there to the recorder's first block: a
    user, too, speaks a moment after pressing."""
    import numpy as np
    import soundfile

    data, rate = soundfile.read(AUDIO_FIXTURES / fixture, dtype="float32")
    data = np.concatenate([np.zeros(int(lead_s * rate), dtype=np.float32), data])
    out = Path(folder) / (Path(fixture).stem + ".wav")
    soundfile.write(out, data, rate, subtype="PCM_16")
    return out


def fixture_seconds(fixture: str, lead_s: float = LEAD_S) -> float:
    """How long the fake microphone's file lasts: the fixture after its lead of silence."""
    import soundfile

    return lead_s + soundfile.info(str(AUDIO_FIXTURES / fixture)).duration


class UiProcess:
    """One `teachbot ui` process on its own port; `url` is the page, `get`/`post` call its API."""

    def __init__(self, connect: list[str], assistant: str = "teachbot", robot: str = "cobot",
                 port: int | None = None, extra: tuple = ()):
        self.connect = list(connect)
        self.assistant, self.robot = assistant, robot
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}/"
        self.extra = tuple(extra)
        self.logs: list[Path] = []
        self.process = None
        try:
            for attempt in range(PORT_ATTEMPTS):
                try:
                    self.start()
                    break
                except RuntimeError:  # another process took the free port before ours bound it
                    if port or attempt == PORT_ATTEMPTS - 1 or not port_taken(self.log()):
                        raise
                    self._log.close()
                    self.port = free_port()
                    self.url = f"http://127.0.0.1:{self.port}/"
        except BaseException:
            self.close()
            raise

    def start(self) -> None:
        """Start the process (again, on the same port) and wait until it answers."""
        command = [sys.executable, "-m", "cli", "ui", "--assistant", self.assistant, "--robot",
                   self.robot, "--port", str(self.port), *map(str, self.extra)]
        for endpoint in self.connect:
            command += ["--connect", endpoint]
        log = Path(tempfile.mkstemp(prefix="teachbot-ui-", suffix=".log")[1])
        self.logs.append(log)
        self._log = open(log, "wb")
        self.process = subprocess.Popen(command, cwd=REPO, stdout=self._log,
                                        stderr=subprocess.STDOUT,
                                        env=dict(os.environ, PYTHONUNBUFFERED="1"))
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            if self.process.poll() is not None:
                raise RuntimeError(f"teachbot ui exited with {self.process.returncode}:\n{self.log()}")
            try:
                self.get("/api/targets", timeout_s=2.0)
                return
            except (OSError, urllib.error.URLError):
                pass
            if time.monotonic() > deadline:
                raise TimeoutError(f"teachbot ui did not answer in {START_TIMEOUT_S} s:\n{self.log()}")
            time.sleep(0.1)

    def log(self) -> str:
        return "".join(p.read_text(errors="replace") for p in self.logs)

    def request(self, method: str, path: str, body: dict | None = None,
                timeout_s: float = 60.0) -> tuple[int, object]:
        """(status, decoded JSON) of one request; an error status is returned, not raised."""
        data = None if body is None else json.dumps(body).encode()
        request = urllib.request.Request(self.url.rstrip("/") + path, data=data, method=method,
                                         headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(request, timeout=timeout_s) as response:
                return response.status, json.loads(response.read() or b"null")
        except urllib.error.HTTPError as error:
            return error.code, json.loads(error.read() or b"null")

    def get(self, path: str, timeout_s: float = 60.0):
        status, data = self.request("GET", path, timeout_s=timeout_s)
        if status != 200:
            raise urllib.error.URLError(f"GET {path}: {status} {data}")
        return data

    def stop(self) -> None:
        """SIGTERM, then SIGKILL after 10 s; the logs are kept until close()."""
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(10)
        self._log.close()

    def close(self) -> None:
        self.stop()
        for log in self.logs:
            log.unlink(missing_ok=True)


class Browser:
    """Headless Chromium on the page at `url`. `microphone`: a WAV its fake microphone plays
    (once per stream), else the fake device's beep; `microphone_allowed=False`: the page's
    request for the microphone is refused, as a user who says no. `artifacts`: where
    `screenshot()` writes."""

    def __init__(self, url: str, microphone: Path | None = None, artifacts: Path | None = None,
                 size: tuple[int, int] = (1400, 1000), microphone_allowed: bool = True,
                 extra: tuple = ()):
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service

        # Chromium keeps its profile and singleton sockets under TMPDIR: a folder of its own,
        # removed on close, so a test leaves nothing in /tmp.
        self.scratch = Path(tempfile.mkdtemp(prefix="teachbot-chromium-"))
        options = webdriver.ChromeOptions()
        options.binary_location = CHROMIUM
        options.add_argument(f"--user-data-dir={self.scratch / 'profile'}")
        permission = ("--use-fake-ui-for-media-stream" if microphone_allowed
                      else "--deny-permission-prompts")
        for argument in ("--headless=new", "--no-sandbox", "--disable-gpu",
                         f"--window-size={size[0]},{size[1]}", permission,
                         "--use-fake-device-for-media-stream",
                         "--autoplay-policy=no-user-gesture-required", *extra):
            options.add_argument(argument)
        if microphone is not None:
            options.add_argument(f"--use-file-for-fake-audio-capture={microphone}%noloop")
        options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
        self.url = url
        self.artifacts = Path(artifacts) if artifacts else None
        service = Service(CHROMEDRIVER, env={**os.environ, "TMPDIR": str(self.scratch)})
        try:
            self.driver = webdriver.Chrome(service=service, options=options)
        except Exception:
            shutil.rmtree(self.scratch, ignore_errors=True)
            raise
        self.driver.set_script_timeout(WAIT_S)
        self.driver.get(url)
        self.wait(lambda: self.js("return document.body.dataset.ready === 'true'"), what="the page to start")

    # -- reading the page ---------------------------------------------------------------------
    def js(self, script: str, *args):
        return self.driver.execute_script(script, *args)

    def element(self, css: str):
        from selenium.webdriver.common.by import By

        return self.driver.find_element(By.CSS_SELECTOR, css)

    def text(self, css: str) -> str:
        return self.js("const e = document.querySelector(arguments[0]); return e ? e.textContent : null;", css)

    def conversation(self) -> list[tuple[str, str]]:
        """(kind, text) of each line of #conversation: kind is the event's (heard, reply, said...)."""
        return [tuple(x) for x in self.js(
            "return [...document.querySelectorAll('#conversation li')].map(li => "
            "[li.dataset.kind, li.querySelector('.text').textContent]);")]

    def replies(self) -> list[str]:
        return [text for kind, text in self.conversation() if kind == "reply"]

    def vertices(self) -> list[str]:
        """The ids of the vertex nodes in #graph (v0, v1, ...)."""
        return self.js("return [...document.querySelectorAll('#graph svg g.node')]"
                       ".map(g => g.id).filter(id => /^v[0-9]+$/.test(id));")

    def current(self) -> str | None:
        return self.js("const g = document.querySelector('#graph svg g.node.current'); return g ? g.id : null;")

    def visited(self) -> list[str]:
        return self.js("return [...document.querySelectorAll('#graph svg g.node.visited')].map(g => g.id);")

    def camera_frame(self) -> str | None:
        """A digest (SHA-256, hex) of the camera frame the page shows now, or None."""
        return self.driver.execute_async_script("""
            const done = arguments[arguments.length - 1];
            const src = document.getElementById('camera').src;
            if (!src) { done(null); return; }
            fetch(src).then(r => r.arrayBuffer()).then(b => crypto.subtle.digest('SHA-256', b))
              .then(d => done([...new Uint8Array(d)].map(x => x.toString(16).padStart(2, '0')).join('')),
                    () => done(null));""")

    def errors(self) -> str:
        return self.text("#error") or ""

    def measured(self) -> dict:
        """What the page measured (window.teachbot, ui/static/app.js)."""
        return self.js("const t = window.teachbot; return {pushes: t.pushes, events: t.events, "
                       "currents: t.currents, frames: t.frames, fps: t.fps, spoken: t.spoken};")

    def state(self) -> str:
        """The page as text, for a failure message."""
        return (f"status: {self.text('#status')}\nerror: {self.errors()}\nheard: {self.text('#heard')}\n"
                f"conversation: {self.conversation()[-12:]}\nvertices: {self.vertices()} current "
                f"{self.current()}\nbrowser log: {self.console()[-8:]}")

    def console(self) -> list[str]:
        try:
            return [entry["message"] for entry in self.driver.get_log("browser")]
        except Exception:  # noqa: BLE001 - the log is only for a failure message
            return []

    def wait(self, predicate: Callable[[], object], timeout_s: float = WAIT_S, what: str = "it"):
        """Poll `predicate()` until it is truthy; returns its value. The timeout only catches a
        page that never gets there."""
        deadline = time.monotonic() + timeout_s
        while True:
            value = predicate()
            if value:
                return value
            if time.monotonic() > deadline:
                raise TimeoutError(f"waited {timeout_s} s for {what}; the page:\n{self.state()}")
            time.sleep(0.05)

    def wait_reply(self, text: str, after: int = 0, timeout_s: float = WAIT_S) -> list[str]:
        """Wait until a reply containing `text` is shown, beyond the first `after` replies."""
        return self.wait(lambda: [r for r in self.replies()[after:] if text in r],
                         timeout_s, f"a reply with {text!r}")

    # -- acting on the page -------------------------------------------------------------------
    def click(self, css: str) -> None:
        self.element(css).click()

    def type(self, text: str) -> None:
        """Type an instruction into #text and send it."""
        box = self.element("#text")
        box.clear()
        box.send_keys(text)
        self.click("#send")
        self.wait(lambda: self.js("return document.getElementById('text').value === '' || "
                                  "document.getElementById('error').textContent !== '';"),
                  what=f"{text!r} to be sent")

    def hold(self, css: str, seconds: float) -> None:
        """Press the mouse on the element, hold it for `seconds`, release it."""
        from selenium.webdriver.common.action_chains import ActionChains

        ActionChains(self.driver).click_and_hold(self.element(css)).pause(seconds).release().perform()

    def screenshot(self, name: str) -> Path | None:
        if self.artifacts is None:
            return None
        self.artifacts.mkdir(parents=True, exist_ok=True)
        path = self.artifacts / f"{name}.png"
        self.driver.save_screenshot(str(path))
        return path

    def close(self) -> None:
        try:
            self.driver.quit()
        except Exception:  # noqa: BLE001 - the browser may already be gone
            pass
        shutil.rmtree(self.scratch, ignore_errors=True)


# -- pytest fixtures ------------------------------------------------------------------------------

@pytest.fixture
def artifacts(tmp_path_factory) -> Path:
    """Where the screenshots go: $TEACHBOT_ARTIFACTS, else a folder of pytest's tmp dir."""
    given = os.environ.get("TEACHBOT_ARTIFACTS")
    folder = Path(given) if given else tmp_path_factory.mktemp("ui-artifacts")
    folder.mkdir(parents=True, exist_ok=True)
    return folder


@pytest.fixture
def ui_processes():
    """Starts `teachbot ui` processes: `ui_processes(connect=[...], **UiProcess keywords)`;
    all are closed after the test."""
    started: list[UiProcess] = []

    def start(connect: list[str], **kw) -> UiProcess:
        ui = UiProcess(connect, **kw)
        started.append(ui)
        return ui

    yield start
    for ui in reversed(started):
        ui.close()


@pytest.fixture
def browsers(artifacts):
    """Starts browsers: `browsers(url, microphone=None, **Browser keywords)`; all are closed
    after the test."""
    started: list[Browser] = []

    def start(url: str, **kw) -> Browser:
        kw.setdefault("artifacts", artifacts)
        browser = Browser(url, **kw)
        started.append(browser)
        return browser

    yield start
    for browser in reversed(started):
        browser.close()


# -- the whole system outside pytest (the bench) --------------------------------------------------

class Stack(NamedTuple):
    sim: object  # sim_fixtures.SimProcess
    daemon: object  # daemon_fixtures.DaemonProcess
    ui: UiProcess
    browser: Browser
    root: Path


@contextmanager
def open_stack(world: str = "get_coffee", speed: float = 1.0, microphone: str | None = None,
               artifacts: Path | None = None):
    """A sim, a daemon driving it, `teachbot ui` on both, and a browser on the page; with
    `microphone` (an audio fixture's path below audio_fixtures/) the browser's microphone plays
    it. Everything is stopped, and its temporary folder removed, at the end."""
    from daemon_fixtures import DaemonProcess
    from sim_fixtures import SimProcess

    with ExitStack() as stack:
        root = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="teachbot-ui-")))
        sim = SimProcess(world=world, speed=speed)
        stack.callback(sim.close)
        daemon = DaemonProcess(root / "d", sim.endpoint)
        stack.callback(daemon.close)
        ui = UiProcess([daemon.endpoint, sim.endpoint])
        stack.callback(ui.close)
        wav = microphone_wav(microphone, root) if microphone else None
        browser = Browser(ui.url, microphone=wav, artifacts=artifacts)
        stack.callback(browser.close)
        yield Stack(sim, daemon, ui, browser, root)
