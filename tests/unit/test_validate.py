"""Bad task files: malformed, truncated and hostile files are rejected with a message
naming the file and the place, and nothing in them is ever executed (§3.3, no `eval`)."""

from __future__ import annotations

import pytest

from api.errors import GraphFormatError
from graph.store import MAX_FILE_BYTES, loads, read_task
from graph.validate import loops, problems, validate
from graph.vertices import (Condition, Conditional, Do, DoUntil, GoTo, Graph, Move, Predicate,
                            Say, Shutdown)

from paths import BAD_TASKS as BAD

MARKER = "teachbot-pwned-marker"  # the hostile fixtures' code would create this file

# fixture file -> the place and message its error must contain
EXPECTED = {
    "code-string-in-action.json": "vertices[3].action: unknown key(s) 'code'; allowed keys are "
                                  "dtheta, dx, dy, primitive, vr, vt",
    "primitive-eval.json": "vertices[5].action.primitive: unknown primitive 'eval'; allowed are "
                           "move, say, shutdown",
    "vertex-type-code.json": "vertices[2].type: unknown vertex type",
    "top-level-exec-key.json": "unknown key(s) 'exec'; allowed keys are format, name, start, "
                               "version, vertices",
    "missing-key.json": "vertices[4].condition: missing key(s) 'negate'",
    "bool-as-number.json": "vertices[2].action.dx: must be a number, not the boolean true",
    "string-id.json": "vertices[1].id: must be an integer, not the string '1'",
    "unknown-predicate.json": "vertices[4].condition.predicate: unknown predicate 'smells'; "
                              "allowed are visible, distance, angle, facing",
    "wrong-arity.json": "vertices[4].children: a Conditional vertex has exactly 2 child(ren), "
                        "this one has 1",
    "dangling-edge.json": "vertices[3].children[0]: dangling edge to vertex 9",
    "ids-out-of-order.json": "vertices[1].id: is 2; ids must be 0..n-1 in order",
    "unreachable.json": "vertices[6]: unreachable from the start vertex 0",
    "cycle-without-conditional.json": "the loop through vertices 2, 3, 4 has no way out",
    "loop-without-exit.json": "the loop through vertices 4, 5, 6 has no way out",
    "goto-null.json": "vertices[7].children[0]: a GoTo vertex must point at a vertex, not null",
    "dountil-say.json": "vertices[0].action.primitive: a DoUntil vertex needs a move action",
    "value-on-visible.json": "vertices[4].condition.value: a visible condition has no value",
    "negative-speed.json": "vertices[2].action.vt: -0.5 is out of range; allowed: 0 to 2 m/s",
    "too-new-version.json": "version: is 2: written by a newer teachbot; this one reads version 1",
    "wrong-format.json": "format: must be 'teachbot-task'",
    "start-missing-vertex.json": "start: vertex 7 does not exist",
    "vertices-not-list.json": "vertices: must be a list, not an object",
    "nan.json": "vertices[0].action.dx: NaN is not allowed; numbers must be finite",
    "infinity.json": "vertices[0].action.dx: the number 1e999 is too large; numbers must be "
                     "finite (at most about 1.8e308); allowed: -100 to 100 m",
    "duplicate-key.json": "duplicate key 'id'; each key may appear once in an object",
    "truncated.json": "truncated JSON (it ends too early)",
    "not-json.json": "not valid JSON",
    "not-object.json": "the task must be a JSON object, not a list",
    "empty.json": "the file is empty",
    "deep-nesting.json": "JSON nested too deeply",
    "not-utf8.json": "not UTF-8 text",
    # numbers out of their ranges (graph/limits.py)
    "huge-integer.json": "vertices[2].action.dx: the number 1111111...111 (400 digits) is too "
                         "large; numbers must be finite (at most about 1.8e308); allowed: -100 "
                         "to 100 m",
    "huge-landmark.json": "vertices[4].condition.landmark: the number 3333333...333 (400 digits) "
                          "is too large; numbers must be finite (at most about 1.8e308); "
                          "allowed: 0 to 999",
    "move-too-far.json": "vertices[2].action.dx: 150.0 is out of range; allowed: -100 to 100 m",
    "diagonal-too-far.json": "vertices[2].action.dx: the displacement (dx, dy) is 113.137 m; "
                             "allowed: at most 100 m",
    "turn-too-far.json": "vertices[3].action.dtheta: 100.0 is out of range; allowed: -25.1327 "
                         "to 25.1327 rad",
    "speed-too-high.json": "vertices[2].action.vt: 50.0 is out of range; allowed: 0 to 2 m/s",
    "zero-speed-move.json": "vertices[2].action.vt: is 0 m/s but the move goes somewhere; "
                            "allowed: above 0 m/s",
    "landmark-out-of-range.json": "vertices[4].condition.landmark: 5000 is out of range; "
                                  "allowed: 0 to 999",
    "float-landmark.json": "vertices[4].condition.landmark: must be an integer, not 3.0; "
                           "allowed: 0 to 999",
    "distance-out-of-range.json": "vertices[0].until.value: 1000.0 is out of range; allowed: 0 "
                                  "to 100 m",
    "angle-out-of-range.json": "vertices[1].until.value: 4.0 is out of range; allowed: 0 to "
                               "3.14159 rad",
    # text that is not one line of printable Unicode
    "lone-surrogate.json": "vertices[5].action.text: a string holds a lone surrogate U+D800 at "
                           "character 13; it is not Unicode text",
    "control-character.json": "vertices[5].action.text: holds the control character U+001B at "
                              "character 0; allowed: one line of printable Unicode text",
    "newline-in-name.json": "name: holds the control character U+000A at character 3",
}


