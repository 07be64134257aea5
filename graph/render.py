"""Pictures of instruction graphs, drawn like the paper's Figures 4b and 5b.

`to_dot(graph)` gives Graphviz DOT source; `render(graph, out)` writes `.dot` source or runs the
Graphviz `dot` program for `.svg` / `.png`. Each vertex shows its id and a label in the paper's
notation: `ACT: move(5, 0, 0, 0.5, 0.5)` with `STOP landmark[1].distance <= 0.1` for a DoUntil,
`ACT: say("...")`, `ACT: shutdown`, `COND: landmark[3].visible`, `GOTO 4`. A Conditional's edges
are labelled true / false, null children lead to one END node, and START points at v0.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import textwrap
from pathlib import Path

from api.errors import RenderError
from graph.validate import validate
from graph.vertices import (Action, Condition, Conditional, Do, DoUntil, GoTo, Graph, Move,
                            Predicate, Say, Vertex)

FORMATS = (".svg", ".png", ".dot")
SAY_WRAP_CHARS = 32  # wrap long say texts so a node stays about as wide as a move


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


def to_dot(graph: Graph) -> str:
    """Graphviz DOT source for `graph` (validated first)."""
    validate(graph, graph.name or "graph")
    lines = ["digraph instruction_graph {",
             '  graph [rankdir=TB, ordering=out, nodesep=0.4, ranksep=0.35, fontname="Helvetica"];',
             '  node [fontname="Helvetica", fontsize=11, shape=box, style="rounded,filled", '
             'fillcolor="#f4f6fb", color="#4a5a7a"];',
             '  edge [fontname="Helvetica", fontsize=10, color="#4a5a7a"];']
    if graph.name:
        lines.append(f'  label={_quote(graph.name)}; labelloc=t; fontsize=14;')
    lines.append('  start [label="START", shape=oval, style=filled, fillcolor="#d8ecd8"];')
    for vertex in graph.vertices:
        lines.append(f"  v{vertex.id} [{_node_style(vertex)}label="
                     f"{_quote(f'{vertex.id}' + chr(10) + label(vertex))}];")
    ends = any(child is None for vertex in graph.vertices for child in vertex.children)
    if ends or not graph.vertices:  # declared last so a true branch is drawn left of END
        lines.append('  end [label="END", shape=oval, style=filled, fillcolor="#f0d8d8"];')
    lines.append(f"  start -> {'end' if graph.start is None else f'v{graph.start}'};")
    for vertex in graph.vertices:
        for slot, child in enumerate(vertex.children):
            target = "end" if child is None else f"v{child}"
            attributes = []
            if isinstance(vertex, Conditional):
                attributes.append(f'label="{"true" if slot == 0 else "false"}"')
            if isinstance(vertex, GoTo):
                attributes.append("style=dashed, constraint=false")
            suffix = f" [{', '.join(attributes)}]" if attributes else ""
            lines.append(f"  v{vertex.id} -> {target}{suffix};")
    lines.append("}")
    return "\n".join(lines) + "\n"


def _node_style(vertex: Vertex) -> str:
    if isinstance(vertex, Conditional):
        return 'shape=diamond, style=filled, fillcolor="#fdf3d6", '
    if isinstance(vertex, GoTo):
        return 'shape=box, style="dashed,rounded", fillcolor=white, '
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
    program = shutil.which(dot_program)
    if program is None:
        raise RenderError(f"the Graphviz program {dot_program!r} is not installed (or not on "
                          "PATH); install Graphviz (Debian: apt-get install graphviz), or write "
                          "DOT source with --out FILE.dot")
    try:
        result = subprocess.run([program, f"-T{suffix[1:]}", "-o", str(out)],
                                input=source.encode("utf-8"), capture_output=True, timeout=120)
    except subprocess.TimeoutExpired:
        raise RenderError(f"{out}: Graphviz took more than 120 s; try --out FILE.dot") from None
    if result.returncode != 0:
        raise RenderError(f"{out}: Graphviz failed: "
                          f"{result.stderr.decode('utf-8', 'replace').strip()}")
    return out
