"""Endpointing by what has been heard, and levelling, on synthetic signals (no model): the pause
rule with scripted `continues`/`finished` answers, the command grammar's continuation check, the
VAD's floor-relative thresholds and the streaming gain."""

from __future__ import annotations

import numpy as np
import pytest

from voice.chunks import CHUNK_MS, CHUNK_S, CHUNK_SAMPLES, chunk_energy_dbfs
from voice.endpointer import Endpointer, EndReason, VadConfig
from voice.fsg import (Acceptor, Alt, Continuations, Opt, Seq, command_continuations,
                       command_continues, command_finished, compile_grammar)
from voice.level import LevelConfig, Leveller

RATE = 16000


def tone(seconds, amplitude, freq_hz=220.0):
    t = np.arange(int(seconds * RATE)) / RATE
    return amplitude * np.sin(2 * np.pi * freq_hz * t)


def signal(*parts, floor_dbfs=-75.0, seed=3):
    """Concatenated ("speech", seconds) / ("pause", seconds) parts over a noise floor, as int16
    chunks; "speech" is a tone at -15 dBFS RMS."""
    pieces = [tone(s, 0.25) if kind == "speech" else np.zeros(int(s * RATE)) for kind, s in parts]
    x = np.concatenate(pieces)
    x = x + np.random.default_rng(seed).normal(0, 10 ** (floor_dbfs / 20), len(x))
    pcm = np.clip(np.rint(x * 32768), -32768, 32767).astype(np.int16)
    return [pcm[i:i + CHUNK_SAMPLES] for i in range(0, len(pcm) - CHUNK_SAMPLES + 1, CHUNK_SAMPLES)]


class Script:
    """A scripted answer and a log of when (chunk index) it was asked."""

    def __init__(self, answers):
        self.answers = list(answers)
        self.asked: list[int] = []
        self.endpointer: Endpointer | None = None

    def __call__(self) -> bool:
        self.asked.append(self.endpointer.index)
        return self.answers.pop(0) if self.answers else False


def endpoint(chunks, config=None, continues=None, finished=None):
    e = Endpointer(config or VadConfig(), continues=continues, finished=finished)
    for script in (continues, finished):
        if script is not None:
            script.endpointer = e
    fed = []
    for chunk in chunks:
        step = e.push(chunk)
        fed.extend(step.feed)
        if step.ended is not None:
            return step.ended, fed
    return e.finish(), fed


PAUSED = [("pause", 0.5), ("speech", 0.6), ("pause", 0.7), ("speech", 0.5), ("pause", 2.0)]


def test_words_that_can_go_on_hold_the_pause_and_the_utterance_comes_out_whole():
    config = VadConfig()
    u, fed = endpoint(signal(*PAUSED), config, continues=Script([True, False]))
    assert u.reason == EndReason.SILENCE and not u.held
    assert u.speech_end_s == pytest.approx(0.5 + 0.6 + 0.7 + 0.5, abs=2 * CHUNK_S)  # both parts
    assert u.end_s - u.speech_end_s == pytest.approx(config.hangover_ms / 1000, abs=CHUNK_S)
    assert len(fed) * CHUNK_SAMPLES == len(u.samples)  # the pause was fed too


def test_without_continuation_the_pause_ends_the_utterance_at_the_hangover():
    config = VadConfig()
    for continues in (None, Script([False])):
        u, _ = endpoint(signal(*PAUSED), config, continues=continues)
        assert u.speech_end_s == pytest.approx(0.5 + 0.6, abs=2 * CHUNK_S)  # the first part only
        assert u.end_s - u.speech_end_s == pytest.approx(config.hangover_ms / 1000, abs=CHUNK_S)
        assert not u.held


def test_a_held_pause_ends_at_the_long_bound_and_says_so():
    config = VadConfig(continue_hangover_ms=900)
    script = Script([True])
    u, _ = endpoint(signal(("pause", 0.5), ("speech", 0.6), ("pause", 3.0)), config, continues=script)
    assert u.held and u.reason == EndReason.SILENCE
    assert u.end_s - u.speech_end_s == pytest.approx(0.9, abs=CHUNK_S)
    assert len(script.asked) == 1  # asked once, when the pause reached the short hangover
    last_voiced = round(u.speech_end_s / CHUNK_S)
    assert script.asked[0] - last_voiced == pytest.approx(config.hangover_ms / CHUNK_MS, abs=1)


