"""Benchmark of a fleet through a router: what each robot, the assistant and the router cost,
the perception rate each robot keeps, and what the router adds to a query and to a spoken run,
for K = 1, 2, 4 and 8 robots, each robot on a host of its own.

Real processes on network namespaces (tests/netns.py; root needed), built once: a router host
(`teachbot router`), an operator host (`teachbot daemon --mode client`, and this script's probe),
and eight robot hosts. For each camera size (320x240, 640x480) and each K, K robot hosts run
`teachbot sim --world get_coffee --name cobotI --mode client --connect ROUTER` (a process
each, as a fleet's robots are; landmark 1 is in view from the start, so every frame is rendered
and searched for markers), then:
- CPU and RSS: each process's CPU time (/proc/PID/stat, user + system) over the probe's
  window, as % of one core, and its resident set (VmRSS) at the end;
- perception frames/s per robot: the `landmarks` messages (one per rendered and detected frame)
  each robot publishes per wall second, counted at the operator over --window seconds; the
  sim's target is 30; with them, the bytes per second of everything a robot publishes
  (`state`, `landmarks`, `truth`) and the size of one `camera` JPEG (what a camera stream costs
  per frame);
- router-added query latency: an echo on robot host 1 answers a 16-byte query, once through the
  router (client -> router -> client) and once over a direct link to a second echo on the same
  host, queried in turn --queries times; "added" is the difference of the percentiles (of two
  distributions, so on a loaded machine the p99 difference may even come out negative);
- end of speech -> robot moving: the recorded "run get coffee" sent to the daemon (its default
  robot cobot1, reset to its start first), the VAD's hangover plus the wall time from the
  daemon's end-of-speech decision until cobot1's `state`, through the router, shows motion;
  --runs times; and once, before the K runs, with no router: cobot1's sim listening on its
  host, a second daemon linked to it directly, the probe linked to that daemon (what the router
  adds is the difference of the medians at K = 1).
The largest K that holds 30 Hz is the largest whose slowest robot publishes >= 29.5 frames/s.
`--one-process` runs the K robots in one world instead (one `teachbot sim --robots` process on
robot host 1, the empty world, which has room for eight side by side): each robot's CPU and RSS
is then the process's divided by K.

The machine is shared while others work: rerun it idle for the numbers of docs/fleet.md. It
takes about 6 minutes with the defaults (each K starts its sims afresh; the daemon loads its
recogniser once).

    sudo .venv/bin/python bench/fleet_bench.py [--ks 1,2,4,8] [--window 10] [--queries 300]
        [--runs 3] [--one-process]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO / "bench"))
sys.path.insert(0, str(REPO))

from percentiles import percentile  # noqa: E402  (bench/percentiles.py)

from api.assistant import DEFAULT_ASSISTANT  # noqa: E402

ROUTER_PORT, DIRECT_PORT = 7447, 7460
ECHO = b"teachbot-bench-0"  # 16 bytes
ROUTED_KEY, DIRECT_KEY = "teachbot/bench/routed", "teachbot/bench/direct"
SIZES = ((320, 240), (640, 480))
WORLD = "world"  # the one sim process of --one-process
ONE_PROCESS_WORLD = "empty"  # room for eight robots side by side (get_coffee's lab has three)
TARGET_HZ = 30.0
HOLDS_HZ = 29.5  # a robot "holds 30 Hz" at this rate or more (a count over a finite window)
START_TIMEOUT_S = 180.0
HERE = Path(__file__).resolve()


# -- what runs inside the hosts -----------------------------------------------------------------
def serve_echo(args: argparse.Namespace) -> int:
    """An echo queryable: through the router as a client, or listening for a direct link."""
    import signal
    import threading

    from api.session import open_session

    if args.direct:
        session = open_session(connect=[], listen=[args.direct])
        key = DIRECT_KEY
    else:
        session = open_session(connect=[args.router], mode="client")
        key = ROUTED_KEY
    queryable = session.declare_queryable(key, lambda query: query.reply(key, ECHO))
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    print("echo ready", flush=True)
    done.wait()
    queryable.undeclare()
    session.close()
    return 0


def probe_rates(args: argparse.Namespace) -> int:
    """Count each robot's landmarks messages and the bytes of everything it publishes over the
    window, then fetch one camera frame of each; print them as JSON."""
    import threading

    from api import robot as api
    from api.session import open_session

    session = open_session(connect=[args.router], mode="client")
    frames: dict[str, int] = {}
    sent: dict[str, int] = {}
    lock = threading.Lock()
    counting = threading.Event()

    def on_sample(sample) -> None:
        if counting.is_set():
            _, _, name, leaf = str(sample.key_expr).split("/", 3)
            with lock:
                sent[name] = sent.get(name, 0) + len(sample.payload.to_bytes())
                if leaf == api.LANDMARKS:
                    frames[name] = frames.get(name, 0) + 1

    subs = [session.declare_subscriber(f"teachbot/robot/*/{leaf}", on_sample)
            for leaf in (api.STATE, api.LANDMARKS, api.TRUTH)]
    time.sleep(1.0)  # the subscriptions reach every robot
    counting.set()
    start = time.monotonic()
    time.sleep(args.window)
    counting.clear()
    elapsed = time.monotonic() - start
    for sub in subs:
        sub.undeclare()
    jpeg = {}
    for name in args.robots:
        replies = [r.ok.payload.to_bytes() for r in
                   session.get(api.robot_key(name, api.CAMERA), timeout=10) if r.ok is not None]
        jpeg[name] = len(replies[0]) if replies else 0
    session.close()
    print(json.dumps({"rates": {n: frames.get(n, 0) / elapsed for n in args.robots},
                      "bytes_per_s": {n: sent.get(n, 0) / elapsed for n in args.robots},
                      "jpeg": jpeg}))
    return 0


def probe_latency(args: argparse.Namespace) -> int:
    """Query the two echoes in turn, then time spoken runs; print the samples as JSON."""
    from api.session import open_session

    routed = open_session(connect=[args.router], mode="client")
    direct = open_session(connect=[args.direct], listen=[])
    samples: dict[str, list[float]] = {"routed": [], "direct": [], "moving": []}
    for session, key, label in ((routed, ROUTED_KEY, "routed"), (direct, DIRECT_KEY, "direct")):
        _ask(session, key)  # warm up: the route and the link exist
    for i in range(args.queries):
        for session, key, label in ((routed, ROUTED_KEY, "routed"), (direct, DIRECT_KEY, "direct")):
            value = _ask(session, key)
            if value is not None:
                samples[label].append(value)
    samples["moving"] = moving_latencies(routed, DEFAULT_ASSISTANT, args.recording, args.runs)
    routed.close()
    direct.close()
    print(json.dumps(samples))
    return 0


def probe_moving(args: argparse.Namespace) -> int:
    """Time spoken runs through a daemon reached over a direct link (no router)."""
    from api.session import open_session

    session = open_session(connect=[args.direct], listen=[])
    samples = moving_latencies(session, args.assistant, args.recording, args.runs)
    session.close()
    print(json.dumps({"moving": samples}))
    return 0


def moving_latencies(session, assistant: str, recording: str, runs: int) -> list[float]:
    """End of speech -> cobot1 moving, `runs` times: cobot1 reset to its start, the recorded
    "run get coffee" sent to `assistant`, the hangover plus the wall time from the daemon's
    end-of-speech decision to the first `state` that shows motion; then "stop"."""
    import threading

    from api import robot as api
    from assistant.client import AssistantClient

    client = AssistantClient(session, assistant, timeout_s=120)
    client.wait_alive(60)
    moving_at: list[float] = []
    lock = threading.Lock()

    def on_state(sample) -> None:
        state = json.loads(sample.payload.to_bytes())
        if state["moving"] or abs(state["vel"]["vx"]) > 0.01:
            with lock:
                moving_at.append(time.time())

    sub = session.declare_subscriber(api.robot_key("cobot1", api.STATE), on_state)
    data = Path(recording).read_bytes()
    samples = []
    for _ in range(runs):
        for _reply in session.get(api.robot_key("cobot1", api.RESET), payload=b"{}", timeout=30):
            break
        time.sleep(0.5)
        with lock:
            moving_at.clear()
        reply = client.audio(data)
        decided, hangover = reply.timing.get("decided"), reply.timing.get("hangover_s") or 0.0
        deadline = time.monotonic() + 30
        first = None
        while decided is not None and time.monotonic() < deadline and first is None:
            with lock:
                first = next((t for t in moving_at if t >= decided), None)
            time.sleep(0.002)
        if first is not None:
            samples.append(hangover + first - decided)
        client.instruct("stop")
        time.sleep(1.0)
    sub.undeclare()
    return samples


def _ask(session, key: str) -> float | None:
    start = time.perf_counter()
    for reply in session.get(key, timeout=10):
        if reply.ok is not None:
            return time.perf_counter() - start
    return None


# -- the driver -------------------------------------------------------------------------------
def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def this(*args) -> list[str]:
    return [sys.executable, str(HERE), *map(str, args)]


def measure(net, endpoint: str, processes: dict, k: int, size, args) -> dict:
    """Start K sims at `size`, measure, stop them; the row of the table."""
    from daemon_fixtures import teachbot

    width, height = size
    names = [f"cobot{i}" for i in range(1, k + 1)]
    sims = {}
    camera = ("--width", width, "--height", height, "--mode", "client", "--connect", endpoint,
              "--log-level", "warning")
    if args.one_process:  # every robot in one world, one process, on robot host 1
        sims[WORLD] = net["robot1"].start(teachbot(
            "sim", "--world", ONE_PROCESS_WORLD, "--robots", ",".join(names), *camera), "world",
            cwd=REPO)
    for i, name in enumerate([] if args.one_process else names, 1):
        sims[name] = net[f"robot{i}"].start(teachbot(
            "sim", "--world", "get_coffee", "--name", name, *camera), name, cwd=REPO)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:  # every robot publishes: the window can start
            if all(rate > 0 for rate in _rates(net, endpoint, names, 2.0)["rates"].values()):
                break
        watched = {**processes, **{name: sim.process for name, sim in sims.items()}}
        before = {label: cpu_seconds(p.pid) for label, p in watched.items()}
        wall = time.monotonic()
        seen = _rates(net, endpoint, names, args.window)
        wall = time.monotonic() - wall
        cpu = {label: 100 * (cpu_seconds(p.pid) - before[label]) / wall
               for label, p in watched.items()}
        rss = {label: rss_mib(p.pid) for label, p in watched.items()}
        if args.one_process:  # each robot's share of the one process
            cpu_share, rss_share = cpu.pop(WORLD) / k, rss.pop(WORLD) / k
            cpu.update({name: cpu_share for name in names})
            rss.update({name: rss_share for name in names})
        latency = {}
        if size == SIZES[0]:
            result = net["operator"].run(this(
                "probe-latency", "--router", endpoint, "--direct",
                f"tcp/{net['robot1'].address}:{DIRECT_PORT}", "--queries", args.queries,
                "--runs", args.runs, "--recording", args.recording), 600, cwd=REPO)
            if result.returncode:
                raise RuntimeError(f"latency probe failed:\n{result.stderr[-3000:]}")
            latency = json.loads(result.stdout.strip().splitlines()[-1])
        return {"k": k, "size": f"{width}x{height}", "rates": seen["rates"], "cpu": cpu,
                "rss": rss, "latency": latency, "robots": names,
                "bytes_per_s": seen["bytes_per_s"], "jpeg": seen["jpeg"]}
    finally:
        for sim in sims.values():
            if sim.process.poll() is None:
                sim.process.terminate()
        for sim in sims.values():
            try:
                sim.process.wait(20)
            except Exception:  # noqa: BLE001
                sim.process.kill()


def _rates(net, endpoint: str, names: list[str], window: float) -> dict:
    result = net["operator"].run(this("probe-rates", "--router", endpoint, "--window", window,
                                      "--robots", *names), window + 120, cwd=REPO)
    if result.returncode:
        raise RuntimeError(f"rate probe failed:\n{result.stderr[-3000:]}")
    return json.loads(result.stdout.strip().splitlines()[-1])


def baseline(net, root: Path, args) -> list[float]:
    """End of speech -> moving with no router: cobot1's sim a peer listening on robot host 1, a
    second daemon ("direct") linked to it, the probe linked to that daemon; then both stop."""
    from daemon_fixtures import teachbot

    robot = f"tcp/{net['robot1'].address}:{DIRECT_PORT + 1}"
    assistant = f"tcp/{net['operator'].address}:{DIRECT_PORT + 2}"
    sim = net["robot1"].start(teachbot("sim", "--world", "get_coffee", "--name", "cobot1",
                                       "--listen", robot), "direct-sim", cwd=REPO)
    daemon = net["operator"].start(teachbot(
        "daemon", "--name", "direct", "--robot", "cobot1", "--tasks", root / "tasks",
        "--state", root / "direct-state", "--no-speaker", "--say-to", root / "direct-say",
        "--connect", robot, "--listen", assistant), "direct-daemon", cwd=REPO)
    try:
        sim.wait_log("ready in world", START_TIMEOUT_S)
        daemon.wait_log("ready:", START_TIMEOUT_S)
        result = net["operator"].run(this("probe-moving", "--direct", assistant, "--assistant",
                                          "direct", "--runs", args.runs, "--recording",
                                          args.recording), 600, cwd=REPO)
        if result.returncode:
            raise RuntimeError(f"direct probe failed:\n{result.stderr[-3000:]}")
        return json.loads(result.stdout.strip().splitlines()[-1])["moving"]
    finally:
        for process in (daemon.process, sim.process):
            process.terminate()
        for process in (daemon.process, sim.process):
            try:
                process.wait(30)
            except Exception:  # noqa: BLE001
                process.kill()


def run_bench(args: argparse.Namespace) -> int:
    from daemon_fixtures import teachbot
    from netns import Network
    from paper import GET_COFFEE, taught

    from graph.store import TaskLibrary

    ks = [int(k) for k in args.ks.split(",")]
    args.recording = str(next((REPO / "audio_fixtures" / "clean").glob("kw_run__*.flac")))
    rows = []
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="teachbot-fleet-bench-") as tmp, \
            Network("router", "operator", *[f"robot{i}" for i in range(1, max(ks) + 1)]) as net:
        root = Path(tmp)
        TaskLibrary(root / "tasks").save("get coffee", taught(GET_COFFEE))
        endpoint = f"tcp/{net['router'].address}:{ROUTER_PORT}"
        router = net["router"].start(teachbot("router", "--listen", endpoint), "router", cwd=REPO)
        router.wait_log("router ready", START_TIMEOUT_S)
        daemon = net["operator"].start(teachbot(
            "daemon", "--robot", "cobot1", "--tasks", root / "tasks", "--state", root / "state",
            "--no-speaker", "--say-to", root / "say", "--mode", "client", "--connect", endpoint),
            "daemon", cwd=REPO)
        daemon.wait_log("ready:", START_TIMEOUT_S)
        echoes = [net["robot1"].start(this("echo", "--router", endpoint), "echo", cwd=REPO),
                  net["robot1"].start(this("echo", "--direct",
                                           f"tcp/{net['robot1'].address}:{DIRECT_PORT}"),
                                      "echo-direct", cwd=REPO)]
        for echo in echoes:
            echo.wait_log("echo ready", START_TIMEOUT_S)
        processes = {"router": router.process, "assistant": daemon.process}
        direct_moving = baseline(net, root, args)
        for size in SIZES:
            for k in ks:
                row = measure(net, endpoint, processes, k, size, args)
                rows.append(row)
                print(f"measured K={k} at {row['size']} ({time.monotonic() - started:.0f} s)",
                      file=sys.stderr, flush=True)
    print_table(rows, time.monotonic() - started, args.one_process, direct_moving)
    return 0


def print_table(rows: list[dict], took_s: float, one_process: bool = False,
                direct_moving: list[float] = ()) -> None:
    how = (f"all K robots in one `sim --robots` process on one host ({ONE_PROCESS_WORLD} world; "
           "per robot: the process's CPU and RSS / K)" if one_process else
           "one robot per network namespace, a process each (get_coffee world)")
    print(f"\nteachbot fleet benchmark: K robots through a router, {how}; {os.cpu_count()} "
          f"cores; took {took_s / 60:.1f} min\n")
    print("| K | camera | frames/s per robot (min / mean) | CPU per robot process (% of a "
          "core, mean) | RSS per robot (MiB) | router CPU % | router RSS (MiB) | assistant "
          "CPU % | assistant RSS (MiB) | state + landmarks + truth per robot (kB/s) | one "
          "camera JPEG (kB) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        robots = row["robots"]
        rates = [row["rates"][n] for n in robots]
        cpu = [row["cpu"][n] for n in robots]
        rss = [row["rss"][n] for n in robots]
        print(f"| {row['k']} | {row['size']} | {min(rates):.1f} / {sum(rates) / len(rates):.1f} "
              f"| {sum(cpu) / len(cpu):.0f} | {sum(rss) / len(rss):.0f} | "
              f"{row['cpu']['router']:.1f} | {row['rss']['router']:.0f} | "
              f"{row['cpu']['assistant']:.1f} | {row['rss']['assistant']:.0f} | "
              f"{_mean(row['bytes_per_s'], robots) / 1000:.1f} | "
              f"{_mean(row['jpeg'], robots) / 1000:.1f} |")
    print("\n| K | query through the router p50 / p99 (ms) | direct p50 / p99 (ms) | router adds "
          "p50 / p99 (ms) | end of speech -> robot moving, through the router (ms, median of "
          "runs) |")
    print("|---|---|---|---|---|")
    ms = 1000.0
    for row in rows:
        lat = row["latency"]
        if not lat:
            continue
        r, d, m = lat["routed"], lat["direct"], lat["moving"]
        moving = f"{percentile(m, 0.5) * ms:.0f} ({len(m)} runs)" if m else "none moved"
        print(f"| {row['k']} | {percentile(r, 0.5) * ms:.2f} / {percentile(r, 0.99) * ms:.2f} | "
              f"{percentile(d, 0.5) * ms:.2f} / {percentile(d, 0.99) * ms:.2f} | "
              f"{(percentile(r, 0.5) - percentile(d, 0.5)) * ms:.2f} / "
              f"{(percentile(r, 0.99) - percentile(d, 0.99)) * ms:.2f} | {moving} |")
    routed_one = next((row["latency"]["moving"] for row in rows
                       if row["k"] == 1 and row["latency"]), [])
    if direct_moving and routed_one:
        direct, routed = percentile(direct_moving, 0.5), percentile(routed_one, 0.5)
        print(f"\nend of speech -> robot moving with one robot and no router (the daemon linked "
              f"to the sim directly): {direct * ms:.0f} ms (median of {len(direct_moving)} runs); "
              f"the router adds {(routed - direct) * ms:.0f} ms at K=1")
    for size in dict.fromkeys(row["size"] for row in rows):
        holding = [row["k"] for row in rows if row["size"] == size
                   and min(row["rates"][n] for n in row["robots"]) >= HOLDS_HZ]
        print(f"\nlargest K holding {TARGET_HZ:g} Hz at {size}: "
              f"{max(holding) if holding else 'none'}")


def _mean(values: dict, names: list[str]) -> float:
    return sum(values[n] for n in names) / len(names)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command")
    parser.add_argument("--ks", default="1,2,4,8", help="robot counts (default: 1,2,4,8)")
    parser.add_argument("--window", type=float, default=10.0,
                        help="seconds over which frames and CPU are counted (default: 10)")
    parser.add_argument("--queries", type=int, default=300, help="queries each way (default: 300)")
    parser.add_argument("--runs", type=int, default=3, help="spoken runs per K (default: 3)")
    parser.add_argument("--one-process", action="store_true",
                        help="run the K robots in one world, one `sim --robots` process, on one "
                             f"robot host ({ONE_PROCESS_WORLD} world), instead of a process each")
    echo = commands.add_parser("echo")
    echo.add_argument("--router")
    echo.add_argument("--direct")
    rates = commands.add_parser("probe-rates")
    rates.add_argument("--router", required=True)
    rates.add_argument("--window", type=float, required=True)
    rates.add_argument("--robots", nargs="+", required=True)
    latency = commands.add_parser("probe-latency")
    for flag in ("--router", "--direct", "--recording"):
        latency.add_argument(flag, required=True)
    latency.add_argument("--queries", type=int, required=True)
    latency.add_argument("--runs", type=int, required=True)
    moving = commands.add_parser("probe-moving")
    for flag in ("--direct", "--assistant", "--recording"):
        moving.add_argument(flag, required=True)
    moving.add_argument("--runs", type=int, required=True)
    args = parser.parse_args()
    handler = {"echo": serve_echo, "probe-rates": probe_rates, "probe-latency": probe_latency,
               "probe-moving": probe_moving}.get(args.command, run_bench)
    return handler(args)


if __name__ == "__main__":
    sys.exit(main())
