"""The task language's one codec: actions, conditions, vertices and graphs to JSON values and back.

The task file (graph/store.py), the parser's command wire format (nlu/parser.py) and the run's
trace (executor/) write and read these values here, under one set of rules: every key is
required and no other key is allowed, every number is finite and within its range
(graph/limits.py), and every text is one line of printable Unicode. Decoding raises
GraphFormatError naming the place and what is allowed, e.g.
`get-coffee.json: vertices[3].action: unknown key(s) 'code'; allowed keys are dx, dy, ...`.
The shapes, with a task file's top level, are documented in graph/store.py.
"""

from __future__ import annotations

from typing import Any

from api.errors import GraphFormatError
from graph import limits
from graph.limits import Range
from graph.validate import ARITY, validate
from graph.vertices import (Action, Condition, Conditional, Do, DoUntil, GoTo, Graph, Move,
                            Predicate, Primitive, Say, Shutdown, Vertex, VertexType)

FORMAT = "teachbot-task"
VERSION = 1

TOP_KEYS = ("format", "version", "name", "start", "vertices")
VERTEX_KEYS: dict[VertexType, tuple[str, ...]] = {
    VertexType.DO: ("id", "type", "action", "children"),
    VertexType.DO_UNTIL: ("id", "type", "action", "until", "children"),
    VertexType.CONDITIONAL: ("id", "type", "condition", "children"),
    VertexType.GOTO: ("id", "type", "children"),
}
ACTION_KEYS: dict[Primitive, tuple[str, ...]] = {
    Primitive.MOVE: ("primitive", "dx", "dy", "dtheta", "vt", "vr"),
    Primitive.SAY: ("primitive", "text"),
    Primitive.SHUTDOWN: ("primitive",),
}
CONDITION_KEYS = ("landmark", "predicate", "value", "negate")


# --- encoding ---------------------------------------------------------------------------------

def encode_action(action: Action) -> dict:
    """`{"primitive": "move", "dx": .., "dy": .., "dtheta": .., "vt": .., "vr": ..}`,
    `{"primitive": "say", "text": ..}` or `{"primitive": "shutdown"}`."""
    if isinstance(action, Move):
        return {"primitive": str(action.primitive), "dx": action.dx, "dy": action.dy,
                "dtheta": action.dtheta, "vt": action.vt, "vr": action.vr}
    if isinstance(action, Say):
        return {"primitive": str(action.primitive), "text": action.text}
    if isinstance(action, Shutdown):
        return {"primitive": str(action.primitive)}
    raise GraphFormatError(f"not an action: {limits.shown(action)}; allowed are "
                           f"{', '.join(str(p) for p in Primitive)}")


def encode_condition(condition: Condition) -> dict:
    """`{"landmark": .., "predicate": .., "value": .. or null, "negate": ..}`."""
    return {"landmark": condition.landmark, "predicate": str(condition.predicate),
            "value": condition.value, "negate": condition.negate}


def encode_vertex(vertex: Vertex) -> dict:
    """A vertex as the task file holds it: id, type, its action/until/condition, children."""
    out: dict[str, Any] = {"id": vertex.id, "type": str(vertex.type)}
    if isinstance(vertex, (Do, DoUntil)):
        out["action"] = encode_action(vertex.action)
    if isinstance(vertex, DoUntil):
        out["until"] = encode_condition(vertex.until)
    if isinstance(vertex, Conditional):
        out["condition"] = encode_condition(vertex.condition)
    out["children"] = list(vertex.children)
    return out


def encode_graph(graph: Graph) -> dict:
    """The task file's JSON object for `graph` (validated first: invalid graphs are not saved)."""
    validate(graph, "graph to save")
    data = {"format": FORMAT, "version": VERSION, "name": graph.name, "start": graph.start,
            "vertices": [encode_vertex(v) for v in graph.vertices]}
    decode_graph(data, "graph to save")  # never write what the reader would refuse
    return data


# --- decoding ---------------------------------------------------------------------------------

def decode_action(data: Any, place: str = "action", source: str = "") -> Action:
    """The action `data` describes; GraphFormatError names `source`, `place` and the rule."""
    return _Reader(source).action(data, place)


