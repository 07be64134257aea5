"""The zenoh session: how every teachbot process opens its session.

Every process that speaks zenoh (sim, executor, assistant, CLI) opens its session here, so the
defaults are the same everywhere: peer mode, multicast scouting off, loopback only, so nothing
leaves the machine unless the user asks for it with `--connect`, `--listen` or `--zenoh-config`.
A config file is merged over these defaults, never instead of them, and a non-loopback listener
or multicast scouting that a file or flag turns on is logged. With `--secure DIR`
(`api.security`) the session authenticates with mutual TLS and a password as its role, and
refuses locally what its role may not do.

With no flags, a process tries to listen on DEFAULT_ENDPOINT; if another teachbot process has it
already, it connects to that one instead (and listens on a free loopback port, so later peers can
reach it through gossip). `teachbot sim` in one terminal and `teachbot run` in another therefore
find each other with no configuration.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import socket
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from api.errors import RobotError
from api.security import Role, SecureSession, SecureSetup

if TYPE_CHECKING:  # zenoh is imported lazily so `teachbot --help` stays fast
    import zenoh

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 7450
DEFAULT_ENDPOINT = f"tcp/{DEFAULT_HOST}:{DEFAULT_PORT}"
ANY_PORT_ENDPOINT = f"tcp/{DEFAULT_HOST}:0"
CLIENT = "client"  # the zenoh mode of a process that joins a fleet through a router
LOG = logging.getLogger("teachbot.session")


def endpoint_free(endpoint: str) -> bool:
    """True when a `tcp/HOST:PORT` (or `tls/`) endpoint can be bound now (nobody listens
    there)."""
    host, port = parse_tcp_endpoint(endpoint)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError:
            return False
    return True


def parse_tcp_endpoint(endpoint: str) -> tuple[str, int]:
    """`tcp/127.0.0.1:7450` -> ("127.0.0.1", 7450); `tls/` endpoints likewise."""
    try:
        proto, address = endpoint.split("/", 1)
        host, port = address.rsplit(":", 1)
        if proto not in ("tcp", "tls"):
            raise ValueError
        return host.strip("[]"), int(port)
    except ValueError:
        raise RobotError(f"zenoh endpoint {endpoint!r} is not of the form tcp/HOST:PORT") from None


def free_endpoint(host: str = DEFAULT_HOST) -> str:
    """A `tcp/host:port` endpoint on a port that is free now (for tests and second robots)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((host, 0))
        return f"tcp/{host}:{probe.getsockname()[1]}"


def user_settings(config_file: str | Path) -> dict[str, Any]:
    """What a zenoh config file really sets: its leaves that differ from zenoh's own defaults,
    as {"a/b/c": value}. zenoh reads (and validates) the file; a leaf the file sets to zenoh's
    default value is not told apart from one it leaves out."""
    import zenoh

    try:
        given = json.loads(str(zenoh.Config.from_file(str(config_file))))
    except zenoh.ZError as error:
        text = str(error).split(" at /", 1)[0]
        if text.startswith("Invalid configuration: {"):  # zenoh prints the whole config
            text = ("zenoh finds it invalid on its own (each file must be a valid zenoh "
                    "config by itself: e.g. a password needs its user)")
        raise RobotError(f"zenoh config {config_file}: {text}") from None
    return dict(_differences(given, json.loads(str(zenoh.Config())), ""))


def _differences(given: Any, default: Any, path: str):
    if isinstance(given, dict) and isinstance(default, dict) and given.keys() == default.keys():
        for key in given:
            yield from _differences(given[key], default[key], f"{path}/{key}".lstrip("/"))
    elif given != default:
        yield path, given


def _insert(config: "zenoh.Config", path: str, value: Any) -> None:
    config.insert_json5(path, json.dumps(value))


def _endpoints(value: Any, mode: str) -> list[str]:
    """An endpoint list of a config (a list, or one list per mode)."""
    if isinstance(value, dict):
        value = value.get(mode) or []
    return list(value or [])


