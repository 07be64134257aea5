"""Who may do what on the wire: the roles, their policy, and the secure session that knows it.

Security is opt-in (`teachbot secure init DIR`, then `--secure DIR` on every process). A secure
set-up uses zenoh's own mechanisms only: mutual TLS (`tls/` links, one certificate per role, a
small CA of the set-up), user/password authentication (`transport/auth/usrpwd`) and zenoh's
access control (`access_control`). This module holds what they share:

- `Role` and `grants`: what each role may originate, as zenoh ACL messages on key expressions.
  The same table is written out as the ACL every process enforces on its ingress
  (`acl_config`), and checked locally by `SecureSession` before a message leaves.
- identities: every process shows a certificate whose common name is its identity. For the
  assistant, operator, viewer and router the identity is the role; each robot has its own,
  `robot.<name>` (`robot_identity`), whose grants name its own keys only
  (`teachbot/robot/<name>/state`, ...), so one robot of a fleet cannot publish as another.
- `SecureSetup`: the files `teachbot secure init` writes, and where an identity's config lives.
- `SecureSession`: a thin proxy over a zenoh session. zenoh answers a query its peers' ACL
  denies with silence (no reply at all) and drops a denied put without a word, so a denied
  action would look like an absent robot or daemon. The proxy refuses it at once instead, with
  `AccessDenied` naming the role, the action, the key and the policy file.
- `identity_of`: the authenticated name (the certificate's common name) of a query's or
  sample's sender, for servers that label what they receive.

Subjects are matched by the TLS certificate's common name, which zenoh 1.10 knows on both ends
of a link. The user name of `usrpwd` is known only on the accepting end (the side that opens a
link presents its password; the other does not), so an ACL subject that required it would deny
every message from a peer this process connected to. The password is still checked by zenoh at
every listener: a peer with a valid certificate but no valid user/password pair is refused at
the handshake.
"""

from __future__ import annotations

import itertools
import json
import re
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable

from api.errors import RobotError
from api.robot import DEFAULT_ROBOT, robot_key

if TYPE_CHECKING:  # zenoh is imported lazily, as in api.session
    import zenoh

ROBOT = "teachbot/robot/*"
ASSISTANT = "teachbot/assistant/*"
EVERYTHING = "teachbot/**"


class Role(StrEnum):
    """A process's role. For the assistant, operator and viewer it is also the identity (the
    certificate's common name, the user name, the ACL subject); a robot's is `robot.<name>`."""

    ROBOT = "robot"  # the sim (or a real robot): one identity per robot, `robot.<name>`
    ASSISTANT = "assistant"  # the daemon: runs tasks on the robot, serves its own keys
    OPERATOR = "operator"  # remote, run and the other clients that drive and teach
    VIEWER = "viewer"  # a client that only watches, and may latch the e-stop
    ROUTER = "router"  # `teachbot router`: forwards what the others send, originates nothing


class Action(StrEnum):
    """zenoh 1.10's ACL message kinds (`access_control` rules' `messages`)."""

    PUT = "put"
    DELETE = "delete"
    DECLARE_SUBSCRIBER = "declare_subscriber"
    QUERY = "query"
    DECLARE_QUERYABLE = "declare_queryable"
    REPLY = "reply"
    LIVELINESS_TOKEN = "liveliness_token"
    DECLARE_LIVELINESS_SUBSCRIBER = "declare_liveliness_subscriber"
    LIVELINESS_QUERY = "liveliness_query"


# How AccessDenied names an action.
VERBS = {Action.PUT: "publish on", Action.DELETE: "delete", Action.QUERY: "query",
         Action.DECLARE_SUBSCRIBER: "subscribe to", Action.DECLARE_QUERYABLE: "serve",
         Action.REPLY: "reply on", Action.LIVELINESS_TOKEN: "declare the liveliness token",
         Action.DECLARE_LIVELINESS_SUBSCRIBER: "watch the liveliness of",
         Action.LIVELINESS_QUERY: "query the liveliness of"}


@dataclass(frozen=True)
class Grant:
    """Permission to originate these messages on these key expressions."""

    actions: tuple[Action, ...]
    keys: tuple[str, ...]


