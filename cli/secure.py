"""`teachbot secure init | add-robot | rotate | check`: make a secure set-up, add a robot to
it, renew its keys or passwords, and say what a set-up exposes.

`init DIR` writes a small CA, one certificate and key per identity (common name = the
identity: `assistant`, `operator`, `viewer`, `router`, and `robot.<name>` for each robot), a zenoh usrpwd
dictionary with a random password per identity, the ACL (`api.security.acl_config`) and one
zenoh config file per identity that uses all of them, with the safe defaults (peer mode, no
multicast scouting, loopback endpoints). `add-robot` adds a robot's identity from the same CA
and writes the ACL that names it into every config; the other keys stay. The keys come from
the `cryptography` package (ECDSA P-256, SHA-256 signatures); every file is private to its
owner.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
from pathlib import Path

from api.errors import RobotError
from api.robot import DEFAULT_ROBOT
from api.security import (ACL_FILE, CA_CERT, CA_KEY, CREDENTIALS, Role, acl_config, cert_file,
                          config_file, dumps, identities, key_file, parse_identity,
                          policy_summary, robot_identity, robots_of)
from api.router import DEFAULT_ROUTER_PORT as ROUTER_PORT
from api.session import DEFAULT_HOST, DEFAULT_PORT, parse_tcp_endpoint

CA_DAYS = 3650
CERT_DAYS = 365
ROLE_HOSTS = ("127.0.0.1", "localhost")  # every certificate's names, before --host

DESCRIPTION = """\
Authentication and access control for teachbot's zenoh traffic, with zenoh's own mechanisms:
mutual TLS (a CA of the set-up, a certificate per role, and one per robot), user/password, and
an ACL by role (robot, assistant, operator, viewer). `secure init DIR` makes the set-up; every
process then takes `--secure DIR` (sim as the robot of its --name, daemon as the assistant, the
others as the operator or `--role viewer`). Each robot may publish and serve under its own name
only; `secure add-robot DIR NAME` adds one. `secure check` says what a set-up exposes. See
docs/security.md.
"""

EPILOG = """\
examples:
  teachbot secure init ~/.config/teachbot/secure
  teachbot sim --secure ~/.config/teachbot/secure &
  teachbot daemon --secure ~/.config/teachbot/secure &
  teachbot remote --secure ~/.config/teachbot/secure "forward 1 meter"
  teachbot secure check --secure ~/.config/teachbot/secure
  teachbot secure init ./lab --host 192.168.1.20    # certificates valid for that address too
  teachbot secure init ./fleet --robot cobot --robot cobot2
  teachbot secure add-robot ~/.config/teachbot/secure cobot2
  teachbot sim --secure ~/.config/teachbot/secure --name cobot2 &
  teachbot secure rotate ~/.config/teachbot/secure --certs robot.cobot2 operator
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("secure", help="make a secure set-up (TLS, passwords, ACL), "
                                                  "or check what a set-up exposes",
                                   description=DESCRIPTION, epilog=EPILOG,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="secure_command", metavar="ACTION", required=True)
    init = commands.add_parser("init", help="create the CA, the role certificates, the "
                                            "passwords, the ACL and the zenoh config files")
    init.add_argument("dir", type=Path, metavar="DIR", help="the directory to create")
    init.add_argument("--host", action="append", default=[], metavar="IP|NAME",
                      help="another address or host name the certificates are valid for "
                           "(repeatable; 127.0.0.1 and localhost always are)")
    init.add_argument("--robot", action="append", default=None, metavar="NAME",
                      help="a robot of the set-up, with an identity of its own (repeatable; "
                           f"default: the one robot {DEFAULT_ROBOT}, `teachbot sim`'s default "
                           "name); add others later with `secure add-robot`")
    init.add_argument("--port", type=int, default=DEFAULT_PORT,
                      help=f"the robots' TLS port in the config files (default: {DEFAULT_PORT})")
    init.add_argument("--force", action="store_true",
                      help="replace an existing DIR's files (new CA, new keys, new passwords)")
    init.set_defaults(func=init_command)
    add = commands.add_parser("add-robot", help="add robots to a set-up: an identity each, from "
                                                "the set-up's CA, and the ACL that names them")
    add.add_argument("dir", type=Path, metavar="DIR", help="a set-up made by `secure init`")
    add.add_argument("names", nargs="+", metavar="NAME", help="the robots' names (sim --name)")
    add.add_argument("--host", action="append", default=[], metavar="IP|NAME",
                     help="another address or host name the new certificates are valid for "
                          "(repeatable; they are valid for the set-up's addresses already)")
    add.set_defaults(func=add_robot_command)
    rotate = commands.add_parser("rotate", help="new keys and certificates for identities, from "
                                                "the set-up's CA, or new passwords for all")
    rotate.add_argument("dir", type=Path, metavar="DIR", help="a set-up made by `secure init`")
    what = rotate.add_mutually_exclusive_group(required=True)
    what.add_argument("--certs", nargs="*", metavar="IDENTITY",
                      help="new key and certificate for these identities: assistant, operator, "
                           "viewer, router, robot.NAME, or robot for every robot (default: "
                           "all), valid for the same addresses")
    what.add_argument("--passwords", action="store_true",
                      help=f"new random passwords in {CREDENTIALS} and every identity's config")
    rotate.set_defaults(func=rotate_command)
    check = commands.add_parser("check", help="print the listeners, scouting, authentication "
                                              "and ACL of a set-up; non-zero exit on exposure")
    source = check.add_mutually_exclusive_group()
    source.add_argument("--secure", metavar="DIR", default=None,
                        help="check the role config files of this set-up")
    source.add_argument("--zenoh-config", metavar="FILE", default=None,
                        help="check this zenoh config file, merged over the defaults")
    check.add_argument("--role", choices=[r.value for r in Role], default=None,
                       help="with --secure: only this role (default: all; robot: every robot)")
    check.set_defaults(func=check_command)


