"""The blocks of an instruction graph: the nested steps a user taught, read back off the vertices.

The builder (graph/builder.py) flattens nested blocks into vertices and edges (§3.2, Figure 2);
`blocks()` undoes that, so a task can be described step by step (graph/describe.py) and edited
by step number (graph/edit.py):

- a Do or DoUntil vertex is an `Act`;
- a Conditional that a GoTo jumps back to is the head of a `While`: its true edge leads into the
  body, which ends at that GoTo, its false edge leads on;
- a Conditional whose true edge is the only way into a GoTo that jumps back to an earlier vertex
  closes a `DoWhile`: the body runs from the GoTo's target up to the Conditional;
- any other Conditional is an `If`: both branches run up to the vertex where they meet again
  (the Conditional's immediate post-dominator), which is where the sequence goes on.

A graph that is not made of blocks (a hand-written task file whose GoTo jumps into the middle of
something) still reads: where a walk meets a vertex it has already placed, the sequence ends in a
`Jump` to it. `build()` turns blocks back into a graph through the builder; for every graph the
builder makes, `build(blocks(graph))` is the same graph.
"""

from __future__ import annotations

from dataclasses import dataclass

from graph.builder import GraphBuilder
from graph.vertices import Action, Condition, Conditional, Do, DoUntil, GoTo, Graph


@dataclass(frozen=True)
class Act:
    """One action (a Do or DoUntil vertex)."""

    vertex: int | None  # its id in the graph it was read from (None: not in a graph yet)
    action: Action
    until: Condition | None = None


@dataclass(frozen=True)
class If:
    vertex: int | None  # the Conditional
    condition: Condition
    then: tuple[Block, ...] = ()
    other: tuple[Block, ...] = ()


@dataclass(frozen=True)
class While:
    vertex: int | None  # the Conditional heading the loop
    condition: Condition
    body: tuple[Block, ...] = ()


@dataclass(frozen=True)
class DoWhile:
    vertex: int | None  # the Conditional closing the loop
    condition: Condition
    body: tuple[Block, ...] = ()


@dataclass(frozen=True)
class Jump:
    """A jump that closes no block (only in graphs not made of blocks): go on at `target`."""

    vertex: int | None  # the GoTo, or None when the walk simply met a vertex placed before
    target: int


@dataclass(frozen=True)
class Subtask:
    """A run of steps that is a saved task loaded here (§3.3), found by `graph/describe.py`."""

    name: str
    body: tuple[Block, ...]
    vertex: int | None = None


Block = Act | If | While | DoWhile | Jump | Subtask


def blocks(graph: Graph) -> tuple[Block, ...]:
    """The graph's top-level sequence of blocks (empty for an empty graph)."""
    if graph.start is None or not graph.vertices:
        return ()
    return tuple(_Reader(graph).sequence(graph.start, None))


def build(sequence: tuple[Block, ...] | list[Block], name: str | None = None) -> Graph:
    """The graph the builder makes from `sequence` (BuildError for a `Jump`, which no block
    makes)."""
    builder = GraphBuilder(name)
    _teach(builder, sequence)
    return builder.build()


def same_steps(a: tuple[Block, ...], b: tuple[Block, ...]) -> bool:
    """True when two sequences teach the same steps, wherever their vertices are."""
    return _key(a) == _key(b)


def walk(sequence: tuple[Block, ...]):
    """Every block in `sequence`, nested ones included, in the order they are described."""
    for block in sequence:
        if isinstance(block, DoWhile):
            yield from walk(block.body)
            yield block
            continue
        yield block
        if isinstance(block, If):
            yield from walk(block.then)
            yield from walk(block.other)
        elif isinstance(block, (While, Subtask)):
            yield from walk(block.body)


# --- reading blocks off the vertices ----------------------------------------------------------

