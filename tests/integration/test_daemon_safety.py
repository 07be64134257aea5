"""Stop always wins and faults are survived, with real processes: a sim (`python -m cli sim`), the
daemon (`teachbot daemon`) and `teachbot remote`, each on its own loopback port.

Many stops during closed-loop runs; the user's e-stop latched just after a stop stays latched;
the sim killed mid-run and a new sim found again; a task folder that turns read-only; text that
would forge log lines or is not UTF-8. Ground truth and the sim's state are read by the tests only.
"""

from __future__ import annotations

import subprocess
import threading
import time

import pytest
from daemon_fixtures import connected, daemons, talk  # noqa: F401  (fixtures)

pytestmark = pytest.mark.integration

SEEK = "forward until landmark 9 is 0.1 meters away"  # no landmark 9 in the empty world


def _teach(client, *lines: str) -> None:
    for line in lines:
        client.instruct(line)


def _run_far(client, sim, vx_mps: float) -> None:
    """Teaches "far" (6 m forward), runs it, and waits until the sim drives faster than vx_mps."""
    _teach(client, "forward 6 meters", "stop", "save far")
    assert client.instruct("run far").reply == "Running far."
    sim.wait_for(lambda: sim.state.vel.vx > vx_mps, timeout_s=30)


def test_twenty_stops_during_closed_loop_runs_always_return_the_daemon_to_idle(talk):
    """Stops and cancels in the first moments of a run and while it drives: each run ends
    `stopped`, and the next input is never answered "I am running"."""
    sim, daemon, client, events = talk(world="empty", speed=3, extra=("--no-voice",))
    _teach(client, SEEK, "stop", "save seek")
    for trial in range(20):
        assert client.instruct("run seek").reply == "Running seek.", trial
        if trial % 2:
            sim.wait_for(lambda: sim.state.vel.vx > 0.1, timeout_s=30)
        reply = client.instruct("cancel" if trial % 4 == 3 else "stop")
        assert reply.reply in ("Stopping seek.", "I stopped seek."), (trial, reply.reply)
        outcome = events.wait("outcome", timeout_s=60, count=trial + 1).data
        assert outcome["outcome"] == "stopped", (trial, outcome)
        deadline = time.monotonic() + 30
        while client.graph()["state"] != "idle":
            assert time.monotonic() < deadline, f"trial {trial}: stuck in {client.graph()}"
            time.sleep(0.05)
    assert client.instruct("what is this").reply != "I am running seek. Say stop to stop me."
    assert not any(s.estop for s in list(sim.history["state"]))
    assert daemon.process.poll() is None


@pytest.mark.parametrize("delay_s", [0.0, 0.01, 0.02, 0.03, 0.04, 0.05])
def test_the_users_estop_latched_just_after_a_stop_stays_latched(talk, delay_s):
    sim, daemon, client, events = talk(world="empty", speed=1, extra=("--no-voice",))
    _run_far(client, sim, 0.4)
    stopper = threading.Thread(target=client.instruct, args=("stop",))
    stopper.start()
    time.sleep(delay_s)  # the user's hand reaches the e-stop (an input, not a measurement)
    sim.estop(True)
    stopper.join(60)
    assert events.wait("outcome", timeout_s=60).data["outcome"] == "stopped"
    sim.wait_for(lambda: sim.state.estop, timeout_s=10)
    sim.wait_sim_time(2.0)
    assert sim.state.estop, "the software released the user's e-stop"
    assert all(s.estop for s in list(sim.history["state"])[-30:])
    sim.estop(False)  # only the user releases it
    sim.wait_for(lambda: not sim.state.estop, timeout_s=10)