def init_command(args: argparse.Namespace) -> int:
    robots = args.robot or [DEFAULT_ROBOT]
    root = init(args.dir, args.host, args.port, args.force, robots)
    print(f"secure set-up written to {root}: CA, certificates for "
          f"{', '.join(identities(robots_of(root)))}, {CREDENTIALS}, {ACL_FILE}, "
          "<identity>.json5")
    name = "" if robots_of(root) == [DEFAULT_ROBOT] else f" --name {robots_of(root)[0]}"
    print(f"next: teachbot sim --secure {root}{name}; teachbot daemon --secure {root}; "
          f"teachbot remote --secure {root} \"forward 1 meter\"")
    return 0


def init(root: Path, hosts: list[str] = (), port: int = DEFAULT_PORT,
         force: bool = False, robots: list[str] = (DEFAULT_ROBOT,)) -> Path:
    """Write a whole set-up into `root` for these robots (see the module docstring); returns
    it, absolute."""
    root = Path(root).expanduser().absolute()
    robots = list(dict.fromkeys(robots))
    if not robots:
        raise RobotError("a set-up needs at least one robot")
    for robot in robots:
        robot_identity(robot)  # validates the name before anything is written
    names = list(dict.fromkeys([*ROLE_HOSTS, *hosts]))
    if root.exists() and not force and (not root.is_dir() or any(root.iterdir())):
        raise RobotError(f"{root} exists: refusing to replace its keys (use --force to make a "
                         f"new set-up there, or `teachbot secure add-robot {root} NAME` to add "
                         f"a robot to it)")
    root.mkdir(mode=0o700, parents=True, exist_ok=True)
    root.chmod(0o700)
    for old in robots_of(root):  # --force: the old robots go with the old CA
        for name in (cert_file(robot_identity(old)), key_file(robot_identity(old)),
                     config_file(robot_identity(old))):
            (root / name).unlink(missing_ok=True)
    ca_key, ca = _ca()
    _write(root / CA_KEY, _key_pem(ca_key))
    _write(root / CA_CERT, _cert_pem(ca))
    everyone = identities(robots)
    for identity in everyone:
        _new_leaf(root, ca_key, ca, identity, names)
    passwords = {identity: secrets.token_urlsafe(24) for identity in everyone}
    _write_credentials(root, passwords)
    acl = acl_config(robots)
    _write(root / ACL_FILE, dumps({"access_control": acl}).encode())
    for identity in everyone:
        _write(root / config_file(identity),
               dumps(role_config(root, identity, passwords[identity], acl, port)).encode())
    return root