class _Reader:
    def __init__(self, graph: Graph):
        self.graph = graph
        self.ipdom = post_dominators(graph)
        self.while_ends: dict[int, int] = {}  # a while's Conditional -> its GoTo
        self.do_ends: dict[int, list[int]] = {}  # a do body's first vertex -> its Conditionals
        self.do_gotos: dict[int, int] = {}  # a do-while's Conditional -> its GoTo
        into: dict[int, list[tuple[int, int]]] = {}
        for vertex in graph.vertices:
            for slot, child in enumerate(vertex.children):
                if child is not None:
                    into.setdefault(child, []).append((vertex.id, slot))
        for vertex in graph.vertices:
            if not isinstance(vertex, GoTo):
                continue
            sources = into.get(vertex.id, [])
            closer = graph[sources[0][0]] if len(sources) == 1 else None
            if isinstance(closer, Conditional) and sources[0][1] == 0 \
                    and vertex.target != closer.id:
                self.do_ends.setdefault(vertex.target, []).append(closer.id)
                self.do_gotos[closer.id] = vertex.id
            elif isinstance(graph[vertex.target], Conditional):
                self.while_ends.setdefault(vertex.target, vertex.id)
        for ends in self.do_ends.values():
            ends.sort(reverse=True)  # the outermost loop closes last: the largest id
        self.placed: set[int] = set()
        self.open_dos: set[int] = set()

    def sequence(self, start: int | None, stop: int | None) -> list[Block]:
        out: list[Block] = []
        at = start
        while at is not None and at != stop:
            loops = [c for c in self.do_ends.get(at, ()) if c not in self.open_dos]
            if loops and at not in self.placed:
                closer = loops[0]
                self.open_dos.add(closer)
                body = self.sequence(at, closer)
                self.open_dos.discard(closer)
                conditional = self.graph[closer]
                self.placed.update((closer, self.do_gotos[closer]))
                out.append(DoWhile(closer, conditional.condition, tuple(body)))
                at = conditional.children[1]
                continue
            if at in self.placed:
                out.append(Jump(None, at))
                break
            vertex = self.graph[at]
            self.placed.add(at)
            if isinstance(vertex, (Do, DoUntil)):
                out.append(Act(at, vertex.action, vertex.until if isinstance(vertex, DoUntil)
                               else None))
                at = vertex.children[0]
            elif isinstance(vertex, GoTo):
                out.append(Jump(at, vertex.target))
                break
            elif at in self.while_ends:
                goto = self.while_ends[at]
                body = self.sequence(vertex.children[0], goto)
                self.placed.add(goto)
                out.append(While(at, vertex.condition, tuple(body)))
                at = vertex.children[1]
            else:
                meet = self.ipdom.get(at)
                then = self.sequence(vertex.children[0], meet)
                other = self.sequence(vertex.children[1], meet)
                out.append(If(at, vertex.condition, tuple(then), tuple(other)))
                at = meet
        return out


def post_dominators(graph: Graph) -> dict[int, int | None]:
    """Each vertex's immediate post-dominator: the first vertex every path from it to the end of
    the task passes through (None: the end itself). Vertices that cannot reach the end are left
    out. Cooper, Harvey and Kennedy's iterative algorithm on the reversed graph."""
    n = len(graph.vertices)
    end = n  # the end of the task, as one more node
    preds: list[list[int]] = [[] for _ in range(n + 1)]  # in the reversed graph: successors
    for vertex in graph.vertices:
        for child in vertex.children:
            preds[end if child is None else child].append(vertex.id)
    order: list[int] = []  # postorder of the reversed graph from the end
    seen = {end}
    stack = [(end, iter(preds[end]))]
    while stack:
        node, children = stack[-1]
        for child in children:
            if child not in seen:
                seen.add(child)
                stack.append((child, iter(preds[child])))
                break
        else:
            stack.pop()
            order.append(node)
    number = {node: i for i, node in enumerate(order)}
    idom: dict[int, int] = {end: end}

    def successors(node: int) -> list[int]:
        return [end if c is None else c for c in graph[node].children]

    def intersect(a: int, b: int) -> int:
        while a != b:
            while number[a] < number[b]:
                a = idom[a]
            while number[b] < number[a]:
                b = idom[b]
        return a

    changed = True
    while changed:
        changed = False
        for node in reversed(order):
            if node == end:
                continue
            done = [s for s in successors(node) if s in idom]
            if not done:
                continue
            new = done[0]
            for other in done[1:]:
                new = intersect(other, new)
            if idom.get(node) != new:
                idom[node] = new
                changed = True
    return {node: (None if dom == end else dom) for node, dom in idom.items() if node != end}


# --- blocks back into a graph ---------------------------------------------------------------

def _teach(builder: GraphBuilder, sequence) -> None:
    from api.errors import BuildError

    for block in sequence:
        if isinstance(block, Act):
            builder.add_action(block.action, block.until)
        elif isinstance(block, If):
            builder.begin_if(block.condition)
            _teach(builder, block.then)
            if block.other:
                builder.begin_else()
                _teach(builder, block.other)
            builder.end_if()
        elif isinstance(block, While):
            builder.begin_while(block.condition)
            _teach(builder, block.body)
            builder.end_while()
        elif isinstance(block, DoWhile):
            builder.begin_do()
            _teach(builder, block.body)
            builder.end_do_while(block.condition)
        elif isinstance(block, Subtask):
            _teach(builder, block.body)
        else:
            raise BuildError(f"a jump to vertex {block.target} is not a block; only a graph "
                             "made of blocks can be rebuilt")


def _key(sequence) -> tuple:
    """What a sequence teaches, without its vertex ids."""
    out = []
    for block in sequence:
        if isinstance(block, Act):
            out.append(("act", block.action, block.until))
        elif isinstance(block, If):
            out.append(("if", block.condition, _key(block.then), _key(block.other)))
        elif isinstance(block, While):
            out.append(("while", block.condition, _key(block.body)))
        elif isinstance(block, DoWhile):
            out.append(("do", block.condition, _key(block.body)))
        elif isinstance(block, Subtask):
            out.extend(_key(block.body))
        else:
            out.append(("jump", block.target))
    return tuple(out)