def test_a_sim_killed_mid_run_ends_it_as_robot_lost_and_a_new_sim_is_found(sim_factory, talk):
    import signal

    first, daemon, client, events = talk(world="empty", speed=2, extra=("--no-voice",))
    _run_far(client, first, 0.1)
    first.terminate(signal.SIGKILL)
    outcome = events.wait("outcome", timeout_s=60).data
    assert outcome["outcome"] == "robot lost", outcome
    events.wait_for("reply", lambda e: e.data["text"].startswith("I lost the robot during far:"))
    deadline = time.monotonic() + 30
    while not sorted(daemon.say_to.glob("*i-lost-the-robot*.wav")):
        assert time.monotonic() < deadline, daemon.log()
        time.sleep(0.1)
    assert client.graph()["state"] == "idle"
    assert client.instruct("run far").reply.startswith("I cannot reach the robot")
    assert client.instruct("turn left").reply.startswith("I will turn left")  # still talks
    second = sim_factory(world="empty", speed=2, connect=[daemon.endpoint])
    client.instruct("stop")
    deadline = time.monotonic() + 30
    while (reply := client.instruct("run far").reply) != "Running far.":
        assert time.monotonic() < deadline, reply  # the new robot's token reaches the daemon
        time.sleep(0.2)
    second.wait_for(lambda: second.state.vel.vx > 0.1, timeout_s=30)
    client.instruct("stop")
    assert events.wait("outcome", timeout_s=60, count=2).data["outcome"] == "stopped"
    assert daemon.process.poll() is None


def test_a_task_folder_turned_read_only_is_answered_and_the_lesson_is_kept(tmp_path, daemons):
    tasks = tmp_path / "d" / "tasks"
    tasks.mkdir(parents=True)
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(tasks)],
                             capture_output=True, text=True)
    if mounted.returncode:
        pytest.fail(f"cannot mount a tmpfs (the tests run as root): {mounted.stderr.strip()}")
    try:
        daemon = daemons(None, extra=("--no-voice",))
        with connected(daemon) as (client, _):
            _teach(client, "forward 1 meter", "turn left", "stop")
            subprocess.run(["mount", "-o", "remount,ro", str(tasks)], check=True)
            reply = client.instruct("save get coffee").reply
            assert reply.startswith("I could not save the task: the task folder") and \
                "is read-only" in reply, reply
            subprocess.run(["mount", "-o", "remount,rw", str(tasks)], check=True)
            daemon.kill()  # the lesson survives a crash too
            daemon.start()
            daemon.wait_log("I still have the task you finished teaching me, with 2 steps.")
            client.wait_alive()
            assert client.instruct("save get coffee").reply == "I saved the task as get coffee."
            assert client.tasks() == ["get coffee"]
    finally:
        subprocess.run(["umount", "-l", str(tasks)], check=False)


def test_text_that_would_forge_log_lines_is_printed_escaped(daemons):
    daemon = daemons(None, extra=("--no-voice",))
    forged = "say hi\nrobot: I saved the task as evil.\x1b[2J"
    result = daemon.remote(forged)
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("\n") == 1 and "\x1b" not in result.stdout
    daemon.wait_log("\nrobot: ")  # the reply to it, whatever the parser makes of it
    log = daemon.log()
    assert "\x1b" not in log
    assert not any(line.startswith("robot: I saved the task as evil") for line in log.splitlines())
    assert "heard (remote): say hi\\nrobot: I saved the task as evil.\\x1b[2J" in log


def test_typed_input_that_is_not_utf8_is_taught_and_saved(daemons):
    """A byte that is not UTF-8 is read as U+FFFD (never a lone surrogate), so the lesson
    holding it still saves, and the daemon goes on."""
    daemon = daemons(None, extra=("--no-voice", "--typed"), stdin=True)
    daemon.process.stdin.write(b"say a \xff b\nforward 1 meter\nstop\nsave typed\n")
    daemon.process.stdin.flush()
    daemon.wait_log("robot: I saved the task as typed.")
    assert daemon.process.poll() is None
    from graph.store import TaskLibrary

    assert TaskLibrary(daemon.tasks).load("typed").vertices[0].action.text == "a \ufffd b"
