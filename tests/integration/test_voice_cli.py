"""`teachbot hear`: one JSON line per file; `command` is exactly what `teachbot parse` prints for
the transcript; unreadable files give an error line and exit status 2. Also `teachbot listen
--help`, the scripted unit tests of the two-recogniser choice, and the decoders' threads."""

from __future__ import annotations

import json
import subprocess
import sys
import threading

import numpy as np
import pytest

from voice.recogniser import CommandRecogniser, Decoder, Hypothesis, Word, choose, vote
from voice_fixtures import FIXTURES, REPO, command_key, entries

TEACHBOT = [sys.executable, "-m", "cli"]


def run(*args, **kw):
    return subprocess.run([*TEACHBOT, *args], cwd=REPO, capture_output=True, text=True,
                          timeout=300, **kw)


def test_hear_prints_one_json_line_per_file_with_the_parse_output(tmp_path):
    picks = [next(e for e in entries() if e["id"] == uid) for uid in ("fig5_01", "fig5_06", "neg_time")]
    bad = tmp_path / "bad.wav"
    bad.write_text("not audio")
    result = run("hear", *[str(FIXTURES / e["file"]) for e in picks], str(bad))
    assert result.returncode == 2  # one file could not be read
    lines = [json.loads(line) for line in result.stdout.splitlines()]
    assert len(lines) == 4
    for e, line in zip(picks, lines):
        assert set(line) >= {"file", "transcript", "confidence", "alternatives", "decoder", "command"}
        assert line["file"] == str(FIXTURES / e["file"])
        parsed = run("parse", line["transcript"])
        assert line["command"] == json.loads(parsed.stdout)  # exactly `teachbot parse`
        assert command_key(line["command"]) == command_key(e["expected"])
        assert line["decoder"] in {"grammar", "free", "grammar+free", "none"}
        assert line["confidence"] is None or 0.0 <= line["confidence"] <= 1.0
        assert all(set(a) == {"transcript", "confidence"} for a in line["alternatives"])
    assert lines[3]["file"] == str(bad) and "not an audio file" in lines[3]["error"]
    assert "teachbot: error:" in result.stderr


def test_help_texts_are_complete():
    for command in ("hear", "listen"):
        text = run(command, "--help").stdout
        assert "--hangover-ms" in text and "--model" in text
    assert "--calibrate" in run("listen", "--help").stdout


def words(text, start=0.0, step=0.3):
    return tuple(Word(w, start + i * step, start + (i + 1) * step) for i, w in enumerate(text.split()))


def hyp(text, score=100.0, start=0.0):
    return Hypothesis(words(text, start), score)


def parse(text):
    from nlu.parser import parse as real

    return real(text)


def test_grammar_command_is_used_and_misheard_numbers_are_repaired_from_the_n_best():
    c = choose([hyp("turn right until you are thirty degrees from landmark to", 101),
                hyp("turn right until you are thirty degrees from landmark two", 100)],
               [hyp("turn right until you're thirty degrees from landmark to")], parse)
    assert c.decoder == Decoder.GRAMMAR and c.transcript.endswith("landmark two")
    assert 0 < c.confidence < 0.5  # the repaired hypothesis was the runner-up


def test_out_of_vocabulary_speech_is_not_understood_even_if_forced_onto_grammar_words():
    mostly_unk = choose([hyp("[unk] [unk] turn [unk] [unk]")], [hyp("i'd like to return the book")], parse)
    assert not parse(mostly_unk.transcript).understood
    # forced words fit the audio badly: the free hypothesis scores far higher (measured ~40/s)
    forced = choose([hyp("while tag eleven is visible", 100.0)], [hyp("what time is it", 150.0)], parse)
    assert forced.transcript == "what time is it" and forced.decoder == Decoder.FREE
    assert not parse(forced.transcript).understood
    # a command the free recogniser merely misheard fits about as well: the grammar is trusted
    noisy = choose([hyp("forward six meters", 100.0)], [hyp("home with me", 101.0)], parse)
    assert parse(noisy.transcript).understood


