"""The instruction graph's data model (§3.1): vertices ⟨ID, ActionType, Action⟩ and their edges.

This is the contract every stage shares: `nlu/` produces actions and conditions, `graph/builder.py`
turns them into vertices, `graph/store.py` saves them, `executor/` runs them. Everything here is
plain typed data. The paper stores Python code strings and runs them with `eval()`; we store typed
actions and dispatch on their primitive name instead, so a task file can never run code.

Units: meters, radians, m/s and rad/s everywhere, as in the paper (§3.4). Angles follow REP-103:
counter-clockwise (left) is positive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum


class VertexType(StrEnum):
    """The four action types of §3.1."""

    DO = "Do"
    DO_UNTIL = "DoUntil"
    CONDITIONAL = "Conditional"
    GOTO = "GoTo"


class Primitive(StrEnum):
    """Robot primitives an action may name (§3.4)."""

    MOVE = "move"
    SAY = "say"
    # The paper draws Shutdown as `move(0,0,0,0,0)` (Figure 5b); we give it its own primitive so
    # the executor can end the run with the outcome "shutdown" rather than a zero motion.
    SHUTDOWN = "shutdown"


class Predicate(StrEnum):
    """What a condition asks of a landmark (§4: existence, relative distance, relative angle)."""

    VISIBLE = "visible"
    DISTANCE = "distance"  # value: meters from the robot base to the landmark
    ANGLE = "angle"  # value: radians, the landmark's bearing magnitude from the robot's heading
    FACING = "facing"  # value: None; the landmark is straight ahead (bearing about 0)


@dataclass(frozen=True)
class Move:
    """Move(Δx, Δy, Δθ, vt, vr) of §3.4, in the robot base frame.

    In a DoUntil vertex the displacement is the bound of the closed-loop motion (Figure 5's
    `move(5,0,0,0.5,0.5) STOP landmark[1]`): the robot never goes further than this.
    """

    dx: float = 0.0  # meters, forward positive
    dy: float = 0.0  # meters, left positive
    dtheta: float = 0.0  # radians, left (counter-clockwise) positive
    vt: float = 0.5  # m/s, maximum translational speed
    vr: float = 0.5  # rad/s, maximum rotational speed
    primitive: Primitive = field(default=Primitive.MOVE, init=False)


@dataclass(frozen=True)
class Say:
    """Say(text): the robot speaks a message (§3.4)."""

    text: str
    primitive: Primitive = field(default=Primitive.SAY, init=False)


@dataclass(frozen=True)
class Shutdown:
    """Shutdown (§3.1): terminates the task execution."""

    primitive: Primitive = field(default=Primitive.SHUTDOWN, init=False)


Action = Move | Say | Shutdown


@dataclass(frozen=True)
class Condition:
    """A sensing condition on a numbered landmark (§4; our landmarks are ArUco marker ids)."""

    landmark: int
    predicate: Predicate
    value: float | None = None  # meters for DISTANCE, radians for ANGLE, None otherwise
    negate: bool = False


@dataclass(frozen=True)
class Do:
    """An open-loop action. children = (next,), where None ends the task."""

    id: int
    action: Action
    children: tuple[int | None] = (None,)
    type: VertexType = field(default=VertexType.DO, init=False)


@dataclass(frozen=True)
class DoUntil:
    """A closed-loop action, performed until `until` holds or the action's bound is reached."""

    id: int
    action: Move
    until: Condition
    children: tuple[int | None] = (None,)
    type: VertexType = field(default=VertexType.DO_UNTIL, init=False)


@dataclass(frozen=True)
class Conditional:
    """A fork: children = (if true, if false). Heads if/else and while; ends a do-while."""

    id: int
    condition: Condition
    children: tuple[int | None, int | None] = (None, None)
    type: VertexType = field(default=VertexType.CONDITIONAL, init=False)


@dataclass(frozen=True)
class GoTo:
    """A jump, used only to close loops (§3.2). children = (target,); never created by the user."""

    id: int
    children: tuple[int]
    type: VertexType = field(default=VertexType.GOTO, init=False)

    @property
    def target(self) -> int:
        return self.children[0]


Vertex = Do | DoUntil | Conditional | GoTo


@dataclass(frozen=True)
class Graph:
    """An instruction graph G = ⟨V, E⟩ (§3.1). Edges are the vertices' ordered children.

    The paper's v0 is an empty root before the first instruction; we start at the first
    instruction's own vertex instead, so `start` is 0 for any non-empty graph, and IDs are the
    creation order 0..n-1.
    """

    vertices: tuple[Vertex, ...] = ()
    start: int | None = None
    name: str | None = None

    def __post_init__(self) -> None:
        for index, vertex in enumerate(self.vertices):
            if vertex.id != index:
                raise ValueError(f"vertex at index {index} has id {vertex.id}")

    def __getitem__(self, vertex_id: int) -> Vertex:
        return self.vertices[vertex_id]

    def __len__(self) -> int:
        return len(self.vertices)


def degrees(angle_deg: float) -> float:
    """Degrees to radians: the only unit conversion the data model offers."""
    return math.radians(angle_deg)
