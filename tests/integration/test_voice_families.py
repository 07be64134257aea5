"""The fixture families beyond the base set (audio_fixtures/, docs/testing.md) through the real
VAD and Vosk recognisers.

* pauses: every command said with a pause at a phrase boundary comes out whole: its expected
  command, and the utterance did not end inside the pause (`Utterance.end_s` after the pause's
  end, the manifest's `pause_s`);
* far: speech at -30 and -40 dBFS peak over a quiet room, and near clipping, is heard whole (each
  of the everyday utterances once, the conditions in turn);
* reverb, tempo, noise, unseen voices: the whole-command accuracy of a fixed sample (a few
  utterances per condition) is printed, and asserted only against floors well below what
  bench/voice_bench.py measures on the whole family, so a real regression fails without making
  the test flaky; no spurious command may come from the negatives;
* fragments and answers: each gives its expected command (a fragment's kind, or nothing
  understood for an answer, which only the dialogue's question gives a meaning); the words are
  printed.

The sample keeps this module to a couple of minutes on a loaded machine; the benchmark hears
every file.
"""

from __future__ import annotations

import pytest

from voice_fixtures import command_key, family_entries, hear_all

PAUSES = family_entries("pauses")
FAR_CONDITIONS = ("-30 dBFS", "-40 dBFS", "near clipping")
SAMPLED_FAMILIES = ("reverb", "tempo", "noise", "unseen voices")
PER_CONDITION = 2  # utterances heard per condition of a sampled family

# Floors for the whole-command accuracy of each sampled family, well below what this sample gives
# (measured: reverb and tempo 100 %, noise 75 %, unseen voices 75 %; the whole families are in
# bench/voice_bench.py's table).
FLOORS = {"reverb": 0.5, "tempo": 0.75, "noise": 0.5, "unseen voices": 0.5}


def _name(e: dict) -> str:
    return e["file"].split("/")[-1]


def _far_sample() -> list[dict]:
    """Every everyday utterance once, in the far conditions in turn."""
    by_condition = [family_entries("far", c) for c in FAR_CONDITIONS]
    return [by_condition[i % len(FAR_CONDITIONS)][i] for i in range(len(by_condition[0]))]


def _sample(family: str) -> list[dict]:
    """PER_CONDITION utterances of each condition, spread over the list and different from one
    condition to the next."""
    out = []
    conditions = sorted({e["condition"] for e in family_entries(family)})
    for k, condition in enumerate(conditions):
        es = family_entries(family, condition)
        step = len(es) // PER_CONDITION
        out += [es[(5 * k + j * step) % len(es)] for j in range(PER_CONDITION)]
    return out


FAR = _far_sample()


def _why(e: dict, heard) -> str:
    u = heard.utterance
    return (f"{e['text']!r} ({e['condition']}) heard as {heard.transcript!r} ({heard.decoder}; "
            f"utterance {u.start_s:.2f}-{u.end_s:.2f} s, {u.reason})")


@pytest.fixture(scope="module")
def heard():
    return hear_all([e["file"] for e in PAUSES + FAR])


@pytest.mark.parametrize("entry", [pytest.param(e, id=_name(e)) for e in PAUSES])
def test_a_paused_command_comes_out_whole(entry, heard):
    h = heard[entry["file"]]
    start_s, end_s = entry["pause_s"]
    assert h.utterance.end_s > end_s, (f"ended inside the pause {start_s:.2f}-{end_s:.2f} s: "
                                       + _why(entry, h))
    assert command_key(h.command.to_dict()) == command_key(entry["expected"]), _why(entry, h)


@pytest.mark.parametrize("entry", [pytest.param(e, id=_name(e)) for e in FAR])
def test_far_and_loud_speech_is_heard_whole(entry, heard):
    h = heard[entry["file"]]
    assert command_key(h.command.to_dict()) == command_key(entry["expected"]), _why(entry, h)


def test_far_sample_covers_every_utterance_and_condition():
    assert {e["id"] for e in FAR} == {e["id"] for e in family_entries("far")}
    assert {e["condition"] for e in FAR} == set(FAR_CONDITIONS)


def test_family_accuracy_summary(capsys):
    rows = []
    for family in SAMPLED_FAMILIES:
        sample = _sample(family)
        got = hear_all([e["file"] for e in sample])
        right = [command_key(got[e["file"]].command.to_dict()) == command_key(e["expected"])
                 for e in sample]
        spurious = [_name(e) for e in sample
                    if got[e["file"]].command.understood and not e["expected"]["understood"]]
        by_condition: dict[str, list[bool]] = {}
        for e, ok in zip(sample, right):
            by_condition.setdefault(e["condition"], []).append(ok)
        rows.append((family, len(sample), sum(right) / len(sample), spurious, by_condition))
    with capsys.disabled():
        print(f"\nfixture families, whole command right ({PER_CONDITION} per condition):")
        for family, n, accuracy, spurious, by_condition in rows:
            detail = ", ".join(f"{c} {sum(v)}/{len(v)}" for c, v in by_condition.items())
            print(f"  {family:14s} {accuracy:6.1%} of {n:3d}   spurious: {len(spurious)}"
                  f"   ({detail})")
    for family, n, accuracy, spurious, _ in rows:
        assert accuracy >= FLOORS[family], (family, accuracy)
        assert not spurious, (family, spurious)


def test_fragments_and_answers_give_their_expected_commands(capsys):
    shorts = family_entries("fragments") + family_entries("answers")
    got = hear_all([e["file"] for e in shorts])
    with capsys.disabled():
        print("\nfragments and answers, words heard:")
        for e in shorts:
            h = got[e["file"]]
            mark = "ok" if h.transcript == e["transcript"] else "  "
            print(f"  {mark} {e['transcript']!r:24s} heard {h.transcript!r}")
    for e in shorts:  # a fragment is a fragment (never a step of its own); an answer no command
        h = got[e["file"]]
        assert command_key(h.command.to_dict()) == command_key(e["expected"]), _why(e, h)
