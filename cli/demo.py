"""`teachbot demo`: the README's main job, the whole paper from the user's mouth to the wheels.

1. The simulated CoBot starts headless as a child process (`python -m cli sim --world
   get_coffee`) on a free loopback port; the demo's assistant (assistant/conversation.py, in this
   process) joins it over zenoh.
2. The paper's "get coffee" conversation (Figure 5) is replayed from the recorded fixtures in
   audio_fixtures/: each recording goes through the VAD and Vosk, and the recognised
   text, the robot's replies and its prompts are printed as they happen. "Save as get coffee"
   (spoken too) saves the task; the demo draws its graph (like Figure 5b) with Graphviz.
3. "Run get coffee" (spoken) runs it in get_coffee: the robot drives to the cafe counter, sees
   landmark 3 (open) and says the coffee sentence, to a WAV file and to the speaker if there is
   one.
4. A summary: transcripts, the graph, the path taken, the files written. Every process the demo
   started is stopped.

Without the recordings (a checkout without audio_fixtures/) the same conversation is typed
instead, and the demo says so. `--typed` asks for that explicitly.

With `--ui` the paper plays in the browser too: the demo's assistant serves its zenoh API
(assistant/server.py, as `teachbot daemon` does, under the default assistant name) on a free
loopback port, `teachbot ui` starts as a second child process, a client of it and of the sim,
and the demo gives the user a few seconds to open the page before it teaches, paces the utterances so a viewer can
follow, and keeps the page up after the summary until Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from api.assistant import DEFAULT_ASSISTANT
from executor.trace import step_line
from graph.codec import encode_action, encode_condition

TASK_NAME = "get coffee"
DEFAULT_OUT = Path("out/demo")
FIXTURES = Path(__file__).resolve().parents[1] / "audio_fixtures"
WORLD = "get_coffee"
DEFAULT_SPEED = 3.0
COFFEE = "I would like to order a cup of coffee"
SPEECH_TIMEOUT_S = 120.0  # wall s to wait for the replies still being spoken before the summary
DEFAULT_UI_PORT = 8765
DEFAULT_UI_WAIT_S = 10.0  # wall s given to the user to open the page before teaching
UI_PACE_S = 1.5  # wall s between the utterances with --ui, so a viewer can follow
UI_START_TIMEOUT_S = 60.0

# Figure 5a, the instruction conversation for the "get coffee" task (user side).
GET_COFFEE = (
    "Move Forward until you are 0.1 meters from Landmark 1 max 5 meters.",
    "Turn right until you are 30 degrees from Landmark 2.",
    "Forward 5 meters",
    "Turn left",
    "If Landmark 3 is visible",
    "Say \"I would like to order a cup of coffee\"",
    "End If",
    "Shutdown",
    "Stop",
)
# The same conversation as recorded fixtures (manifest ids), then the Save and the Run.
SPOKEN = tuple(f"fig5_{i:02d}" for i in range(1, 10))
SAVE_ID, RUN_ID = "kw_save", "kw_run"  # "save as get coffee", "run get coffee"

DEMO_HELP = """\
Run the demonstration of the paper (Mericli et al. 2014) end to end: start the simulated robot
(headless, world get_coffee, as a child process), replay the recorded "get coffee" conversation
of Figure 5 through voice activity detection and Vosk into the assistant, print what it heard and
answered, save the task as "get coffee" in the task library, draw its instruction graph
(OUT/get-coffee.svg and .dot), run it in the sim until the robot is at the cafe counter and
asks for coffee (spoken to OUT/speech/*.wav, and to the speaker when there is one), and print a
summary. Takes well under a minute; every process it starts is stopped.

With --ui, watch it in the browser: the demo serves its assistant's zenoh API (as `teachbot
daemon` does, name "teachbot"), starts `teachbot ui` on 127.0.0.1:--ui-port as a child process,
prints "Open http://127.0.0.1:PORT/ to watch", and gives you --ui-wait seconds to open it
before teaching starts (the page shows only what happens once it is open). It shows the
conversation, the graph growing step by step, the run with the vertex about to run
highlighted, and the robot's camera. The utterances are paced (%.1f s apart) so they can be followed. After the summary the page
stays up until Ctrl-C; then every child process is stopped.
""" % UI_PACE_S


def register(subparsers: argparse._SubParsersAction) -> None:
    from cli.tasks import add_tasks_argument

    parser = subparsers.add_parser(
        "demo", help="the paper end to end: speak \"get coffee\", save, draw, run it in the sim",
        description=DEMO_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", metavar="DIR", type=Path, default=DEFAULT_OUT,
                        help=f"folder for the pictures, speech WAVs and trace "
                             f"(default: ./{DEFAULT_OUT})")
    parser.add_argument("--speed", type=float, default=DEFAULT_SPEED, metavar="N",
                        help=f"run the sim N times faster than real time "
                             f"(default: {DEFAULT_SPEED:g})")
    parser.add_argument("--typed", action="store_true",
                        help="type the conversation instead of replaying the recordings")
    parser.add_argument("--no-speaker", action="store_true",
                        help="speech to WAV files only, never to the audio device")
    parser.add_argument("--no-run", action="store_true",
                        help="teach, save and draw only (no sim, no run)")
    parser.add_argument("--secure", metavar="DIR", type=Path, default=None,
                        help="run the sim and talk to it with the set-up made by "
                             "`teachbot secure init DIR` (mutual TLS, user/password, the ACL)")
    parser.add_argument("--ui", action="store_true",
                        help="show it all in the browser too (teachbot ui as a child process); "
                             "keeps the page up after the summary until Ctrl-C")
    parser.add_argument("--ui-port", type=int, default=DEFAULT_UI_PORT, metavar="PORT",
                        help=f"with --ui: the page's port on 127.0.0.1 (default: "
                             f"{DEFAULT_UI_PORT})")
    parser.add_argument("--ui-wait", type=float, default=DEFAULT_UI_WAIT_S, metavar="SECONDS",
                        help=f"with --ui: wait SECONDS after printing the page's address, for "
                             f"you to open it, before teaching (0: start at once; default: "
                             f"{DEFAULT_UI_WAIT_S:g})")
    add_tasks_argument(parser)
    parser.set_defaults(func=run_demo)


def run_demo(args: argparse.Namespace) -> int:
    """The demo's steps, in order; each prints what it did. With --ui, the page's server runs
    beside them, and stays up after the summary until Ctrl-C (or SIGTERM)."""
    from cli.tasks import library_from_args

    if args.ui:
        check_ui_arguments(args)
    library = library_from_args(args)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    recordings = None if args.typed else recorded_conversation()
    started = time.monotonic()
    if args.ui:  # Ctrl-C ends the demo even when started with SIGINT ignored (in the background)
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, _interrupt)
    try:
        with DemoRobot(out, args.speed, enabled=not args.no_run, secure=args.secure,
                       serve=args.ui) as robot:
            name = DEFAULT_ASSISTANT if args.ui else "demo"
            assistant, printer = make_assistant(library, robot, out, args.no_speaker, name)
            try:
                if not args.ui:
                    return play(args, library, assistant, printer, robot, recordings, started)
                with DemoPage(robot, assistant, out, args.ui_port) as page:
                    print(f"Open {page.url} to watch", flush=True)
                    page.wait_for_viewer(args.ui_wait)
                    code = play(args, library, assistant, printer, robot, recordings, started,
                                pace_s=UI_PACE_S)
                    page.keep_up()
                    return code
            finally:
                assistant.close()
    finally:
        if args.ui:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            signal.signal(signal.SIGINT, signal.default_int_handler)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def check_ui_arguments(args: argparse.Namespace) -> None:
    """--ui needs the sim, and a TCP port; the demo's page is plain HTTP on loopback."""
    from api.errors import TeachbotError

    if args.no_run:
        raise TeachbotError("--ui shows the robot too: drop --no-run")
    if args.secure is not None:
        raise TeachbotError("--ui with --secure: the demo's page is plain HTTP on loopback; "
                            "run `teachbot ui --secure DIR` beside a secure daemon instead")
    if not 0 < args.ui_port < 65536:
        raise TeachbotError(f"--ui-port {args.ui_port} is not a TCP port (1-65535)")
    if args.ui_wait < 0:
        raise TeachbotError(f"--ui-wait {args.ui_wait:g} is not a number of seconds (0 or more)")


def play(args, library, assistant, printer, robot, recordings, started, pace_s: float = 0.0) -> int:
    """Teach, save, draw, run and sum up; 0 when the task was saved and the run ended well.
    `pace_s`: wall seconds between two utterances (for a viewer of the page)."""
    first = True

    def pace() -> None:
        nonlocal first
        if pace_s and not first:
            assistant.wait_idle(60)
            time.sleep(pace_s)
        first = False

    if recordings is None:
        why = "--typed" if args.typed else f"no recordings in {FIXTURES}"
        print(f"== Teaching \"{TASK_NAME}\" (Figure 5), typed ({why}) ==")
        for text in (*GET_COFFEE, f"Save {TASK_NAME}"):
            pace()
            print(f"User: {text}", flush=True)
            assistant.hear(text, source="typed")
    else:
        print(f"== Teaching \"{TASK_NAME}\" (Figure 5), spoken: {len(recordings) - 1} "
              f"recordings through VAD + Vosk ==", flush=True)
        for path in recordings[:-1]:
            pace()
            assistant.hear_heard(assistant.ears.hear_file(path), source=path.name)
    print("\n== Saved ==")
    saved = [turn.saved for turn in assistant.dialogue.turns if turn.saved is not None]
    if not library.exists(TASK_NAME) or not saved:
        print("teachbot: error: the task was not saved", file=sys.stderr)
        return 1
    graph = library.load(TASK_NAME)
    print(f"\"{TASK_NAME}\" is in the task library: {saved[-1]}")
    print("\n== Drawing ==")
    pictures = draw_step(graph, args.out)
    for picture in pictures:
        print(f"Drew the instruction graph to {picture}")
    trace = None
    if robot.enabled:
        print(f"\n== Running \"{TASK_NAME}\" in the sim ({WORLD}, {args.speed:g}x real "
              f"time) ==", flush=True)
        pace()
        if recordings is None:
            print(f"User: run {TASK_NAME}", flush=True)
            assistant.hear(f"run {TASK_NAME}", source="typed")
        else:
            assistant.hear_heard(assistant.ears.hear_file(recordings[-1]),
                                 source=recordings[-1].name)
        assistant.wait_idle(300)
        trace = assistant.last_trace
        if trace is not None:
            trace.write(args.out / "trace.json")
    assistant.mouth.wait_quiet(SPEECH_TIMEOUT_S)  # every reply's WAV is written
    summary(printer, graph, pictures, trace, robot, args.out, library, started)
    if trace is not None and str(trace.outcome) not in ("completed", "shutdown"):
        return 1
    return 0


def recorded_conversation() -> list[Path] | None:
    """The recordings of Figure 5 (one voice each), then "save as get coffee", "run get coffee";
    None when the fixtures are not there."""
    manifest_path = FIXTURES / "manifest.json"
    if not manifest_path.is_file():
        return None
    files = json.loads(manifest_path.read_text())["files"]
    chosen = []
    for wanted in (*SPOKEN, SAVE_ID, RUN_ID):
        entry = next((f for f in files if f["id"] == wanted and f["snr_db"] is None
                      and f.get("family", "base") == "base"), None)
        if entry is None or not (FIXTURES / entry["file"]).is_file():
            return None
        chosen.append(FIXTURES / entry["file"])
    return chosen


class _Printer:
    """Prints the conversation as it happens (User / Robot lines) and keeps what it printed."""

    def __init__(self):
        self.heard: list[tuple[str, str, str]] = []  # (source, transcript, decoder)
        self.poses: list[dict] = []

    def __call__(self, event) -> None:
        d, kind = event.data, str(event.kind)
        if kind == "heard" and d.get("text") and d.get("source") != "typed":
            self.heard.append((d.get("source"), d["text"], d.get("decoder") or ""))
            print(f"User: {d['text']}    [heard from {d.get('source')}, {d.get('decoder')}]",
                  flush=True)
        elif kind == "reply":
            print(f"Robot: {d['text']}", flush=True)
        elif kind == "said":
            print(f"Robot (Say): {d['text']}", flush=True)
        elif kind == "step" and d.get("record"):
            r = d["record"]
            self.poses.append(r["pose"])
            print(f"  {step_line(r)}  pose ({r['pose']['x']:.2f}, {r['pose']['y']:.2f}, "
                  f"{r['pose']['theta']:.2f})", flush=True)
        elif kind == "outcome":
            print(f"  outcome: {d['outcome']} ({d['reason']})", flush=True)
        elif kind == "error":
            print(f"teachbot: error: {d.get('error')}", flush=True)


def make_assistant(library, robot: "DemoRobot", out: Path, no_speaker: bool,
                   name: str = "demo"):
    from assistant.conversation import Assistant
    from assistant.ears import Ears
    from executor.speech import TextToSpeech

    printer = _Printer()
    speaker = TextToSpeech(out / "speech", device=False if no_speaker else True,
                           warn=lambda message: print(f"(speech: {message})", flush=True))
    assistant = Assistant(library, name=name, session=robot.session, speaker=speaker,
                          ears=Ears(), listeners=[printer])
    return assistant.open(), printer


class DemoRobot:
    """The sim as a child process on a free loopback port, and a zenoh session joined to it."""

    def __init__(self, out: Path, speed: float, enabled: bool = True, secure: Path | None = None,
                 serve: bool = False):
        """`secure`: a `teachbot secure init` directory; the sim is then the robot role on a
        tls/ port, and the demo's session the assistant role (it runs the task). `serve`: the
        demo's session listens too, on a free loopback port (`listen_endpoint`), for the page's
        server to reach the assistant's API."""
        self.out, self.speed, self.enabled, self.secure = out, speed, enabled, secure
        self.serve = serve
        self.endpoint = self.listen_endpoint = None
        self.process = None
        self.session = None
        self.truth = None
        self._truth_sub = None
        self.log_path = out / "sim.log"

    def __enter__(self) -> "DemoRobot":
        if not self.enabled:
            return self
        from api.session import free_endpoint, open_session

        endpoint = free_endpoint()
        secure = []
        if self.secure is not None:
            endpoint = endpoint.replace("tcp/", "tls/", 1)
            secure = ["--secure", str(self.secure)]
        self.endpoint = endpoint
        listen = []
        if self.serve:
            self.listen_endpoint = free_endpoint()
            listen = [self.listen_endpoint]
        self._log = open(self.log_path, "wb")
        self.process = subprocess.Popen(
            [sys.executable, "-m", "cli", "sim", "--world", WORLD, "--speed", str(self.speed),
             "--listen", endpoint, *secure], stdout=self._log, stderr=subprocess.STDOUT,
            env=dict(os.environ, PYTHONUNBUFFERED="1"))
        print(f"(started the sim, pid {self.process.pid}, world {WORLD}, on {endpoint}; "
              f"log {self.log_path})", flush=True)
        try:
            self.session = open_session(connect=[endpoint], listen=listen, secure=self.secure,
                                        role="assistant")
            self._wait_alive()
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def _wait_alive(self, timeout_s: float = 60.0) -> None:
        from api import robot as api

        deadline = time.monotonic() + timeout_s
        key = api.robot_key(api.DEFAULT_ROBOT, api.ALIVE)
        while not any(r.ok is not None for r in self.session.liveliness().get(key, timeout=1.0)):
            if self.process.poll() is not None or time.monotonic() > deadline:
                from api.errors import TeachbotError

                raise TeachbotError(f"the sim did not start: {self.log_path.read_text()[-1500:]}")
            time.sleep(0.1)

        def on_truth(sample):  # ground truth, for the demo's summary only (never the executor)
            try:
                self.truth = api.Truth.from_dict(api.decode_json(sample.payload.to_bytes(), "truth"))
            except (ValueError, api.RobotError):
                pass

        self._truth_sub = self.session.declare_subscriber(
            api.robot_key(api.DEFAULT_ROBOT, api.TRUTH), on_truth)

    def __exit__(self, *exc) -> None:
        if self._truth_sub is not None:
            self._truth_sub.undeclare()
        if self.session is not None:
            self.session.close()
            self.session = None
        if self.process is not None:
            stop_child(self.process)
            print(f"(stopped the sim, pid {self.process.pid})", flush=True)
            self._log.close()


def stop_child(process: subprocess.Popen, wait_s: float = 10.0) -> None:
    """SIGTERM, then SIGKILL if the child has not exited within `wait_s`."""
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(wait_s)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(wait_s)


class DemoPage:
    """The web page of the demo: its assistant's zenoh API served on the robot's session (as
    `teachbot daemon` serves it), and `teachbot ui` as a child process, a client of that API and
    of the sim, on 127.0.0.1:`port`."""

    def __init__(self, robot: DemoRobot, assistant, out: Path, port: int):
        self.robot, self.assistant, self.port = robot, assistant, port
        self.url = f"http://127.0.0.1:{port}/"
        self.log_path = out / "ui.log"
        self.server = None
        self.process = None

    def __enter__(self) -> "DemoPage":
        from assistant.server import AssistantServer

        self.server = AssistantServer(self.robot.session, self.assistant, DEFAULT_ASSISTANT)
        try:
            self.server.open()
            self._log = open(self.log_path, "wb")
            self.process = subprocess.Popen(
                [sys.executable, "-m", "cli", "ui", "--assistant", DEFAULT_ASSISTANT,
                 "--port", str(self.port), "--connect", self.robot.listen_endpoint,
                 "--connect", self.robot.endpoint], stdout=self._log, stderr=subprocess.STDOUT,
                env=dict(os.environ, PYTHONUNBUFFERED="1"))
            print(f"(started the page's server, pid {self.process.pid}, on {self.url}; "
                  f"log {self.log_path})", flush=True)
            self._wait_up()
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def targets(self) -> dict | None:
        """The page server's /api/targets, or None while it does not answer."""
        import urllib.error
        import urllib.request

        try:
            with urllib.request.urlopen(self.url + "api/targets", timeout=5) as response:
                return json.loads(response.read())
        except (OSError, urllib.error.URLError, ValueError):
            return None

    def _wait_up(self) -> None:
        """Until the server answers and sees the assistant and the robot up."""
        from api.errors import TeachbotError
        from api.robot import DEFAULT_ROBOT

        deadline = time.monotonic() + UI_START_TIMEOUT_S
        while True:
            targets = self.targets()
            if targets and DEFAULT_ASSISTANT in targets.get("assistants", ()) \
                    and DEFAULT_ROBOT in targets.get("robots", ()):
                return
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise TeachbotError(f"the page's server did not start on port {self.port}: "
                                    f"{self.log_path.read_text(errors='replace')[-1500:]}")
            time.sleep(0.2)

    def wait_for_viewer(self, delay_s: float) -> None:
        """Give the user `delay_s` wall seconds to open the page before teaching starts."""
        if delay_s > 0:
            print(f"(teaching starts in {delay_s:g} s)", flush=True)
            time.sleep(delay_s)

    def keep_up(self) -> None:
        """Keep the page up until Ctrl-C or SIGTERM."""
        print(f"\nThe page stays up at {self.url}; press Ctrl-C to stop.", flush=True)
        try:
            while self.process.poll() is None:
                time.sleep(0.5)
            print(f"(the page's server exited with {self.process.returncode})", flush=True)
        except KeyboardInterrupt:
            pass

    def __exit__(self, *exc) -> None:
        if self.process is not None:
            stop_child(self.process)
            print(f"(stopped the page's server, pid {self.process.pid})", flush=True)
            self._log.close()
            self.process = None
        if self.server is not None:
            self.server.close()
            self.server = None


def summary(printer: _Printer, graph, pictures, trace, robot: DemoRobot, out: Path, library,
            started: float) -> None:
    print("\n== Summary ==")
    if printer.heard:
        print("Recognised (VAD + Vosk):")
        for source, text, decoder in printer.heard:
            print(f"  {source:32s} {text!r} [{decoder}]")
    print("Graph:")
    for vertex in graph.vertices:
        body = ""
        if hasattr(vertex, "action"):
            body = json.dumps(encode_action(vertex.action))
        if getattr(vertex, "until", None) is not None:
            body += " UNTIL " + json.dumps(encode_condition(vertex.until))
        if getattr(vertex, "condition", None) is not None:
            body = json.dumps(encode_condition(vertex.condition))
        print(f"  {vertex.id}: {vertex.type} {body} -> {list(vertex.children)}")
    if trace is not None:
        print(f"Run: {trace.outcome} ({trace.reason}), {len(trace.steps)} steps, "
              f"{trace.sim_time_s:.1f} s of sim time")
        path = " -> ".join(f"({s.pose['x']:.2f}, {s.pose['y']:.2f})" for s in trace.steps)
        print(f"Path taken (odometry after each step): {path}")
        print(f"Said: {trace.said}")
        if robot.truth is not None:
            from sim.world import load_world

            counter = load_world(WORLD).places.get("counter")
            if counter is not None:
                import math

                gap = math.hypot(robot.truth.robot.x - counter.x, robot.truth.robot.y - counter.y)
                print(f"Ground truth (sim only): the robot ended {gap:.2f} m from the counter")
    print("Files written:")
    print(f"  task: {library.path(TASK_NAME)}")
    for picture in pictures:
        print(f"  graph: {picture}")
    if trace is not None:
        print(f"  trace: {out / 'trace.json'}")
        for wav in trace.wavs:
            print(f"  the Say WAV: {wav}")
    speech = sorted((out / "speech").glob("*.wav"))
    print(f"  replies as WAVs: {len(speech)} in {out / 'speech'}")
    print(f"Done in {time.monotonic() - started:.1f} s.")


def teach_step(library, out=None):
    """Teach the typed Figure 5 conversation, then save it with the paper's Save command (§3.3)."""
    from nlu.dialogue import Dialogue, teach

    dialogue = Dialogue(library)
    teach(dialogue, (*GET_COFFEE, f"Save {TASK_NAME}"), out=out or sys.stdout, echo=True)
    return dialogue


def draw_step(graph, out_dir: Path) -> list[Path]:
    """Draw the graph as SVG and Graphviz source into out_dir."""
    from graph.render import render
    from graph.store import slug

    out_dir.mkdir(parents=True, exist_ok=True)
    stem = slug(TASK_NAME)
    return [render(graph, out_dir / f"{stem}.svg"), render(graph, out_dir / f"{stem}.dot")]