def build_config(connect: list[str] | None = None, listen: list[str] | None = None,
                 config_file: str | None = None, secure: SecureSetup | None = None,
                 fail_fast: bool = False, mode: str | None = None) -> "zenoh.Config":
    """The zenoh Config: the project defaults, then the secure set-up's role file, then the
    user's config file, then the explicit endpoints (each over the one before).

    The project defaults are peer mode, no multicast scouting, a loopback listener; a file
    changes only what it really sets (`user_settings`), so a file that holds only an auth
    section keeps them all. A non-loopback listener or multicast scouting comes only from a
    file or a flag, and is logged as a warning. When nothing sets an endpoint (the default
    topology): listen on DEFAULT_ENDPOINT when it is free, else connect to it and listen on a
    free loopback port (tls/ instead of tcp/ with a secure set-up); a robot of a secure set-up
    whose role file's loopback port is taken (another robot of the set-up runs on this host)
    connects there instead, and listens nowhere. With a secure set-up every
    endpoint is a tls/ one; a tcp/ endpoint is refused. `fail_fast` (for clients; the operator
    and viewer role files set it too): opening fails at once when a connect endpoint cannot be
    reached or refuses us (zenoh's connect `exit_on_failure`, no retry), instead of retrying in
    the background while every query goes unanswered. `mode` "client" (a process that joins a
    fleet through `teachbot router`): a zenoh client, which listens nowhere and reaches every
    other process through its --connect endpoints (a router forwards for its clients; it does
    not forward between peers, which expect to link to each other directly).
    """
    import zenoh

    config = zenoh.Config()
    _insert(config, "mode", "peer")
    _insert(config, "scouting/multicast/enabled", False)
    settings: dict[str, Any] = {}
    for path in ([secure.config] if secure else []) + ([config_file] if config_file else []):
        for key, value in user_settings(path).items():
            settings[key] = value
            _insert(config, key, value)
    scheme = "tls" if secure else "tcp"
    if getattr(secure, "role", None) is Role.ROBOT and listen is None and connect is None \
            and config_file is None:
        # A second robot of the set-up on this host finds the robots' port taken by the first:
        # it connects there, and listens nowhere. Its peers all listen (the role files' free
        # port), so it opens each link itself: two peers that both listen may open a link to
        # each other at the same moment through gossip, and zenoh can then drop both.
        ports = _endpoints(settings.get("listen/endpoints"), "peer")
        if len(ports) == 1 and is_loopback(ports[0]) and not endpoint_free(ports[0]):
            listen, connect = [], ports
    if listen is None and connect is None and not any(
            key.startswith(("listen/endpoints", "connect/endpoints")) for key in settings):
        default = f"{scheme}/{DEFAULT_HOST}:{DEFAULT_PORT}"
        if endpoint_free(default):
            listen, connect = [default], []
        else:
            listen, connect = [f"{scheme}/{DEFAULT_HOST}:0"], [default]
    elif listen is None and not any(key.startswith("listen/endpoints") for key in settings):
        listen = [f"{scheme}/{DEFAULT_HOST}:0"]
    if mode == CLIENT:
        if not (connect or _endpoints(settings.get("connect/endpoints"), CLIENT)):
            raise RobotError("a client (--mode client) needs --connect ENDPOINT: the router "
                             "(or peer) it reaches everything through")
        _insert(config, "mode", CLIENT)
        listen = []
    elif mode not in (None, "peer"):
        raise RobotError(f"zenoh mode {mode!r}: peer (the default) or client")
    if listen is not None:
        _insert(config, "listen/endpoints", list(listen))
    if connect is not None:
        _insert(config, "connect/endpoints", list(connect))
    if fail_fast:
        for key, fast in (("connect/exit_on_failure", True), ("connect/timeout_ms", 0)):
            if key not in settings:
                _insert(config, key, fast)
    mode = json.loads(config.get_json("mode")) or "peer"
    listening = _endpoints(json.loads(config.get_json("listen/endpoints")), mode)
    connecting = _endpoints(json.loads(config.get_json("connect/endpoints")), mode)
    check_exposure(config, listening, connecting, bool(secure))
    return config


def check_exposure(config: "zenoh.Config", listening: list[str], connecting: list[str],
                   secure: bool, log: logging.Logger = LOG, who: str = "this process") -> None:
    """Refuse a plain endpoint in a secure set-up; log a listener other hosts can reach and
    multicast scouting (the safe defaults are loopback only, no multicast)."""
    if secure:
        plain = [e for e in listening + connecting if not e.startswith("tls/")]
        if plain:
            raise RobotError(f"--secure speaks TLS only: use tls/HOST:PORT, not "
                             f"{', '.join(plain)} (e.g. {plain[0].replace('tcp/', 'tls/', 1)})")
    for endpoint in listening:
        if not is_loopback(endpoint):
            log.warning("listening on %s, which is not a loopback address: other hosts can "
                        "reach %s", endpoint, who)
    if json.loads(config.get_json("scouting/multicast/enabled")) is not False:
        log.warning("multicast scouting is on: %s announces itself to the network and joins "
                    "any zenoh peer that answers", who)


