"""The instruction-graph builder (§3.2, Algorithms 1-2): steps in, a `Graph` out.

The dialogue calls one method per understood instruction. Blocks (if / else, while, do-while)
nest to any depth, kept on a stack as in Algorithm 2. Instead of the paper's single
`v_current`, the builder keeps a list of "open ends" (vertex, child slot): every place the next
vertex must be linked from. After an if/else there are two (the ends of both branches), after a
loop one (the Conditional's false edge), so the next vertex is joined to all of them at once.

- if / else: a Conditional; its true edge leads into the if branch, its false edge into the
  else branch (or, without an else, to whatever follows the block).
- while: the Conditional heads the loop; a GoTo at the end of the body points back to it; the
  false edge leads to whatever follows the loop (Figure 2).
- do-while: the Conditional comes after the body; its true edge goes to a GoTo that jumps to
  the body's first vertex, so the body always runs once; the false edge leads on.
- load (§3.3): the saved graph is appended at the open ends, IDs renumbered, so that a library
  of subtasks composes; the loaded task's ends become the new open ends.

The builder is event-sourced: it keeps the list of operations, so `undo()` rebuilds without
the last one (the paper has no undo; users ask for it). Mutation stays inside this module; the
result of `build()` is the frozen data model of `graph/vertices.py`.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from enum import StrEnum

from api.errors import BuildError
from graph.vertices import (Action, Condition, Conditional, Do, DoUntil, GoTo, Graph, Move,
                            Vertex, VertexType)


class BlockKind(StrEnum):
    """Which block is innermost, and in the if's case which branch: for the dialogue's prompts."""

    IF = "if"  # the true branch of an if
    ELSE = "else"  # the other case
    WHILE = "while"
    DO = "do"  # a do-while body, closed by "do while CONDITION"


@dataclass(frozen=True)
class OpenBlock:
    """The innermost open block: its kind, its condition (None for a do body), its vertex."""

    kind: BlockKind
    condition: Condition | None
    vertex: int | None  # the Conditional's id; for a do body, its first vertex (None if empty)


@dataclass
class _Frame:
    kind: BlockKind
    condition: Condition | None = None
    conditional: int | None = None  # id of the Conditional (if / while)
    first: int | None = None  # do: the body's first vertex
    then_ends: list[tuple[int, int]] = field(default_factory=list)  # if: ends of the if branch


@dataclass(frozen=True)
class _Op:
    name: str
    args: tuple = ()


class GraphBuilder:
    """Builds an instruction graph one step at a time; see the module docstring."""

    def __init__(self, name: str | None = None) -> None:
        self.name = name
        self._ops: list[_Op] = []
        self._reset()

    # --- state ---------------------------------------------------------------------------

    def _reset(self) -> None:
        self._vertices: list[dict] = []  # {"type", "action", "until", "condition", "children"}
        self._open: list[tuple[int, int]] = []  # (vertex id, child slot) the next vertex fills
        self._stack: list[_Frame] = []

    @property
    def depth(self) -> int:
        """How many blocks are open."""
        return len(self._stack)

    @property
    def innermost(self) -> OpenBlock | None:
        """The innermost open block, or None at the top level."""
        if not self._stack:
            return None
        frame = self._stack[-1]
        vertex = frame.first if frame.kind == BlockKind.DO else frame.conditional
        return OpenBlock(frame.kind, frame.condition, vertex)

    @property
    def blocks(self) -> tuple[OpenBlock, ...]:
        """Every open block, outermost first."""
        return tuple(OpenBlock(f.kind, f.condition,
                               f.first if f.kind == BlockKind.DO else f.conditional)
                     for f in self._stack)

    @property
    def steps(self) -> int:
        """How many operations (steps) have been taken; `undo()` removes the last."""
        return len(self._ops)

    def __len__(self) -> int:
        return len(self._vertices)

    # --- linking -------------------------------------------------------------------------

    def _new(self, record: dict) -> int:
        """Add a vertex, join every open end to it, and return its id."""
        vertex_id = len(self._vertices)
        self._vertices.append(record)
        self._join_open_ends(vertex_id)
        return vertex_id

    def _join_open_ends(self, vertex_id: int) -> None:
        """Link every open end to `vertex_id`; it is the first vertex of any do body still empty."""
        for source, slot in self._open:
            self._vertices[source]["children"][slot] = vertex_id
        for frame in self._stack:
            if frame.kind == BlockKind.DO and frame.first is None:
                frame.first = vertex_id

    # --- public operations (each one is a step) ------------------------------------------

    def add_action(self, action: Action, until: Condition | None = None) -> int:
        """Algorithm 1: a Do vertex, or a DoUntil when `until` is given. Returns its id."""
        if until is not None and not isinstance(action, Move):
            raise BuildError(f"only a move can be closed-loop, not {action!r}")
        return self._do("add_action", action, until)

    def begin_if(self, condition: Condition) -> int:
        """Algorithm 2, beginConditional: a Conditional; the steps that follow are its if branch."""
        return self._do("begin_if", condition)

    def begin_else(self) -> None:
        """Close the if branch and open the other case (the Conditional's false edge)."""
        self._do("begin_else")

    def end_if(self) -> None:
        """Close the innermost if (from its if branch or its other case)."""
        self._do("end_if")

    def begin_while(self, condition: Condition) -> int:
        """A Conditional heading a loop; the steps that follow are its body."""
        return self._do("begin_while", condition)

    def end_while(self) -> int:
        """Close the innermost while: a GoTo back to its Conditional. Returns the GoTo's id."""
        return self._do("end_while")

    def begin_do(self) -> None:
        """Open a do-while body; no vertex until its first step."""
        self._do("begin_do")

    def end_do_while(self, condition: Condition) -> int:
        """Close the innermost do body with its condition. Returns the Conditional's id."""
        return self._do("end_do_while", condition)

    def end(self) -> None:
        """Close the innermost block of any kind (an if with or without its other case, a while)."""
        if not self._stack:
            raise BuildError("there is no open block to end")
        kind = self._stack[-1].kind
        if kind == BlockKind.DO:
            raise BuildError("a do loop ends with its condition: do while CONDITION")
        if kind == BlockKind.WHILE:
            self.end_while()
        else:
            self.end_if()

    def append(self, graph: Graph) -> int | None:
        """§3.3 Load: append a saved graph at the open ends (union plus one edge, IDs renumbered).

        Returns the id the loaded start vertex gets here (None for an empty graph).
        """
        return self._do("append", graph)

    def close_all(self) -> None:
        """Close every open block ("Stop"). An open do body without a condition runs once."""
        while self._stack:
            if self._stack[-1].kind == BlockKind.DO:
                self._do("drop_do")
            else:
                self.end()

    def undo(self) -> bool:
        """Remove the last step (rebuilding from the others). False when there is none."""
        if not self._ops:
            return False
        ops = self._ops[:-1]
        self._ops = []
        self._reset()
        for op in ops:
            self._do(op.name, *op.args)
        return True

    @property
    def last_op(self) -> tuple[str, tuple] | None:
        """The last step as (operation name, arguments), e.g. ("add_action", (move, None))."""
        return (self._ops[-1].name, self._ops[-1].args) if self._ops else None

    def copy(self) -> GraphBuilder:
        """An independent builder in the same state (for saving a closed copy mid-dialogue)."""
        twin = GraphBuilder(self.name)
        twin._ops = list(self._ops)
        twin._vertices = copy.deepcopy(self._vertices)
        twin._open = list(self._open)
        twin._stack = copy.deepcopy(self._stack)
        return twin

    def build(self, close: bool = False) -> Graph:
        """The graph so far; open ends lead to None (end of task). With `close`, the graph as
        it would be after `close_all()`, leaving this builder as it is."""
        if close and self._stack:
            twin = self.copy()
            twin.close_all()
            return twin.build()
        vertices = tuple(_freeze(i, r) for i, r in enumerate(self._vertices))
        return Graph(vertices, 0 if vertices else None, self.name)

    # --- the operations themselves -------------------------------------------------------

    def _do(self, name: str, *args):
        result = getattr(self, "_op_" + name)(*args)  # raises BuildError before any change
        self._ops.append(_Op(name, args))
        return result

    def _top(self, *kinds: BlockKind) -> _Frame:
        if not self._stack or self._stack[-1].kind not in kinds:
            inner = self._stack[-1].kind.value if self._stack else "none"
            wanted = " or ".join(k.value for k in kinds)
            raise BuildError(f"the innermost open block is {inner}, not {wanted}")
        return self._stack[-1]

    def _op_add_action(self, action: Action, until: Condition | None) -> int:
        vertex_type = VertexType.DO if until is None else VertexType.DO_UNTIL
        vertex_id = self._new({"type": vertex_type, "action": action, "until": until,
                               "children": [None]})
        self._open = [(vertex_id, 0)]
        return vertex_id

    def _conditional(self, condition: Condition) -> int:
        return self._new({"type": VertexType.CONDITIONAL, "condition": condition,
                          "children": [None, None]})

    def _op_begin_if(self, condition: Condition) -> int:
        vertex_id = self._conditional(condition)
        self._stack.append(_Frame(BlockKind.IF, condition, vertex_id))
        self._open = [(vertex_id, 0)]
        return vertex_id

    def _op_begin_else(self) -> None:
        frame = self._top(BlockKind.IF)
        frame.kind = BlockKind.ELSE
        frame.then_ends = self._open
        self._open = [(frame.conditional, 1)]

    def _op_end_if(self) -> None:
        frame = self._top(BlockKind.IF, BlockKind.ELSE)
        self._stack.pop()
        if frame.kind == BlockKind.IF:  # no other case: the false edge leads past the block
            self._open = self._open + [(frame.conditional, 1)]
        else:
            self._open = frame.then_ends + self._open

    def _op_begin_while(self, condition: Condition) -> int:
        vertex_id = self._conditional(condition)
        self._stack.append(_Frame(BlockKind.WHILE, condition, vertex_id))
        self._open = [(vertex_id, 0)]
        return vertex_id

    def _op_end_while(self) -> int:
        frame = self._top(BlockKind.WHILE)
        self._stack.pop()
        goto = self._new({"type": VertexType.GOTO, "children": [frame.conditional]})
        # Algorithm 2 line 11 sets child[1] to the body's last vertex; the text and Figure 2 mean
        # the false edge leads to whatever follows the loop, so it stays open here.
        self._open = [(frame.conditional, 1)]
        return goto

    def _op_begin_do(self) -> None:
        self._stack.append(_Frame(BlockKind.DO))

    def _op_end_do_while(self, condition: Condition) -> int:
        frame = self._top(BlockKind.DO)
        self._stack.pop()
        conditional = self._conditional(condition)  # an empty body: the loop is the test itself
        first = frame.first if frame.first is not None else conditional
        self._open = [(conditional, 0)]
        self._new({"type": VertexType.GOTO, "children": [first]})
        self._open = [(conditional, 1)]
        return conditional

    def _op_drop_do(self) -> None:
        self._top(BlockKind.DO)
        self._stack.pop()  # the body stays as a plain sequence

    def _op_append(self, graph: Graph) -> int | None:
        if graph.start is None or not graph.vertices:
            return None
        offset = len(self._vertices)
        ends: list[tuple[int, int]] = []
        start = graph.start + offset
        for vertex in graph.vertices:
            record = _thaw(vertex)
            record["children"] = [None if c is None else c + offset for c in record["children"]]
            for slot, child in enumerate(record["children"]):
                if child is None:
                    ends.append((vertex.id + offset, slot))
            self._vertices.append(record)
        self._join_open_ends(start)  # the one extra edge of §3.3: to the loaded task's start
        self._open = ends
        return start


def _thaw(vertex: Vertex) -> dict:
    record: dict = {"type": vertex.type, "children": list(vertex.children)}
    if isinstance(vertex, (Do, DoUntil)):
        record["action"] = vertex.action
        record["until"] = vertex.until if isinstance(vertex, DoUntil) else None
    elif isinstance(vertex, Conditional):
        record["condition"] = vertex.condition
    return record


def _freeze(vertex_id: int, record: dict) -> Vertex:
    children = tuple(record["children"])
    kind = record["type"]
    if kind == VertexType.DO:
        return Do(vertex_id, record["action"], children)
    if kind == VertexType.DO_UNTIL:
        return DoUntil(vertex_id, record["action"], record["until"], children)
    if kind == VertexType.CONDITIONAL:
        return Conditional(vertex_id, record["condition"], children)
    return GoTo(vertex_id, children)
