"""`teachbot hear`: one JSON line per file; `command` is exactly what `teachbot parse` prints for
the transcript; unreadable files give an error line and exit status 2. Also `teachbot listen
--help`, and the decoders' threads (the choice among their hypotheses is tested in
tests/unit/test_ranking.py)."""

from __future__ import annotations

import json
import subprocess
import sys
import threading

import numpy as np
import pytest

from voice.recogniser import CommandRecogniser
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
