"""Property tests (hypothesis) over random, well-nested command programs (§3.2-3.3).

A program is a tree of statements: actions (Do / DoUntil), if / else, while, do-while, loads of
saved subgraphs; nested to depth 4. It is flattened to GraphBuilder calls, possibly cut short
("Stop" mid-way closes every open block), with random undos. The built graph must validate,
round-trip through the task file format unchanged, reach every vertex from the start, and give
every loop a way out.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from graph import limits
from graph.builder import GraphBuilder
from graph.store import TaskLibrary, dumps, loads
from graph.validate import problems
from graph.vertices import (Condition, Conditional, Do, DoUntil, GoTo, Graph, Move, Predicate,
                            Say, Shutdown)

SETTINGS = settings(max_examples=200, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
UNDO_SETTINGS = settings(SETTINGS, max_examples=100)  # undo replays the steps: keep it quick
MAX_DEPTH = 4

# Values anywhere in the task language's ranges (graph/limits.py; graph/store.py refuses others).
half_diagonal_m = limits.MAX_MOVE_DISTANCE_M / math.sqrt(2)  # any (dx, dy) within it is in range
distance = st.floats(min_value=-half_diagonal_m, max_value=half_diagonal_m)
rotation = st.floats(min_value=-limits.MAX_MOVE_ROTATION_RAD,
                     max_value=limits.MAX_MOVE_ROTATION_RAD)
speed = st.floats(min_value=0.01, max_value=limits.SPEED_CAP_MPS.high)
turn_rate = st.floats(min_value=0.01, max_value=limits.TURN_RATE_CAP_RADPS.high)
moves = st.builds(Move, distance, distance, rotation, speed, turn_rate)
printable = st.characters(blacklist_categories=tuple(limits.UNPRINTABLE_CATEGORIES))
actions = st.one_of(moves, st.builds(Say, st.text(printable, max_size=40)), st.just(Shutdown()))
VALUE_RANGES = {Predicate.DISTANCE: limits.LANDMARK_DISTANCE_M,
                Predicate.ANGLE: limits.LANDMARK_ANGLE_RAD}


@st.composite
def conditions(draw) -> Condition:
    predicate = draw(st.sampled_from(list(Predicate)))
    allowed = VALUE_RANGES.get(predicate)
    value = draw(st.floats(allowed.low, allowed.high)) if allowed else None
    return Condition(draw(st.integers(0, int(limits.LANDMARK_ID.high))), predicate, value,
                     draw(st.booleans()))


# --- programs -------------------------------------------------------------------------------

@dataclass(frozen=True)
class Act:
    action: object
    until: Condition | None


@dataclass(frozen=True)
class If:
    condition: Condition
    then: tuple
    other: tuple | None  # None: no else; () an empty other case
    close_with_end: bool  # "end" instead of "end if"


@dataclass(frozen=True)
class While:
    condition: Condition
    body: tuple
    close_with_end: bool


@dataclass(frozen=True)
class DoWhile:
    body: tuple
    condition: Condition


@dataclass(frozen=True)
class Load:
    graph: Graph  # a saved task: built from a smaller program, saved and read back


@st.composite
def act(draw) -> Act:
    action = draw(actions)
    until = draw(st.none() | conditions()) if isinstance(action, Move) else None
    return Act(action, until)


def block(depth: int):
    """A list of statements; blocks nest until `depth` reaches MAX_DEPTH."""
    statement = act()
    if depth < MAX_DEPTH:
        inner = st.deferred(lambda: block(depth + 1))
        statement = st.one_of(
            act(), act(),
            st.builds(If, conditions(), inner, st.none() | inner, st.booleans()),
            st.builds(While, conditions(), inner, st.booleans()),
            st.builds(DoWhile, inner, conditions()),
        )
    return st.lists(statement, max_size=3 if depth else 6).map(tuple)


def flatten(program: tuple) -> list[tuple[str, tuple]]:
    """The builder calls that teach `program`, in order."""
    ops: list[tuple[str, tuple]] = []
    for statement in program:
        if isinstance(statement, Act):
            ops.append(("add_action", (statement.action, statement.until)))
        elif isinstance(statement, If):
            ops.append(("begin_if", (statement.condition,)))
            ops += flatten(statement.then)
            if statement.other is not None:
                ops.append(("begin_else", ()))
                ops += flatten(statement.other)
            ops.append(("end", ()) if statement.close_with_end else ("end_if", ()))
        elif isinstance(statement, While):
            ops.append(("begin_while", (statement.condition,)))
            ops += flatten(statement.body)
            ops.append(("end", ()) if statement.close_with_end else ("end_while", ()))
        elif isinstance(statement, DoWhile):
            ops.append(("begin_do", ()))
            ops += flatten(statement.body)
            ops.append(("end_do_while", (statement.condition,)))
        else:
            ops.append(("append", (statement.graph,)))
    return ops


def build(ops: list[tuple[str, tuple]], name: str | None = None) -> Graph:
    builder = GraphBuilder(name)
    for method, args in ops:
        getattr(builder, method)(*args)
    builder.close_all()
    return builder.build()


@st.composite
def saved_tasks(draw) -> Graph:
    """A subtask as the library holds it: built from a small program, saved, read back."""
    graph = build(flatten(draw(block(MAX_DEPTH - 2))), name="subtask")
    return loads(dumps(graph), "subtask.json")


@st.composite
def programs(draw) -> list[tuple[str, tuple]]:
    """Builder calls for a random program with loads spliced in, maybe cut short ("Stop")."""
    ops = flatten(draw(block(0)))
    for _ in range(draw(st.integers(0, 2))):
        # a load goes wherever an action could: any point of a well-nested sequence
        ops.insert(draw(st.integers(0, len(ops))), ("append", (draw(saved_tasks()),)))
    if ops and draw(st.booleans()):
        ops = ops[:draw(st.integers(0, len(ops)))]  # "Stop" mid-way: close_all() closes blocks
    return ops


# --- independent checks (not graph.validate's own code) ------------------------------------

def reachable(graph: Graph) -> set[int]:
    if graph.start is None:
        return set()
    seen, queue = {graph.start}, deque([graph.start])
    while queue:
        for child in graph[queue.popleft()].children:
            if child is not None and child not in seen:
                seen.add(child)
                queue.append(child)
    return seen


def can_finish(graph: Graph) -> set[int]:
    """Vertices from which some path reaches the end of the task (a None child)."""
    finishing = {v.id for v in graph.vertices if None in v.children}
    changed = True
    while changed:
        changed = False
        for vertex in graph.vertices:
            if vertex.id not in finishing and any(c in finishing for c in vertex.children):
                finishing.add(vertex.id)
                changed = True
    return finishing


def acyclic_without_conditionals(graph: Graph) -> bool:
    """Remove every Conditional: is what is left free of cycles (Kahn's algorithm)?"""
    kept = {v.id for v in graph.vertices if not isinstance(v, Conditional)}
    indegree = {i: 0 for i in kept}
    for i in kept:
        for child in graph[i].children:
            if child in kept:
                indegree[child] += 1
    ready = [i for i in kept if indegree[i] == 0]
    removed = 0
    while ready:
        i = ready.pop()
        removed += 1
        for child in graph[i].children:
            if child in kept:
                indegree[child] -= 1
                if indegree[child] == 0:
                    ready.append(child)
    return removed == len(kept)


def action_counts(ops: list[tuple[str, tuple]]) -> Counter:
    counts: Counter = Counter()
    for method, args in ops:
        if method == "add_action":
            counts[args] += 1
        elif method == "append":
            for vertex in args[0].vertices:
                if isinstance(vertex, DoUntil):
                    counts[(vertex.action, vertex.until)] += 1
                elif isinstance(vertex, Do):
                    counts[(vertex.action, None)] += 1
    return counts


def built_action_counts(graph: Graph) -> Counter:
    return Counter((v.action, v.until if isinstance(v, DoUntil) else None)
                   for v in graph.vertices if isinstance(v, (Do, DoUntil)))


# --- the properties -------------------------------------------------------------------------

@SETTINGS
@given(programs())
def test_built_graphs_are_valid_tasks(ops):
    """One generated program, every promise of §3.1-3.3 checked on it."""
    graph = build(ops, name="random task")
    # it validates, and save -> load gives it back unchanged
    assert problems(graph) == []
    assert loads(dumps(graph)) == graph
    assert (graph.start is None) == (len(graph) == 0)
    # every vertex is reachable from the start
    assert reachable(graph) == set(range(len(graph)))
    # every loop has a way out. From every vertex the task can still end; as only a Conditional
    # has two children, that means every cycle holds a Conditional with a branch leaving it.
    assert can_finish(graph) == set(range(len(graph)))
    assert acyclic_without_conditionals(graph)
    # no action lost or invented, and a GoTo only ever closes a loop (it jumps back)
    assert built_action_counts(graph) == action_counts(ops)
    for vertex in graph.vertices:
        if isinstance(vertex, GoTo):
            assert vertex.target <= vertex.id


@UNDO_SETTINGS
@given(programs(), st.data())
def test_undo_removes_exactly_the_last_step(ops, data):
    if not ops:
        assert GraphBuilder().undo() is False
        return
    cut = data.draw(st.integers(1, len(ops)))
    builder = GraphBuilder("t")
    for method, args in ops[:cut]:
        getattr(builder, method)(*args)
    extra = data.draw(act())  # a wrong step the user cancels
    builder.add_action(extra.action, extra.until)
    assert builder.undo() is True
    assert builder.build() == _partial(ops[:cut])
    assert builder.undo() is True
    assert builder.build() == _partial(ops[:cut - 1])


def _partial(ops: list[tuple[str, tuple]]) -> Graph:
    builder = GraphBuilder("t")
    for method, args in ops:
        getattr(builder, method)(*args)
    return builder.build()


@UNDO_SETTINGS
@given(programs(), st.data())
def test_undone_steps_leave_no_trace_in_the_finished_graph(ops, data):
    """Undo interleaved anywhere: step, undo, step again gives the graph without the undo."""
    builder = GraphBuilder("t")
    for method, args in ops:
        if data.draw(st.booleans()):
            wrong = data.draw(act())
            builder.add_action(wrong.action, wrong.until)
            builder.undo()
        getattr(builder, method)(*args)
    builder.close_all()
    assert builder.build() == build(ops, "t")


@pytest.fixture(scope="module")
def library(tmp_path_factory) -> TaskLibrary:
    """One task library for every example of the property below (saving again is the point)."""
    return TaskLibrary(tmp_path_factory.mktemp("library"))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(block(1), block(1))
def test_tasks_saved_in_the_library_compose_by_load(library, first, second):
    """§3.3: save a task, load it into another: union plus one edge, and it still validates."""
    sub = build(flatten(first))
    library.save("sub task", sub)
    loaded = library.load("sub task")
    assert loaded == Graph(sub.vertices, sub.start, "sub task")
    ops = flatten(second) + [("append", (loaded,))]
    whole = build(ops, "whole")
    assert problems(whole) == []
    assert len(whole) == len(build(flatten(second))) + len(sub)
    assert library.load("sub task") == loaded
    library.save("whole", whole)
    assert library.load("whole") == whole
