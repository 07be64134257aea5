"""Shared fixtures: markers, the integration marker for everything under tests/integration/,
robot processes and the Debian tools the suite needs.

`sim_factory` (function scope) starts `python -m cli sim` processes (tests/sim_fixtures.py's
SimProcess) and stops them all at teardown:

    def test_something(sim_factory):
        sim = sim_factory(world="get_coffee", speed=4)          # waits for the `alive` token
        reply = sim.move(dx=1.0)                                # MoveReply, after the motion
        stop = sim.stop_since(t)                                # where it slowed, where it rested
        truth = sim.truth                                       # ground truth: tests only!

`sim` is the same with defaults (world "empty", speed 1); parametrise it with a marker:
`@pytest.mark.sim(world="follow_sign", speed=4, name="cobot", args=["--width", "640"])`.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest
from paths import TESTS
from sim_fixtures import SimProcess


def pytest_configure(config):
    # libpulse (PortAudio's pulse plugin, in this process and in every child) makes
    # /tmp/pulse-<random> when no runtime folder is set: the run gets one of its own.
    if not os.environ.get("PULSE_RUNTIME_PATH") and not os.environ.get("XDG_RUNTIME_DIR"):
        config._pulse_runtime = tempfile.mkdtemp(prefix="teachbot-pulse-run-")
        os.environ["PULSE_RUNTIME_PATH"] = config._pulse_runtime
    config.addinivalue_line("markers", "sim(world=..., speed=..., name=..., args=[...]): "
                                       "options for the `sim` fixture's robot process")
    config.addinivalue_line("markers", "integration: needs a real part (the sim process, the "
                                       "daemon, the Vosk model, espeak-ng, an audio device); "
                                       "every test under tests/integration/ has it, and "
                                       "`-m 'not integration'` runs the quick unit tests only")


def pytest_unconfigure(config):
    runtime = getattr(config, "_pulse_runtime", None)
    if runtime:
        shutil.rmtree(runtime, ignore_errors=True)


def pytest_collection_modifyitems(config, items):
    integration = TESTS / "integration"
    for item in items:
        if integration in Path(item.fspath).parents:
            item.add_marker(pytest.mark.integration)


@pytest.fixture
def sim_factory():
    """Start robot processes: `sim_factory(world=..., name=..., speed=..., args=[...])`."""
    started: list[SimProcess] = []

    def start(**options) -> SimProcess:
        robot = SimProcess(**options)
        started.append(robot)
        return robot

    yield start
    for robot in reversed(started):
        robot.close()


@pytest.fixture
def sim(request, sim_factory) -> SimProcess:
    """One robot process; options from `@pytest.mark.sim(...)` (default: empty world, speed 1)."""
    marker = request.node.get_closest_marker("sim")
    options = dict(marker.kwargs) if marker else {}
    return sim_factory(**options)


# Tools the suite needs from Debian. `make test` installs them, so a missing one is a failure, not
# a skip: a skipped test would hide a missing part.
def _require(tools: list[str], packages: str) -> None:
    missing = [tool for tool in tools if shutil.which(tool) is None]
    if missing:
        pytest.fail(f"{', '.join(missing)} not installed (Debian {packages}; `make test` installs it)")


@pytest.fixture
def graphviz() -> None:
    _require(["dot"], "package graphviz")


@pytest.fixture
def pulseaudio() -> None:
    _require(["pulseaudio", "pactl", "paplay"], "packages pulseaudio, pulseaudio-utils")