def is_loopback(endpoint: str) -> bool:
    """True for an endpoint on a loopback address (`tcp/127.0.0.1:7450`, `tls/[::1]:0`,
    `tls/localhost:7450`), and for local sockets that are not IP at all."""
    proto, _, address = endpoint.partition("/")
    if proto not in ("tcp", "tls", "udp", "quic", "ws"):
        return proto.startswith("unix")
    host = address.split("#", 1)[0].rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def open_session(connect: list[str] | None = None, listen: list[str] | None = None,
                 config_file: str | None = None, secure: str | Path | None = None,
                 role: Role | str = Role.OPERATOR, fail_fast: bool = False,
                 robot: str | None = None, mode: str | None = None):
    """Open a zenoh session with the project defaults (see the module docstring).

    `connect` / `listen` are zenoh endpoints such as `tcp/127.0.0.1:7450`; `config_file` is a
    zenoh JSON5 config whose settings the explicit endpoints then override. `secure` is a
    directory made by `teachbot secure init`: the session then authenticates as `role` (for
    the robot role, as the robot named `robot`, DEFAULT_ROBOT by default: its own identity),
    and is a SecureSession that refuses at once what that identity may not do. `mode`
    "client" joins a router (see `build_config`). A secure
    session (or one opened with `fail_fast`) whose peer refuses its credentials fails here, at
    once, saying why; one whose peer is not listening yet tries again for CONNECT_WAIT_S, then
    fails.
    """
    import zenoh

    setup = SecureSetup.open(secure, role, robot) if secure is not None else None
    deadline = time.monotonic() + CONNECT_WAIT_S
    while True:
        try:
            session = zenoh.open(build_config(connect, listen, config_file, setup, fail_fast,
                                              mode))
            break
        except zenoh.ZError as error:
            why = refusal(str(error))
            # a peer that is still starting is waited for; a refusal of our credentials is final
            if why.startswith(NOTHING_LISTENS) and time.monotonic() < deadline:
                time.sleep(CONNECT_RETRY_S)
                continue
            where = f"connect={connect}, listen={listen}, config={config_file}"
            if setup is not None:
                where += f", secure={secure} as {setup.identity}"
            raise RobotError(f"cannot open the zenoh session ({where}): {why}") from None
    if setup is None:
        return session
    return SecureSession(session, setup.role, setup.policy, setup.robot)


def refusal(error: str) -> str:
    """zenoh's error on opening a session, with what it means first."""
    text = error.split(" at /", 1)[0].split(" on: ", 1)[0]
    for marker, meaning in REFUSALS:
        if marker in text:
            return f"{meaning} ({text})"
    return text


NOTHING_LISTENS = "nothing listens there"
CONNECT_WAIT_S = 10.0  # how long a fail-fast session waits for a peer that is not listening yet
CONNECT_RETRY_S = 0.2

REFUSALS = (
    ("Connection refused", NOTHING_LISTENS),
    ("CertificateRequired", "authentication was refused: the peer wants a client certificate"),
    ("UnknownIssuer", "authentication was refused: the peer's certificate is not from this "
                      "session's CA (no --secure, or another set-up's files)"),
    ("BadSignature", "authentication was refused: the peer's certificate is not from this "
                     "session's CA (no --secure, or another set-up's files)"),
    ("certificate", "authentication was refused: TLS certificate check failed"),
    ("in response to an OpenSyn", "authentication was refused: wrong user name or password"),
    ("in response to an InitSyn", "authentication was refused: no user/password, or the "
                                  "peer does not accept this link"),
    ("early eof", "the peer closed the link at once: it may want tls/ and certificates"),
    ("Timeout", "nothing answered in time, or authentication was refused"),
)


def declare_safety_publisher(session: "zenoh.Session", key: str):
    """A publisher for the messages that make a robot stop (e-stop, brake): zenoh's highest
    priority, sent at once (express), and never dropped when the link is busy. Zenoh's default
    drops a put whose queue is full, so a stop sent while a camera stream or a flood fills the
    link could be lost; this one waits for room instead, on a queue of its own priority."""
    import zenoh

    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                     priority=zenoh.Priority.REAL_TIME, express=True)
