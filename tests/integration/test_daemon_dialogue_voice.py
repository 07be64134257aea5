"""By voice, through the running daemon's zenoh `audio` leaf (Vosk with the real model): "what
does get coffee do", "in get coffee after step three add turn left", "in get coffee delete step
two" and "try get coffee", spoken (the dialogue fixture family)."""

from __future__ import annotations

import math

from daemon_fixtures import connected, daemons, talk  # noqa: F401  (fixtures)
from voice_fixtures import family_entries

from graph.describe import describe
from graph.store import TaskLibrary, read_task
from paths import AUDIO_FIXTURES, GOLDEN

COFFEE = read_task(GOLDEN / "fig5_get_coffee.graph.json")


def spoken(transcript: str) -> bytes:
    entry = next(e for e in family_entries("dialogue") if e["transcript"] == transcript)
    return (AUDIO_FIXTURES / entry["file"]).read_bytes()


def test_describe_edit_and_try_by_voice(talk):
    sim, daemon, client, _ = talk(world="get_coffee_closed", timeout_s=180)
    library = TaskLibrary(daemon.tasks)
    library.save("get coffee", COFFEE)
    described = client.audio(spoken("what does get coffee do"), timeout_s=180)
    assert described.transcript == "what does get coffee do"
    assert described.reply.startswith(describe(COFFEE, name="get coffee").text)

    added = client.audio(spoken("in get coffee after step three add turn left"), timeout_s=180)
    assert added.command["kind"] == "edit"
    assert "step 4 is turn left for 90 degrees" in added.reply
    assert len(library.load("get coffee")) == len(COFFEE) + 1
    deleted = client.audio(spoken("in get coffee delete step two"), timeout_s=180)
    assert deleted.command["kind"] == "edit" and "I deleted step 2 of get coffee" in deleted.reply
    steps = [s.text for s in describe(library.load("get coffee")).steps]
    assert steps[1:4] == ["go forward for 5 meters", "turn left for 90 degrees",
                          "turn left for 90 degrees"]

    before = sim.truth.robot
    tried = client.audio(spoken("try get coffee"), timeout_s=180)
    assert tried.command["kind"] == "dry_run"
    assert tried.reply.startswith("If I did get coffee now, I would go forward 3.1 meters")
    after = sim.truth.robot
    assert math.hypot(after.x - before.x, after.y - before.y) < 0.01  # it did not move