def test_a_pause_longer_than_the_long_bound_still_ends_the_utterance():
    parts = [("pause", 0.5), ("speech", 0.6), ("pause", 1.5), ("speech", 0.5), ("pause", 2.0)]
    u, _ = endpoint(signal(*parts), VadConfig(continue_hangover_ms=1000), continues=Script([True]))
    assert u.held and u.speech_end_s == pytest.approx(1.1, abs=2 * CHUNK_S)


def test_each_pause_is_judged_afresh():
    parts = [("pause", 0.5), ("speech", 0.5), ("pause", 0.6), ("speech", 0.5), ("pause", 0.6),
             ("speech", 0.5), ("pause", 2.0)]
    script = Script([True, True, False])
    u, _ = endpoint(signal(*parts), VadConfig(), continues=script)
    assert len(script.asked) == 3 and not u.held
    assert u.speech_end_s == pytest.approx(3.2, abs=2 * CHUNK_S)


def test_a_finished_command_ends_sooner_than_the_hangover():
    config = VadConfig()
    finished = Script([True])
    u, _ = endpoint(signal(("pause", 0.5), ("speech", 0.6), ("pause", 2.0)), config,
                    continues=Script([True]), finished=finished)
    assert u.end_s - u.speech_end_s == pytest.approx(config.finished_hangover_ms / 1000, abs=CHUNK_S)
    assert not u.held and len(finished.asked) == 1


def test_finished_is_asked_at_each_chunk_until_the_words_catch_up():
    config = VadConfig(finished_hangover_ms=90, hangover_ms=300)
    finished = Script([False, False, True])  # the recogniser writes the last word two chunks late
    u, _ = endpoint(signal(("pause", 0.5), ("speech", 0.6), ("pause", 2.0)), config,
                    finished=finished)
    assert finished.asked == [finished.asked[0], finished.asked[0] + 1, finished.asked[0] + 2]
    assert u.end_s - u.speech_end_s == pytest.approx(0.09 + 2 * CHUNK_S, abs=CHUNK_S)


def test_a_command_not_finished_waits_for_the_hangover():
    config = VadConfig()
    finished = Script([])  # always False
    u, _ = endpoint(signal(("pause", 0.5), ("speech", 0.6), ("pause", 2.0)), config,
                    continues=Script([False]), finished=finished)
    assert u.end_s - u.speech_end_s == pytest.approx(config.hangover_ms / 1000, abs=CHUNK_S)
    window = (config.hangover_ms - config.finished_hangover_ms) // CHUNK_MS
    assert len(finished.asked) == pytest.approx(window, abs=1)  # only inside its window


def test_a_click_is_still_no_speech_whatever_the_grammar_says():
    chunks = signal(("pause", 1.0), ("pause", 1.0))
    knock = np.random.default_rng(7).normal(0, 8000, 2 * CHUNK_SAMPLES).astype(np.int16)
    chunks[30], chunks[31] = knock[:CHUNK_SAMPLES], knock[CHUNK_SAMPLES:]  # a 60 ms knock
    u, _ = endpoint(chunks, VadConfig(), continues=Script([True] * 5), finished=Script([True] * 5))
    assert not u.heard_speech


def test_the_long_bound_is_not_shorter_than_the_hangover():
    with pytest.raises(ValueError):
        VadConfig(hangover_ms=300, continue_hangover_ms=200)


# -- thresholds that follow the floor -------------------------------------------------------

