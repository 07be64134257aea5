"""Did you mean, by voice, through the running daemon over zenoh: a recording whose hearing the
recogniser cannot settle between two numbers is sent to the daemon's audio key; the reply is a
question with its choices and teaches nothing; the spoken answer (the answers fixture family)
settles it and the step is taught; "no" teaches nothing.

Which recordings raise a doubt is the recogniser's and nlu/ranking.py's business (DOUBT_RATIO):
DOUBTFUL lists fixtures the benchmark (bench/voice_bench.py) shows asking, and the test uses the
first that asks in the daemon; it fails if none does.
"""

from __future__ import annotations

import re
import time

import pytest
from daemon_fixtures import connected, daemons  # noqa: F401  (fixtures)
from voice_fixtures import family_entries

from paths import AUDIO_FIXTURES

NUMBER = re.compile(r"\d+(?:\.\d+)?")
# near-equal readings of a landmark or a distance in the fixtures (bench: "asked")
DOUBTFUL = ("clean/num_landmark_9__en-us_180.flac", "noisy/num_landmark_9__en-us_180__snr10.flac",
            "noisy/fig5_02__en-m3_140__snr5.flac", "noisy/fig4_03__en-m3_180__snr5.flac")


def answer(transcript: str) -> bytes:
    entry = next(e for e in family_entries("answers") if e["transcript"] == transcript)
    return (AUDIO_FIXTURES / entry["file"]).read_bytes()


def ask(client):
    """Sends the DOUBTFUL recordings until one is asked about; returns (its bytes, the reply).
    One that is not asked about is taught and undone."""
    for name in DOUBTFUL:
        audio = (AUDIO_FIXTURES / name).read_bytes()
        reply = client.audio(audio, timeout_s=120)
        if reply.choices:
            return audio, reply
        if reply.command and reply.command.get("understood"):
            client.instruct("undo")
    pytest.fail(f"none of {DOUBTFUL} raised a did-you-mean question in the daemon")


def question_event(events, timeout_s: float = 30.0) -> dict:
    """The data of the first reply event that carries choices (events arrive on their own)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        asked = [e.data for e in events.of("reply") if e.data.get("choices")]
        if asked:
            return asked[0]
        time.sleep(0.05)
    pytest.fail("no reply event with choices")


def test_a_spoken_doubt_is_asked_and_the_spoken_answer_settles_it(daemons):
    daemon = daemons()
    with connected(daemon) as (client, events):
        audio, asked = ask(client)
        assert 2 <= len(asked.choices) <= 3
        assert asked.reply.startswith(("Did you say", "Should I"))
        # each choice's numbers are in the question ("Did you say 60 or 16 degrees?" offers
        # "60 degrees" and "16 degrees"); a choice without numbers (say / save) is in it whole
        for choice in asked.choices:
            numbers = NUMBER.findall(choice)
            assert set(numbers) <= set(NUMBER.findall(asked.reply)) if numbers else \
                choice in asked.reply
        assert client.graph()["graph"]["vertices"] == []  # a question changes nothing
        assert question_event(events)["choices"] == asked.choices  # and so does the event
        # "the first one": the most likely option, which is the command the reply carries
        settled = client.audio(answer("the first one"), timeout_s=120)
        assert not settled.choices
        vertices = client.graph()["graph"]["vertices"]
        assert len(vertices) == 1
        first = asked.command["vertex"]
        assert {k: vertices[0][k] for k in first if k in vertices[0]} == \
            {k: v for k, v in first.items() if k in vertices[0]}
        # the same doubt again, answered "no": nothing is taught, the step is to be said again
        again = client.audio(audio, timeout_s=120)
        assert again.choices == asked.choices
        refused = client.audio(answer("no"), timeout_s=120)
        assert "again" in refused.reply and not refused.choices
        assert len(client.graph()["graph"]["vertices"]) == 1