def _grant(actions: Iterable[Action], *keys: str) -> Grant:
    return Grant(tuple(actions), keys)


SERVE = (Action.DECLARE_QUERYABLE, Action.REPLY)
ROBOT_CONTROL = (
    _grant([Action.PUT], f"{ROBOT}/cmd_vel", f"{ROBOT}/brake", f"{ROBOT}/release"),
    _grant([Action.QUERY], f"{ROBOT}/move", f"{ROBOT}/reset", f"{ROBOT}/camera"),
    _grant([Action.LIVELINESS_TOKEN], f"{ROBOT}/commander/*"),
)
# Every authenticated role watches everything, and may latch the e-stop (never release it).
EVERY_ROLE = (
    _grant([Action.DECLARE_SUBSCRIBER, Action.DECLARE_LIVELINESS_SUBSCRIBER,
            Action.LIVELINESS_QUERY], EVERYTHING),
    _grant([Action.PUT], f"{ROBOT}/stop"),
    _grant([Action.QUERY], f"{ASSISTANT}/stop"),
)
READ_TASKS = (f"{ASSISTANT}/graph", f"{ASSISTANT}/tasks", f"{ASSISTANT}/tasks/**")
EDIT_TASKS = (f"{ASSISTANT}/rename", f"{ASSISTANT}/delete")  # renaming and deleting saved tasks
# What each role may do whatever its name. A robot may do more on its own keys (`grants`).
GRANTS: dict[Role, tuple[Grant, ...]] = {
    Role.ROBOT: EVERY_ROLE,
    Role.ASSISTANT: EVERY_ROLE + ROBOT_CONTROL + (
        _grant(SERVE, f"{ASSISTANT}/instruct", f"{ASSISTANT}/audio", f"{ASSISTANT}/stop",
               f"{ASSISTANT}/release", *READ_TASKS, *EDIT_TASKS),
        _grant([Action.PUT], f"{ASSISTANT}/events"),
        _grant([Action.LIVELINESS_TOKEN], f"{ASSISTANT}/alive"),
    ),
    Role.OPERATOR: EVERY_ROLE + ROBOT_CONTROL + (
        _grant([Action.QUERY], f"{ASSISTANT}/instruct", f"{ASSISTANT}/audio",
               f"{ASSISTANT}/release", *READ_TASKS, *EDIT_TASKS),
    ),
    Role.VIEWER: EVERY_ROLE + (
        _grant([Action.QUERY], *READ_TASKS),
    ),
    # A router's links carry every peer's messages, so what arrives from it may be anything
    # some role may send: the router's own ACL has checked each one against its sender's
    # certificate on the sender's link (ingress), before forwarding it.
    Role.ROUTER: (_grant(tuple(Action), EVERYTHING),),
}


def own_robot_grants(robot: str) -> tuple[Grant, ...]:
    """What only the robot named `robot` may do: publish what it perceives, serve its queries
    and hold its `alive` token, all under `teachbot/robot/<robot>/`."""
    own = robot_key(robot, "alive").rsplit("/", 1)[0]
    return (
        _grant([Action.PUT], f"{own}/state", f"{own}/landmarks", f"{own}/truth"),
        _grant(SERVE, f"{own}/move", f"{own}/reset", f"{own}/camera"),
        _grant([Action.LIVELINESS_TOKEN], f"{own}/alive"),
    )


def grants(role: Role, robot: str | None = None) -> tuple[Grant, ...]:
    """The grants of `role`; for the robot role, of the robot named `robot` (with no name, only
    what every robot may: a robot's own keys need its name)."""
    role = Role(role)
    if role is Role.ROBOT and robot is not None:
        return GRANTS[role] + own_robot_grants(robot)
    return GRANTS[role]


ROBOT_NAME = re.compile(r"[0-9A-Za-z][0-9A-Za-z_.-]{0,63}")


def robot_identity(robot: str) -> str:
    """The identity of the robot named `robot`: its certificate's common name, its user name,
    its ACL subject and the stem of its files (`robot.cobot`, `robot.cobot.pem`, ...)."""
    if not ROBOT_NAME.fullmatch(robot) or robot.endswith("-key"):
        raise RobotError(f"robot name {robot!r} cannot have an identity in a secure set-up: "
                         "use letters, digits, _ . - (at most 64, starting with a letter or "
                         "digit, not ending in -key)")
    return f"{Role.ROBOT}.{robot}"


