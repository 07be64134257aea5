"""`teachbot model fetch|where`: set up the offline Vosk model, or say where it is."""

from __future__ import annotations

import argparse
import sys

from cli.voice import add_model_argument
from voice.model import MODEL_NAME, find_model, supports_grammar


def register(subparsers: argparse._SubParsersAction) -> None:
    model = subparsers.add_parser(
        "model", help=f"set up the offline Vosk model ({MODEL_NAME}) or print where it is",
        description=f"Set up the offline Vosk model {MODEL_NAME}: look for it (--model, "
                    "$VOSK_MODEL_PATH, the project cache ${XDG_CACHE_HOME:-~/.cache}/teachbot, "
                    "vosk's own folders), else fetch it from the local Maven repository, "
                    "with `mvn`, or by vosk's download, and unpack it into the project cache.")
    sub = model.add_subparsers(dest="action", required=True, metavar="ACTION")
    fetch = sub.add_parser("fetch", help="find the model, or fetch and unpack it into the project "
                                         "cache; does nothing when it is already there")
    where = sub.add_parser("where", help="print the model folder; never fetches (exit 2 if none)")
    for p in (fetch, where):
        add_model_argument(p)
    fetch.add_argument("--quiet", action="store_true", help="no progress output")
    model.set_defaults(func=_model)


def _model(args: argparse.Namespace) -> int:
    path = find_model(args.model, fetch=args.action == "fetch", quiet=getattr(args, "quiet", False))
    if args.action == "fetch" and not args.quiet:
        grammar = "with" if supports_grammar(path) else "WITHOUT"
        print(f"Vosk model ready: {path} ({grammar} grammar support)", file=sys.stderr)
    if args.action == "where":
        print(path)
    return 0
