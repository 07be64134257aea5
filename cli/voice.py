"""`teachbot hear` (WAV replay) and `teachbot listen` (push-to-talk), the voice package's edge.

Both run the same path: chunks -> VAD -> grammar + free Vosk recognisers -> nlu parser. Heavy
imports (vosk, sounddevice, numpy) happen inside the handlers so `teachbot --help` stays fast.
"""

from __future__ import annotations

import argparse
import json
import sys

from voice.model import MODEL_NAME
from voice.push_to_talk import wait_for_key

VAD_HELP = """\
VAD (energy endpointer) settings; defaults in brackets. Levels are dBFS (0 = int16 full scale).
A recording starts when the level is --start-margin-db above the adaptive noise floor (and above
--min-level-dbfs, a guard against digital silence) for 2 chunks of 30 ms, keeps --pre-roll-ms of
audio from before that, and ends after a pause below --stop-margin-db above the floor: a command
that nothing can continue ends after --finished-hangover-ms, words that can still go on ("turn to
your right", "say") are waited for up to --continue-hangover-ms, anything else ends after
--hangover-ms; or after --max-seconds. --no-level feeds the recognisers the input level as it is
(otherwise a streaming gain brings speech to one level)."""


def add_vad_arguments(parser: argparse.ArgumentParser) -> None:
    from voice.endpointer import VadConfig  # light: numpy only

    d = VadConfig()
    group = parser.add_argument_group("voice activity detection", VAD_HELP)
    group.add_argument("--hangover-ms", type=int, default=d.hangover_ms, metavar="MS",
                       help=f"silence that ends an utterance [{d.hangover_ms}]")
    group.add_argument("--finished-hangover-ms", type=int, default=d.finished_hangover_ms,
                       metavar="MS", help=f"silence that ends a command nothing can continue "
                                          f"[{d.finished_hangover_ms}]")
    group.add_argument("--continue-hangover-ms", type=int, default=d.continue_hangover_ms,
                       metavar="MS", help=f"longest pause inside a command that can still go on "
                                          f"[{d.continue_hangover_ms}]")
    group.add_argument("--start-margin-db", type=float, default=d.start_margin_db, metavar="DB",
                       help=f"level above the noise floor that starts speech [{d.start_margin_db}]")
    group.add_argument("--stop-margin-db", type=float, default=d.stop_margin_db, metavar="DB",
                       help=f"level above the noise floor that keeps speech going "
                            f"[{d.stop_margin_db}]")
    group.add_argument("--min-level-dbfs", type=float, default=d.min_level_dbfs, metavar="DBFS",
                       help=f"nothing quieter is ever speech (the thresholds follow the noise "
                            f"floor; this guards against digital silence) [{d.min_level_dbfs}]")
    group.add_argument("--noise-floor-dbfs", type=float, default=None, metavar="DBFS",
                       help="fix the noise floor (e.g. from `listen --calibrate`) instead of "
                            "adapting it")
    group.add_argument("--pre-roll-ms", type=int, default=d.pre_roll_ms, metavar="MS",
                       help=f"audio kept from before the detected start [{d.pre_roll_ms}]")
    group.add_argument("--max-seconds", type=float, default=d.max_utterance_s, metavar="S",
                       help=f"longest utterance [{d.max_utterance_s}]")
    group.add_argument("--no-level", action="store_true",
                       help="feed the recognisers the input level as it is (no streaming gain)")
    group.add_argument("--no-dereverb", action="store_true",
                       help="never dereverberate, even in a room judged reverberant")
    group.add_argument("--no-denoise", action="store_true",
                       help="never suppress steady noise, even above a quiet room's floor")


def vad_from_args(args: argparse.Namespace, timeout_s: float | None = None):
    from voice.endpointer import VadConfig

    from api.errors import AudioError

    try:
        return VadConfig(start_margin_db=args.start_margin_db, stop_margin_db=args.stop_margin_db,
                         min_level_dbfs=args.min_level_dbfs, hangover_ms=args.hangover_ms,
                         finished_hangover_ms=args.finished_hangover_ms,
                         continue_hangover_ms=args.continue_hangover_ms,
                         pre_roll_ms=args.pre_roll_ms, max_utterance_s=args.max_seconds,
                         noise_floor_dbfs=args.noise_floor_dbfs, no_speech_timeout_s=timeout_s)
    except ValueError as error:
        raise AudioError(f"invalid VAD settings: {error}") from error


def front_end_from_args(args: argparse.Namespace) -> dict:
    """The Transcriber's front-end keywords: `level` None with --no-level, `dereverb` None with
    --no-dereverb, `denoise` None with --no-denoise, the defaults otherwise."""
    options = {}
    if getattr(args, "no_level", False):
        options["level"] = None
    if getattr(args, "no_dereverb", False):
        options["dereverb"] = None
    if getattr(args, "no_denoise", False):
        options["denoise"] = None
    return options


MODEL_HELP = (f"Vosk model folder (default: $VOSK_MODEL_PATH, else "
              f"${{XDG_CACHE_HOME:-~/.cache}}/teachbot/{MODEL_NAME}, else vosk's own folders; "
              "`teachbot model fetch` fetches it once, `teachbot model where` prints the one "
              "found)")


def add_model_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", metavar="PATH", default=None,
                        help=MODEL_HELP)