def add_robot_command(args: argparse.Namespace) -> int:
    root = Path(args.dir).expanduser().absolute()
    added = add_robots(root, args.names, args.host)
    print(f"added {', '.join(added)} to {root}: a certificate, key and config each, and the "
          f"ACL that names them in {ACL_FILE} and every identity's config")
    print(f"next: copy {', '.join(config_file(i) for i in identities(robots_of(root)))} and "
          f"{ACL_FILE} to every host of the set-up (and each new robot's files, {CA_CERT} and "
          f"{CREDENTIALS} to its host), then restart every process; no other key changes")
    return 0


def add_robots(root: Path, robots: list[str], hosts: list[str] = ()) -> list[str]:
    """Add robots to the set-up at `root`: for each, a key and a certificate from the set-up's
    CA (valid for the names of the set-up's operator certificate and `hosts`), a password in
    the dictionary and a config; then the ACL that names every robot, in ACL_FILE and in
    every identity's config. Other keys, certificates and passwords are unchanged. Returns
    the new identities."""
    root = Path(root)
    ca_key, ca = _load_ca(root)
    known = robots_of(root)
    robots = list(dict.fromkeys(robots))
    new = [robot_identity(robot) for robot in robots]  # validates the names
    already = [robot for robot in robots if robot in known]
    if already:
        raise RobotError(f"{root} has an identity for {', '.join(already)} already (new keys: "
                         f"`teachbot secure rotate {root} --certs "
                         f"{' '.join(robot_identity(r) for r in already)}`)")
    passwords = _read_credentials(root)
    names = list(dict.fromkeys([*_names_of(root / cert_file(Role.OPERATOR)), *hosts]))
    port = _robot_port(root)
    everyone = known + robots
    acl = acl_config(everyone)
    for identity in new:
        _new_leaf(root, ca_key, ca, identity, names)
        passwords[identity] = secrets.token_urlsafe(24)
    _write_credentials(root, passwords)
    _write(root / ACL_FILE, dumps({"access_control": acl}).encode())
    missing = [i for i in identities(known) if not (root / config_file(i)).is_file()]
    for identity in missing:  # a set-up from before an identity existed (the router) gets it
        _new_leaf(root, ca_key, ca, identity, names)
        passwords[identity] = secrets.token_urlsafe(24)
    new += missing
    _write_credentials(root, passwords)
    for identity in identities(everyone):
        if identity in new:
            config = role_config(root, identity, passwords[identity], acl, port)
        else:
            config = _read_config(root, identity)
            config["access_control"] = acl
        _write(root / config_file(identity), dumps(config).encode())
    return new


def rotate_command(args: argparse.Namespace) -> int:
    root = Path(args.dir).expanduser().absolute()
    if args.passwords:
        rotate_passwords(root)
        print(f"new passwords in {root / CREDENTIALS} and every identity's config: restart "
              "every process of the set-up")
    else:
        chosen = set_up_identities(root, args.certs)
        rotate_certs(root, chosen)
        print(f"new keys and certificates for {', '.join(chosen)}: restart those processes "
              "(the others keep theirs)")
    return 0


def set_up_identities(root: Path, wanted: list[str] | None) -> list[str]:
    """The identities of the set-up at `root` that `wanted` names (all for none; `robot` for
    every robot); refuses one the set-up does not have."""
    present = identities(robots_of(root))
    if not wanted:
        return present
    chosen = []
    for name in wanted:
        if name == Role.ROBOT:
            chosen += [i for i in present if parse_identity(i)[0] is Role.ROBOT]
            continue
        parse_identity(name)
        if name not in present:
            raise RobotError(f"{root} has no identity {name}: it has {', '.join(present)}")
        chosen.append(name)
    return list(dict.fromkeys(chosen))