def test_every_fixture_has_an_expectation():
    on_disk = {p.name for p in BAD.glob("*.json") if not p.name.startswith("_")}
    assert on_disk == set(EXPECTED)


def test_the_control_file_is_valid():
    """The bad fixtures are mutations of this file, so each is bad for exactly its own reason."""
    graph = read_task(BAD / "_control-valid.json")
    assert len(graph) == 7 and graph.name == "get coffee"


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_bad_file_is_rejected_naming_file_and_place(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # where the hostile code would drop its marker
    path = BAD / name
    with pytest.raises(GraphFormatError) as caught:
        read_task(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: "), message
    assert EXPECTED[name] in message
    assert not (tmp_path / MARKER).exists()


def test_hostile_code_is_never_run_even_when_it_is_valid_say_text(tmp_path, monkeypatch):
    """Code inside a say text is only words to speak: it loads, and nothing runs."""
    monkeypatch.chdir(tmp_path)
    code = f"__import__('os').system('touch {MARKER}')"
    text = (BAD / "_control-valid.json").read_text().replace(
        "I would like to order a cup of coffee", code.replace("'", "\\u0027"))
    graph = loads(text, "hostile.json")
    assert graph[5].action == Say(code)
    assert not (tmp_path / MARKER).exists()


def test_huge_file_is_refused_before_reading(tmp_path):
    path = tmp_path / "huge.json"
    with open(path, "wb") as file:
        file.truncate(MAX_FILE_BYTES + 1)  # sparse: no 10 MB written
    with pytest.raises(GraphFormatError, match=r"huge\.json: the file is \d+ bytes; task files are "
                                                r"limited to 10485760 bytes"):
        read_task(path)


def test_directory_is_not_a_task(tmp_path):
    with pytest.raises(GraphFormatError, match="is a directory"):
        read_task(tmp_path)


def test_absurdly_long_integer_is_a_format_error():
    text = (BAD / "_control-valid.json").read_text().replace('"landmark": 3', '"landmark": '
                                                             + "9" * 5000)
    with pytest.raises(GraphFormatError, match="x.json: "):
        loads(text, "x.json")


def test_a_source_names_the_file_in_messages_from_loads():
    with pytest.raises(GraphFormatError, match=r"^my-task\.json: not valid JSON"):
        loads("{nope", "my-task.json")


# --- structural checks on Graph values, as the builder's graphs are checked ------------------

FWD = Move(dx=1.0)
SEEN = Condition(3, Predicate.VISIBLE)


def test_valid_while_loop_has_one_loop_with_a_way_out():
    graph = Graph((Conditional(0, SEEN, (1, None)), Do(1, FWD, (2,)), GoTo(2, (0,))), start=0)
    assert validate(graph) is graph
    assert loops(graph) == [{0, 1, 2}]


def test_self_loop_goto_is_a_loop_with_no_way_out():
    graph = Graph((Do(0, FWD, (1,)), GoTo(1, (1,))), start=0)
    assert problems(graph) == ["vertices[1]: the loop through vertices 1 has no way out (it needs "
                               "a Conditional with a branch that leaves the loop)"]


def test_conditional_whose_both_branches_stay_in_the_loop_is_refused():
    graph = Graph((Conditional(0, SEEN, (1, 2)), GoTo(1, (0,)), GoTo(2, (0,))), start=0)
    with pytest.raises(GraphFormatError, match="^t: vertices.0.: the loop through vertices 0, 1, 2"):
        validate(graph, "t")


def test_empty_graph_is_valid_only_with_null_start():
    assert problems(Graph()) == []
    assert problems(Graph(start=0)) == ["start: is 0 but the graph has no vertices (use null)"]


def test_nonempty_graph_needs_a_start():
    assert problems(Graph((Do(0, Shutdown()),), start=None)) == [
        "start: must be a vertex id 0..0, not None"]


def test_wrong_arity_in_code_built_graph():
    graph = Graph((Conditional(0, SEEN, (None,)),), start=0)
    assert problems(graph) == ["vertices[0].children: a Conditional vertex has exactly 2 "
                               "child(ren), this one has 1"]


def test_dountil_with_say_in_code_built_graph():
    graph = Graph((DoUntil(0, Say("hi"), SEEN),), start=0)
    assert problems(graph) == ["vertices[0].action: a DoUntil vertex needs a move action, not Say"]


def test_many_problems_are_counted_in_the_message():
    graph = Graph((Do(0, FWD, (7,)), Do(1, FWD, (8,))), start=0)
    with pytest.raises(GraphFormatError, match=r"vertex 7, .* \(and 1 more problem\(s\)\)"):
        validate(graph)


def test_long_straight_task_does_not_overflow_the_stack():
    n = 20_000
    graph = Graph(tuple(Do(i, FWD, (i + 1 if i + 1 < n else None,)) for i in range(n)), start=0)
    assert problems(graph) == []
    looped = Graph((Conditional(0, SEEN, (1, None)),)
                   + tuple(Do(i, FWD, (i + 1,)) for i in range(1, n))
                   + (GoTo(n, (0,)),), start=0)
    assert problems(looped) == [] and loops(looped) == [set(range(n + 1))]
