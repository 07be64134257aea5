"""The zenoh flags as session endpoints: which process listens and which connects."""

from __future__ import annotations

import argparse

import pytest

from api.session import ANY_PORT_ENDPOINT
from cli.zenoh_args import add_zenoh_arguments, endpoints_from_args

E, F = "tcp/127.0.0.1:7460", "tcp/127.0.0.1:7461"


def endpoints(*argv: str):
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser)
    return endpoints_from_args(parser.parse_args(list(argv)))


@pytest.mark.parametrize("argv, expected", [
    ((), (None, None)),  # the default topology of api.session
    (("--connect", E), ([E], [ANY_PORT_ENDPOINT])),  # reachable by the peers it meets at E
    (("--listen", E), ([], [E])),
    (("--connect", E, "--listen", F), ([E], [F])),
    (("--connect", E, "--connect", F), ([E, F], [ANY_PORT_ENDPOINT])),
    (("--zenoh-config", "z.json5"), (None, None)),
    (("--zenoh-config", "z.json5", "--connect", E), ([E], None)),  # the file's listen stays
], ids=["none", "connect", "listen", "both", "two-connects", "file", "file-and-connect"])
def test_a_process_given_only_connect_also_listens_on_a_free_loopback_port(argv, expected):
    assert endpoints(*argv) == expected