def rotate_certs(root: Path, chosen: list[str]) -> None:
    """A new key and certificate for each identity, signed by the set-up's CA, for the same
    names as the old certificate (the other identities, and the CA, are unchanged)."""
    ca_key, ca = _load_ca(root)
    for identity in chosen:
        _new_leaf(root, ca_key, ca, identity, _names_of(root / cert_file(identity)))


def rotate_passwords(root: Path) -> None:
    """New random passwords: the dictionary, and each identity's own in its config file."""
    everyone = identities(robots_of(root))
    passwords = {identity: secrets.token_urlsafe(24) for identity in everyone}
    for identity in everyone:
        config = _read_config(root, identity)
        try:
            config["transport"]["auth"]["usrpwd"]["password"] = passwords[identity]
        except (KeyError, TypeError) as error:
            raise RobotError(f"{root / config_file(identity)}: not a config of `secure init` "
                             f"({error})") from None
        _write(root / config_file(identity), dumps(config).encode())
    _write_credentials(root, passwords)


def _load_ca(root: Path):
    from cryptography import x509
    from cryptography.hazmat.primitives import serialization

    try:
        ca = x509.load_pem_x509_certificate((root / CA_CERT).read_bytes())
        ca_key = serialization.load_pem_private_key((root / CA_KEY).read_bytes(), None)
    except (OSError, ValueError) as error:
        raise RobotError(f"{root}: cannot read the set-up's CA ({error})") from None
    return ca_key, ca


def _names_of(cert_path: Path) -> list[str]:
    """The addresses and host names a certificate is valid for (ROLE_HOSTS if unreadable)."""
    from cryptography import x509

    try:
        cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
        alt = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        return [str(n.value) for n in alt]
    except (OSError, ValueError, x509.ExtensionNotFound):
        return list(ROLE_HOSTS)


def _new_leaf(root: Path, ca_key, ca, identity: str, names: list[str]) -> None:
    key, cert = _leaf(ca_key, ca, identity, names)
    _write(root / key_file(identity), _key_pem(key))
    _write(root / cert_file(identity), _cert_pem(cert))


def _read_config(root: Path, identity: str) -> dict:
    path = root / config_file(identity)
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise RobotError(f"{path}: not a config of `secure init` ({error})") from None


def _read_credentials(root: Path) -> dict[str, str]:
    try:
        lines = (root / CREDENTIALS).read_text().splitlines()
    except OSError as error:
        raise RobotError(f"{root}: cannot read {CREDENTIALS} ({error})") from None
    return dict(line.split(":", 1) for line in lines if ":" in line)


def _write_credentials(root: Path, passwords: dict[str, str]) -> None:
    _write(root / CREDENTIALS, "".join(f"{user}:{password}\n"
                                       for user, password in passwords.items()).encode())


def _robot_port(root: Path) -> int:
    """The robots' TLS port in the set-up's configs (the operator connects there)."""
    try:
        return parse_tcp_endpoint(_read_config(root, Role.OPERATOR)["connect"]["endpoints"][0])[1]
    except (RobotError, KeyError, IndexError, TypeError):
        return DEFAULT_PORT


