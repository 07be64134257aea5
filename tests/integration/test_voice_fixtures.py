"""Recorded instructions (audio_fixtures/) through the real VAD and Vosk recognisers.

The manifest is checked for every family (files, family and condition, the expected command is
the parser's, the pauses' `pause_s`, the room families' levels); the other families are heard in
test_voice_families.py. Every clean fixture of the base family must give its expected command (the manifest's, computed by the parser from
the transcript when the fixtures were generated). For the noisy copies the suite prints an
accuracy summary; it asserts only floors well below what bench/voice_bench.py measures, so a
real regression fails without making the test flaky.
"""

from __future__ import annotations

import numpy as np
import pytest
import soundfile

from nlu.parser import parse
from voice_fixtures import FIXTURES, command_key, entries, family_entries, hear_all, manifest

CLEAN = entries()
# Clean fixtures the recognisers mishear today (measured; bench/voice_bench.py prints the rate):
# the free-text payload "the kitchen is closed today" in espeak-ng en-m3 at 180 wpm (the small
# model's free recogniser heard "say look you to close the night"). Recognition is deterministic
# (voice/recogniser.py: our own dither, a fresh feature pipeline per utterance), so it fails on
# every run; strict: when it starts passing, the test says so and it leaves the list.
KNOWN_MISHEARD = {"kw_say_free__en-m3_180.flac"}


def _param(e):
    name = e["file"].split("/")[-1]
    marks = []
    if name in KNOWN_MISHEARD:
        marks = [pytest.mark.xfail(strict=True, reason="known misrecognition (see KNOWN_MISHEARD)")]
    return pytest.param(e, id=name, marks=marks)


# The fixture families and their conditions (audio_fixtures/generate.py; docs/testing.md).
FAMILIES = {
    "base": {"clean", "white 20 dB", "white 10 dB", "white 5 dB"},
    "pauses": {"sox 0.4 s", "sox 0.7 s", "sox 1.0 s", "espeak comma"},
    "far": {"-30 dBFS", "-40 dBFS", "near clipping"},
    "reverb": {"small room", "large room"},
    "tempo": {"0.85x", "1.15x"},
    "noise": {f"{kind} {snr} dB" for kind in ("pink", "brown", "fan", "babble") for snr in (10, 5)},
    "unseen voices": {"clean", "pink 10 dB"},
    "fragments": {"clean"},
    "answers": {"clean"},
    "dialogue": {"clean"},
}

# Floors for the whole-command accuracy (measured values are in the bench table / README).
NOISY_FLOORS = {20: 0.92, 10: 0.92, 5: 0.70}


@pytest.fixture(scope="module")
def clean_heard():
    return hear_all([e["file"] for e in CLEAN])


def test_manifest_matches_the_files_and_the_parser():
    files = manifest()
    assert len({e["file"] for e in files}) == len(files)
    for e in files:
        assert (FIXTURES / e["file"]).is_file(), e["file"]
        assert isinstance(e["family"], str) and isinstance(e["condition"], str), e["file"]
        # the expected command is what the parser says today (regenerate when the parser changes)
        assert command_key(parse(e["transcript"]).to_dict()) == command_key(e["expected"]), e["id"]
    base = [e for e in files if e["family"] == "base"]
    sets = {e["set"] for e in base}
    assert sets >= {"fig4", "fig5", "fig7", "paraphrase", "keywords", "numbers", "negative", "nonspeech"}
    assert {e["snr_db"] for e in base} == {None, 20, 10, 5}
    assert {e["condition"] for e in base} == {"clean", "white 20 dB", "white 10 dB", "white 5 dB"}
    assert entries("all") == base  # the default selection is the base family, as before
    assert {e["family"] for e in files} == set(FAMILIES)
    for e in files:  # an SNR is given exactly for the noise conditions ("pink 10 dB")
        noisy = e["condition"].endswith(" dB")
        assert (e["snr_db"] is not None) == noisy, e["file"]
        if noisy:
            assert e["snr_db"] == float(e["condition"].split()[-2]), e["file"]


def test_every_family_has_its_conditions():
    for family, conditions in FAMILIES.items():
        assert {e["condition"] for e in family_entries(family)} == conditions, family


def test_pause_fixtures_hold_their_pause_inside_the_speech():
    for e in family_entries("pauses"):
        start_s, end_s = e["pause_s"]
        x, rate_hz = soundfile.read(FIXTURES / e["file"], dtype="float32")
        assert 0.3 < start_s < end_s < len(x) / rate_hz - 0.3, e["file"]
        if e["condition"].startswith("sox"):
            assert end_s - start_s == pytest.approx(float(e["condition"].split()[1]), abs=1e-4)
        else:
            assert 0.3 <= end_s - start_s <= 1.0, e["file"]
        pause = x[round(start_s * rate_hz): round(end_s * rate_hz)]
        before = x[int((start_s - 0.3) * rate_hz): int(start_s * rate_hz)]
        after = x[int(end_s * rate_hz): int((end_s + 0.3) * rate_hz)]
        peak = float(np.max(np.abs(x)))
        assert float(np.max(np.abs(pause))) <= 0.01 * peak, e["file"]  # silent: below -40 dB
        assert float(np.max(np.abs(before))) > 0.1 * peak, e["file"]  # speech on both sides
        assert float(np.max(np.abs(after))) > 0.1 * peak, e["file"]
        # the transcript is the whole command, and it is understood
        assert e["expected"]["understood"], e["file"]


