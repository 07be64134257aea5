"""The zenoh flags every networked subcommand shares: --connect, --listen, --zenoh-config,
--mode and --secure (with --role for the clients)."""

from __future__ import annotations

import argparse
import textwrap
from typing import TYPE_CHECKING

from api.security import Role
from api.session import ANY_PORT_ENDPOINT, CLIENT, DEFAULT_ENDPOINT, open_session

if TYPE_CHECKING:
    import zenoh

TOPOLOGY_HELP = (
    f"Default: listen on {DEFAULT_ENDPOINT}, or connect to it if another teachbot process "
    "already listens there. With only --connect, this process also listens on a free loopback "
    "port, so the peers it meets there reach it too: `sim --listen E`, `daemon --connect E` and "
    "`remote --connect E` find each other. Loopback only, no multicast.")

# The role a subcommand's process authenticates as with --secure; clients default to operator.
SERVER_ROLES = {"sim": Role.ROBOT, "daemon": Role.ASSISTANT}
CLIENT_ROLES = (Role.OPERATOR, Role.VIEWER)


def add_zenoh_arguments(parser: argparse.ArgumentParser,
                        purpose: str = "Where to find the robot.",
                        role: Role | None = None) -> None:
    """Add --connect, --listen, --zenoh-config and --secure to a subcommand's parser; `purpose`
    opens the group's help (what the endpoints are for, in this subcommand). `role` is the
    role the process takes with --secure (default: from the subcommand's name, `sim` is the
    robot, `daemon` the assistant; any other is a client, operator or --role viewer)."""
    # filled here: the raw formatters of some subcommands print a group's text as it is
    text = textwrap.fill(f"{purpose} {TOPOLOGY_HELP}", width=78, break_on_hyphens=False)
    group = parser.add_argument_group("zenoh", text)
    group.add_argument("--connect", action="append", metavar="ENDPOINT", default=None,
                       help="zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7450 (repeatable)")
    group.add_argument("--listen", action="append", metavar="ENDPOINT", default=None,
                       help="zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7451 (repeatable)")
    group.add_argument("--zenoh-config", metavar="FILE", default=None,
                       help="zenoh JSON5 config file for anything else (mode, routers, TLS...), "
                            "merged over the safe defaults (and over --secure's file); "
                            "--connect and --listen replace its endpoint lists")
    group.add_argument("--mode", choices=("peer", CLIENT), default="peer", dest="zenoh_mode",
                       help="zenoh mode: peer (default), or client to join a fleet through "
                            "`teachbot router`: listen nowhere, reach everything through the "
                            "--connect endpoint (a router forwards for clients, not between "
                            "peers); see docs/fleet.md")
    role = role or SERVER_ROLES.get(parser.prog.split()[-1])
    group.add_argument("--secure", metavar="DIR", default=None,
                       help="authenticate with the set-up made by `teachbot secure init DIR` "
                            "(mutual TLS, password, access control by role); endpoints are "
                            "then tls/HOST:PORT" + (f"; this process is the {role}" if role
                                                    else "")
                            + (", with the identity of its --name (`teachbot secure add-robot "
                               "DIR NAME` adds one)" if role is Role.ROBOT else ""))
    if role is None:
        group.add_argument("--role", choices=[r.value for r in CLIENT_ROLES],
                           default=Role.OPERATOR.value,
                           help="with --secure: the role to take (default: operator; a viewer "
                                "only watches, reads tasks and may latch the e-stop)")
    else:
        parser.set_defaults(role=role.value)
    # a client fails at once when it cannot reach or authenticate to its --connect endpoints;
    # a server keeps trying (its peers may start after it)
    parser.set_defaults(zenoh_fail_fast=role is None)


def endpoints_from_args(args: argparse.Namespace) -> tuple[list[str] | None, list[str] | None]:
    """(connect, listen) for `open_session`: None for both when no flag is given (the default
    topology), a free loopback listener with only --connect, no connection with only --listen.

    With --zenoh-config or --secure, the flags given replace the files' endpoint lists and None
    keeps them (a free loopback listener when no file sets one either).
    """
    connect, listen = args.connect, args.listen
    if args.zenoh_config is not None or getattr(args, "secure", None) is not None:
        return connect, listen
    if connect is not None and listen is None:
        listen = [ANY_PORT_ENDPOINT]  # gossip gives peers this port, so they can reach us
    if listen is not None and connect is None:
        connect = []
    return connect, listen


def session_from_args(args: argparse.Namespace) -> "zenoh.Session":
    """Open the session described by the flags of `add_zenoh_arguments`."""
    connect, listen = endpoints_from_args(args)
    role = Role(getattr(args, "role", None) or Role.OPERATOR)
    return open_session(connect, listen, args.zenoh_config, secure=getattr(args, "secure", None),
                        role=role, fail_fast=getattr(args, "zenoh_fail_fast", False),
                        robot=getattr(args, "name", None) if role is Role.ROBOT else None,
                        mode=getattr(args, "zenoh_mode", None))
