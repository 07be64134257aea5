"""Benchmark of the teachbot daemon: latency from the end of speech to the reply and to
the robot moving, and the daemon's memory over 1,000 utterances.

Real processes, as in the tests: `python -m cli sim` (empty world), `teachbot daemon`, and this
script as the zenoh client. Recordings are the clean fixtures of audio_fixtures/.

- end of speech -> reply ready: the VAD's hangover (audio time after the last speech chunk) plus
  the daemon's wall time from the VAD's end decision to the reply being ready; "at the client"
  adds the trip back over zenoh. (Over zenoh the file is recognised as fast as the CPU goes; with
  a microphone the decoders run while the user speaks, so the same part remains after speech.)
- end of speech -> robot moving: a spoken "run get coffee" (a task starting with a move):
  hangover + wall time from the end decision until the sim's `state` first shows motion.
- memory: the daemon's RSS (/proc) after 0, 100, 250, 500, 1000 utterances (every 5th one a
  recording, the rest typed lessons of 10 utterances ending in "stop", each step autosaved),
  counted after a warm-up in which every recording is heard once: the free recogniser caches the
  part of its lazily composed decoding graph each new recording explores (about 0.4 MiB for
  each recording heard for the first time, kept for the recogniser's life; glibc's in-use bytes
  grow with it, its free bytes do not, so it is a cache and not fragmentation). It grows with the
  distinct audio heard, not with the number of utterances, and is reported separately.

    .venv/bin/python bench/daemon_bench.py [--utterances 1000] [--runs 10]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO))

from sim_fixtures import SimProcess  # noqa: E402  (tests/sim_fixtures.py: the sim as a process)
from daemon_fixtures import DaemonProcess  # noqa: E402
from percentiles import percentile  # noqa: E402  (bench/percentiles.py)

from assistant.client import AssistantClient  # noqa: E402

LESSON = ["forward 1 meter", "turn left", "if landmark 3 is visible", "say hello there",
          "end if", "turn right for 30 degrees", "while landmark 1 is visible",
          "turn until landmark 1 is ahead", "end loop", "stop"]


def clean_recordings(exclude=("kw_run", "kw_load", "kw_correct")) -> list[Path]:
    manifest = json.loads((REPO / "audio_fixtures" / "manifest.json").read_text())["files"]
    return [REPO / "audio_fixtures" / f["file"] for f in manifest
            if f["snr_db"] is None and f.get("family", "base") == "base" and f["set"] not in ("nonspeech",) and f["id"] not in exclude
            and f["expected"].get("understood")]


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def reply_latency(client, recordings, count):
    ready, client_side = [], []
    for i in range(count):
        data = recordings[i % len(recordings)].read_bytes()
        reply = client.audio(data)
        received = time.time()
        t = reply.timing
        if t.get("hangover_s") is None:
            continue
        ready.append(t["hangover_s"] + (t["ready"] - t["decided"]))
        client_side.append(t["hangover_s"] + (received - t["decided"]))
        if i % 10 == 9:
            client.instruct("stop")
    return ready, client_side


def moving_latency(sim, client, run_recording, runs):
    moving_at: list[float] = []
    lock = threading.Lock()

    def on_state(sample):
        state = json.loads(sample.payload.to_bytes())
        if state["moving"] or abs(state["vel"]["vx"]) > 0.01:
            with lock:
                moving_at.append(time.time())

    sub = sim.session.declare_subscriber(sim.key("state"), on_state)
    latencies, stop_sim_s = [], []
    try:
        for _ in range(runs):
            with lock:
                moving_at.clear()
            reply = client.audio(run_recording.read_bytes())
            assert reply.reply == "Running get coffee.", reply.reply
            decided, hangover = reply.timing["decided"], reply.timing["hangover_s"] or 0.0
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                with lock:
                    first = next((t for t in moving_at if t >= decided), None)
                if first is not None:
                    break
                time.sleep(0.002)
            latencies.append(hangover + (first - decided))
            sim.wait_for(lambda: sim.state.vel.vx > 0.3, timeout_s=20)
            t_stop = sim.state.t
            client.instruct("stop")
            sim.wait_for(lambda: abs(sim.state.vel.vx) < 0.01 and not sim.state.moving, timeout_s=20)
            rest = next(s.t for s in list(sim.history["state"]) if s.t >= t_stop
                        and abs(s.vel.vx) < 0.01)
            stop_sim_s.append(rest - t_stop)
            sim.wait_for(lambda: not sim.state.estop, timeout_s=10)
            time.sleep(0.3)
    finally:
        sub.undeclare()
    return latencies, stop_sim_s


def memory(daemon, client, recordings, total):
    """RSS before and after a warm-up that plays every recording once (see the module doc), then
    over `total` utterances (every 5th a recording, the rest typed)."""
    before = rss_mib(daemon.process.pid)
    for n in range(len(recordings)):
        client.audio(recordings[n % len(recordings)].read_bytes())
        if n % 10 == 9:
            client.instruct("stop")
    marks = {0, 100, 250, 500, total}
    table = [("before warm-up", before), (0, rss_mib(daemon.process.pid))]
    lesson_i = 0
    for n in range(1, total + 1):
        if n % 5 == 0:
            client.audio(recordings[n % len(recordings)].read_bytes())
        else:
            client.instruct(LESSON[lesson_i % len(LESSON)])
            lesson_i += 1
        if n in marks:
            table.append((n, rss_mib(daemon.process.pid)))
    return table


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--utterances", type=int, default=1000)
    parser.add_argument("--replies", type=int, default=60, help="recordings timed for the reply")
    parser.add_argument("--runs", type=int, default=10)
    args = parser.parse_args()
    recordings = clean_recordings()
    run_recording = next(p for p in (REPO / "audio_fixtures" / "clean").glob("kw_run__*.flac"))
    with tempfile.TemporaryDirectory(prefix="teachbot-bench-") as tmp:
        sim = SimProcess(world="empty", speed=1.0)
        daemon = DaemonProcess(Path(tmp), sim.endpoint)
        session = daemon.session()
        try:
            client = AssistantClient(session, timeout_s=60)
            client.wait_alive()
            for text in ("forward 0.4 meters", "backward 0.4 meters", "stop", "save get coffee"):
                client.instruct(text)
            latencies, stops = moving_latency(sim, client, run_recording, args.runs)
            ready, at_client = reply_latency(client, recordings, args.replies)
            client.instruct("stop")
            mem = memory(daemon, client, recordings, args.utterances)
        except BaseException:
            # the daemon's log goes with it on close: show its end (and whether it still runs)
            state = "running" if daemon.process.poll() is None else f"exited {daemon.process.returncode}"
            print(f"daemon ({state}), end of its log:\n{daemon.log()[-6000:]}", file=sys.stderr)
            raise
        finally:
            session.close()
            daemon.close()
            sim.close()
    ms = lambda v: f"{v * 1000:7.1f}"  # noqa: E731
    print(f"\nteachbot daemon benchmark ({len(ready)} recordings for replies, {len(latencies)} "
          f"spoken runs; sim empty world at 1x; 2-core machine)\n")
    print("| measure | median | p95 |")
    print("|---|---|---|")
    print(f"| end of speech -> reply ready in the daemon (ms) | {ms(statistics.median(ready))} | "
          f"{ms(percentile(ready, 0.95))} |")
    print(f"| end of speech -> reply at the zenoh client (ms) | {ms(statistics.median(at_client))} | "
          f"{ms(percentile(at_client, 0.95))} |")
    print(f"| end of speech -> robot starts moving, \"run get coffee\" (ms) | "
          f"{ms(statistics.median(latencies))} | {ms(percentile(latencies, 0.95))} |")
    print(f"| \"stop\" sent -> robot at rest (sim ms) | {ms(statistics.median(stops))} | "
          f"{ms(percentile(stops, 0.95))} |")
    print(f"\n| utterances (after a warm-up hearing each of the {len(recordings)} recordings once) "
          f"| daemon RSS (MiB) |")
    print("|---|---|")
    for n, rss in mem:
        print(f"| {n} | {rss:.1f} |")
    print(f"\nRSS change over {mem[-1][0]} utterances after the warm-up: "
          f"{mem[-1][1] - mem[1][1]:+.1f} MiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
