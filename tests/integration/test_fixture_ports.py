"""The test fixtures' children are told a free port and listen on it; on a shared machine another
process may take it first. A sim or daemon that finds its port taken is started again on another
one; one told its port explicitly is not."""

from __future__ import annotations

import socket

import pytest

import api.session
import sim_fixtures
from daemon_fixtures import DaemonProcess
from sim_fixtures import SimProcess


@pytest.fixture
def taken_endpoint():
    """A loopback port held open by this test: `tcp/127.0.0.1:PORT`."""
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        yield f"tcp/127.0.0.1:{held.getsockname()[1]}"


def first_taken(taken: str, real):
    """A free_endpoint that gives the taken endpoint first, then free ones."""
    given = []

    def free_endpoint(*args, **kwargs):
        given.append(taken if not given else real(*args, **kwargs))
        return given[-1]

    return free_endpoint, given


def test_a_sim_whose_free_port_was_taken_starts_on_another(monkeypatch, taken_endpoint):
    fake, given = first_taken(taken_endpoint, sim_fixtures.free_endpoint)
    monkeypatch.setattr(sim_fixtures, "free_endpoint", fake)
    sim = SimProcess()
    try:
        assert given[0] == taken_endpoint and len(given) == 2
        assert sim.endpoint == given[1] and sim.state is not None
    finally:
        sim.close()


def test_a_sim_told_a_taken_port_says_so(taken_endpoint):
    with pytest.raises(RuntimeError, match="Address already in use"):
        SimProcess(endpoint=taken_endpoint)


def test_a_daemon_whose_free_port_was_taken_starts_on_another(monkeypatch, taken_endpoint,
                                                               tmp_path):
    fake, given = first_taken(taken_endpoint, api.session.free_endpoint)
    monkeypatch.setattr(api.session, "free_endpoint", fake)
    daemon = DaemonProcess(tmp_path / "d")
    try:
        assert given[0] == taken_endpoint and len(given) == 2
        assert daemon.endpoint == given[1] and daemon.process.poll() is None
        assert "ready:" in daemon.log()  # the log of the attempt that lives, readable
    finally:
        daemon.close()
