"""Pictures of instruction graphs, drawn like the paper's Figures 4b and 5b.

`to_dot(graph)` gives Graphviz DOT source; `render(graph, out)` writes `.dot` source or runs the
Graphviz `dot` program for `.svg` / `.png`; `to_svg(graph)` returns the SVG text (what the web
page shows). In SVG every vertex node is the group `id="v<N>"` (N its vertex id); with
`current` (the vertex about to run, or the last one taught) and `visited` (the path taken so
far, in order) the current node has the class `current` and is filled amber, the visited ones
the class `visited` and a green fill, and each edge taken between two of them the class
`visited`, drawn thick. Each vertex shows its id and a label in the paper's
notation: `ACT: move(5, 0, 0, 0.5, 0.5)` with `STOP landmark[1].distance <= 0.1` for a DoUntil,
`ACT: say("...")`, `ACT: shutdown`, `COND: landmark[3].visible`, `GOTO 4`. A Conditional's edges
are labelled true / false, null children lead to one END node, and START points at v0.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import textwrap
from collections.abc import Iterable
from pathlib import Path

from api.errors import RenderError
from graph.validate import validate
from graph.vertices import (Action, Condition, Conditional, Do, DoUntil, GoTo, Graph, Move,
                            Predicate, Say, Vertex)

FORMATS = (".svg", ".png", ".dot")
SAY_WRAP_CHARS = 32  # wrap long say texts so a node stays about as wide as a move
CURRENT_FILL = "#ffd24d"
VISITED_FILL = "#cdebc5"
TAKEN_EDGE = "#2e7d32"
DOT_TIMEOUT_S = 120.0


def number(value: float) -> str:
    """A number as the figures print it: at most 3 decimals, no trailing zeros (5, 0.5, -1.571)."""
    text = f"{value:.3f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def describe_action(action: Action) -> str:
    """`move(dx, dy, dtheta, vt, vr)` (meters, radians, m/s, rad/s), `say("...")`, `shutdown`."""
    if isinstance(action, Move):
        values = (action.dx, action.dy, action.dtheta, action.vt, action.vr)
        return f"move({', '.join(number(v) for v in values)})"
    if isinstance(action, Say):
        lines = textwrap.wrap(action.text, SAY_WRAP_CHARS) or [""]
        return 'say("' + "\n".join(lines) + '")'
    return str(action.primitive)


def describe_condition(condition: Condition) -> str:
    """`landmark[3].visible`, `landmark[1].distance <= 0.1`, `landmark[2].angle ~ 0.524 (30°)`."""
    subject = f"landmark[{condition.landmark}]"
    if condition.predicate is Predicate.DISTANCE:
        operator = ">" if condition.negate else "<="
        return f"{subject}.distance {operator} {number(condition.value)}"
    elif condition.predicate is Predicate.ANGLE:
        text = (f"{subject}.angle ~ {number(condition.value)} "
                f"({number(math.degrees(condition.value))}°)")
    else:
        text = f"{subject}.{condition.predicate}"
    return f"not {text}" if condition.negate else text


def label(vertex: Vertex) -> str:
    """The vertex's text, lines separated by newlines (without its id)."""
    if isinstance(vertex, DoUntil):
        return (f"ACT: {describe_action(vertex.action)}\n"
                f"STOP {describe_condition(vertex.until)}")
    if isinstance(vertex, Do):
        return f"ACT: {describe_action(vertex.action)}"
    if isinstance(vertex, Conditional):
        return f"COND: {describe_condition(vertex.condition)}"
    return f"GOTO {vertex.target}"


