"""Structural checks on an instruction graph (§3.1-3.2): is this a graph the executor can run?

`graph/store.py` checks a task file's keys and types and then calls `validate()` on the Graph it
built; the builder's property tests call it on every graph they build. The checks are the
graph-level promises of §3.1-3.2:

- each vertex has the right number of children (Do, DoUntil, GoTo: one; Conditional: two);
- every edge points at a vertex that exists (None, "end of task", is allowed except for a GoTo);
- the start vertex exists, and every vertex is reachable from it;
- every loop has a way out: a loop (a strongly connected set of vertices) must contain a
  Conditional with a branch that leaves it. A cycle of only Do/DoUntil/GoTo vertices can never
  exit, so the task would run forever.

Pure functions over `graph.vertices`; nothing here reads files.
"""

from __future__ import annotations

from api.errors import GraphFormatError
from graph.limits import shown
from graph.vertices import (Conditional, Do, DoUntil, GoTo, Graph, Move, Say, Shutdown, Vertex,
                            VertexType)

# How many children each vertex type has (§3.1: a Conditional's are [true, false]).
ARITY: dict[VertexType, int] = {
    VertexType.DO: 1,
    VertexType.DO_UNTIL: 1,
    VertexType.CONDITIONAL: 2,
    VertexType.GOTO: 1,
}


def problems(graph: Graph) -> list[str]:
    """Every structural problem of `graph`, each naming its place (`vertices[3].children[0]`).

    An empty list means the graph is valid.
    """
    found: list[str] = []
    n = len(graph.vertices)
    for index, vertex in enumerate(graph.vertices):
        found.extend(_vertex_problems(index, vertex, n))
    if found:
        return found  # reachability and loops are meaningless over broken edges
    if n == 0:
        if graph.start is not None:
            found.append(f"start: is {graph.start} but the graph has no vertices (use null)")
        return found
    if isinstance(graph.start, bool) or not isinstance(graph.start, int):
        return [f"start: must be a vertex id 0..{n - 1}, not {graph.start!r}"]
    if not 0 <= graph.start < n:
        return [f"start: vertex {shown(graph.start)} does not exist (ids are 0..{n - 1})"]
    reachable = reachable_from(graph, graph.start)
    unreachable = [i for i in range(n) if i not in reachable]
    if unreachable:
        found.append(f"vertices[{unreachable[0]}]: unreachable from the start vertex "
                     f"{graph.start} (unreachable: {_ids(unreachable)})")
    for component in loops(graph):
        if not _has_exit(graph, component):
            members = sorted(component)
            found.append(f"vertices[{members[0]}]: the loop through vertices {_ids(members)} has "
                         "no way out (it needs a Conditional with a branch that leaves the loop)")
    return found


def validate(graph: Graph, source: str = "<graph>") -> Graph:
    """Return `graph` unchanged if it is valid; else raise GraphFormatError naming the place."""
    found = problems(graph)
    if found:
        raise GraphFormatError(f"{source}: {found[0]}"
                               + (f" (and {len(found) - 1} more problem(s))" if len(found) > 1
                                  else ""))
    return graph


def successors(vertex: Vertex) -> list[int]:
    """The vertex ids `vertex` may go to next (None children, "end of task", left out)."""
    return [child for child in vertex.children if child is not None]


def reachable_from(graph: Graph, start: int) -> set[int]:
    """The ids reachable from `start` along edges, `start` included."""
    seen = {start}
    stack = [start]
    while stack:
        for child in successors(graph.vertices[stack.pop()]):
            if child not in seen:
                seen.add(child)
                stack.append(child)
    return seen


def loops(graph: Graph) -> list[set[int]]:
    """The graph's loops: strongly connected components with at least one cycle in them.

    Tarjan's algorithm, iterative so a long task cannot overflow Python's stack.
    """
    n = len(graph.vertices)
    index_of: dict[int, int] = {}
    low: dict[int, int] = {}
    on_stack: set[int] = set()
    stack: list[int] = []
    components: list[set[int]] = []
    counter = 0
    for root in range(n):
        if root in index_of:
            continue
        work = [(root, iter(successors(graph.vertices[root])))]
        index_of[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            advanced = False
            for child in children:
                if child not in index_of:
                    index_of[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(successors(graph.vertices[child]))))
                    advanced = True
                    break
                if child in on_stack:
                    low[node] = min(low[node], index_of[child])
            if advanced:
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index_of[node]:
                component: set[int] = set()
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.add(member)
                    if member == node:
                        break
                self_loop = node in successors(graph.vertices[node])
                if len(component) > 1 or self_loop:
                    components.append(component)
    return components


def _has_exit(graph: Graph, component: set[int]) -> bool:
    """Does some Conditional in the loop have a branch that leaves it (or ends the task)?"""
    for vertex_id in component:
        vertex = graph.vertices[vertex_id]
        if isinstance(vertex, Conditional) and any(
                child is None or child not in component for child in vertex.children):
            return True
    return False


def _vertex_problems(index: int, vertex: object, n: int) -> list[str]:
    place = f"vertices[{index}]"
    if not isinstance(vertex, (Do, DoUntil, Conditional, GoTo)):
        return [f"{place}: not a vertex ({type(vertex).__name__})"]
    found = []
    if isinstance(vertex, Do) and not isinstance(vertex.action, (Move, Say, Shutdown)):
        found.append(f"{place}.action: not an action ({type(vertex.action).__name__})")
    if isinstance(vertex, DoUntil) and not isinstance(vertex.action, Move):
        found.append(f"{place}.action: a DoUntil vertex needs a move action, not "
                     f"{type(vertex.action).__name__}")
    children = vertex.children
    arity = ARITY[vertex.type]
    if not isinstance(children, tuple) or len(children) != arity:
        count = len(children) if isinstance(children, (tuple, list)) else "no"
        return found + [f"{place}.children: a {vertex.type} vertex has exactly {arity} "
                        f"child(ren), this one has {count}"]
    for slot, child in enumerate(children):
        where = f"{place}.children[{slot}]"
        if child is None:
            if isinstance(vertex, GoTo):
                found.append(f"{where}: a GoTo vertex must point at a vertex, not null")
        elif isinstance(child, bool) or not isinstance(child, int):
            found.append(f"{where}: must be a vertex id or null, not {shown(child)}")
        elif not 0 <= child < n:
            found.append(f"{where}: dangling edge to vertex {shown(child)}, which does not exist "
                         f"(ids are 0..{n - 1})")
    return found


def _ids(ids: list[int], limit: int = 12) -> str:
    shown = ", ".join(str(i) for i in ids[:limit])
    return shown + (f", ... ({len(ids)} in all)" if len(ids) > limit else "")
