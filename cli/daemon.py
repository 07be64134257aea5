"""`teachbot daemon` and `teachbot remote`: the assistant daemon and its remote control.

Registered by cli/main.py (`register(subparsers)`); zenoh, vosk and sounddevice are imported
inside the handlers, so `teachbot --help` stays fast.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from api.assistant import DEFAULT_ASSISTANT, printable
from api.errors import TeachbotError
from voice.push_to_talk import wait_for_key

DAEMON_HELP = """\
Run the teachbot assistant: one long-running conversation that is taught tasks by voice or text,
runs them on the robot, corrects them, and answers aloud (Mericli et al. 2014, §3-§5).

Inputs, all feeding the same conversation:
  push-to-talk on this terminal (--push-to-talk: press Enter or Space, speak; the recording
  ends after a short silence), WAV replay (--replay FILE...), typed lines (--typed), and text
  or audio sent over zenoh (teachbot remote, or the API under teachbot/assistant/NAME/).

What it understands: the teaching language of `teachbot teach` (each step is confirmed and
autosaved; "stop" ends the lesson, "save NAME" keeps it), plus "run NAME" (stop / cancel stop
the run at once), "correct NAME" (correction mode: confirm / revert each action, "go to step
N"), "load NAME", "run NAME on ROBOT", "what does NAME do", "try NAME" (a dry run in a private
copy of the world: the robot does not move), and edits by step number ("in NAME, after step 3,
add turn left", "delete step 2", "change step 3 to forward 6 meters").
"""

DAEMON_EPILOG = """\
autosave: the lesson being taught is saved after every confirmed step to
STATE/lessons/NAME.json (STATE: --state, else $TEACHBOT_STATE, else
${XDG_STATE_HOME:-~/.local/state}/teachbot); a daemon killed mid-lesson resumes it on restart
and says so.

zenoh API (docs/assistant-api.md): instruct, audio, stop, release, graph, tasks, tasks/TASK,
rename, delete (queryables), events (publisher), alive (liveliness token), all under
teachbot/assistant/NAME/.

examples:
  teachbot sim --world get_coffee &      # the robot
  teachbot daemon --say-to out/speech    # the assistant (replies spoken and saved as WAVs)
  teachbot remote "forward 1 meter"      # from any other terminal
  teachbot daemon --push-to-talk --device pulse
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    from cli.remote import DESCRIPTION, EPILOG, add_arguments, remote_command
    from cli.run import add_budget_argument
    from cli.tasks import add_tasks_argument
    from cli.voice import add_model_argument, add_vad_arguments
    from cli.zenoh_args import add_zenoh_arguments

    parser = subparsers.add_parser(
        "daemon", help="run the assistant daemon (voice, replay, zenoh remote control)",
        description=DAEMON_HELP, epilog=DAEMON_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--name", default=DEFAULT_ASSISTANT,
                        help=f"assistant name: keys teachbot/assistant/NAME/... and the autosave "
                             f"file (default: {DEFAULT_ASSISTANT})")
    parser.add_argument("--robot", default="cobot", metavar="NAME",
                        help="the robot to run tasks on: teachbot/robot/NAME/ (default: cobot); "
                             "\"run TASK on ROBOT\" runs on any other robot that is up")
    parser.add_argument("--world", metavar="NAME|FILE", default=None,
                        help="the world dry runs (\"try TASK\") use (default: the one the "
                             "robot's sim names, else empty)")
    parser.add_argument("--push-to-talk", action="store_true",
                        help="push-to-talk on this terminal: Enter or Space records one utterance "
                             "(q quits)")
    parser.add_argument("--device", default=None, metavar="DEVICE",
                        help="input device for --push-to-talk (index or part of its name; "
                             "default: the system default)")
    parser.add_argument("--replay", nargs="+", type=Path, metavar="FILE", default=(),
                        help="replay these recordings as utterances at start-up, in order")
    parser.add_argument("--typed", action="store_true",
                        help="also read typed utterances from standard input, one per line")
    parser.add_argument("--no-speaker", action="store_true",
                        help="do not speak to the audio device (WAV files only, with --say-to)")
    parser.add_argument("--say-to", type=Path, metavar="DIR",
                        help="also render every sentence the robot says to a WAV file in DIR")
    parser.add_argument("--tts", choices=("pyttsx3", "espeak-ng"), default="pyttsx3",
                        help="text-to-speech backend, as teachbot run (default: pyttsx3)")
    parser.add_argument("--no-voice", action="store_true",
                        help="no speech recogniser (audio is refused; starts faster)")
    parser.add_argument("--state", type=Path, metavar="DIR", default=None,
                        help="where the lesson autosave lives (default: $TEACHBOT_STATE, else "
                             "${XDG_STATE_HOME:-~/.local/state}/teachbot)")
    add_budget_argument(parser, "budget of every run")
    add_model_argument(parser)
    add_vad_arguments(parser)
    add_tasks_argument(parser)
    add_zenoh_arguments(parser, "Where to find the robot (`teachbot sim`), and where "
                                "`teachbot remote` finds this daemon.")
    parser.set_defaults(func=daemon_command)

    remote = subparsers.add_parser(
        "remote", help="send text or audio to the daemon, follow its events, drive the e-stop",
        description=DESCRIPTION, epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(remote)
    remote.set_defaults(func=remote_command)


def muted(chunks, mouth):
    """The microphone's chunks, with silence in place of anything recorded while the robot
    speaks (and SPEECH_GUARD_S after), so its own voice never becomes a command."""
    import numpy as np

    for chunk in chunks:
        yield np.zeros_like(chunk) if mouth.busy else chunk


def push_to_talk(assistant, device, stop: threading.Event, vad=None) -> None:
    """The terminal loop: a key press records one utterance from the microphone."""
    from voice.recorder import Microphone

    with Microphone(device) as mic:
        print(f"push-to-talk on {printable(mic.device_name)!r} ({mic.rate_hz} Hz)", file=sys.stderr,
              flush=True)
        while not stop.is_set() and wait_for_key("press Enter or Space and speak (q to quit) > "):
            assistant.mouth.wait_quiet()
            mic.drain()  # nothing recorded before the key press (or while the robot spoke) counts
            _heard(lambda: assistant.hear_heard(assistant.ears.hear_chunks(
                muted(mic.chunks(stop), assistant.mouth), source=f"mic:{mic.device_name}",
                on_start=lambda: print("... recording", file=sys.stderr, flush=True)),
                source="push-to-talk"))


def _heard(hear) -> None:
    """One utterance from a terminal input: input the assistant refuses is printed, and the
    loop goes on."""
    try:
        hear()
    except TeachbotError as error:
        print(f"teachbot: error: {printable(error)}", file=sys.stderr, flush=True)


def daemon_command(args: argparse.Namespace) -> int:
    import zenoh

    from assistant.server import AssistantServer
    from assistant.conversation import Assistant
    from assistant.ears import Ears
    from assistant.printer import print_events
    from assistant.lesson import Lesson
    from executor.speech import TextToSpeech
    from cli.tasks import library_from_args
    from cli.zenoh_args import session_from_args

    zenoh.init_log_from_env_or("error")
    library = library_from_args(args)
    def new_speaker():
        return TextToSpeech(args.say_to, device=not args.no_speaker, backend=args.tts)

    speaker = new_speaker()
    ears = None
    if not args.no_voice:
        from cli.voice import front_end_from_args, vad_from_args

        ears = Ears(getattr(args, "model", None), vad_from_args(args), **front_end_from_args(args)).open()
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_signal)
    session = session_from_args(args)
    assistant = Assistant(library, name=args.name, robot_name=args.robot, session=session,
                          speaker=speaker, ears=ears,
                          lesson=Lesson.for_assistant(args.name, args.state), budget=args.budget,
                          listeners=[print_events()], renew_speaker=new_speaker,
                          dry_world=args.world)
    server = AssistantServer(session, assistant, args.name)
    try:
        server.open()
        assistant.open()
        print(f"teachbot daemon {printable(args.name)!r} ready: "
              f"teachbot/assistant/{printable(args.name)}/ (robot {printable(args.robot)!r}, "
              f"tasks in {printable(library.root)})", file=sys.stderr, flush=True)
        for path in args.replay:
            _heard(lambda: assistant.hear_heard(ears.hear_file(path), source=str(path)))
            assistant.wait_idle(3600)
        if args.push_to_talk:
            push_to_talk(assistant, args.device, stop)
        elif args.typed:
            sys.stdin.reconfigure(errors="replace")  # bytes that are not UTF-8 read as U+FFFD
            for line in sys.stdin:
                if line.strip():
                    _heard(lambda: assistant.hear(line.strip(), source="typed"))
        else:
            stop.wait()
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        server.close()
        assistant.close()
        session.close()
    return 0
