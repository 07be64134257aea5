"""Shared helpers for the voice tests: the fixture manifest, one Vosk transcriber per worker thread
(the model is loaded once per process), a cached replay of every fixture file, and a PulseAudio
virtual microphone of the test's own (its own runtime dir and socket; stopped by its pid).

Imported by tests/integration/test_voice_*.py (`from voice_fixtures import ...`); pytest puts tests/ on the
path. Not a conftest: tests/conftest.py belongs to the sim tests.
"""

from __future__ import annotations

import functools
import json
import os
import shutil
import subprocess
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

from paths import REPO
FIXTURES = REPO / "audio_fixtures"
WORKERS = 2  # Vosk releases the GIL while decoding: two threads use both cores

_local = threading.local()


@functools.lru_cache(maxsize=1)
def manifest() -> list[dict]:
    return json.loads((FIXTURES / "manifest.json").read_text())["files"]


def entries(snr_db="clean", set_: str | None = None) -> list[dict]:
    """Entries of the base family: clean (snr_db None) by default, or at one SNR of white noise,
    or all with snr_db='all'."""
    out = []
    for e in manifest():
        if e["family"] != "base":
            continue
        if snr_db == "clean" and e["snr_db"] is not None:
            continue
        if snr_db not in ("clean", "all") and e["snr_db"] != snr_db:
            continue
        if set_ is not None and e["set"] != set_:
            continue
        out.append(e)
    return out


def family_entries(family: str, condition: str | None = None) -> list[dict]:
    """Entries of one fixture family (manifest "family": "pauses", "far", "reverb", "tempo",
    "noise", "unseen voices", "fragments", "answers" or "base"), optionally of one condition."""
    out = [e for e in manifest() if e["family"] == family
           and (condition is None or e["condition"] == condition)]
    if not out:
        of = f"family {family!r}" + (f", condition {condition!r}" if condition else "")
        raise KeyError(f"no fixtures of {of}")
    return out


def command_key(d: dict) -> dict:
    """What "the same command" means: the whole wire-format dict except `text` (the input echo,
    which differs between "5" and "five"); for a command not understood, only that it was not
    (its `reason` names the first missing keyword, which depends on the misheard words)."""
    d = dict(d)
    d.pop("text", None)
    return d if d.get("understood") else {"understood": False}


def transcriber():
    """This thread's open Transcriber (grammar + free recognisers)."""
    if not hasattr(_local, "transcriber"):
        from voice.transcriber import Transcriber

        _local.transcriber = Transcriber().open()
    return _local.transcriber


def hear_one(path: str | Path):
    return transcriber().hear_file(path)


_cache: dict[str, object] = {}
_cache_lock = threading.Lock()


def hear_all(paths: list[str]) -> dict[str, object]:
    """Heard values for fixture files (relative to audio_fixtures/), computed once per session
    on WORKERS threads."""
    todo = [p for p in paths if p not in _cache]
    if todo:
        with ThreadPoolExecutor(WORKERS) as pool:
            for path, heard in zip(todo, pool.map(lambda p: hear_one(FIXTURES / p), todo)):
                with _cache_lock:
                    _cache[path] = heard
    return {p: _cache[p] for p in paths}


def pulseaudio_available() -> str | None:
    """None when a virtual microphone can be made here, else why not."""
    for tool in ("pulseaudio", "pactl", "paplay"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed (Debian packages pulseaudio, pulseaudio-utils)"
    return None


@contextmanager
def virtual_microphone():
    """A PulseAudio daemon of our own with a null sink `vmic` whose monitor is the default
    source: what is played into `vmic` is what the `pulse` input device records. Yields the env
    (PULSE_SERVER etc.) for clients; this process's env is set too (PortAudio's ALSA pulse plugin
    reads it when the device is opened) and restored afterwards. Stops only the daemon it
    started, by its pid. Everything the daemon and its clients write (socket, cookie, state,
    log) is in its runtime folder, removed at the end: nothing in HOME or elsewhere in TMPDIR."""
    runtime = Path(tempfile.mkdtemp(prefix="teachbot-pulse-"))
    socket = runtime / "native"
    env = dict(os.environ, PULSE_RUNTIME_PATH=str(runtime), PULSE_STATE_PATH=str(runtime),
               PULSE_SERVER=f"unix:{socket}", PULSE_COOKIE=str(runtime / "cookie"),
               XDG_RUNTIME_DIR=str(runtime))
    log = open(runtime / "pulseaudio.log", "wb")
    daemon = subprocess.Popen(
        ["pulseaudio", "-n", "--daemonize=no", "--exit-idle-time=-1", "--use-pid-file=no",
         "--disable-shm=yes", "--log-target=stderr",
         "-L", f"module-native-protocol-unix socket={socket} auth-anonymous=1 "
               f"auth-cookie={runtime / 'cookie'}",
         "-L", "module-null-sink sink_name=vmic rate=48000"],
        env=env, stdout=log, stderr=subprocess.STDOUT)
    saved = {k: os.environ.get(k) for k in ("PULSE_SERVER", "PULSE_COOKIE", "PULSE_RUNTIME_PATH")}
    try:
        deadline = time.monotonic() + 10
        while subprocess.run(["pactl", "info"], env=env, capture_output=True).returncode != 0:
            if daemon.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("pulseaudio did not start: "
                                   + (runtime / "pulseaudio.log").read_text(errors="replace")[-2000:])
            time.sleep(0.1)
        for command in (["pactl", "set-default-sink", "vmic"],
                        ["pactl", "set-default-source", "vmic.monitor"]):
            subprocess.run(command, env=env, check=True, capture_output=True)
        for key in saved:
            os.environ[key] = env[key]
        yield env
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        daemon.terminate()
        try:
            daemon.wait(timeout=5)
        except subprocess.TimeoutExpired:
            daemon.kill()
            daemon.wait()
        log.close()
        shutil.rmtree(runtime, ignore_errors=True)
