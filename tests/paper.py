"""The paper's typed conversations, read from the golden files (tests/golden/), so every test
teaches Figures 4 and 5 with exactly the words the goldens check; and the two figures' graphs
written out in the data model, for tests of the store and the pictures that need no teaching."""

from __future__ import annotations

import json

from graph.vertices import (Condition, Conditional, Do, DoUntil, GoTo, Graph, Move, Predicate,
                            Say, Shutdown, degrees)
from nlu.dialogue import Dialogue

from paths import GOLDEN


def conversation(name: str) -> list[str]:
    """The user's side of a golden conversation, e.g. `conversation("fig5_get_coffee")`."""
    return [turn["user"] for turn in json.loads((GOLDEN / f"{name}.json").read_text())["turns"]]


GET_COFFEE = conversation("fig5_get_coffee")  # Figure 5a
FOLLOW_THE_SIGN = conversation("fig4_follow_the_sign")  # Figure 4a
COFFEE = "I would like to order a cup of coffee"  # what Figure 5's task says at the counter

# Figure 5b, "get coffee", as our data model draws it (turn left is +pi/2, counter-clockwise).
FIGURE_5B = Graph(name="get coffee", start=0, vertices=(
    DoUntil(0, Move(5.0, 0.0, 0.0, 0.5, 0.5), Condition(1, Predicate.DISTANCE, 0.1), (1,)),
    DoUntil(1, Move(0.0, 0.0, -12.5, 0.2, 0.2), Condition(2, Predicate.ANGLE, degrees(30)), (2,)),
    Do(2, Move(5.0, 0.0, 0.0, 0.5, 0.5), (3,)),
    Do(3, Move(0.0, 0.0, degrees(90), 0.2, 0.2), (4,)),
    Conditional(4, Condition(3, Predicate.VISIBLE), (5, 6)),
    Do(5, Say(COFFEE), (None,)),
    Do(6, Shutdown(), (None,)),
))

# Figure 4b, "follow the sign": a while loop around two closed-loop actions.
FIGURE_4B = Graph(name="follow the sign", start=0, vertices=(
    Conditional(0, Condition(1, Predicate.VISIBLE), (1, None)),
    DoUntil(1, Move(0.0, 0.0, 12.5, 0.2, 0.2), Condition(1, Predicate.FACING), (2,)),
    DoUntil(2, Move(0.2, 0.0, 0.0, 0.5, 0.5), Condition(1, Predicate.DISTANCE, 0.5, True), (3,)),
    GoTo(3, (0,)),
))


def taught(lines: list[str]):
    """The graph a typed conversation teaches."""
    dialogue = Dialogue()
    for line in lines:
        dialogue.hear(line)
    return dialogue.graph