def role_config(root: Path, identity: str, password: str, acl: dict, port: int) -> dict:
    """The zenoh config of one identity: safe defaults, mutual TLS, usrpwd, the ACL. A robot
    listens on the loopback port (a second robot on the same host finds it taken, and
    connects there instead: `api.session.build_config`); the others connect to it and listen
    on a free loopback port for their peers. The clients (operator, viewer) fail at once when
    they cannot reach or authenticate to it; the assistant, a server, keeps trying, as zenoh's
    peers do. The router listens on zenoh's router port on loopback (`teachbot router
    --listen` moves it) and connects nowhere."""
    role = parse_identity(identity)[0]
    robot = f"tls/{DEFAULT_HOST}:{port}"
    listen = [robot] if role is Role.ROBOT else [f"tls/{DEFAULT_HOST}:0"]
    connect = {"endpoints": [] if role is Role.ROBOT else [robot]}
    if role is Role.ROUTER:  # `teachbot router --listen` says where; nobody it connects to
        listen, connect = [f"tls/{DEFAULT_HOST}:{ROUTER_PORT}"], {"endpoints": []}
    if role in (Role.OPERATOR, Role.VIEWER):
        connect.update(exit_on_failure=True, timeout_ms=0)
    files = {name: str(root / name) for name in (CA_CERT, cert_file(identity),
                                                 key_file(identity))}
    return {
        "mode": "peer",
        "scouting": {"multicast": {"enabled": False}},
        "listen": {"endpoints": listen},
        "connect": connect,
        "transport": {
            "link": {
                "protocols": ["tls"],
                "tls": {
                    "root_ca_certificate": files[CA_CERT],
                    "enable_mtls": True,
                    "verify_name_on_connect": True,
                    "listen_certificate": files[cert_file(identity)],
                    "listen_private_key": files[key_file(identity)],
                    "connect_certificate": files[cert_file(identity)],
                    "connect_private_key": files[key_file(identity)],
                },
            },
            "auth": {"usrpwd": {"user": identity, "password": password,
                                "dictionary_file": str(root / CREDENTIALS)}},
        },
        "access_control": acl,
    }


def _write(path: Path, data: bytes) -> None:
    """Write a private file (0600), replacing any file there."""
    path.unlink(missing_ok=True)
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(descriptor, "wb") as out:
        out.write(data)


def _ca():
    import datetime

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.timezone.utc)
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "teachbot set-up CA")])
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=CA_DAYS))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True,
                                         crl_sign=True, content_commitment=False,
                                         key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False,
                                         decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()),
                           critical=False)
            .sign(key, hashes.SHA256()))
    return key, cert


def _leaf(ca_key, ca, common_name: str, names: list[str]):
    """A key and a certificate for one identity, for both ends of a TLS link (server and
    client)."""
    import datetime
    import ipaddress

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    def san(name: str):
        try:
            return x509.IPAddress(ipaddress.ip_address(name))
        except ValueError:
            return x509.DNSName(name)

    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.timezone.utc)
    cert = (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)]))
            .issuer_name(ca.subject).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=CERT_DAYS))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.SubjectAlternativeName([san(n) for n in names]), critical=False)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                  ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(
                ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256()))
    return key, cert


def _key_pem(key) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _cert_pem(cert) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return cert.public_bytes(serialization.Encoding.PEM)


def check_command(args: argparse.Namespace) -> int:
    from api.security import SecureSetup

    if args.secure is not None:
        setups = []
        for identity in identities(robots_of(args.secure)):
            role, robot = parse_identity(identity)
            if args.role is None or role == args.role:
                setups.append(SecureSetup.open(args.secure, role, robot))
        if not setups:  # no robot identity at all: say which files are missing
            setups.append(SecureSetup.open(args.secure, args.role or Role.ROBOT))
        reports = [exposure_report(f"{s.identity} ({s.config})", s.config, secure=True)
                   for s in setups]
    else:
        reports = [exposure_report(args.zenoh_config or "the defaults (no --secure, no "
                                   "--zenoh-config)", args.zenoh_config)]
    warnings = 0
    for lines, exposures in reports:
        print("\n".join(lines))
        for exposure in exposures:
            print(f"warning: {exposure}")
        warnings += len(exposures)
        print()
    print(f"{warnings} exposure(s)" if warnings else "no exposure found")
    return 1 if warnings else 0


