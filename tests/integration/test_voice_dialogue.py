"""§5.2 by voice: the Figure 5 "get coffee" conversation replayed from the WAV fixtures, through
VAD and Vosk, builds the same graph (and gets the same replies) as the typed conversation."""

from __future__ import annotations

import json

import pytest

from graph.store import graph_to_dict
from nlu.dialogue import Dialogue
from voice_fixtures import FIXTURES, entries, hear_all

from paths import GOLDEN

TYPED = json.loads((GOLDEN / "fig5_get_coffee.json").read_text())


def fig5_files(variant: int) -> list[str]:
    by_id: dict[str, list[dict]] = {}
    for e in entries(set_="fig5"):
        by_id.setdefault(e["id"], []).append(e)
    return [by_id[uid][variant]["file"] for uid in sorted(by_id)]


@pytest.mark.parametrize("variant", [0, 1], ids=["voices-a", "voices-b"])
def test_figure5_by_voice_builds_the_typed_graph(variant):
    typed = Dialogue()
    typed_replies = [typed.hear(turn["user"]).reply for turn in TYPED["turns"]]
    files = fig5_files(variant)
    assert len(files) == len(TYPED["turns"])
    heard = hear_all(files)
    spoken = Dialogue()
    # each transcript parsed once: the dialogue takes the command the voice path parsed
    spoken_replies = [spoken.hear(heard[f].transcript, command=heard[f].command).reply
                      for f in files]
    assert spoken_replies == typed_replies, [heard[f].transcript for f in files]
    assert graph_to_dict(spoken.graph) == graph_to_dict(typed.graph)
    assert all((FIXTURES / f).suffix == ".flac" for f in files)