def test_quiet_speech_over_a_quiet_floor_is_speech():
    # a -50 dBFS RMS voice over a -75 dBFS room: far below the old fixed -55 dBFS floor
    x = np.concatenate([np.zeros(RATE // 2), tone(0.8, 10 ** (-47 / 20)), np.zeros(RATE)])
    x = x + np.random.default_rng(5).normal(0, 10 ** (-75 / 20), len(x))
    pcm = np.rint(x * 32768).astype(np.int16)
    chunks = [pcm[i:i + CHUNK_SAMPLES] for i in range(0, len(pcm) - CHUNK_SAMPLES + 1, CHUNK_SAMPLES)]
    u, _ = endpoint(chunks)
    assert u.heard_speech and u.start_s == pytest.approx(0.5, abs=2 * CHUNK_S)
    assert u.speech_end_s == pytest.approx(1.3, abs=2 * CHUNK_S)


def test_a_dropout_of_zeros_does_not_lower_the_floor_of_a_room():
    chunks = signal(("pause", 1.0), ("pause", 1.0), floor_dbfs=-70.0)
    chunks[20:25] = [np.zeros(CHUNK_SAMPLES, np.int16)] * 5
    u, _ = endpoint(chunks)
    assert not u.heard_speech and u.noise_floor_dbfs > -75


def test_digital_silence_and_a_single_bit_of_noise_are_not_speech():
    pcm = np.zeros(RATE * 3, np.int16)
    pcm[RATE:2 * RATE] = np.random.default_rng(6).integers(-1, 2, RATE)  # the int16 floor
    chunks = [pcm[i:i + CHUNK_SAMPLES] for i in range(0, len(pcm), CHUNK_SAMPLES)]
    u, _ = endpoint(chunks)
    assert not u.heard_speech


# -- the command grammar's continuation check -----------------------------------------------

@pytest.mark.parametrize("text", [
    "go forward until you are zero point one meters from landmark one",  # max N may follow
    "turn to your right",  # N degrees
    "forward",  # a distance
    "go forward five",  # a unit
    "say",  # its text
    "say hello",  # a say text can always go on
    "say [unk] [unk]",
    "if landmark",  # its number
    "go forward until you are",
    "end",  # "end if"
    "please",
])
def test_words_that_a_command_can_continue(text):
    assert command_continues(text) and not command_finished(text)


@pytest.mark.parametrize("text", [
    "stop", "end if", "confirm", "revert", "shutdown", "forward five meters",
    "if landmark three is visible", "stop please", "go forward five meters please",
])
def test_whole_commands_that_nothing_but_a_polite_word_can_follow(text):
    assert not command_continues(text) and command_finished(text)


@pytest.mark.parametrize("text", ["what [unk] is it", "[unk] [unk]", "landmark forward", ""])
def test_what_is_no_command_prefix_continues_nothing(text):
    assert not command_continues(text) and not command_finished(text)


def test_the_check_follows_the_acceptor():
    fsa = compile_grammar(Seq("go", Opt("far", 0.5), Opt("please", 0.5)))
    c = Continuations(fsa, ignored=frozenset({"please"}))
    assert c.continues("go") and c.complete("go")
    assert not c.continues("go far") and c.complete("go far")
    assert not c.continues("go far please") and not c.continues("far")
    plain = Continuations(fsa)  # without ignored words, "please" is a word that matters
    assert plain.continues("go far")
    assert isinstance(fsa, Acceptor) and Alt  # the grammar expressions used here


def test_the_compiled_check_is_built_once():
    assert command_continuations() is command_continuations()


# -- the leveller ---------------------------------------------------------------------------

def speech_chunks(peak_dbfs, seconds=1.5, seed=4):
    """A syllable-like signal (a 220 Hz tone whose loudness swells 4 times a second) with the
    given sample peak, as int16 chunks."""
    t = np.arange(int(seconds * RATE)) / RATE
    x = np.sin(2 * np.pi * 220 * t) * (0.55 + 0.45 * np.sin(2 * np.pi * 4 * t))
    x = x / np.max(np.abs(x)) * 10 ** (peak_dbfs / 20)
    x = x + np.random.default_rng(seed).normal(0, 10 ** (-80 / 20), len(x))
    pcm = np.clip(np.rint(x * 32768), -32768, 32767).astype(np.int16)
    return [pcm[i:i + CHUNK_SAMPLES] for i in range(0, len(pcm) - CHUNK_SAMPLES + 1, CHUNK_SAMPLES)]


def level_all(chunks, config=None, held_ms=0):
    leveller = Leveller(config, held_ms)
    out = [y for x in chunks for y in leveller.push(x)] + leveller.flush()
    return out, leveller


def loudest_dbfs(chunks):
    return max(chunk_energy_dbfs(c) for c in chunks)


@pytest.mark.parametrize("peak_dbfs", [-30.0, -40.0])
def test_quiet_speech_is_raised_into_the_band(peak_dbfs):
    config = LevelConfig()
    chunks = speech_chunks(peak_dbfs)
    out, leveller = level_all(chunks, config)
    assert len(out) == len(chunks)
    assert loudest_dbfs(chunks) < config.low_dbfs - 10
    assert loudest_dbfs(out) == pytest.approx(config.low_dbfs, abs=1.0)
    assert loudest_dbfs(out[:5]) > loudest_dbfs(chunks[:5]) + 10  # the first chunks too


def test_speech_at_an_ordinary_level_passes_unchanged():
    chunks = speech_chunks(-6.0)
    out, leveller = level_all(chunks)
    assert all(np.array_equal(a, b) for a, b in zip(chunks, out))
    assert set(leveller.gains_db) == {0.0}


def test_loud_speech_is_turned_down_at_once_and_never_clips_more():
    chunks = speech_chunks(-0.3)
    config = LevelConfig(high_dbfs=-12.0)
    out, leveller = level_all(chunks, config)
    assert loudest_dbfs(out) == pytest.approx(-12.0, abs=1.0)
    assert max(int(np.abs(c.astype(np.int32)).max()) for c in out) < 32767


def test_a_sudden_loud_word_turns_the_gain_down_in_its_chunk_and_a_quiet_one_raises_it_slowly():
    config = LevelConfig(lookahead_ms=0)
    quiet, loud = speech_chunks(-40.0, 1.0), speech_chunks(-10.0, 0.5)
    out, leveller = level_all(quiet + loud + quiet, config)
    gains = leveller.gains_db
    n, m = len(quiet), len(loud)
    assert gains[n - 1] > 15 and max(gains[n:n + m]) < 1  # down within the first loud chunk
    after = gains[n + m:]
    assert after[0] < 1 and after[-1] - after[0] <= config.boost_db_per_s * len(after) * CHUNK_S + 0.5
    assert max(chunk_energy_dbfs(c) for c in out[n:n + m]) <= config.high_dbfs + 1


def test_the_gain_is_bounded_so_a_silent_room_stays_silent():
    config = LevelConfig()
    room = [np.random.default_rng(i).normal(0, 10 ** (-85 / 20) * 32768, CHUNK_SAMPLES)
            .round().astype(np.int16) for i in range(40)]
    out, leveller = level_all(room, config)
    assert max(leveller.gains_db) == config.max_gain_db
    assert loudest_dbfs(out) < -50


def test_the_look_ahead_holds_the_pre_roll_and_the_first_speech_back():
    config = LevelConfig(lookahead_ms=240)
    leveller = Leveller(config, held_ms=300)
    chunks = speech_chunks(-40.0)
    ready = [leveller.push(c) for c in chunks]
    held = (300 + 240) // CHUNK_MS
    assert all(r == [] for r in ready[:held - 1]) and len(ready[held - 1]) == held
    assert all(len(r) == 1 for r in ready[held:])


def test_invalid_level_settings_are_refused():
    with pytest.raises(ValueError):
        LevelConfig(low_dbfs=-10.0, high_dbfs=-20.0)
    with pytest.raises(ValueError):
        LevelConfig(max_gain_db=-1.0)


# -- Heard: held and the options passed through ---------------------------------------------

def test_heard_reports_held_and_adds_options_only_when_there_are_some():
    from nlu.parser import parse
    from nlu.ranking import Decoder
    from voice.endpointer import Utterance
    from voice.transcriber import Heard

    u = Utterance(samples=np.zeros(480, np.int16), reason=EndReason.SILENCE, start_s=0.3,
                  speech_end_s=1.2, end_s=2.4, noise_floor_dbfs=-70.0, peak_dbfs=-20.0,
                  speech_dbfs=-30.0, held=True)
    sixty, sixteen = parse("turn left sixty degrees"), parse("turn left sixteen degrees")
    plain = Heard(transcript=sixty.text, confidence=0.6, alternatives=[], decoder=Decoder.GRAMMAR,
                  command=sixty, utterance=u)
    assert plain.to_dict()["audio"]["held"] is True and "options" not in plain.to_dict()
    doubtful = Heard(transcript=sixty.text, confidence=0.6, alternatives=[], decoder=Decoder.GRAMMAR,
                     command=sixty, utterance=u, options=(sixty, sixteen))
    assert doubtful.to_dict()["options"] == [sixty.to_dict(), sixteen.to_dict()]