def test_say_payload_with_unknown_words_comes_from_the_free_recogniser():
    c = choose([hyp("say [unk] [unk] closed today")], [hyp("say the kitchen is closed today")], parse)
    assert c.decoder == Decoder.GRAMMAR_FREE and c.transcript == "say the kitchen is closed today"
    # the free recogniser misheard the keyword: its words after the grammar's "say" are spliced on
    c = choose([hyp("say [unk] [unk]")], [Hypothesis(words("so the kitchen", 0.0), 50.0)], parse)
    assert c.transcript == "say the kitchen"
    # every payload word known to the grammar: kept as heard, pronoun I restored
    c = choose([hyp("say i would like to order a cup of coffee")], [hyp("so you would like to order a cup of coffee")], parse)
    assert c.decoder == Decoder.GRAMMAR and c.transcript == "say I would like to order a cup of coffee"


def test_a_keyword_the_free_recogniser_heard_without_a_name_is_no_command():
    # "hello there" (espeak-ng en-us): the free recogniser's own hypotheses with "load" name no
    # task, so no lower-ranked "the load air" is taken and nothing is spliced on
    grammar = [Hypothesis((Word("load", 0.33, 0.75), Word("[unk]", 0.81, 1.2)), 95.7)]
    free = [hyp("the load their", 98.9), hyp("the load there", 98.9), hyp("the load air", 97.9)]
    c = choose(grammar, free, parse)
    assert not parse(c.transcript).understood
    # with a name it is the free recogniser's most likely hypothesis that heard the keyword
    free = [hyp("the low their", 99.0), hyp("the load get coffee", 98.0), hyp("the load air", 97.9)]
    assert parse(choose(grammar, free, parse).transcript).name == "get coffee"


def test_the_payload_keyword_is_the_one_both_recognisers_heard():
    # "say" and "save" differ by a consonant: the grammar's runner-up "say", which the free
    # recogniser heard throughout, beats its "save" that the free recogniser never heard
    grammar = [hyp("save [unk] load [unk]", 142.4), hyp("say [unk] load named [unk]", 140.8)]
    free = [hyp("say the kitchen is closed today", 120.0), hyp("say lucky is closed today", 119.0)]
    c = choose(grammar, free, parse)
    assert c.transcript == "say the kitchen is closed today" and c.decoder == Decoder.GRAMMAR_FREE
    # ... but not a "say" the grammar holds below MIN_ALTERNATIVE_SHARE (here e^-6 = 0.25 %)
    grammar = [hyp("save as [unk] [unk]", 142.4), hyp("say [unk] [unk]", 136.4)]
    c = choose(grammar, [hyp("say as get coffee", 120.0)], parse)
    assert parse(c.transcript).kind == "save"
    # and when they agree nothing changes
    c = choose([hyp("save as [unk]", 142.4), hyp("say [unk]", 141.0)], [hyp("save as lunch", 120.0)], parse)
    assert c.transcript == "save as lunch"


def test_the_same_audio_gives_the_same_hypotheses_every_time():
    """Kaldi's dither drew from a generator shared by both decoder threads, so a near tie such as
    "hello there" came out one way or the other from run to run; ours restarts per utterance."""
    from voice.transcriber import Transcriber

    picks = [FIXTURES / next(e for e in entries() if e["id"] == uid)["file"] for uid in ("neg_hello", "fig5_01")]
    with Transcriber() as first, Transcriber() as second:
        before = first.hear_file(picks[0])
        second.hear_file(picks[1])  # another utterance first, and another recogniser
        again = [second.hear_file(picks[0]), first.hear_file(picks[0])]
    for heard in again:
        assert [(h.text, h.score) for h in heard.grammar] == [(h.text, h.score) for h in before.grammar]
        assert [(h.text, h.score) for h in heard.free] == [(h.text, h.score) for h in before.free]
        assert heard.transcript == before.transcript


def test_nothing_heard_is_nothing():
    c = choose([], [], parse)
    assert c.transcript == "" and c.decoder == Decoder.NONE and c.confidence is None