def exposure_report(title: str, path, secure: bool = False) -> tuple[list[str], list[str]]:
    """The lines `secure check` prints for one config (merged over the defaults as a process
    would merge it), and its exposures: a non-loopback listener without authentication,
    multicast scouting, no ACL."""
    from api.session import build_config, is_loopback, user_settings

    settings = user_settings(path) if path else {}
    config = json.loads(str(_quiet(build_config, None, None, None if secure else path,
                                   _setup_of(path) if secure else None)))
    mode = config.get("mode") or "peer"
    listen = config["listen"]["endpoints"]
    listen = listen.get(mode, []) if isinstance(listen, dict) else listen
    tls = config["transport"]["link"]["tls"]
    mtls = bool(tls.get("enable_mtls")) and bool(tls.get("root_ca_certificate"))
    usrpwd = config["transport"]["auth"]["usrpwd"]
    password = bool(usrpwd.get("dictionary_file"))
    authenticated = mtls or password
    acl = config.get("access_control") or {}
    multicast = config["scouting"]["multicast"].get("enabled") is not False
    lines = [f"{title}:"]
    for endpoint in listen:
        lines.append(f"  listener {endpoint} ({'loopback' if is_loopback(endpoint) else 'NOT loopback'})")
    if not listen:
        lines.append("  no listener")
    lines.append(f"  multicast scouting {'on' if multicast else 'off'}")
    lines.append(f"  TLS {'mutual (client certificates required)' if mtls else 'off'}; "
                 f"user/password {'on' if password else 'off'}")
    exposures = []
    if acl.get("enabled"):
        lines.append(f"  ACL on, default {acl.get('default_permission', 'deny')}:")
        lines.extend(f"    {line}" for line in _acl_lines(acl))
        if acl.get("default_permission") == "allow":
            exposures.append(f"{title}: the ACL allows by default what no rule denies")
    else:
        lines.append("  ACL off: every peer that connects may do everything")
        exposures.append(f"{title}: no ACL (access_control is off)")
    for endpoint in listen:
        if not is_loopback(endpoint) and not authenticated:
            exposures.append(f"{title}: listener {endpoint} is not loopback and has no "
                             "authentication")
    if multicast:
        exposures.append(f"{title}: multicast scouting is on")
    if "transport/auth/usrpwd/password" in settings and not password:
        exposures.append(f"{title}: a password is set but no dictionary_file checks peers")
    return lines, exposures


def _acl_lines(acl: dict) -> list[str]:
    """The ACL in force, by subject: "operator (cert CN operator): put teachbot/... ".
    For our own ACL the identities' grants say it shortest."""
    prefix = f"{Role.ROBOT}."
    robots = [s.get("id", "")[len(prefix):] for s in acl.get("subjects") or []
              if str(s.get("id", "")).startswith(prefix)]
    try:
        ours = _strip(acl) == _strip(acl_config(robots))
    except RobotError:  # a subject that no robot of ours could be
        ours = False
    if ours:
        return [f"{identity}: {grant}" for identity in identities(robots)
                for grant in policy_summary(*parse_identity(identity))]
    rules = {rule["id"]: rule for rule in acl.get("rules") or []}
    subjects = {s["id"]: s for s in acl.get("subjects") or []}
    lines = []
    for policy in acl.get("policies") or []:
        who = ", ".join(_subject(subjects.get(s, {"id": s})) for s in policy.get("subjects", []))
        for rule_id in policy.get("rules", []):
            rule = rules.get(rule_id, {})
            lines.append(f"{who}: {rule.get('permission')} {'/'.join(rule.get('flows') or ['both'])} "
                         f"{', '.join(rule.get('messages', []))}: "
                         f"{', '.join(rule.get('key_exprs', []))}")
    return lines


def _strip(data):
    """`data` without its null entries (zenoh fills every field it knows, as null)."""
    if isinstance(data, dict):
        return {key: _strip(value) for key, value in data.items() if value is not None}
    if isinstance(data, list):
        return [_strip(value) for value in data]
    return data


def _subject(subject: dict) -> str:
    parts = [f"{key} {'|'.join(map(str, value))}" for key, value in subject.items()
             if key != "id" and value]
    return f"{subject['id']} ({'; '.join(parts) or 'anyone'})"


def _setup_of(path):
    """A stand-in SecureSetup for one role's config file (build_config reads `.config`)."""
    from types import SimpleNamespace

    return SimpleNamespace(config=path)


def _quiet(function, *args):
    """Call build_config without its warnings on stderr: `check` reports them itself."""
    import logging

    logger = logging.getLogger("teachbot.session")
    level, logger.level = logger.level, logging.ERROR
    try:
        return function(*args)
    finally:
        logger.setLevel(level)

