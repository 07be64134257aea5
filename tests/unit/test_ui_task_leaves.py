"""The assistant API's `rename` and `delete` leaves (what the web page's task library uses):
their requests in the contract, and the daemon's server renaming and deleting saved tasks by
name only, with the daemon's errors for an unknown task, a taken name and a running task."""

from __future__ import annotations

import json

import pytest

from api.assistant import (AssistantError, DeleteRequest, Leaf, RenameRequest, State,
                           assistant_key, decode_object)
from api.errors import TeachbotError
from assistant.server import AssistantServer, LaneName
from graph.store import TaskLibrary
from paper import FIGURE_4B as FOLLOW
from paper import FIGURE_5B as GET_COFFEE


class _Payload:
    def __init__(self, data: bytes):
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data


class _Query:
    def __init__(self, key: str, payload: bytes):
        self.key_expr = key
        self.payload = _Payload(payload)


class _Guarded:
    """What the server may read of the conversation's library: its folder."""

    def __init__(self, root):
        self.root = root


class _Assistant:
    def __init__(self, root, state=State.IDLE, task=None):
        self.library = _Guarded(root)
        self.state = state
        self._task = task

    def task_name(self):
        return self._task


@pytest.fixture
def library(tmp_path) -> TaskLibrary:
    library = TaskLibrary(tmp_path / "tasks")
    library.save("get coffee", FOLLOW)
    library.save("get coffee", GET_COFFEE)  # FOLLOW becomes a kept older version
    return library


def _ask(server: AssistantServer, leaf: Leaf, payload: dict | bytes):
    """Sort and answer one query the way the server's lanes do; (lane, key, reply)."""
    data = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
    query = _Query(assistant_key("teachbot", leaf), data)
    sort = {Leaf.RENAME: server._sort_rename, Leaf.DELETE: server._sort_delete}[leaf]
    lane, handler = sort(query)
    key, reply = handler(query)
    return lane, key, reply


def test_the_requests_read_only_task_names():
    assert RenameRequest.from_dict({"task": "get coffee", "to": "fetch"}) == \
        RenameRequest("get coffee", "fetch")
    assert DeleteRequest.from_dict({"task": "x"}).to_dict() == {"task": "x"}
    for bad, match in (({"task": "a"}, "missing to"), ({"task": "a", "to": "b", "x": 1},
                                                        "unknown key.*x"),
                       ({"task": "", "to": "b"}, "non-empty"), ({"task": 3, "to": "b"}, "got 3"),
                       ({"task": "a", "to": "b" * 1001}, "at most 1000"),
                       ({"task": "a\ud800", "to": "b"}, "lone surrogate"), ([], "JSON object")):
        with pytest.raises(AssistantError, match=match):
            RenameRequest.from_dict(bad)
    with pytest.raises(AssistantError, match="not JSON"):
        DeleteRequest.from_dict(decode_object(b"{nope", "delete"))


def test_rename_moves_the_task_and_its_versions(library):
    server = AssistantServer(None, _Assistant(library.root))
    lane, key, reply = _ask(server, Leaf.RENAME, {"task": "Get Coffee", "to": "Fetch  Coffee"})
    assert lane is LaneName.TEXT
    assert key == "teachbot/assistant/teachbot/rename"
    assert reply == {"name": "fetch coffee", "tasks": ["fetch coffee"]}
    assert library.load("fetch coffee").name == "fetch coffee"
    assert len(library.versions("fetch coffee")) == 1
    assert not library.exists("get coffee")


def test_delete_removes_the_task(library):
    library.save("other", GET_COFFEE)
    server = AssistantServer(None, _Assistant(library.root))
    _, key, reply = _ask(server, Leaf.DELETE, {"task": "get coffee"})
    assert key == "teachbot/assistant/teachbot/delete"
    assert reply == {"deleted": "get coffee", "tasks": ["other"]}
    assert library.names() == ["other"]
    assert sorted(p.name for p in library.root.iterdir() if not p.name.startswith(".")) == \
        ["other.json"]
    assert not (library.root / ".versions" / "get-coffee").exists()  # its kept versions too


def test_an_unknown_task_is_the_daemons_not_found_error(library):
    server = AssistantServer(None, _Assistant(library.root))
    for leaf, payload in ((Leaf.DELETE, {"task": "tea"}),
                          (Leaf.RENAME, {"task": "tea", "to": "x"}),
                          (Leaf.DELETE, {"task": "../get-coffee"})):
        with pytest.raises(TeachbotError, match="no task named .*saved tasks: 'get coffee'"):
            _ask(server, leaf, payload)
    assert library.names() == ["get coffee"]


def test_a_taken_or_path_shaped_new_name_is_refused(library):
    library.save("tea", GET_COFFEE)
    server = AssistantServer(None, _Assistant(library.root))
    with pytest.raises(TeachbotError, match="a task named 'tea' already exists"):
        _ask(server, Leaf.RENAME, {"task": "get coffee", "to": "tea"})
    with pytest.raises(TeachbotError, match="shaped like a path"):
        _ask(server, Leaf.RENAME, {"task": "get coffee", "to": "../x"})
    assert library.names() == ["get coffee", "tea"]


def test_a_running_task_is_not_renamed_or_deleted(library):
    library.save("tea", GET_COFFEE)
    server = AssistantServer(None, _Assistant(library.root, State.RUNNING, "get coffee"))
    for leaf, payload in ((Leaf.DELETE, {"task": "get coffee"}),
                          (Leaf.RENAME, {"task": "get coffee", "to": "x"})):
        with pytest.raises(AssistantError, match="'get coffee' is running; stop it first"):
            _ask(server, leaf, payload)
    assert _ask(server, Leaf.DELETE, {"task": "tea"})[2]["tasks"] == ["get coffee"]


def test_operators_rename_and_delete_and_viewers_do_not():
    from api.security import SERVE, Action, Role, allows

    for leaf in (Leaf.RENAME, Leaf.DELETE):
        key = assistant_key("teachbot", leaf)
        assert allows(Role.OPERATOR, Action.QUERY, key)
        assert not allows(Role.VIEWER, Action.QUERY, key)
        assert all(allows(Role.ASSISTANT, action, key) for action in SERVE)
        assert not allows(Role.OPERATOR, Action.DECLARE_QUERYABLE, key)