def to_dot(graph: Graph, current: int | None = None, visited: Iterable[int] = ()) -> str:
    """Graphviz DOT source for `graph` (validated first); `current` and `visited` (the path
    taken, in order) are marked as the module docstring says. Ids not in the graph are
    ignored."""
    validate(graph, graph.name or "graph")
    path = [v for v in visited if 0 <= v < len(graph.vertices)]
    seen = set(path)
    taken = set(zip(path, path[1:]))
    lines = ["digraph instruction_graph {",
             '  graph [rankdir=TB, ordering=out, nodesep=0.4, ranksep=0.35, fontname="Helvetica"];',
             '  node [fontname="Helvetica", fontsize=11, shape=box, style="rounded,filled", '
             'fillcolor="#f4f6fb", color="#4a5a7a"];',
             '  edge [fontname="Helvetica", fontsize=10, color="#4a5a7a"];']
    if graph.name:
        lines.append(f'  label={_quote(graph.name)}; labelloc=t; fontsize=14;')
    lines.append('  start [id="start", label="START", shape=oval, style=filled, '
                 'fillcolor="#d8ecd8"];')
    for vertex in graph.vertices:
        lines.append(f'  v{vertex.id} [id="v{vertex.id}", {_node_style(vertex)}'
                     f'{_mark(vertex.id, current, seen)}label='
                     f"{_quote(f'{vertex.id}' + chr(10) + label(vertex))}];")
    ends = any(child is None for vertex in graph.vertices for child in vertex.children)
    if ends or not graph.vertices:  # declared last so a true branch is drawn left of END
        lines.append('  end [id="end", label="END", shape=oval, style=filled, '
                     'fillcolor="#f0d8d8"];')
    lines.append(f"  start -> {'end' if graph.start is None else f'v{graph.start}'};")
    for vertex in graph.vertices:
        for slot, child in enumerate(vertex.children):
            target = "end" if child is None else f"v{child}"
            attributes = []
            if isinstance(vertex, Conditional):
                attributes.append(f'label="{"true" if slot == 0 else "false"}"')
            if isinstance(vertex, GoTo):
                attributes.append("style=dashed, constraint=false")
            if (vertex.id, child) in taken:
                attributes.append(f'class="visited", color="{TAKEN_EDGE}", penwidth=2.5')
            suffix = f" [{', '.join(attributes)}]" if attributes else ""
            lines.append(f"  v{vertex.id} -> {target}{suffix};")
    lines.append("}")
    return "\n".join(lines) + "\n"


def _mark(vertex_id: int, current: int | None, visited: set[int]) -> str:
    """The attributes that mark the current and the visited vertices."""
    if vertex_id == current:
        return f'class="current", fillcolor="{CURRENT_FILL}", penwidth=3, '
    if vertex_id in visited:
        return f'class="visited", fillcolor="{VISITED_FILL}", '
    return ""


def _node_style(vertex: Vertex) -> str:
    if isinstance(vertex, Conditional):
        return 'shape=diamond, style=filled, fillcolor="#fdf3d6", '
    if isinstance(vertex, GoTo):
        return 'shape=box, style="dashed,rounded,filled", fillcolor=white, '
    return ""


def _quote(text: str) -> str:
    """A DOT double-quoted string; newlines become centred line breaks."""
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\r", "")
    return '"' + escaped.replace("\n", "\\n") + '"'


def render(graph: Graph, out: str | Path, dot_program: str = "dot") -> Path:
    """Draw `graph` into `out`: `.dot` writes DOT source; `.svg` / `.png` run Graphviz `dot`."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in FORMATS:
        raise RenderError(f"{out}: cannot draw a {suffix or 'suffix-less'} file; use one of "
                          f"{', '.join(FORMATS)}")
    source = to_dot(graph)
    out.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".dot":
        out.write_text(source, encoding="utf-8")
        return out
    _run_dot(source, suffix[1:], dot_program, out)
    return out


def to_svg(graph: Graph, current: int | None = None, visited: Iterable[int] = (),
           dot_program: str = "dot") -> str:
    """The SVG picture of `graph`, with `current` and `visited` marked (see `to_dot`)."""
    return _run_dot(to_dot(graph, current, visited), "svg", dot_program).decode("utf-8")


def _run_dot(source: str, form: str, dot_program: str, out: Path | None = None) -> bytes:
    """Run Graphviz on `source`: into the file `out`, or its output (`form`) returned."""
    what = out if out is not None else "the picture"
    program = shutil.which(dot_program)
    if program is None:
        raise RenderError(f"the Graphviz program {dot_program!r} is not installed (or not on "
                          "PATH); install Graphviz (Debian: apt-get install graphviz), or write "
                          "DOT source with --out FILE.dot")
    argv = [program, f"-T{form}"] + (["-o", str(out)] if out is not None else [])
    try:
        result = subprocess.run(argv, input=source.encode("utf-8"), capture_output=True,
                                timeout=DOT_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise RenderError(f"{what}: Graphviz took more than {DOT_TIMEOUT_S:g} s; try --out "
                          "FILE.dot") from None
    if result.returncode != 0:
        raise RenderError(f"{what}: Graphviz failed: "
                          f"{result.stderr.decode('utf-8', 'replace').strip()}")
    return result.stdout