def identity_of_role(role: Role | str, robot: str | None = None) -> str:
    """The identity of a process of `role`: the role itself, or a robot's own (`robot.<name>`,
    DEFAULT_ROBOT when no name is given)."""
    role = Role(role)
    return robot_identity(robot or DEFAULT_ROBOT) if role is Role.ROBOT else role.value


def parse_identity(identity: str) -> tuple[Role, str | None]:
    """`robot.cobot` -> (Role.ROBOT, "cobot"); `operator` -> (Role.OPERATOR, None)."""
    role, dot, robot = identity.partition(".")
    try:
        role = Role(role)
    except ValueError:
        raise RobotError(f"unknown identity {identity!r}: assistant, operator, viewer, "
                         "router or robot.NAME") from None
    if (role is Role.ROBOT) != bool(dot) or (dot and not robot):
        raise RobotError(f"unknown identity {identity!r}: assistant, operator, viewer, "
                         "router or robot.NAME")
    if robot:
        robot_identity(robot)  # validates the name
    return role, robot or None


# The files of a set-up (`teachbot secure init DIR`), relative to DIR.
CA_CERT = "ca.pem"
CA_KEY = "ca-key.pem"
CREDENTIALS = "credentials.txt"  # zenoh's usrpwd dictionary: one `user:password` a line
ACL_FILE = "acl.json5"


def cert_file(identity: str) -> str:
    """An identity's certificate (`operator.pem`, `robot.cobot.pem`)."""
    return f"{identity}.pem"


def key_file(identity: str) -> str:
    return f"{identity}-key.pem"


def config_file(identity: str) -> str:
    return f"{identity}.json5"


def role_config_file(root: str | Path, role: Role | str, robot: str | None = None) -> Path:
    """The zenoh config file of `role` (of the robot `robot`, DEFAULT_ROBOT by default) in the
    set-up at `root` (JSON, so JSON5 too)."""
    return Path(root) / config_file(identity_of_role(role, robot))


def robots_of(root: str | Path) -> list[str]:
    """The names of the robots that have an identity in the set-up at `root`, sorted."""
    prefix, names = f"{Role.ROBOT}.", []
    for path in Path(root).glob(f"{prefix}*.pem"):
        stem = path.name[len(prefix):-len(".pem")]
        if not stem.endswith("-key") and ROBOT_NAME.fullmatch(stem):
            names.append(stem)
    return sorted(names)


def identities(robots: Iterable[str]) -> list[str]:
    """Every identity of a set-up with these robots: the robots', then the other roles'."""
    return [robot_identity(r) for r in robots] + [r.value for r in Role if r is not Role.ROBOT]


class AccessDenied(RobotError):
    """An action the session's role may not do: refused locally, before it reaches the wire."""

    def __init__(self, role: Role, action: Action, key: str, policy: str,
                 robot: str | None = None) -> None:
        who = f"the robot {robot}" if robot else f"the {role} role"
        super().__init__(f"{who} may not {VERBS[action]} {key} (policy: {policy})")
        self.role, self.action, self.key, self.policy = role, action, key, policy
        self.robot = robot


def allows(role: Role, action: Action, key: str, robot: str | None = None) -> bool:
    """True when the grants of `role` (of the robot `robot`, for the robot role) include `key`
    (a key expression, wildcards allowed) for `action`: every key it matches is granted, as
    zenoh's ACL decides for a declaration. Always False for the router: its grants say what its
    links may carry (`acl_config`), and it originates nothing of its own."""
    import zenoh

    if Role(role) is Role.ROUTER:
        return False

    wanted = zenoh.KeyExpr(key)
    return any(action in grant.actions and zenoh.KeyExpr(allowed).includes(wanted)
               for grant in grants(role, robot) for allowed in grant.keys)


