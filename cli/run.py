"""`teachbot run TASK`: run a taught task on the robot over zenoh (§3.4), or correct it (§3.5).

Registered by cli/main.py (`register(subparsers)`); heavy imports (zenoh) stay inside the
handler so `teachbot --help` stays fast.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

from api.errors import TeachbotError
from executor.runner import DEFAULT_MAX_SIM_TIME_S, DEFAULT_MAX_STEPS, Budget
from executor.trace import step_line

RESET_STATE_TIMEOUT_S = 5.0
DRY_RUN_FIND_S = 2.0  # wall s --dry-run looks for the robot's pose before using the world's start

EPILOG = f"""\
outcomes: completed (end of the task), shutdown (a Shutdown action), stopped (e-stop, stop,
Ctrl-C, or correction ended), budget (steps or sim time used up), error (the robot went away,
refused or failed a motion). The exit status is 1 for error, 0 otherwise.

budget: at most {DEFAULT_MAX_STEPS} executed vertices and {DEFAULT_MAX_SIM_TIME_S:g} s of sim time
spent executing (time waiting for correction answers does not count); change it with
--budget steps=N,time=SECONDS.

correction mode (--correct): before each action the robot says it and asks "Should I confirm
this action or revert it?"; answer "confirm", "revert" (then give the replacement command), or
"stop". Answers come from --answers, else from standard input, one per line. A corrected task
is saved to the task library as a new version (the old one is kept).

reset (--reset): the robot is first put back at its world's start pose, at rest, so a task
runs again from the same start (`teachbot remote --reset` does only that).

dry run (--dry-run): the task runs in a private copy of the world in this process, faster than
real time, from the robot's current pose when a robot answers (else the world's start; with
--reset, always the world's start, as a real run with --reset would be); the robot does not
move. It prints what would happen (the path, what would be said, where it would end) and what
would go wrong (a move into an obstacle, a condition never met, a loop that never ends), and
--trace writes the trace as a real run's. The world is --world, else the world the robot's sim
names, else `empty`. A dry run asks nothing and says nothing aloud, so --correct, --answers
and --say-to are refused with it.

examples:
  teachbot sim --world get_coffee          # in another terminal
  teachbot run "get coffee" --say-to out/ --trace out/trace.json
  teachbot run "get coffee" --dry-run --world get_coffee_closed
  # Figure 7: confirm the first two actions, replace "forward 5 meters" by 6, confirm the rest
  teachbot run "get coffee" --reset --correct \\
      --answers confirm confirm revert "forward 6 meters" confirm confirm confirm
"""


def budget_argument(text: str) -> Budget:
    """`--budget steps=N,time=S` for argparse: a Budget, or argparse's own usage error."""
    try:
        return Budget.parse(text)
    except TeachbotError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def add_budget_argument(parser: argparse.ArgumentParser, what: str = "run budget") -> None:
    parser.add_argument("--budget", type=budget_argument, default=Budget(),
                        metavar="steps=N,time=S",
                        help=f"{what} (default: steps={DEFAULT_MAX_STEPS},"
                             f"time={DEFAULT_MAX_SIM_TIME_S:g})")


def register(subparsers: argparse._SubParsersAction) -> None:
    from cli.tasks import add_tasks_argument
    from cli.zenoh_args import add_zenoh_arguments

    parser = subparsers.add_parser(
        "run", help="run a taught task on the robot (or correct it step by step)",
        description="Run an instruction graph on the robot over zenoh (Algorithm 3 of the paper):\n"
                    "open-loop moves through the robot's move, closed-loop actions on its\n"
                    "landmark perception, Say through text-to-speech.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("task", metavar="TASK",
                        help="a task name in the library, or a task file path")
    parser.add_argument("--robot", default="cobot", metavar="NAME",
                        help="robot name: keys teachbot/robot/NAME/... (default: cobot)")
    parser.add_argument("--correct", action="store_true",
                        help="correction mode: confirm or revert each action before it runs")
    parser.add_argument("--answers", nargs="+", metavar="TEXT", default=None,
                        help="scripted answers for --correct, in order (default: standard input); "
                             "only with --correct")
    parser.add_argument("--reset", action="store_true",
                        help="first put the robot back at its world's start pose, at rest (with "
                             "--dry-run: start the dry run there; the robot is not touched)")
    parser.add_argument("--dry-run", action="store_true",
                        help="run the task in a private copy of the world instead, and say what "
                             "would happen (the robot does not move; not with --correct, "
                             "--answers or --say-to)")
    parser.add_argument("--world", metavar="NAME|FILE", default=None,
                        help="the world of --dry-run (default: the one the robot's sim names, "
                             "else empty)")
    parser.add_argument("--perception", choices=("geometry", "camera"), default="geometry",
                        help="--dry-run's landmark perception: geometry (fast, the default) or "
                             "camera (rendered and detected as the sim does; slow)")
    parser.add_argument("--trace", type=Path, metavar="FILE", help="write the run's trace as JSON")
    parser.add_argument("--say-to", type=Path, metavar="DIR",
                        help="also render every sentence the robot says to a WAV file in DIR "
                             "(not with --dry-run)")
    parser.add_argument("--no-speaker", action="store_true",
                        help="do not speak to the audio device (WAV files only, with --say-to)")
    parser.add_argument("--tts", choices=("pyttsx3", "espeak-ng"), default="pyttsx3",
                        help="text-to-speech backend: pyttsx3 with its espeak-ng driver "
                             "(default), or the espeak-ng command line as a fallback")
    add_budget_argument(parser)
    parser.add_argument("--quiet", action="store_true", help="do not print each step")
    add_tasks_argument(parser)
    add_zenoh_arguments(parser, "Where to find the robot (`teachbot sim`).")
    parser.set_defaults(func=run_command, usage_error=parser.error)


