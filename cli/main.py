"""The `teachbot` command line: one console script, one subcommand per capability.

Argument parsing stays in this package: one module per subcommand group, each with
`register(subparsers)`. The handlers import their heavy dependencies (pybullet, vosk, zenoh)
only when they run, so `teachbot --help` stays fast. No other package imports this one.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from api.errors import TeachbotError

# The subcommand groups, in the order `--help` lists them.
COMMAND_MODULES = ("cli.parse", "cli.tasks", "cli.voice", "cli.model", "cli.sim", "cli.run",
                   "cli.daemon", "cli.demo", "cli.secure", "cli.router", "cli.ui")


def build_parser(modules: tuple[str, ...] = COMMAND_MODULES) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="teachbot",
        description="Teach a mobile service robot new tasks by talking to it: instruction "
                    "graphs from spoken or typed English (Mericli et al., AAMAS 2014).",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in modules:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: list[str] | None = None, modules: tuple[str, ...] = COMMAND_MODULES) -> int:
    parser = build_parser(modules)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except TeachbotError as error:
        from api.assistant import printable

        print(f"teachbot: error: {printable(error)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