def acl_config(robots: Iterable[str] = (DEFAULT_ROBOT,)) -> dict[str, Any]:
    """The zenoh `access_control` section of every config of a set-up with these robots:
    default deny; on ingress, a peer may originate what its identity's grants allow; on egress,
    everything goes to an authenticated peer (what this process sends is its own business,
    checked by SecureSession). Subjects are TLS links whose certificate's common name is the
    identity: the role, or `robot.<name>` for each robot."""
    rules, policies, subjects = [], [], []
    for identity in identities(robots):
        role, robot = parse_identity(identity)
        ids = []
        for number, grant in enumerate(grants(role, robot), 1):
            ids.append(f"{identity}-{number}")
            rules.append({"id": ids[-1], "permission": "allow", "flows": ["ingress"],
                          "messages": [str(a) for a in grant.actions],
                          "key_exprs": list(grant.keys)})
        policies.append({"id": f"{identity}-sends", "rules": ids, "subjects": [identity]})
        subjects.append({"id": identity, "cert_common_names": [identity],
                         "link_protocols": ["tls"]})
    rules.append({"id": "egress", "permission": "allow", "flows": ["egress"],
                  "messages": [str(a) for a in Action], "key_exprs": ["**"]})
    policies.append({"id": "to-peers", "rules": ["egress"],
                     "subjects": [s["id"] for s in subjects]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


@dataclass(frozen=True)
class SecureSetup:
    """A directory written by `teachbot secure init`, seen by one identity: a role, and for
    the robot role the robot's name."""

    root: Path
    role: Role
    robot: str | None = None

    @classmethod
    def open(cls, root: str | Path, role: Role | str, robot: str | None = None) -> "SecureSetup":
        """The set-up at `root` for `role` (the robot `robot`, DEFAULT_ROBOT by default, for the
        robot role); refuses a directory that lacks the identity's files."""
        try:
            role = Role(role)
        except ValueError:
            raise RobotError(f"unknown role {role!r}: one of "
                             f"{', '.join(r.value for r in Role)}") from None
        if role is Role.ROBOT:
            robot = robot or DEFAULT_ROBOT
        setup = cls(Path(root), role, robot if role is Role.ROBOT else None)
        identity = setup.identity
        shared = [name for name in (CA_CERT, CREDENTIALS, ACL_FILE)
                  if not (setup.root / name).is_file()]
        own = [name for name in (cert_file(identity), key_file(identity), config_file(identity))
               if not (setup.root / name).is_file()]
        if shared or (own and role is not Role.ROBOT):
            raise RobotError(f"{root} is not a complete secure set-up for the {role} role: "
                             f"missing {', '.join(shared + own)} (make one with `teachbot "
                             f"secure init {root}`)")
        if own:
            known = ", ".join(robots_of(root)) or "none"
            raise RobotError(f"{root} has no identity for the robot {robot} (missing "
                             f"{', '.join(own)}; robots there: {known}): add one with "
                             f"`teachbot secure add-robot {root} {robot}`, then copy the "
                             f"set-up's new configs and {CREDENTIALS} to its hosts")
        return setup

    @property
    def identity(self) -> str:
        """The common name of the certificate this process shows (`operator`, `robot.cobot`)."""
        return identity_of_role(self.role, self.robot)

    @property
    def config(self) -> Path:
        """The identity's zenoh config file."""
        return self.root / config_file(self.identity)

    @property
    def policy(self) -> Path:
        return self.root / ACL_FILE


class SecureSession:
    """A zenoh session that refuses, at once, what its role may not do (see the module
    docstring); everything else passes through to the zenoh session. Its puts and queries
    carry the session's source info, so a server can name the sender (`identity_of`)."""

    def __init__(self, session: "zenoh.Session", role: Role, policy: str | Path,
                 robot: str | None = None) -> None:
        self._session = session
        self.role = Role(role)
        self.robot = robot if self.role is Role.ROBOT else None
        self.policy = str(policy)
        self._sn = itertools.count(1)

    def check(self, action: Action, key) -> None:
        """Raise AccessDenied unless the role (the robot, for a robot) may do `action` on
        `key`."""
        if not allows(self.role, action, str(key), self.robot):
            raise AccessDenied(self.role, action, str(key), self.policy, self.robot)

    def source_info(self):
        import zenoh

        return zenoh.SourceInfo(self._session.id, next(self._sn))

    def put(self, key_expr, payload, **options):
        self.check(Action.PUT, key_expr)
        options.setdefault("source_info", self.source_info())
        return self._session.put(key_expr, payload, **options)

    def delete(self, key_expr, **options):
        self.check(Action.DELETE, key_expr)
        return self._session.delete(key_expr, **options)

    def get(self, selector, *args, **options):
        self.check(Action.QUERY, str(selector).split("?", 1)[0])
        options.setdefault("source_info", self.source_info())
        return self._session.get(selector, *args, **options)

    def declare_publisher(self, key_expr, **options):
        self.check(Action.PUT, key_expr)
        return _Stamped(self._session.declare_publisher(key_expr, **options), self)

    def declare_querier(self, key_expr, **options):
        self.check(Action.QUERY, key_expr)
        return _Stamped(self._session.declare_querier(key_expr, **options), self)

    def declare_subscriber(self, key_expr, *args, **options):
        self.check(Action.DECLARE_SUBSCRIBER, key_expr)
        return self._session.declare_subscriber(key_expr, *args, **options)

    def declare_queryable(self, key_expr, *args, **options):
        self.check(Action.DECLARE_QUERYABLE, key_expr)
        return self._session.declare_queryable(key_expr, *args, **options)

    def liveliness(self) -> "_Liveliness":
        return _Liveliness(self._session.liveliness(), self)

    def __getattr__(self, name: str):
        return getattr(self._session, name)

    def __enter__(self) -> "SecureSession":
        self._session.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self._session.__exit__(*exc)


class _Stamped:
    """A publisher or querier whose puts and gets carry the session's source info."""

    def __init__(self, inner, session: SecureSession) -> None:
        self._inner, self._session = inner, session

    def put(self, payload, **options):
        options.setdefault("source_info", self._session.source_info())
        return self._inner.put(payload, **options)

    def get(self, *args, **options):
        options.setdefault("source_info", self._session.source_info())
        return self._inner.get(*args, **options)

    def __getattr__(self, name: str):
        return getattr(self._inner, name)

    def __enter__(self):
        self._inner.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self._inner.__exit__(*exc)


class _Liveliness:
    def __init__(self, inner, session: SecureSession) -> None:
        self._inner, self._session = inner, session

    def declare_token(self, key_expr):
        self._session.check(Action.LIVELINESS_TOKEN, key_expr)
        return self._inner.declare_token(key_expr)

    def declare_subscriber(self, key_expr, *args, **options):
        self._session.check(Action.DECLARE_LIVELINESS_SUBSCRIBER, key_expr)
        return self._inner.declare_subscriber(key_expr, *args, **options)

    def get(self, key_expr, *args, **options):
        self._session.check(Action.LIVELINESS_QUERY, key_expr)
        return self._inner.get(key_expr, *args, **options)


def identity_of(session, message) -> str | None:
    """The authenticated name of whoever sent `message` (a zenoh Query or Sample) to
    `session`: the common name of the certificate on the link to the sender, else None.

    zenoh 1.10 sets no source info by default, on a put or a get: a plain session's messages
    arrive with `source_info` None, and their sender cannot be found (None). A SecureSession
    stamps its puts and queries with its own id; the id's zid is looked up among this session's
    links (`session.info.links()`, `Link.zid`), and the link's `auth_identifier` is the
    peer's certificate common name (with mutual TLS; the usrpwd user name only on a link with
    no certificate). A sender names its own zid, so the name is the one of an authenticated
    peer of this session; which of them sent the message rests on the sender's word, while the
    ACL has already checked that the real sender's role may send it.
    """
    source = getattr(message, "source_info", None)
    if source is None:
        return None
    zid = str(source.source_id.zid)
    for link in session.info.links():
        if str(link.zid) == zid and link.auth_identifier:
            return link.auth_identifier
    return None


def policy_summary(role: Role, robot: str | None = None) -> list[str]:
    """One line per grant of `role` (of the robot `robot`): "query: teachbot/assistant/*/graph,
    ..." (secure check)."""
    return [f"{', '.join(a.value for a in grant.actions)}: {', '.join(grant.keys)}"
            for grant in grants(role, robot)]


def dumps(data: Any) -> str:
    """JSON text for a config file (JSON is valid JSON5)."""
    return json.dumps(data, indent=2) + "\n"
