"""`teachbot ui`: the web page of a running daemon and robot (ui/), served on loopback.

Registered by cli/main.py (`register(subparsers)`); starlette, uvicorn and zenoh are imported
when it runs, so `teachbot --help` stays fast.
"""

from __future__ import annotations

import argparse
import ipaddress
import sys

from api.assistant import DEFAULT_ASSISTANT
from api.errors import TeachbotError

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765

DESCRIPTION = """\
Serve the web page of a running `teachbot daemon` and robot (`teachbot sim`): push-to-talk in
the browser, the conversation as it happens, the instruction graph live, the robot's camera
with its landmarks boxed and numbered, its pose, an e-stop, and the task library. The server
is a zenoh client of the daemon's and the robot's APIs, like `teachbot remote`.
"""

EPILOG = f"""\
security: it binds to {DEFAULT_HOST} (loopback) only. Binding any other address needs
--allow-remote (which warns) and --secure DIR: the page is then served over HTTPS with DIR's
certificate of this process's --role (operator by default), and a browser must show a client
certificate of the same set-up (e.g. operator.pem, as remote control does); the zenoh session
authenticates with DIR too. See docs/ui.md.

examples:
  teachbot sim --world get_coffee &
  teachbot daemon &
  teachbot ui                        # then open http://127.0.0.1:{DEFAULT_PORT}/
  teachbot ui --robot cobot2 --assistant lab
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    from cli.zenoh_args import add_zenoh_arguments

    parser = subparsers.add_parser(
        "ui", help="serve the web page of a running daemon and robot",
        description=DESCRIPTION, epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--assistant", default=DEFAULT_ASSISTANT, metavar="NAME",
                        help=f"the daemon to talk to first (its --name; default: "
                             f"{DEFAULT_ASSISTANT}); the page can choose another")
    parser.add_argument("--robot", default="cobot", metavar="NAME",
                        help="the robot to watch first (its --name; default: cobot)")
    parser.add_argument("--host", default=DEFAULT_HOST, metavar="ADDRESS",
                        help=f"the address to serve on (default: {DEFAULT_HOST}; any other "
                             "needs --allow-remote and --secure)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, metavar="PORT",
                        help=f"the TCP port to serve on (default: {DEFAULT_PORT})")
    parser.add_argument("--allow-remote", action="store_true",
                        help="allow --host to be an address other hosts can reach")
    add_zenoh_arguments(parser, "Where to find the daemon and the robot.")
    # a server: it keeps trying its --connect endpoints (the daemon may start after it, or
    # go away and come back) instead of failing at once
    parser.set_defaults(func=ui_command, zenoh_fail_fast=False)


def is_loopback_host(host: str) -> bool:
    """True for a loopback address or `localhost`."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def check_bind(host: str, allow_remote: bool, secure) -> None:
    """Refuse a bind beyond loopback without --allow-remote and --secure; warn for one."""
    if is_loopback_host(host):
        return
    if not allow_remote:
        raise TeachbotError(f"--host {host} is not a loopback address: other hosts could "
                            "drive the robot; add --allow-remote (and --secure DIR) to mean it")
    if secure is None:
        raise TeachbotError(f"--host {host} with --allow-remote needs --secure DIR: the page "
                            "then asks browsers for the same certificates as remote control")
    print(f"teachbot: warning: serving the web page on {host}, which other hosts can reach; "
          "browsers need a client certificate of the secure set-up", file=sys.stderr)


def tls_options(secure, role: str) -> dict:
    """uvicorn's TLS settings with --secure: this role's certificate and key, and client
    certificates required, signed by the set-up's CA."""
    import ssl

    from api.security import CA_CERT, SecureSetup, cert_file, key_file

    setup = SecureSetup.open(secure, role)
    return {"ssl_certfile": str(setup.root / cert_file(setup.identity)),
            "ssl_keyfile": str(setup.root / key_file(setup.identity)),
            "ssl_ca_certs": str(setup.root / CA_CERT), "ssl_cert_reqs": ssl.CERT_REQUIRED}


def ui_command(args: argparse.Namespace) -> int:
    import uvicorn

    from cli.zenoh_args import session_from_args
    from ui.app import LOOPBACK_HOSTS, create_app
    from ui.bridge import Bridge

    check_bind(args.host, args.allow_remote, args.secure)
    if not 0 < args.port < 65536:
        raise TeachbotError(f"--port {args.port} is not a TCP port (1-65535)")
    tls = tls_options(args.secure, args.role) if args.secure is not None else {}
    hosts = list(LOOPBACK_HOSTS) if is_loopback_host(args.host) else ["*"]
    with session_from_args(args) as session, \
            Bridge(session, args.assistant, args.robot) as bridge:
        app = create_app(bridge, allowed_hosts=hosts)
        scheme = "https" if tls else "http"
        shown = f"[{args.host}]" if ":" in args.host else args.host
        config = uvicorn.Config(app, host=args.host, port=args.port, log_level="warning",
                                ws="websockets-sansio", lifespan="off", **tls)
        server = uvicorn.Server(config)
        started = server.startup

        async def startup(*a, **k):
            await started(*a, **k)
            if server.started:
                print(f"teachbot ui: {scheme}://{shown}:{args.port}/", file=sys.stderr,
                      flush=True)

        server.startup = startup
        server.run()
        if not server.started:
            raise TeachbotError(f"cannot serve on {args.host}:{args.port} (is the port taken?)")
    return 0
