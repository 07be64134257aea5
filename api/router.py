"""The zenoh router of a fleet: the one process every robot, assistant and client connects to.

Without a router, teachbot's processes are zenoh peers that find each other on one host's
loopback (`api.session`). A fleet spread over hosts needs a meeting point: `teachbot router`
opens a zenoh session in router mode (zenoh-python's own router, the same routing code as the
`zenohd` binary), listening where it is told, and every other process connects to it with
`--connect tcp/ROUTER:PORT`. The router forwards puts, queries, replies and liveliness tokens
between them; a process whose link to it breaks loses its tokens there when zenoh's transport
lease runs out, so a robot that cannot reach the router sees its commanders go (`sim.lease`)
and brakes.

The router keeps the safe defaults of `api.session`: no multicast scouting, no gossip that
would make it connect out to the peers' own listeners, and a non-loopback listener logged. Its
storage, admin space and REST plugins are zenoh's defaults (none loaded). With `--secure DIR`
it shows the `router` identity's certificate, checks every peer's certificate and password,
and enforces the set-up's ACL on what each peer sends (`api.security`).
"""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path
from typing import TYPE_CHECKING, Any

from api.errors import RobotError
from api.security import Role, SecureSetup
from api.session import check_exposure, refusal, user_settings

if TYPE_CHECKING:  # zenoh is imported lazily, as in api.session
    import zenoh

DEFAULT_ROUTER_PORT = 7447  # zenoh's own default router port
ZENOHD = "zenohd"
# A router answers a query it forwards with a Timeout error once this passes (zenoh's default
# is 10 s), but a robot answers `move` when the motion ends: as long as the longest move a
# client waits for (executor.robot.MAX_MOVE_TIMEOUT_S). Each querier still sets its own.
QUERY_TIMEOUT_MS = 3_600_000
LOG = logging.getLogger("teachbot.router")


def default_listen(secure: bool = False) -> list[str]:
    """Where a router listens when no endpoint is given: loopback, zenoh's router port."""
    return [f"{'tls' if secure else 'tcp'}/127.0.0.1:{DEFAULT_ROUTER_PORT}"]


def router_config(listen: list[str] | None = None, config_file: str | Path | None = None,
                  secure: SecureSetup | None = None) -> "zenoh.Config":
    """The router's zenoh Config: router mode, no multicast scouting, no gossip
    auto-connection, queries forwarded for as long as a move lasts, then the secure set-up's router file, then the user's file, then `listen`
    (each over the one before). With a secure set-up every endpoint must be tls/."""
    import zenoh

    config = zenoh.Config()
    for key, value in (("mode", "router"), ("scouting/multicast/enabled", False),
                       ("scouting/gossip/autoconnect", {"router": [], "peer": []}),
                       ("connect/endpoints", []),
                       ("queries_default_timeout", QUERY_TIMEOUT_MS)):
        config.insert_json5(key, json.dumps(value))
    settings: dict[str, Any] = {}
    for path in ([secure.config] if secure else []) + ([config_file] if config_file else []):
        for key, value in user_settings(path).items():
            settings[key] = value
            config.insert_json5(key, json.dumps(value))
    if listen is not None:
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    elif not any(key.startswith("listen/endpoints") for key in settings):
        config.insert_json5("listen/endpoints", json.dumps(default_listen(secure is not None)))
    config.insert_json5("mode", json.dumps("router"))  # a file cannot make it something else
    endpoints = listening(config)
    if not endpoints:
        raise RobotError("a router must listen somewhere: give --listen tcp/HOST:PORT")
    check_exposure(config, endpoints, [], secure is not None, LOG, "this router")
    return config


def listening(config: "zenoh.Config") -> list[str]:
    """The router's listen endpoints in `config` (a list, or one list per mode)."""
    value = json.loads(config.get_json("listen/endpoints"))
    if isinstance(value, dict):
        value = value.get("router") or []
    return list(value or [])


def open_router(listen: list[str] | None = None, config_file: str | Path | None = None,
                secure: str | Path | None = None):
    """Open the router session (zenoh-python's router mode); close it to stop routing."""
    import zenoh

    setup = SecureSetup.open(secure, Role.ROUTER) if secure is not None else None
    config = router_config(listen, config_file, setup)
    try:
        router = zenoh.open(config)
    except zenoh.ZError as error:
        raise RobotError(f"cannot start the router (listen={listening(config)}): "
                         f"{refusal(str(error))}") from None
    LOG.info("router %s listening on %s%s", router.info.zid(), ", ".join(listening(config)),
             f" as {setup.identity} of {setup.root}" if setup else "")
    return router


def zenohd_command(config_path: str | Path) -> list[str] | None:
    """The `zenohd` command line that runs a router with the config file at `config_path`
    (`config_json` written out), or None when zenohd is not on PATH."""
    binary = shutil.which(ZENOHD)
    return None if binary is None else [binary, "--config", str(config_path)]


def config_json(listen: list[str] | None = None, config_file: str | Path | None = None,
                secure: str | Path | None = None) -> str:
    """The router's whole config as JSON text (for `zenohd --config FILE`)."""
    setup = SecureSetup.open(secure, Role.ROUTER) if secure is not None else None
    return str(router_config(listen, config_file, setup))