def decode_condition(data: Any, place: str = "condition", source: str = "") -> Condition:
    """The condition `data` describes; GraphFormatError names `source`, `place` and the rule."""
    return _Reader(source).condition(data, place)


def decode_vertex(data: Any, index: int, source: str = "") -> Vertex:
    """Vertex `index` of a task file (`vertices[index]`); its id must be `index`."""
    return _Reader(source).vertex(data, index)


def decode_graph(data: Any, source: str = "<task>") -> Graph:
    """The Graph a task file's JSON object describes, after checking every key and type.

    Raises GraphFormatError naming `source` and the place, e.g.
    `get-coffee.json: vertices[3].action: unknown key(s) 'code'; allowed keys are dx, dy, ...`.
    """
    reader = _Reader(source)
    top = reader.object(data, "", "the task")
    if top.get("format") != FORMAT:
        reader.fail("format", f"must be {FORMAT!r}, not {short(top.get('format'))} "
                              "(is this a teachbot task file?)")
    version = reader.integer(top.get("version"), "version", limits.FORMAT_VERSION)
    if version > VERSION:
        reader.fail("version", f"is {version}: written by a newer teachbot; this one reads "
                               f"version {VERSION}")
    reader.keys(top, TOP_KEYS, "")
    name = reader.get(top, "name", TOP_KEYS, "")
    if name is not None:
        name = reader.text(name, "name", limits.MAX_NAME_CHARS)
    raw_vertices = reader.get(top, "vertices", TOP_KEYS, "")
    if not isinstance(raw_vertices, list):
        reader.fail("vertices", f"must be a list, not {kind_of(raw_vertices)}")
    vertices = tuple(reader.vertex(raw, index) for index, raw in enumerate(raw_vertices))
    start = reader.get(top, "start", TOP_KEYS, "")
    if start is not None:
        start = reader.integer(start, "start", limits.VERTEX_ID)
    return validate(Graph(vertices=vertices, start=start, name=name), source)


