"""The zenoh flags every networked subcommand shares: --connect, --listen, --zenoh-config."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from api.session import DEFAULT_ENDPOINT, open_session

if TYPE_CHECKING:
    import zenoh


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """Add --connect, --listen and --zenoh-config to a subcommand's parser."""
    group = parser.add_argument_group(
        "zenoh", f"Where to find the robot. Default: listen on {DEFAULT_ENDPOINT}, or connect to it "
                 "if another teachbot process already listens there (loopback only, no multicast).")
    group.add_argument("--connect", action="append", metavar="ENDPOINT", default=None,
                       help="zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7450 (repeatable)")
    group.add_argument("--listen", action="append", metavar="ENDPOINT", default=None,
                       help="zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7451 (repeatable)")
    group.add_argument("--zenoh-config", metavar="FILE", default=None,
                       help="zenoh JSON5 config file for anything else (mode, routers, TLS...)")


def session_from_args(args: argparse.Namespace) -> "zenoh.Session":
    """Open the session described by the flags of `add_zenoh_arguments`.

    With only --connect given, the process does not listen; with only --listen, it does not connect.
    """
    connect, listen = args.connect, args.listen
    if connect is not None and listen is None:
        listen = []
    if listen is not None and connect is None:
        connect = []
    return open_session(connect, listen, args.zenoh_config)
