"""The short soak (bench/soak.py --quick): a real sim and daemon under a seeded mixed workload
with stops, e-stops, floods, hostile payloads and kills; every safety counter must be zero.

The soak's module docstring defines each counter. Only counts are asserted here, never
timings or the memory slope; the table and its findings are in the assertion message.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys

import pytest

from paths import REPO
SOAK = REPO / "bench" / "soak.py"
SEED = 1
WALL_LIMIT_S = 900  # the soak bounds itself; this only guards against a hung driver
ZERO = ("stops_refused", "stuck_states", "outlived_motions", "crashes", "latches_released",
        "lost_steps")


def run_soak(*args: str) -> tuple[dict, str]:
    process = subprocess.Popen([sys.executable, str(SOAK), "--quick", "--seed", str(SEED),
                                "--json", *args], cwd=REPO, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    try:
        out, err = process.communicate(timeout=WALL_LIMIT_S)
    except subprocess.TimeoutExpired:
        process.send_signal(signal.SIGTERM)  # the soak stops everything it started
        out, err = process.communicate(timeout=60)
        pytest.fail(f"the soak did not end in {WALL_LIMIT_S} s:\n{err[-6000:]}")
    lines = [line for line in out.splitlines() if line.startswith("{")]
    assert process.returncode == 0 and lines, f"soak exited {process.returncode}:\n{err[-6000:]}"
    return json.loads(lines[-1]), err


@pytest.mark.integration
def test_the_short_soak_has_no_refused_stop_stuck_state_runaway_motion_crash_or_lost_step():
    result, log = run_soak()
    counters, also = result["counters"], result["also"]
    table = log[log.find("teachbot soak:"):] if "teachbot soak:" in log else log[-6000:]
    # the workload really happened: without these the zero counts below would mean nothing
    assert counters["utterances"] > 0 and counters["runs"] > 0 and counters["stops"] > 0, table
    assert also["sim_kills"] > 0 and also["daemon_kills"] > 0 and also["commander_kills"] > 0, table
    assert also["confirmed_steps_checked"] > 0 and also["hostile_sent"] > 0, table
    failing = {name: counters[name] for name in ZERO if counters[name] != 0}
    assert failing == {}, table
