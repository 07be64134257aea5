"""The paper's typed conversations, read from the golden files (tests/golden/), so every test
teaches Figures 4 and 5 with exactly the words the goldens check."""

from __future__ import annotations

import json

from nlu.dialogue import Dialogue

from paths import GOLDEN


def conversation(name: str) -> list[str]:
    """The user's side of a golden conversation, e.g. `conversation("fig5_get_coffee")`."""
    return [turn["user"] for turn in json.loads((GOLDEN / f"{name}.json").read_text())["turns"]]


GET_COFFEE = conversation("fig5_get_coffee")  # Figure 5a
FOLLOW_THE_SIGN = conversation("fig4_follow_the_sign")  # Figure 4a
COFFEE = "I would like to order a cup of coffee"  # what Figure 5's task says at the counter


def taught(lines: list[str]):
    """The graph a typed conversation teaches."""
    dialogue = Dialogue()
    for line in lines:
        dialogue.hear(line)
    return dialogue.graph
