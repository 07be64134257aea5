"""Benchmark of "stop always wins" in the teachbot daemon: stops during runs while a flood of
audio queries fills the audio lane.

Real processes, as in the tests: `python -m cli sim` (empty world), `teachbot daemon` (with the
recogniser, so audio queries are really recognised), and this script as the zenoh client. A
flood thread sends a clean recording on `audio` at --flood-hz for the whole benchmark; the main
thread runs tasks (a closed-loop and an open-loop one, alternately) and says "stop" or "cancel"
at a random moment (a quarter of them within the first 50 ms of the run). It prints:

- stops sent and stops refused (the goal is 0), the daemon's reply time to a stop (wall ms),
  the time from a stop to the run's outcome event and to the daemon being idle (wall ms), and
  the sim time from the stop to the robot at rest (braking);
- how often the robot's e-stop was latched (the software never latches it: the goal is 0);
- the audio queries of the flood: answered, and refused as busy (the audio lane is bounded).

    .venv/bin/python bench/stop_bench.py [--trials 40] [--flood-hz 100] [--seed 1]
"""

from __future__ import annotations

import argparse
import math
import random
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
from daemon_fixtures import DaemonProcess, Events  # noqa: E402
from percentiles import percentile  # noqa: E402  (bench/percentiles.py)

from assistant.client import AssistantClient  # noqa: E402
from api.assistant import AssistantError, Leaf, assistant_key  # noqa: E402

TASKS = {"seek": "forward until landmark 9 is 0.1 meters away", "far": "forward 6 meters"}
RECORDING = REPO / "audio_fixtures" / "clean" / "fig5_03__en-f3_160.flac"


class Flood:
    """Audio queries at a fixed rate from a thread of their own, answers counted."""

    def __init__(self, session, name: str, rate_hz: float, data: bytes):
        self.session, self.key, self.period_s, self.data = session, assistant_key(name, Leaf.AUDIO), \
            1.0 / rate_hz, data
        self.sent = self.answered = self.busy = self.other = 0
        self._lock = threading.Lock()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _on_reply(self, reply) -> None:
        with self._lock:
            if reply.ok is not None:
                self.answered += 1
            elif b"busy" in reply.err.payload.to_bytes():
                self.busy += 1
            else:
                self.other += 1

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._done.is_set():
            self.session.get(self.key, self._on_reply, payload=self.data, timeout=120)
            self.sent += 1
            next_t += self.period_s
            time.sleep(max(0.0, next_t - time.monotonic()))

    def start(self) -> "Flood":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._done.set()
        self._thread.join(10)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=40)
    parser.add_argument("--flood-hz", type=float, default=100.0)
    parser.add_argument("--speed", type=float, default=2.0, help="sim speed (x real time)")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    rng = random.Random(args.seed)
    with tempfile.TemporaryDirectory(prefix="teachbot-stop-bench-") as tmp:
        sim = SimProcess(world="empty", speed=args.speed)
        daemon = DaemonProcess(Path(tmp), sim.endpoint)
        session = daemon.session()
        try:
            client = AssistantClient(session, timeout_s=60)
            client.wait_alive()
            events = Events(session)
            for name, step in TASKS.items():
                for line in (step, "stop", f"save {name}"):
                    client.instruct(line)
            flood = Flood(session, daemon.name, args.flood_hz, RECORDING.read_bytes()).start()
            time.sleep(1.0)  # the audio lane is full before the first stop
            refused, reply_ms, outcome_ms, idle_ms, rest_sim_s = 0, [], [], [], []
            for trial in range(args.trials):
                task = "seek" if trial % 2 == 0 else "far"
                assert client.instruct(f"run {task}").reply == f"Running {task}."
                if trial % 4:
                    sim.wait_for(lambda: sim.state.vel.vx > 0.1, timeout_s=30)
                    time.sleep(rng.uniform(0.0, 1.0))
                else:
                    time.sleep(rng.uniform(0.0, 0.05))  # the first 50 ms of the run
                outcomes = len(events.of("outcome"))
                t_sim, t0 = sim.state.t, time.monotonic()
                try:
                    client.instruct("cancel" if trial % 3 == 2 else "stop")
                except AssistantError:
                    refused += 1
                reply_ms.append(1000 * (time.monotonic() - t0))
                events.wait("outcome", timeout_s=60, count=outcomes + 1)
                outcome_ms.append(1000 * (time.monotonic() - t0))
                while client.graph()["source"] == "run":  # (the flood teaches meanwhile)
                    time.sleep(0.005)
                idle_ms.append(1000 * (time.monotonic() - t0))
                sim.wait_for(lambda: math.hypot(sim.state.vel.vx, sim.state.vel.vy) < 0.01,
                             timeout_s=20)
                rest = next(s.t for s in list(sim.history["state"]) if s.t >= t_sim
                            and math.hypot(s.vel.vx, s.vel.vy) < 0.01)
                rest_sim_s.append(rest - t_sim)
                print(f"trial {trial}: {task}, reply {reply_ms[-1]:.0f} ms, idle {idle_ms[-1]:.0f} "
                      f"ms, rest {rest_sim_s[-1]:.3f} sim s", file=sys.stderr, flush=True)
            flood.stop()
            latched = sum(1 for s in list(sim.history["state"]) if s.estop)
            events.close()
        finally:
            session.close()
            daemon.close()
            sim.close()
    print(f"stop bench: {args.trials} stops during runs, audio flood at {args.flood_hz:g} Hz, "
          f"sim speed {args.speed:g}x")
    print(f"{'measure':44s} {'p50':>8s} {'p95':>8s} {'max':>8s}")
    for label, values in (("stop -> reply (wall ms)", reply_ms),
                          ("stop -> outcome event (wall ms)", outcome_ms),
                          ("stop -> daemon idle (wall ms)", idle_ms),
                          ("stop -> robot at rest (sim s)", rest_sim_s)):
        print(f"{label:44s} {percentile(values, 0.5):8.3f} {percentile(values, 0.95):8.3f} "
              f"{max(values):8.3f}")
    print(f"{'stops refused (goal 0)':44s} {refused:8d}")
    print(f"{'state messages with the e-stop latched (goal 0)':44s} {latched:8d}")
    print(f"{'audio queries sent':44s} {flood.sent:8d}")
    print(f"{'  answered':44s} {flood.answered:8d}")
    print(f"{'  refused as busy (the audio lane is bounded)':44s} {flood.busy:8d}")
    print(f"{'  other errors':44s} {flood.other:8d}")
    print(f"(median stop -> rest {statistics.median(rest_sim_s):.3f} sim s)")
    return 0 if refused == 0 and latched == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
