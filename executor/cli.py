"""The `teachbot` command line: one console script, one subcommand per capability.

Argument parsing stays at this edge. Each package registers its own subcommands from its
`cli.py` (`register(subparsers)`), and imports its heavy dependencies (pybullet, vosk, zenoh)
only inside the handlers, so `teachbot --help` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from graph.errors import TeachbotError

# Packages whose cli.py contributes subcommands, in the order `--help` lists them.
COMMAND_MODULES = ("nlu.cli", "graph.cli", "voice.cli", "sim.cli", "executor.commands", "executor.daemon_cli", "executor.demo")


def build_parser(modules: tuple[str, ...] = COMMAND_MODULES) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="teachbot",
        description="Teach a mobile service robot new tasks by talking to it: instruction "
                    "graphs from spoken or typed English (Mericli et al., AAMAS 2014).",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in modules:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as error:
            if error.name != name:
                raise
            continue  # a package whose issue has not landed yet contributes no commands
        module.register(subparsers)
    return parser


def main(argv: list[str] | None = None, modules: tuple[str, ...] = COMMAND_MODULES) -> int:
    parser = build_parser(modules)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except TeachbotError as error:
        from executor.assistant import printable

        print(f"teachbot: error: {printable(error)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