def refused_combination(args: argparse.Namespace) -> str | None:
    """Why these options cannot go together (the first reason found), or None."""
    if args.answers is not None and not args.correct:
        return "--answers is only for --correct (the answers to its questions)"
    if args.dry_run:
        if args.correct:
            return ("--correct cannot be used with --dry-run: a dry run asks nothing; correct "
                    "the task in a real run")
        if args.say_to is not None:
            return ("--say-to cannot be used with --dry-run: a dry run says nothing; what the "
                    "robot would say is printed (and in --trace's \"said\")")
    return None


def _print_step(result) -> None:
    if result.record is not None:
        print(step_line(result.record, values=True), flush=True)
    if result.finished:
        print(f"outcome: {result.outcome} ({result.reason})", flush=True)


def run_command(args: argparse.Namespace) -> int:
    from executor.answers import ScriptedAnswers, StdinAnswers
    from executor.correction import Corrector
    from executor.robot import ZenohRobot
    from executor.runner import Executor
    from executor.speech import PrintingSpeaker, TextToSpeech
    from executor.trace import Outcome
    from cli.tasks import library_from_args
    from cli.zenoh_args import session_from_args
    from graph.store import read_task

    refused = refused_combination(args)
    if refused:
        args.usage_error(refused)  # exits with status 2, as argparse does
    library = library_from_args(args)
    path = library.resolve(args.task)  # the user's own command line: a name or a path
    graph = read_task(path)
    name = saved_as(library, args.task, path, graph)
    if args.dry_run:
        return dry_run_command(args, graph, name)
    tts = TextToSpeech(args.say_to, device=not args.no_speaker, backend=args.tts)
    speaker = PrintingSpeaker(tts)
    corrector = None
    if args.correct:
        source = ScriptedAnswers(args.answers) if args.answers is not None else StdinAnswers()
        corrector = Corrector(source, speaker, graph=graph)
    observers = [] if args.quiet else [_print_step]

    previous = signal.signal(signal.SIGTERM, _sigterm)
    try:
        with session_from_args(args) as session, ZenohRobot(session, args.robot) as robot:
            if args.reset:
                reset(session, robot)
            executor = Executor(graph, robot, speaker, budget=args.budget, corrector=corrector,
                                observers=observers)
            trace = executor.run()
            if trace.revisions:
                try:
                    saved = library.save(name, executor.graph)
                except TeachbotError as error:
                    print(f"teachbot: the corrected task is not saved: {error}", file=sys.stderr)
                else:
                    trace.saved = str(saved)
                    print(f"saved the corrected task {name!r} to {saved} (the old version is "
                          "kept)")
    finally:
        signal.signal(signal.SIGTERM, previous)
    if args.trace:
        trace.write(args.trace)
    return 1 if trace.outcome is Outcome.ERROR else 0


def dry_run_command(args: argparse.Namespace, graph, name: str) -> int:
    """`--dry-run`: the task in a private world, from the robot's pose if one answers."""
    from assistant.robot_link import robot_answers, whereabouts
    from cli.zenoh_args import session_from_args
    from executor.dryrun import dry_run, world_for

    pose = named = None
    with session_from_args(args) as session:
        if robot_answers(session, args.robot, DRY_RUN_FIND_S):
            pose, named = whereabouts(session, args.robot)
    if args.reset:
        pose = None  # the pose a real run with --reset starts from: its world's start
    world = world_for(args.world, named)
    where = ("the robot's pose" if pose is not None
             else "the world's start (--reset)" if args.reset else "the world's start")
    print(f"dry run of {name!r} in world {world.name!r} from {where}", flush=True)
    result = dry_run(graph, world=world, pose=pose, budget=args.budget, name=name,
                     perception=args.perception)
    if not args.quiet:
        for record in result.trace.steps:
            print(step_line(record, values=True))
        print(f"outcome: {result.trace.outcome} ({result.trace.reason})")
    print(result.summary)
    for warning in result.warnings:
        print(f"warning: {warning}")
    print(f"{result.sim_seconds:.1f} sim s in {result.wall_seconds:.2f} wall s "
          f"({result.speed:.0f}x real time)")
    if args.trace:
        result.trace.write(args.trace)
    return 0


def saved_as(library, asked: str, path: Path, graph) -> str:
    """The library name a corrected task is saved under: the name it was asked by, else (a
    path to a file) the task's own name, else its file's stem."""
    if library.exists(asked) and library.find(asked) == path:
        return asked
    return graph.name or path.stem


def reset(session, robot) -> None:
    """Put the robot at its world's start pose and wait for a state from after the reset."""
    from executor.robot import reset_robot

    pose = reset_robot(session, robot.name)
    seen = robot.states_received
    deadline = time.monotonic() + RESET_STATE_TIMEOUT_S
    while robot.states_received < seen + 2 and time.monotonic() < deadline:
        time.sleep(0.02)  # the first state may have left the robot before the reset
    print(f"reset robot {robot.name!r} to its start: x={pose.x:.2f} m, y={pose.y:.2f} m, "
          f"theta={pose.theta:.2f} rad", flush=True)


def _sigterm(signum, frame):
    raise KeyboardInterrupt  # the runner turns it into `stopped` with zero velocity