def test_every_decoder_hears_the_same_chunks_on_its_own_thread_and_errors_surface():
    with CommandRecogniser() as recogniser:
        decoders = recogniser._decoders()
        assert list(decoders) == ["grammar", "grammar+10ms", "grammar+20ms", "free"]
        seen = {}
        for kind, decoder in decoders.items():
            real = decoder.accept
            decoder.accept = lambda chunk, kind=kind, real=real: (
                seen.setdefault(kind, []).append((threading.current_thread().name, len(chunk))),
                real(chunk))
        recogniser.reset()
        for _ in range(5):
            recogniser.accept(np.zeros(480, np.int16))
        recogniser.sync()
        assert all([n for _, n in seen[kind]] == [480] * 5 for kind in decoders)
        threads = {kind: {name for name, _ in calls} for kind, calls in seen.items()}
        assert all(len(names) == 1 for names in threads.values())  # one thread each ...
        assert len(set.union(*threads.values())) == len(decoders)  # ... of its own
        assert threading.current_thread().name not in set.union(*threads.values())
        readings, free = recogniser.finish()
        assert len(readings) == 3 and isinstance(free, list)
        recogniser.free_decoder.accept = lambda chunk: 1 / 0  # a decoder failing on a chunk
        recogniser.reset()
        recogniser.accept(np.zeros(480, np.int16))
        with pytest.raises(ZeroDivisionError):
            recogniser.sync()


def test_audio_thrown_away_does_not_change_how_the_next_utterance_is_heard():
    """Vosk's Reset() kept the feature pipeline: after a burst the VAD discarded, "please go
    forward two meters" at 5 dB came out as "if tag four is see"."""
    from voice.replay import file_chunks

    command = list(file_chunks(FIXTURES / next(e for e in entries(10) if e["id"] == "kw_please")["file"]))
    burst = list(file_chunks(FIXTURES / next(e for e in entries(5) if e["id"] == "kw_undo")["file"]))

    def hear(recogniser, chunks):
        recogniser.reset()
        for chunk in chunks:
            recogniser.accept(chunk)
        return recogniser

    with CommandRecogniser() as fresh, CommandRecogniser() as used:
        expected = hear(fresh, command).finish()
        hear(used, burst[:40])  # fed, then dropped: the next utterance starts with reset()
        got = hear(used, command).finish()
    as_text = lambda result: ([[(h.text, h.score) for h in r] for r in result[0]],
                              [(h.text, h.score) for h in result[1]])
    assert as_text(got) == as_text(expected)


def test_the_grammar_readings_of_the_frame_shifts_vote():
    nine, eight = "turn until landmark nine is ahead", "turn until landmark eight is ahead"
    free = [hyp("don't feel landmark idea of head", 150.0)]
    choice, index = vote([[hyp(eight, 172.6), hyp(nine, 171.0)], [hyp(nine, 170.0)], [hyp(nine, 171.3)]],
                         free, parse)
    assert choice.transcript == nine and index == 1  # two of three: the first of them
    choice, index = vote([[hyp(eight)], [hyp("turn until landmark six is ahead")], [hyp(nine)]], free, parse)
    assert choice.transcript == eight and index == 0  # no majority: the unshifted reading
    choice, index = vote([], [hyp("go forward two meters")], parse)  # no grammar recogniser
    assert choice.decoder == Decoder.FREE and choice.transcript == "go forward two meters"
    # a reading that heard nothing (the grammar recogniser exists) never passes a free command
    choice, index = vote([[], [], []], [hyp("go forward two meters")], parse)
    assert not parse(choice.transcript).understood


def test_word_times_leave_the_lead_out():
    from voice.replay import file_chunks

    chunks = list(file_chunks(FIXTURES / next(e for e in entries() if e["id"] == "fig7_02")["file"]))
    with CommandRecogniser() as recogniser:
        recogniser.reset()
        for chunk in chunks:
            recogniser.accept(chunk)
        readings, _ = recogniser.finish()
    starts = [[w.start_s for w in reading[0].words] for reading in readings]
    assert len({len(s) for s in starts}) == 1  # the same words ...
    for shifted in starts[1:]:
        assert all(abs(a - b) <= 0.035 for a, b in zip(starts[0], shifted))  # ... at the same times
