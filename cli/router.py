"""`teachbot router`: run the zenoh router a fleet's processes meet at (`api.router`)."""

from __future__ import annotations

import argparse

DESCRIPTION = """\
Run a zenoh router: the one process that robots, assistants, remotes and the web page on
other hosts connect to (`--connect tcp/ROUTER:7447`), which forwards their messages to each
other. zenoh-python's own router mode by default; `--zenohd` runs the zenohd binary instead
(with the same config) when it is on PATH. Runs until Ctrl-C or SIGTERM. See docs/fleet.md.
"""

EPILOG = """\
examples:
  teachbot router --listen tcp/0.0.0.0:7447             # every interface: the fleet's hosts
  teachbot sim --name cobot1 --connect tcp/ROUTER:7447  # on a robot host
  teachbot daemon --connect tcp/ROUTER:7447             # on the operator's host
  teachbot router --secure DIR --listen tls/0.0.0.0:7447  # the set-up's router identity
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("router", help="run the zenoh router a fleet meets at",
                                   description=DESCRIPTION, epilog=EPILOG,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--listen", action="append", metavar="ENDPOINT", default=None,
                        help="zenoh endpoint to listen on (repeatable; default: "
                             "tcp/127.0.0.1:7447, loopback only); tcp/0.0.0.0:7447 for every "
                             "interface")
    parser.add_argument("--zenoh-config", metavar="FILE", default=None,
                        help="zenoh JSON5 config file merged over the router's safe defaults "
                             "(router mode, no multicast scouting, no gossip auto-connection); "
                             "--listen replaces its endpoint list")
    parser.add_argument("--secure", metavar="DIR", default=None,
                        help="the set-up made by `teachbot secure init DIR`: the router shows "
                             "its router certificate, requires every peer's certificate and "
                             "password, and enforces the set-up's ACL; endpoints are then "
                             "tls/HOST:PORT")
    parser.add_argument("--zenohd", action="store_true",
                        help="run the zenohd binary (on PATH) with this config instead of "
                             "zenoh-python's router mode")
    parser.add_argument("--log-level", default="info",
                        choices=("debug", "info", "warning", "error"),
                        help="stderr log level (default: info)")
    parser.set_defaults(func=run_router)


def run_router(args: argparse.Namespace) -> int:
    import logging
    import signal
    import threading

    logging.basicConfig(level=args.log_level.upper(),
                        format="teachbot router: %(levelname)s: %(message)s")
    done = threading.Event()
    handler = lambda signum, frame: done.set()  # noqa: E731
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    if args.zenohd:
        return run_zenohd(args, done)

    import zenoh

    from api.router import open_router

    zenoh.init_log_from_env_or("error")
    router = open_router(args.listen, args.zenoh_config, args.secure)
    try:
        logging.getLogger("teachbot.router").info("router ready")
        done.wait()
    finally:
        router.close()
    return 0


def run_zenohd(args: argparse.Namespace, done) -> int:
    """The zenohd binary with the router's config, until `done` or until it exits."""
    import subprocess
    import tempfile
    from pathlib import Path

    from api.errors import RobotError
    from api.router import config_json, zenohd_command

    with tempfile.TemporaryDirectory(prefix="teachbot-router-") as folder:
        path = Path(folder) / "router.json5"
        path.write_text(config_json(args.listen, args.zenoh_config, args.secure))
        command = zenohd_command(path)
        if command is None:
            raise RobotError("--zenohd: there is no zenohd on PATH (leave --zenohd out to use "
                             "zenoh-python's router mode)")
        process = subprocess.Popen(command)
        while not done.wait(0.5):
            if process.poll() is not None:
                return process.returncode
        process.terminate()
        return process.wait(10)
