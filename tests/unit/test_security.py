"""The security core without a network: config files merged over the safe defaults, the role
policy (each robot's own keys) and its local refusals, and what `teachbot secure init`,
`add-robot` and `rotate` write."""

from __future__ import annotations

import json
import logging
import stat

import pytest

from api.errors import RobotError
from api.security import (ACL_FILE, CA_CERT, CA_KEY, CREDENTIALS, AccessDenied, Action, Role,
                          SecureSession, SecureSetup, acl_config, allows, cert_file,
                          config_file, identities, identity_of, key_file, robot_identity,
                          robots_of)
from api.session import build_config, free_endpoint, is_loopback, refusal, user_settings
from cli.main import main
from cli.secure import add_robots, init

EVERYONE = ["robot.cobot", "assistant", "operator", "viewer", "router"]  # a default set-up's identities

E = "tls/127.0.0.1:7461"


def value(config, path):
    return json.loads(config.get_json(path))


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


@pytest.fixture(scope="module")
def setup_dir(tmp_path_factory):
    return init(tmp_path_factory.mktemp("secure") / "set-up", hosts=["10.1.2.3", "robot.lab"])


# --- config files are merged over the defaults --------------------------------------------

def test_a_file_with_only_an_auth_section_keeps_peer_mode_no_multicast_and_loopback(tmp_path):
    path = write(tmp_path, "auth.json5",
                 '{transport: {auth: {usrpwd: {user: "a", password: "b"}}}}  // nothing else')
    config = build_config(connect=["tcp/127.0.0.1:7460"], config_file=path)
    assert value(config, "mode") == "peer"
    assert value(config, "scouting/multicast/enabled") is False
    assert value(config, "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert value(config, "transport/auth/usrpwd/user") == "a"


def test_with_no_flags_a_file_with_only_an_auth_section_keeps_the_default_topology(tmp_path):
    path = write(tmp_path, "auth.json5", '{transport: {auth: {usrpwd: {user: "a", password: "b"}}}}')
    config = build_config(config_file=path)
    listen = value(config, "listen/endpoints")
    assert listen and all(e.startswith("tcp/127.0.0.1:") for e in listen)
    assert all(e == "tcp/127.0.0.1:7450" for e in value(config, "connect/endpoints"))
    assert value(config, "scouting/multicast/enabled") is False


def test_a_non_loopback_listener_from_a_flag_is_used_and_logged(caplog):
    with caplog.at_level(logging.WARNING, "teachbot.session"):
        config = build_config(connect=[], listen=["tcp/0.0.0.0:0"])
    assert value(config, "listen/endpoints") == ["tcp/0.0.0.0:0"]
    assert "listening on tcp/0.0.0.0:0, which is not a loopback address" in caplog.text


def test_user_settings_are_what_the_file_changes_from_zenohs_defaults(tmp_path):
    path = write(tmp_path, "z.json5", '{queries_default_timeout: 2500, mode: "peer"}')
    assert user_settings(path) == {"queries_default_timeout": 2500, "mode": "peer"}


def test_a_non_loopback_listener_from_a_file_is_used_and_logged(tmp_path, caplog):
    path = write(tmp_path, "open.json5", '{listen: {endpoints: ["tcp/0.0.0.0:7462"]}}')
    with caplog.at_level(logging.WARNING, "teachbot.session"):
        config = build_config(config_file=path)
    assert value(config, "listen/endpoints") == ["tcp/0.0.0.0:7462"]
    assert "tcp/0.0.0.0:7462" in caplog.text and "not a loopback address" in caplog.text


def test_multicast_scouting_from_a_file_is_used_and_logged(tmp_path, caplog):
    path = write(tmp_path, "scout.json5", '{scouting: {multicast: {enabled: true}}}')
    with caplog.at_level(logging.WARNING, "teachbot.session"):
        config = build_config(connect=[], listen=["tcp/127.0.0.1:0"], config_file=path)
    assert value(config, "scouting/multicast/enabled") is True
    assert "multicast scouting is on" in caplog.text


def test_the_defaults_log_nothing(caplog):
    with caplog.at_level(logging.WARNING, "teachbot.session"):
        build_config(connect=[], listen=["tcp/127.0.0.1:0"])
    assert caplog.text == ""


def test_the_users_file_goes_over_the_secure_one_and_keeps_its_tls(setup_dir, tmp_path):
    path = write(tmp_path, "mine.json5",
                 '{queries_default_timeout: 1234, listen: {endpoints: ["tls/127.0.0.1:7463"]}}')
    config = build_config(None, None, path, SecureSetup.open(setup_dir, Role.OPERATOR))
    assert value(config, "queries_default_timeout") == 1234
    assert value(config, "listen/endpoints") == ["tls/127.0.0.1:7463"]
    assert value(config, "connect/endpoints") == ["tls/127.0.0.1:7450"]  # the role file's
    assert value(config, "transport/link/tls/enable_mtls") is True
    assert value(config, "transport/auth/usrpwd/user") == "operator"
    assert value(config, "access_control/enabled") is True


def test_flags_go_over_the_secure_file(setup_dir):
    config = build_config([E], None, None, SecureSetup.open(setup_dir, Role.VIEWER))
    assert value(config, "connect/endpoints") == [E]
    assert value(config, "listen/endpoints") == ["tls/127.0.0.1:0"]


@pytest.mark.parametrize("connect, listen", [(["tcp/127.0.0.1:7464"], None),
                                             ([], ["tcp/127.0.0.1:7464"])])
def test_a_plain_tcp_endpoint_in_secure_mode_is_refused_and_says_use_tls(setup_dir, connect,
                                                                         listen):
    with pytest.raises(RobotError, match=r"use tls/HOST:PORT.*tls/127.0.0.1:7464"):
        build_config(connect, listen, None, SecureSetup.open(setup_dir, Role.OPERATOR))


@pytest.mark.parametrize("endpoint, loopback", [
    ("tcp/127.0.0.1:7450", True), ("tls/[::1]:0", True), ("tls/localhost:7450", True),
    ("tcp/127.4.5.6:1", True), ("tcp/0.0.0.0:7450", False), ("tcp/[::]:0", False),
    ("tls/192.168.1.20:7450", False), ("tcp/robot.lab:7450", False),
    ("tcp/127.0.0.1:7450#iface=lo", True)])
def test_loopback_endpoints(endpoint, loopback):
    assert is_loopback(endpoint) is loopback


def test_a_missing_set_up_says_how_to_make_one(tmp_path):
    with pytest.raises(RobotError, match="missing .*teachbot secure init"):
        SecureSetup.open(tmp_path, Role.ROBOT)


# --- the policy ----------------------------------------------------------------------------

R, A = "teachbot/robot/cobot", "teachbot/assistant/teachbot"
POLICY = [
    # only the robot publishes what the robot perceives, and serves the robot's queries
    (Role.OPERATOR, Action.PUT, f"{R}/state", False),
    (Role.OPERATOR, Action.PUT, f"{R}/landmarks", False),
    (Role.OPERATOR, Action.PUT, f"{R}/truth", False),
    (Role.OPERATOR, Action.LIVELINESS_TOKEN, f"{R}/alive", False),
    (Role.OPERATOR, Action.DECLARE_QUERYABLE, f"{R}/camera", False),
    (Role.ASSISTANT, Action.PUT, f"{R}/state", False),
    # an operator drives and teaches
    (Role.OPERATOR, Action.PUT, f"{R}/cmd_vel", True),
    (Role.OPERATOR, Action.QUERY, f"{R}/move", True),
    (Role.OPERATOR, Action.QUERY, f"{A}/instruct", True),
    (Role.OPERATOR, Action.QUERY, f"{A}/audio", True),
    (Role.OPERATOR, Action.LIVELINESS_TOKEN, f"{R}/commander/run-1", True),
    (Role.OPERATOR, Action.DECLARE_QUERYABLE, f"{A}/instruct", False),
    # the assistant runs tasks and serves its keys
    (Role.ASSISTANT, Action.QUERY, f"{R}/move", True),
    (Role.ASSISTANT, Action.DECLARE_QUERYABLE, f"{A}/tasks/**", True),
    (Role.ASSISTANT, Action.PUT, f"{A}/events", True),
    (Role.ASSISTANT, Action.QUERY, f"{A}/instruct", False),
    # a viewer watches, reads tasks and may latch, never drive or release
    (Role.VIEWER, Action.DECLARE_SUBSCRIBER, "teachbot/**", True),
    (Role.VIEWER, Action.DECLARE_SUBSCRIBER, f"{R}/state", True),
    (Role.VIEWER, Action.LIVELINESS_QUERY, f"{A}/alive", True),
    (Role.VIEWER, Action.QUERY, f"{A}/graph", True),
    (Role.VIEWER, Action.QUERY, f"{A}/tasks/coffee", True),
    (Role.VIEWER, Action.PUT, f"{R}/stop", True),
    (Role.VIEWER, Action.QUERY, f"{A}/stop", True),
    (Role.VIEWER, Action.PUT, f"{R}/release", False),
    (Role.VIEWER, Action.QUERY, f"{A}/release", False),
    (Role.VIEWER, Action.PUT, f"{R}/cmd_vel", False),
    (Role.VIEWER, Action.QUERY, f"{R}/move", False),
    (Role.VIEWER, Action.QUERY, f"{A}/instruct", False),
    (Role.VIEWER, Action.QUERY, f"{A}/audio", False),
    (Role.VIEWER, Action.PUT, f"{R}/brake", False),
    (Role.VIEWER, Action.LIVELINESS_TOKEN, f"{R}/commander/x", False),
    # a wildcard is granted only when every key it matches is
    (Role.OPERATOR, Action.PUT, f"{R}/*", False),
    (Role.VIEWER, Action.QUERY, f"{A}/**", False),
    (Role.VIEWER, Action.PUT, "teachbot/other/x", False),
]


@pytest.mark.parametrize("role, action, key, allowed", POLICY,
                         ids=[f"{r}-{a}-{k.rsplit('/', 1)[-1]}-{ok}" for r, a, k, ok in POLICY])
def test_the_role_policy(role, action, key, allowed):
    assert allows(role, action, key) is allowed


R2 = "teachbot/robot/cobot2"
ROBOT_POLICY = [
    # a robot publishes what it perceives and serves its queries, under its own name only
    ("cobot", Action.PUT, f"{R}/state", True),
    ("cobot", Action.PUT, f"{R}/landmarks", True),
    ("cobot", Action.PUT, f"{R}/truth", True),
    ("cobot", Action.DECLARE_QUERYABLE, f"{R}/move", True),
    ("cobot", Action.REPLY, f"{R}/camera", True),
    ("cobot", Action.LIVELINESS_TOKEN, f"{R}/alive", True),
    ("cobot", Action.PUT, f"{R2}/state", False),
    ("cobot", Action.PUT, f"{R2}/landmarks", False),
    ("cobot", Action.PUT, f"{R2}/truth", False),
    ("cobot", Action.DECLARE_QUERYABLE, f"{R2}/move", False),
    ("cobot", Action.DECLARE_QUERYABLE, f"{R2}/camera", False),
    ("cobot", Action.LIVELINESS_TOKEN, f"{R2}/alive", False),
    ("cobot2", Action.PUT, f"{R2}/state", True),
    ("cobot2", Action.PUT, f"{R}/state", False),
    ("cobot", Action.PUT, "teachbot/robot/*/state", False),
    ("cobot", Action.PUT, "teachbot/robot/**", False),
    # what every role may do, a robot may do for every robot
    ("cobot", Action.PUT, f"{R2}/stop", True),
    ("cobot", Action.DECLARE_SUBSCRIBER, f"{R2}/state", True),
    ("cobot", Action.QUERY, f"{A}/stop", True),
    # and nothing an operator does
    ("cobot", Action.PUT, f"{R}/cmd_vel", False),
    ("cobot", Action.PUT, f"{R}/release", False),
    ("cobot", Action.QUERY, f"{A}/instruct", False),
    # a robot role with no name has no keys of its own
    (None, Action.PUT, f"{R}/state", False),
    (None, Action.PUT, f"{R}/stop", True),
]


@pytest.mark.parametrize("robot, action, key, allowed", ROBOT_POLICY,
                         ids=[f"{r}-{a}-{k.split('/', 2)[-1]}-{ok}"
                              for r, a, k, ok in ROBOT_POLICY])
def test_each_robots_grants_name_its_own_keys(robot, action, key, allowed):
    assert allows(Role.ROBOT, action, key, robot) is allowed


@pytest.mark.parametrize("name", ["cobot", "cobot-2", "lab.b_3", "R2"])
def test_a_robots_identity_says_role_and_name(name):
    assert robot_identity(name) == f"robot.{name}"


@pytest.mark.parametrize("name", ["", "co/bot", "co*", "-x", "cobot-key", "a b", "x" * 65])
def test_a_robot_name_that_cannot_be_an_identity_is_refused(name):
    with pytest.raises(RobotError, match="cannot have an identity"):
        robot_identity(name)


def granted_to(acl, subject):
    rules = {rule["id"]: rule for rule in acl["rules"]}
    policy = next(p for p in acl["policies"] if p["subjects"] == [subject])
    assert all(rules[r]["flows"] == ["ingress"] for r in policy["rules"])
    return {(m, k) for rule_id in policy["rules"] for m in rules[rule_id]["messages"]
            for k in rules[rule_id]["key_exprs"]}


def test_the_acl_is_the_policy_default_deny_by_certificate_common_name():
    acl = acl_config()
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert {s["id"]: s["cert_common_names"] for s in acl["subjects"]} == \
        {identity: [identity] for identity in EVERYONE}
    operator = granted_to(acl, "operator")
    assert ("put", "teachbot/robot/*/cmd_vel") in operator
    assert ("put", "teachbot/robot/*/state") not in operator


def test_the_acl_gives_each_robot_its_own_keys_only():
    acl = acl_config(["cobot", "cobot2"])
    assert [s["id"] for s in acl["subjects"]] == ["robot.cobot", "robot.cobot2", *EVERYONE[1:]]
    cobot, cobot2 = granted_to(acl, "robot.cobot"), granted_to(acl, "robot.cobot2")
    for leaf in ("state", "landmarks", "truth"):
        assert ("put", f"{R}/{leaf}") in cobot and ("put", f"{R}/{leaf}") not in cobot2
        assert ("put", f"{R2}/{leaf}") in cobot2 and ("put", f"{R2}/{leaf}") not in cobot
    assert ("liveliness_token", f"{R}/alive") in cobot
    assert not any("*" in key for action, key in cobot if action in ("put", "liveliness_token",
                                                                     "declare_queryable")
                   and not key.endswith("/stop"))
    assert ("put", "teachbot/robot/*/stop") in cobot  # the latch, as every role
    egress = next(p for p in acl["policies"] if p["id"] == "to-peers")
    assert egress["subjects"] == ["robot.cobot", "robot.cobot2", *EVERYONE[1:]]


class Recorder:
    """A stand-in zenoh session: records what reaches it."""

    def __init__(self):
        self.calls = []

    def __getattr__(self, name):
        return lambda *args, **options: self.calls.append((name, args))


def test_a_secure_session_refuses_at_once_and_names_role_action_key_and_policy():
    inner = Recorder()
    session = SecureSession(inner, Role.VIEWER, "DIR/acl.json5")
    with pytest.raises(AccessDenied) as denied:
        session.get(f"{A}/instruct?x=1")
    assert str(denied.value) == \
        f"the viewer role may not query {A}/instruct (policy: DIR/acl.json5)"
    assert isinstance(denied.value, RobotError)
    for attempt in (lambda: session.put(f"{R}/cmd_vel", b"{}"),
                    lambda: session.declare_publisher(f"{R}/move"),
                    lambda: session.declare_querier(f"{R}/move"),
                    lambda: session.declare_queryable(f"{A}/instruct"),
                    lambda: session.delete(f"{R}/stop")):
        with pytest.raises(AccessDenied):
            attempt()
    assert inner.calls == []
    session.declare_subscriber(f"{R}/state")
    session.zid()
    assert [name for name, _ in inner.calls] == ["declare_subscriber", "zid"]


def test_a_robots_secure_session_refuses_another_robots_keys_at_once():
    inner = Recorder()
    session = SecureSession(inner, Role.ROBOT, "DIR/acl.json5", robot="cobot")
    with pytest.raises(AccessDenied) as denied:
        session.put(f"{R2}/state", b"{}")
    assert str(denied.value) == \
        f"the robot cobot may not publish on {R2}/state (policy: DIR/acl.json5)"
    for attempt in (lambda: session.declare_publisher(f"{R2}/landmarks"),
                    lambda: session.declare_queryable(f"{R2}/move"),
                    lambda: session.liveliness().declare_token(f"{R2}/alive")):
        with pytest.raises(AccessDenied, match="the robot cobot may not"):
            attempt()
    assert [name for name, _ in inner.calls] == ["liveliness"]  # no token was declared
    session.check(Action.PUT, f"{R}/state")  # its own: no AccessDenied
    session.declare_queryable(f"{R}/camera")
    session.declare_publisher(f"{R}/landmarks")
    assert [name for name, _ in inner.calls] == ["liveliness", "declare_queryable",
                                                 "declare_publisher"]


def test_identity_of_a_message_without_source_info_is_none():
    class Message:
        source_info = None

    assert identity_of(Recorder(), Message()) is None


@pytest.mark.parametrize("error, meaning", [
    ("Can not create a new TLS link ...: Connection refused (os error 111) at /x.rs:1.",
     "nothing listens there"),
    ("received fatal alert: CertificateRequired at /x.rs:226.",
     "authentication was refused: the peer wants a client certificate"),
    ("invalid peer certificate: UnknownIssuer at /x.rs:378.",
     "authentication was refused: the peer's certificate is not from this session's CA"),
    ("Received a close message (reason GENERIC) in response to an OpenSyn on: ...",
     "authentication was refused: wrong user name or password"),
])
def test_zenohs_refusals_say_what_they_mean(error, meaning):
    assert refusal(error).startswith(meaning)
    assert " at /" not in refusal(error)


# --- teachbot secure init ------------------------------------------------------------------

def test_init_writes_private_files_for_every_role_and_the_default_robot(setup_dir):
    names = {CA_CERT, CA_KEY, CREDENTIALS, ACL_FILE} | {
        f(identity) for identity in EVERYONE for f in (cert_file, key_file, config_file)}
    assert robots_of(setup_dir) == ["cobot"]
    assert {p.name for p in setup_dir.iterdir()} == names
    assert stat.S_IMODE(setup_dir.stat().st_mode) == 0o700
    assert {stat.S_IMODE((setup_dir / n).stat().st_mode) for n in names} == {0o600}


def test_the_role_certificates_chain_to_the_ca_with_the_role_as_common_name(setup_dir):
    import ipaddress

    from cryptography import x509
    from cryptography.x509.oid import NameOID

    ca = x509.load_pem_x509_certificate((setup_dir / CA_CERT).read_bytes())
    other_ca = x509.load_pem_x509_certificate(
        (init(setup_dir.parent / "other") / CA_CERT).read_bytes())
    for identity in EVERYONE:
        cert = x509.load_pem_x509_certificate((setup_dir / cert_file(identity)).read_bytes())
        cert.verify_directly_issued_by(ca)
        with pytest.raises(Exception):
            cert.verify_directly_issued_by(other_ca)
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == identity
        names = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert set(names.get_values_for_type(x509.IPAddress)) == \
            {ipaddress.ip_address("127.0.0.1"), ipaddress.ip_address("10.1.2.3")}
        assert set(names.get_values_for_type(x509.DNSName)) == {"localhost", "robot.lab"}


def test_the_credentials_give_each_role_its_own_random_password(setup_dir):
    lines = (setup_dir / CREDENTIALS).read_text().splitlines()
    users = dict(line.split(":", 1) for line in lines)
    assert set(users) == set(EVERYONE)
    assert len(set(users.values())) == len(EVERYONE) and all(len(p) >= 24 for p in users.values())


def test_each_role_file_uses_mutual_tls_its_password_and_the_acl(setup_dir):
    import zenoh

    users = dict(line.split(":", 1) for line in (setup_dir / CREDENTIALS).read_text().split())
    for identity in EVERYONE:
        config = zenoh.Config.from_file(str(setup_dir / config_file(identity)))
        assert value(config, "mode") == "peer"
        assert value(config, "scouting/multicast/enabled") is False
        assert value(config, "transport/link/protocols") == ["tls"]
        tls = value(config, "transport/link/tls")
        assert tls["enable_mtls"] is True and tls["root_ca_certificate"] == str(setup_dir / CA_CERT)
        assert tls["connect_certificate"] == tls["listen_certificate"] == \
            str(setup_dir / cert_file(identity))
        assert value(config, "transport/auth/usrpwd") == {
            "user": identity, "password": users[identity],
            "dictionary_file": str(setup_dir / CREDENTIALS)}
        assert value(config, "access_control/default_permission") == "deny"
        assert all(is_loopback(e) and e.startswith("tls/")
                   for e in value(config, "listen/endpoints") + value(config, "connect/endpoints"))


def test_init_refuses_an_existing_directory_without_force(setup_dir, capsys):
    before = (setup_dir / CA_KEY).read_bytes()
    assert main(["secure", "init", str(setup_dir)]) == 2
    assert "use --force" in capsys.readouterr().err
    assert (setup_dir / CA_KEY).read_bytes() == before


def test_init_with_force_makes_new_keys(tmp_path):
    root = init(tmp_path / "s")
    before = (root / CA_KEY).read_bytes()
    assert main(["secure", "init", str(root), "--force"]) == 0
    assert (root / CA_KEY).read_bytes() != before


# --- teachbot secure check -----------------------------------------------------------------

def test_check_of_a_set_up_finds_no_exposure(setup_dir, capsys):
    assert main(["secure", "check", "--secure", str(setup_dir)]) == 0
    out = capsys.readouterr().out
    assert "TLS mutual" in out and "user/password on" in out and "ACL on, default deny" in out
    assert "viewer: query: teachbot/assistant/*/graph" in out


def test_check_warns_of_each_exposure(tmp_path, capsys):
    path = write(tmp_path, "open.json5",
                 '{listen: {endpoints: ["tcp/0.0.0.0:7465"]}, scouting: {multicast: '
                 '{enabled: true}}}')
    assert main(["secure", "check", "--zenoh-config", path]) == 1
    warnings = [line for line in capsys.readouterr().out.splitlines()
                if line.startswith("warning: ")]
    assert len(warnings) == 3
    assert any("tcp/0.0.0.0:7465 is not loopback and has no authentication" in w
               for w in warnings)
    assert any("multicast scouting is on" in w for w in warnings)
    assert any("no ACL" in w for w in warnings)


# --- teachbot secure rotate ----------------------------------------------------------------

def test_rotating_a_roles_certificate_keeps_the_ca_the_names_and_the_other_roles(tmp_path):
    from cryptography import x509

    root = init(tmp_path / "s", hosts=["10.9.8.7"])
    before = {i: (root / cert_file(i)).read_bytes() for i in EVERYONE}
    ca_before = (root / CA_CERT).read_bytes()
    assert main(["secure", "rotate", str(root), "--certs", "viewer"]) == 0
    assert (root / CA_CERT).read_bytes() == ca_before
    assert (root / cert_file(Role.VIEWER)).read_bytes() != before["viewer"]
    assert all((root / cert_file(i)).read_bytes() == before[i] for i in EVERYONE
               if i != "viewer")
    new = x509.load_pem_x509_certificate((root / cert_file(Role.VIEWER)).read_bytes())
    new.verify_directly_issued_by(x509.load_pem_x509_certificate(ca_before))
    names = new.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {str(n.value) for n in names} == {"127.0.0.1", "localhost", "10.9.8.7"}
    assert stat.S_IMODE((root / key_file(Role.VIEWER)).stat().st_mode) == 0o600
    assert main(["secure", "rotate", str(root), "--certs"]) == 0  # all of them
    assert all((root / cert_file(i)).read_bytes() != before[i] for i in EVERYONE)


def test_rotating_the_passwords_changes_the_dictionary_and_every_roles_own(tmp_path):
    root = init(tmp_path / "s")
    before = (root / CREDENTIALS).read_text()
    assert main(["secure", "rotate", str(root), "--passwords"]) == 0
    users = dict(line.split(":", 1) for line in (root / CREDENTIALS).read_text().split())
    assert (root / CREDENTIALS).read_text() != before
    assert set(users) == set(EVERYONE)
    for identity in EVERYONE:
        config = json.loads((root / config_file(identity)).read_text())
        assert config["transport"]["auth"]["usrpwd"]["password"] == users[identity]
        assert stat.S_IMODE((root / config_file(identity)).stat().st_mode) == 0o600


def test_check_warns_of_an_acl_that_allows_by_default(tmp_path, capsys):
    path = write(tmp_path, "allow.json5",
                 '{access_control: {enabled: true, default_permission: "allow"}}')
    assert main(["secure", "check", "--zenoh-config", path]) == 1
    assert "the ACL allows by default what no rule denies" in capsys.readouterr().out


# --- robot identities: init --robot, add-robot, rotate, a second robot's port ------------

def common_name(path):
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    cert = x509.load_pem_x509_certificate(path.read_bytes())
    return cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value


def test_init_with_robots_gives_each_its_own_certificate_key_password_and_config(tmp_path,
                                                                               capsys):
    root = tmp_path / "fleet"
    assert main(["secure", "init", str(root), "--robot", "cobot", "--robot", "cobot2"]) == 0
    out = capsys.readouterr().out
    assert "certificates for robot.cobot, robot.cobot2, assistant, operator, viewer" in out
    assert robots_of(root) == ["cobot", "cobot2"]
    users = dict(line.split(":", 1) for line in (root / CREDENTIALS).read_text().split())
    assert set(users) == set(identities(["cobot", "cobot2"]))
    for robot in ("cobot", "cobot2"):
        identity = f"robot.{robot}"
        assert common_name(root / cert_file(identity)) == identity
        config = json.loads((root / config_file(identity)).read_text())
        tls = config["transport"]["link"]["tls"]
        assert tls["connect_certificate"] == str(root / cert_file(identity))
        assert tls["connect_private_key"] == str(root / key_file(identity))
        assert config["transport"]["auth"]["usrpwd"]["user"] == identity
        assert config["access_control"] == acl_config(["cobot", "cobot2"])
    assert (root / key_file("robot.cobot")).read_bytes() != \
        (root / key_file("robot.cobot2")).read_bytes()
    assert SecureSetup.open(root, Role.ROBOT).identity == "robot.cobot"  # the default name
    assert SecureSetup.open(root, Role.ROBOT, "cobot2").config == root / "robot.cobot2.json5"


def test_a_set_up_without_a_robots_identity_says_how_to_add_it(setup_dir):
    with pytest.raises(RobotError, match=r"no identity for the robot cobot2 .*"
                                         r"robots there: cobot.*teachbot secure add-robot "
                                         rf"{setup_dir} cobot2"):
        SecureSetup.open(setup_dir, Role.ROBOT, "cobot2")


def test_sim_with_a_name_the_set_up_lacks_says_how_to_add_it(setup_dir, capsys):
    assert main(["sim", "--secure", str(setup_dir), "--name", "cobot7"]) == 2
    assert f"teachbot secure add-robot {setup_dir} cobot7" in capsys.readouterr().err


def test_add_robot_keeps_the_ca_the_other_keys_and_passwords_and_names_it_in_every_acl(tmp_path,
                                                                                      capsys):
    root = init(tmp_path / "s", hosts=["10.9.8.7"])
    kept = {name: (root / name).read_bytes() for name in
            [CA_CERT, CA_KEY] + [f(i) for i in EVERYONE for f in (cert_file, key_file)]}
    users_before = dict(line.split(":", 1) for line in (root / CREDENTIALS).read_text().split())
    assert main(["secure", "add-robot", str(root), "cobot2"]) == 0
    assert "added robot.cobot2" in capsys.readouterr().out
    assert {name: (root / name).read_bytes() for name in kept} == kept
    users = dict(line.split(":", 1) for line in (root / CREDENTIALS).read_text().split())
    assert {u: p for u, p in users.items() if u != "robot.cobot2"} == users_before
    assert len(users["robot.cobot2"]) >= 24
    assert robots_of(root) == ["cobot", "cobot2"]
    acl = acl_config(["cobot", "cobot2"])
    assert json.loads((root / ACL_FILE).read_text())["access_control"] == acl
    for identity in identities(["cobot", "cobot2"]):
        config = json.loads((root / config_file(identity)).read_text())
        assert config["access_control"] == acl
        assert config["transport"]["auth"]["usrpwd"]["password"] == users[identity]
        assert stat.S_IMODE((root / config_file(identity)).stat().st_mode) == 0o600
    from cryptography import x509

    new = x509.load_pem_x509_certificate((root / cert_file("robot.cobot2")).read_bytes())
    new.verify_directly_issued_by(x509.load_pem_x509_certificate(kept[CA_CERT]))
    assert common_name(root / cert_file("robot.cobot2")) == "robot.cobot2"
    names = new.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {str(n.value) for n in names} == {"127.0.0.1", "localhost", "10.9.8.7"}
    with pytest.raises(RobotError, match="has an identity for cobot2 already"):
        add_robots(root, ["cobot2"])


def test_rotate_takes_robot_identities(tmp_path):
    root = init(tmp_path / "s", robots=["cobot", "cobot2", "cobot3"])
    everyone = identities(["cobot", "cobot2", "cobot3"])
    before = {i: (root / cert_file(i)).read_bytes() for i in everyone}
    assert main(["secure", "rotate", str(root), "--certs", "robot.cobot2"]) == 0
    changed = {i for i in everyone if (root / cert_file(i)).read_bytes() != before[i]}
    assert changed == {"robot.cobot2"}
    assert common_name(root / cert_file("robot.cobot2")) == "robot.cobot2"
    assert main(["secure", "rotate", str(root), "--certs", "robot"]) == 0  # every robot
    changed = {i for i in everyone if (root / cert_file(i)).read_bytes() != before[i]}
    assert changed == {"robot.cobot", "robot.cobot2", "robot.cobot3"}
    assert main(["secure", "rotate", str(root), "--certs", "robot.cobot9"]) == 2


def test_check_reports_every_robot_identity(tmp_path, capsys):
    root = init(tmp_path / "s", robots=["cobot", "cobot2"])
    assert main(["secure", "check", "--secure", str(root), "--role", "robot"]) == 0
    out = capsys.readouterr().out
    assert f"robot.cobot ({root / 'robot.cobot.json5'}):" in out
    assert f"robot.cobot2 ({root / 'robot.cobot2.json5'}):" in out
    assert "operator (" not in out
    assert "robot.cobot2: put: teachbot/robot/cobot2/state" in out


def test_a_second_robot_on_the_host_connects_to_the_first_robots_port(tmp_path):
    import socket

    port = int(free_endpoint().rsplit(":", 1)[1])
    root = init(tmp_path / "s", port=port, robots=["cobot", "cobot2"])
    second = SecureSetup.open(root, Role.ROBOT, "cobot2")
    config = build_config(None, None, None, second)
    assert value(config, "listen/endpoints") == [f"tls/127.0.0.1:{port}"]
    with socket.socket() as first:  # the first robot has the port
        first.bind(("127.0.0.1", port))
        first.listen()
        config = build_config(None, None, None, second)
        assert value(config, "listen/endpoints") == []
        assert value(config, "connect/endpoints") == [f"tls/127.0.0.1:{port}"]
        flags = build_config([], ["tls/127.0.0.1:0"], None, second)  # flags still win
        assert value(flags, "connect/endpoints") == []