def test_room_families_are_the_everyday_commands_at_their_level():
    everyday = [(e["id"], e["text"]) for e in family_entries("far", "-30 dBFS")]
    assert len(everyday) >= 30 and sum(not e["expected"]["understood"]
                                       for e in family_entries("far", "-30 dBFS")) == 3
    for family in ("far", "reverb", "tempo", "noise", "unseen voices"):
        for condition in FAMILIES[family]:
            assert [(e["id"], e["text"]) for e in family_entries(family, condition)] == everyday
    first_rendering: dict[str, tuple] = {}  # the room families reuse the first clean rendering
    for e in entries():
        first_rendering.setdefault(e["id"], (e["voice"], e["rate_wpm"]))
    for family in ("far", "reverb", "tempo", "noise"):
        for e in family_entries(family):
            assert (e["voice"], e["rate_wpm"]) == first_rendering[e["id"]], e["file"]
    for e in family_entries("far"):
        x, rate_hz = soundfile.read(FIXTURES / e["file"], dtype="float32")
        peak_dbfs = 20 * np.log10(float(np.max(np.abs(x))))
        if e["condition"] == "near clipping":
            assert peak_dbfs == pytest.approx(-0.3, abs=0.05)
            assert np.sum(np.abs(x) >= np.max(np.abs(x)) - 1e-4) >= 5, e["file"]  # flattened tops
        else:
            assert peak_dbfs == pytest.approx(float(e["condition"].split()[0]), abs=0.5), e["file"]
        lead = x[: int(0.3 * rate_hz)].astype(np.float64)
        room_tone_dbfs = 10 * np.log10(float(np.mean(lead ** 2)))
        assert -80 < room_tone_dbfs < -70, e["file"]  # the quiet room is there, not digital silence
    base_voices = {e["voice"] for e in entries()}
    assert not {e["voice"] for e in family_entries("unseen voices")} & base_voices


@pytest.mark.parametrize("entry", [_param(e) for e in CLEAN])
def test_clean_fixture_gives_its_expected_command(entry, clean_heard):
    heard = clean_heard[entry["file"]]
    got = heard.command.to_dict()
    assert command_key(got) == command_key(entry["expected"]), (
        f"{entry['text']!r} heard as {heard.transcript!r} ({heard.decoder}; grammar "
        f"{heard.grammar[0].text if heard.grammar else None!r}, free "
        f"{heard.free[0].text if heard.free else None!r})")
    assert got == parse(heard.transcript).to_dict()  # `command` is exactly parse(transcript)


def test_out_of_vocabulary_speech_is_not_understood(clean_heard):
    negatives = [e for e in CLEAN if e["set"] == "negative"]
    assert {e["id"] for e in negatives} >= {"neg_time", "neg_more_away"}
    for e in negatives:  # the known misheard ones are counted in the accuracy test below
        if e["file"].split("/")[-1] not in KNOWN_MISHEARD:
            assert not clean_heard[e["file"]].command.understood, e["file"]


def test_clean_accuracy_and_known_failures(clean_heard, capsys):
    wrong = sorted(e["file"].split("/")[-1] for e in CLEAN
                   if command_key(clean_heard[e["file"]].command.to_dict()) != command_key(e["expected"]))
    with capsys.disabled():
        print(f"\nclean fixtures: {1 - len(wrong) / len(CLEAN):.1%} of {len(CLEAN)} whole commands right")
    assert set(wrong) <= KNOWN_MISHEARD


def test_say_payloads_come_from_the_free_recogniser_when_the_grammar_lacks_the_words(clean_heard):
    say = [e for e in CLEAN if e["id"] == "kw_say_free"]
    decoders = {clean_heard[e["file"]].decoder for e in say}
    assert decoders == {"grammar+free"}
    coffee = [e for e in CLEAN if e["id"] == "fig5_06"]  # all words in the grammar: kept as heard
    assert all(clean_heard[e["file"]].command.action.text == "I would like to order a cup of coffee"
               for e in coffee)


def test_noisy_accuracy_summary(capsys):
    rows = []
    for snr in (20, 10, 5):
        noisy = entries(snr)
        heard = hear_all([e["file"] for e in noisy])
        right = sum(command_key(heard[e["file"]].command.to_dict()) == command_key(e["expected"])
                    for e in noisy)
        spurious = sum(heard[e["file"]].command.understood and not e["expected"]["understood"]
                       for e in noisy)
        rows.append((snr, len(noisy), right / len(noisy), spurious))
    with capsys.disabled():
        print("\nnoisy fixtures, whole command right (grammar+free choice):")
        for snr, n, accuracy, spurious in rows:
            print(f"  {snr:>2} dB SNR: {accuracy:6.1%} of {n}   spurious commands: {spurious}")
    for snr, n, accuracy, spurious in rows:
        assert accuracy >= NOISY_FLOORS[snr], (snr, accuracy)