def register(subparsers: argparse._SubParsersAction) -> None:
    hear = subparsers.add_parser(
        "hear", help="recognise recorded instructions (WAV/FLAC/OGG files) and parse them",
        description="Replay audio files through the same VAD and Vosk recognisers as the "
                    "microphone and print one JSON line per file: {\"file\", \"transcript\", "
                    "\"confidence\", \"alternatives\", \"decoder\", \"command\", \"heard\", "
                    "\"audio\"}, where command is exactly what `teachbot parse` prints for the "
                    "transcript. Any rate, channel count and sample format soundfile reads; "
                    "the first utterance of each file is used. A file that cannot be read "
                    "prints {\"file\", \"error\"} and makes the exit status 2.")
    hear.add_argument("files", nargs="+", metavar="FILE", help="audio files")
    hear.add_argument("--decoder", choices=("both", "grammar", "free"), default="both",
                      help="recognisers to run: both (default; see docs/speech.md), grammar "
                           "only, free only")
    add_model_argument(hear)
    add_vad_arguments(hear)
    hear.set_defaults(func=_hear)

    listen = subparsers.add_parser(
        "listen", help="push-to-talk: speak an instruction, see what was heard and parsed",
        description="Push-to-talk loop on the terminal (§4's Speak button): press Enter or Space "
                    "to start a recording, speak, and the VAD ends it after the hangover. Prints "
                    "the heard text, the decoder and the parsed command. q or end of input quits. "
                    "With --calibrate, measures the room's noise level for 3 s and suggests VAD "
                    "settings instead.")
    listen.add_argument("--device", default=None, metavar="DEV",
                        help="input device: index or (part of) its name, e.g. pulse "
                             "[system default]")
    listen.add_argument("--rate", type=int, default=None, metavar="HZ",
                        help="device sample rate [the device's default; resampled to 16 kHz]")
    listen.add_argument("--calibrate", action="store_true",
                        help="measure the noise floor (stay quiet for 3 s) and print suggested "
                             "settings")
    listen.add_argument("--calibrate-seconds", type=float, default=3.0, metavar="S",
                        help=argparse.SUPPRESS)
    listen.add_argument("--timeout", type=float, default=8.0, metavar="S",
                        help="give up a recording when no speech starts within this time [8]")
    listen.add_argument("--once", action="store_true", help="record one utterance and exit")
    listen.add_argument("--json", action="store_true",
                        help="print each result as a `hear` JSON line")
    listen.add_argument("--list-devices", action="store_true", help="list input devices and exit")
    add_model_argument(listen)
    add_vad_arguments(listen)
    listen.set_defaults(func=_listen)


def _hear(args: argparse.Namespace) -> int:
    from api.errors import AudioError
    from voice.transcriber import Transcriber

    vad = vad_from_args(args)
    status = 0
    with Transcriber(args.model, vad=vad, grammar=args.decoder != "free",
                     free=args.decoder != "grammar", **front_end_from_args(args)) as transcriber:
        for path in args.files:
            try:
                heard = transcriber.hear_file(path)
            except AudioError as error:
                print(json.dumps({"file": path, "error": str(error)}), flush=True)
                print(f"teachbot: error: {error}", file=sys.stderr)
                status = 2
                continue
            print(json.dumps(heard.to_dict()), flush=True)
    return status




def _listen(args: argparse.Namespace) -> int:
    from voice.recorder import Microphone, calibrate, input_devices

    if args.list_devices:
        for d in input_devices():
            print(f"{d['index']:3d}  {d['name']}  ({d['channels']} ch, "
                  f"{d['default_rate_hz']:.0f} Hz)")
        return 0
    if args.calibrate:
        with Microphone(args.device, args.rate) as mic:
            print(f"calibrating on {mic.device_name!r} at {mic.rate_hz} Hz: stay quiet for "
                  f"{args.calibrate_seconds:.0f} s ...", file=sys.stderr, flush=True)
            c = calibrate(mic, args.calibrate_seconds)
        print(json.dumps({"device": mic.device_name, "seconds": round(c.seconds, 2),
                          "noise_floor_dbfs": c.floor_dbfs, "median_dbfs": c.median_dbfs,
                          "p95_dbfs": c.p95_dbfs}))
        print(f"suggested: teachbot listen --noise-floor-dbfs {c.floor_dbfs} "
              f"--min-level-dbfs {c.suggested_min_level_dbfs()}", file=sys.stderr)
        return 0
    from voice.transcriber import Transcriber

    vad = vad_from_args(args, timeout_s=args.timeout)
    with Transcriber(args.model, vad=vad, **front_end_from_args(args)) as transcriber, Microphone(args.device, args.rate) as mic:
        print(f"listening on {mic.device_name!r} ({mic.rate_hz} Hz -> 16 kHz)", file=sys.stderr)
        while wait_for_key("press Enter or Space and speak (q to quit) > "):
            mic.drain()
            heard = transcriber.hear_chunks(mic.chunks(), source=f"mic:{mic.device_name}",
                                            on_start=lambda: print("... recording", file=sys.stderr,
                                                                   flush=True))
            if args.json:
                print(json.dumps(heard.to_dict()), flush=True)
            elif not heard.utterance.heard_speech:
                print(f"(no speech: {heard.utterance.reason})", flush=True)
            else:
                conf = "-" if heard.confidence is None else f"{heard.confidence:.2f}"
                print(f"heard: {heard.transcript!r}  [{heard.decoder}, confidence {conf}]")
                print(f"robot: {heard.command.reply}")
                print(json.dumps(heard.command.to_dict()), flush=True)
            if args.once:
                break
    return 0
