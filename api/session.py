"""The zenoh session: how every teachbot process opens its session.

Every process that speaks zenoh (sim, executor, assistant, CLI) opens its session here, so the
defaults are the same everywhere: peer mode, multicast scouting off, loopback only, so nothing leaves the
machine unless the user asks for it with `--connect`, `--listen` or `--zenoh-config`.

With no flags, a process tries to listen on DEFAULT_ENDPOINT; if another teachbot process has it
already, it connects to that one instead (and listens on a free loopback port, so later peers can
reach it through gossip). `teachbot sim` in one terminal and `teachbot run` in another therefore
find each other with no configuration.
"""

from __future__ import annotations

import json
import socket
from typing import TYPE_CHECKING

from api.errors import RobotError

if TYPE_CHECKING:  # zenoh is imported lazily so `teachbot --help` stays fast
    import zenoh

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 7450
DEFAULT_ENDPOINT = f"tcp/{DEFAULT_HOST}:{DEFAULT_PORT}"
ANY_PORT_ENDPOINT = f"tcp/{DEFAULT_HOST}:0"


def endpoint_free(endpoint: str) -> bool:
    """True when a `tcp/HOST:PORT` endpoint can be bound now (nobody listens there)."""
    host, port = parse_tcp_endpoint(endpoint)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError:
            return False
    return True


def parse_tcp_endpoint(endpoint: str) -> tuple[str, int]:
    """`tcp/127.0.0.1:7450` -> ("127.0.0.1", 7450)."""
    try:
        proto, address = endpoint.split("/", 1)
        host, port = address.rsplit(":", 1)
        if proto != "tcp":
            raise ValueError
        return host.strip("[]"), int(port)
    except ValueError:
        raise RobotError(f"zenoh endpoint {endpoint!r} is not of the form tcp/HOST:PORT") from None


def free_endpoint(host: str = DEFAULT_HOST) -> str:
    """A `tcp/host:port` endpoint on a port that is free now (for tests and second robots)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((host, 0))
        return f"tcp/{host}:{probe.getsockname()[1]}"


def build_config(connect: list[str] | None = None, listen: list[str] | None = None,
                 config_file: str | None = None) -> "zenoh.Config":
    """The zenoh Config with the project defaults, then the file, then explicit endpoints.

    Default endpoints (both lists None and no file): listen on DEFAULT_ENDPOINT when it is free,
    else connect to it and listen on a free loopback port.
    """
    import zenoh

    config = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    if not config_file:
        config.insert_json5("mode", json.dumps("peer"))
        config.insert_json5("scouting/multicast/enabled", "false")
    if connect is None and listen is None and not config_file:
        if endpoint_free(DEFAULT_ENDPOINT):
            listen, connect = [DEFAULT_ENDPOINT], []
        else:
            listen, connect = [ANY_PORT_ENDPOINT], [DEFAULT_ENDPOINT]
    if listen is not None:
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect is not None:
        config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return config


def open_session(connect: list[str] | None = None, listen: list[str] | None = None,
                 config_file: str | None = None) -> "zenoh.Session":
    """Open a zenoh session with the project defaults (see the module docstring).

    `connect` / `listen` are zenoh endpoints such as `tcp/127.0.0.1:7450`; `config_file` is a
    zenoh JSON5 config whose settings the explicit endpoints then override.
    """
    import zenoh

    config = build_config(connect, listen, config_file)
    try:
        return zenoh.open(config)
    except zenoh.ZError as error:
        raise RobotError(f"cannot open the zenoh session (connect={connect}, listen={listen}, "
                         f"config={config_file}): {error}") from None


def declare_safety_publisher(session: "zenoh.Session", key: str):
    """A publisher for the messages that make a robot stop (e-stop, brake): zenoh's highest
    priority, sent at once (express), and never dropped when the link is busy. Zenoh's default
    drops a put whose queue is full, so a stop sent while a camera stream or a flood fills the
    link could be lost; this one waits for room instead, on a queue of its own priority."""
    import zenoh

    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                     priority=zenoh.Priority.REAL_TIME, express=True)