class _Reader:
    """Checks one JSON value against the codec's rules, raising GraphFormatError at the first
    problem: unknown keys first, then each key's value in order (a missing key when its turn
    comes), so the first thing to fix is named."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, place: str, message: str) -> None:
        where = ": ".join(part for part in (self.source, place) if part)
        raise GraphFormatError(f"{where}: {message}" if where else message)

    def object(self, value: Any, place: str, what: str) -> dict:
        if not isinstance(value, dict):
            self.fail(place, f"{what} must be a JSON object, not {kind_of(value)}")
        return value

    def keys(self, value: dict, allowed: tuple[str, ...], place: str) -> None:
        """Refuse keys that are not in `allowed`."""
        unknown = [key for key in value if key not in allowed]
        if unknown:
            self.fail(place, f"unknown key(s) {', '.join(short(k) for k in unknown)}; "
                             f"allowed keys are {', '.join(sorted(allowed))}")

    def get(self, value: dict, key: str, allowed: tuple[str, ...], place: str) -> Any:
        """`value[key]`; a missing key is refused with every key `value` lacks."""
        if key in value:
            return value[key]
        missing = ", ".join(repr(name) for name in allowed if name not in value)
        self.fail(place, f"missing key(s) {missing}; required keys are "
                         f"{', '.join(sorted(allowed))}")

    def integer(self, value: Any, place: str, allowed: Range) -> int:
        problem = limits.range_problem(value, allowed)
        if problem:
            self.fail(place, problem)
        return value

    def number(self, value: Any, place: str, allowed: Range) -> float:
        problem = limits.range_problem(value, allowed)
        if problem:
            self.fail(place, problem)
        return float(value)

    def text(self, value: Any, place: str, limit: int = limits.MAX_TEXT_CHARS) -> str:
        if not isinstance(value, str):
            self.fail(place, f"must be a string, not {kind_of(value)}")
        problem = limits.text_problem(value, limit)
        if problem:
            self.fail(place, problem)
        return value

    def enum(self, value: Any, enum: type, place: str, what: str):
        if not isinstance(value, str) or value not in {str(member) for member in enum}:
            self.fail(place, f"unknown {what} {short(value)}; allowed are "
                             f"{', '.join(str(member) for member in enum)}")
        return enum(value)

    def vertex(self, raw: Any, index: int) -> Vertex:
        place = f"vertices[{index}]"
        raw = self.object(raw, place, "a vertex")
        vertex_type = self.enum(raw.get("type"), VertexType, f"{place}.type", "vertex type")
        allowed = VERTEX_KEYS[vertex_type]
        self.keys(raw, allowed, place)
        vertex_id = self.integer(self.get(raw, "id", allowed, place), f"{place}.id",
                                 limits.VERTEX_ID)
        if vertex_id != index:
            self.fail(f"{place}.id", f"is {vertex_id}; ids must be 0..n-1 in order, so this "
                                     f"one must be {index}")
        children = self.children(self.get(raw, "children", allowed, place), vertex_type, place)
        if vertex_type is VertexType.DO:
            return Do(vertex_id, self.action(self.get(raw, "action", allowed, place),
                                             f"{place}.action"), children)
        if vertex_type is VertexType.DO_UNTIL:
            action = self.action(self.get(raw, "action", allowed, place), f"{place}.action")
            if not isinstance(action, Move):
                self.fail(f"{place}.action.primitive", "a DoUntil vertex needs a move action, "
                                                       f"not {action.primitive}")
            until = self.condition(self.get(raw, "until", allowed, place), f"{place}.until")
            return DoUntil(vertex_id, action, until, children)
        if vertex_type is VertexType.CONDITIONAL:
            condition = self.get(raw, "condition", allowed, place)
            return Conditional(vertex_id, self.condition(condition, f"{place}.condition"),
                               children)
        return GoTo(vertex_id, children)

    def children(self, value: Any, vertex_type: VertexType, place: str) -> tuple:
        place = f"{place}.children"
        if not isinstance(value, list):
            self.fail(place, f"must be a list, not {kind_of(value)}")
        if len(value) != ARITY[vertex_type]:
            self.fail(place, f"a {vertex_type} vertex has exactly {ARITY[vertex_type]} "
                             f"child(ren), this one has {len(value)}")
        for slot, child in enumerate(value):
            if child is not None:
                self.integer(child, f"{place}[{slot}]", limits.VERTEX_ID)
        return tuple(value)

    def action(self, raw: Any, place: str) -> Action:
        raw = self.object(raw, place, "an action")
        primitive = self.enum(raw.get("primitive"), Primitive, f"{place}.primitive", "primitive")
        allowed = ACTION_KEYS[primitive]
        self.keys(raw, allowed, place)
        if primitive is Primitive.MOVE:
            move = Move(**{key: self.number(self.get(raw, key, allowed, place), f"{place}.{key}",
                                            ranges)
                           for key, ranges in limits.MOVE_RANGES.items()})
            problem = limits.move_problem(move)
            if problem:
                self.fail(f"{place}.{problem[0]}", problem[1])
            return move
        if primitive is Primitive.SAY:
            return Say(self.text(self.get(raw, "text", allowed, place), f"{place}.text"))
        return Shutdown()

    def condition(self, raw: Any, place: str) -> Condition:
        raw = self.object(raw, place, "a condition")
        allowed = CONDITION_KEYS
        self.keys(raw, allowed, place)
        landmark = self.integer(self.get(raw, "landmark", allowed, place), f"{place}.landmark",
                                limits.LANDMARK_ID)
        predicate = self.enum(self.get(raw, "predicate", allowed, place), Predicate,
                              f"{place}.predicate", "predicate")
        value = self.get(raw, "value", allowed, place)
        if predicate in limits.VALUE_RANGES:
            value = self.number(value, f"{place}.value", limits.VALUE_RANGES[predicate])
        elif value is not None:
            self.fail(f"{place}.value", f"a {predicate} condition has no value; use null")
        negate = self.get(raw, "negate", allowed, place)
        if not isinstance(negate, bool):
            self.fail(f"{place}.negate", f"must be true or false, not {kind_of(negate)}")
        return Condition(landmark, predicate, value, negate)


def kind_of(value: Any) -> str:
    """A value's JSON kind for an error message, with short values shown."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return f"the number {limits.shown(value)}"
    return limits.shown(value, limit=60)


def short(value: Any, limit: int = 60) -> str:
    """`repr(value)`, cut to `limit` characters for an error message."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."
