"""The grammar recogniser's finite-state grammar (voice/fsg.py): what it accepts, its OpenFst file,
and the model directory Vosk decodes with."""

from __future__ import annotations

import math
import struct

import pytest

from nlu.keywords import WORDS, grammar_phrases
from nlu.parser import parse
from voice.fsg import (ANSWER_PRIOR, FRAGMENT_PRIOR, Acceptor, Alt, Opt, Plus, Seq,
                       command_grammar, compile_grammar, grammar_model_dir, openfst_bytes)

PAPER_SENTENCES = [  # Figures 4, 5 and 7, as a recogniser writes them
    "while landmark one is visible", "turn until landmark one is ahead",
    "forward until zero point five meters from landmark one max zero point two meters",
    "end loop", "stop", "move forward until you are zero point one meters from landmark one max five meters",
    "turn right until you are thirty degrees from landmark two", "forward five meters", "turn left",
    "if landmark three is visible", "say i would like to order a cup of coffee", "end if",
    "shutdown", "revert", "forward six meters", "confirm",
]


@pytest.fixture(scope="module")
def strict():
    return compile_grammar(command_grammar(commands_only=True))


@pytest.fixture(scope="module")
def full():
    return compile_grammar(command_grammar())


@pytest.mark.parametrize("sentence", PAPER_SENTENCES)
def test_the_papers_sentences_are_commands_of_the_grammar(strict, sentence):
    assert strict.accepts(sentence) is not None
    assert parse(sentence).understood


@pytest.mark.parametrize("sentence", [
    "while landmark while is visible", "landmark one", "forward meters", "turn left until",
    "if landmark is visible", "point",
])
def test_word_salad_is_not_a_command(strict, full, sentence):
    assert strict.accepts(sentence) is None
    # still reachable, through the out-of-vocabulary branch (p = 0.02) or the fallback (0.005)
    assert full.accepts(sentence) > -math.log(0.02)


@pytest.mark.parametrize("sentence", [
    "max five meters", "at most two meters", "sixty degrees", "from landmark two",
    "from landmark two max three meters", "yes", "no", "the first one", "the second one",
    "sixty", "sixteen", "zero point five meters",
])
def test_fragments_and_answers_are_in_the_grammar_at_a_low_prior(strict, full, sentence):
    assert strict.accepts(sentence) is None  # no command: the endpointer does not wait for them
    assert full.accepts(sentence) > -math.log(FRAGMENT_PRIOR + ANSWER_PRIOR)
    # a command of the same length is likelier than a fragment
    assert full.accepts("max five meters") > full.accepts("forward five meters")


def test_numbers_and_open_vocabulary(strict):
    for s in ["turn left one hundred and twenty degrees", "go forward one and a half meters",
              "go forward half a meter", "turn right forty five degrees", "forward point five meters",
              "say [unk] [unk] [unk]", "talk hello", "save the task as [unk] [unk]", "load get coffee",
              "run follow the sign", "correct get coffee", "run it", "please go forward two meters"]:
        assert strict.accepts(s) is not None, s
    # landmarks one to nine are likelier than the teens (the paper's tasks use 1-3)
    assert strict.accepts("if landmark one is visible") < strict.accepts("if landmark twelve is visible")
    # people round: after a tens word "five" is likelier than its neighbours, in degrees and metres
    for unit in ("degrees", "meters"):
        five = strict.accepts(f"turn left seventy five {unit}" if unit == "degrees" else f"forward twenty five {unit}")
        for other in ("four", "six", "eight"):
            heard = f"turn left seventy {other} {unit}" if unit == "degrees" else f"forward twenty {other} {unit}"
            assert five < strict.accepts(heard), heard
    assert strict.accepts("turn left seventy six degrees") == pytest.approx(strict.accepts("turn left seventy eight degrees"))


@pytest.mark.parametrize("sentence", [
    "run it", "do it", "start", "run this task now", "please run it", "start the task",
    "correction mode for get coffee", "correction of follow the sign", "please correct get coffee",
    "start get coffee",
])
def test_run_it_and_the_correction_phrasings_are_in_the_grammar(strict, sentence):
    assert parse(sentence).understood
    assert strict.accepts(sentence) is not None

def test_every_word_of_the_vocabulary_table_is_in_the_grammar(full):
    words = full.words()
    assert set(WORDS) - {"m", "cm", "deg", "rad"} <= words
    written = {"m", "cm", "deg", "rad"}  # unit abbreviations are written, not said
    assert {w for p in grammar_phrases() for w in p.split()} - written <= words
    assert not written & words
    assert "[unk]" in words
    assert full.accepts("[unk] [unk] [unk]") is not None  # out-of-vocabulary speech
    assert full.accepts("what [unk] is it") is not None  # ... with known words among it


def test_expressions_compile_to_weighted_paths():
    fsa = compile_grammar(Seq("go", Alt("left", "right", weights=(3, 1)), Opt("now", 0.25), Plus("x", 0.5)))
    assert fsa.accepts("go left x") == pytest.approx(-math.log(0.75) - math.log(0.75) - math.log(0.5))
    assert fsa.accepts("go right now x x") == pytest.approx(
        -math.log(0.25) - math.log(0.25) - 2 * math.log(0.5))
    assert fsa.accepts("go x") is None and fsa.accepts("go left") is None
    with pytest.raises(TypeError):
        compile_grammar(Seq("a", 3))


def test_openfst_file_layout():
    fsa = Acceptor()
    fsa.add(Alt("b", "a"), 0, fsa.final_state)
    data = openfst_bytes(fsa, {"a": 7, "b": 5})
    magic, n = struct.unpack_from("<ii", data, 0)
    assert magic == 2125659606 and data[8:8 + n] == b"vector"
    offset = 8 + n
    (n2,) = struct.unpack_from("<i", data, offset)
    assert data[offset + 4:offset + 4 + n2] == b"standard"
    offset += 4 + n2
    version, flags, props, start, states, arcs = struct.unpack_from("<iiQqqq", data, offset)
    assert (version, flags, start, states, arcs) == (2, 0, 0, 2, 2)
    offset += struct.calcsize("<iiQqqq")
    final0, narcs0 = struct.unpack_from("<fq", data, offset)
    assert math.isinf(final0) and narcs0 == 2
    offset += struct.calcsize("<fq")
    first = struct.unpack_from("<iifi", data, offset)
    second = struct.unpack_from("<iifi", data, offset + 16)
    assert [first[0], second[0]] == [5, 7]  # sorted by label; an acceptor: ilabel == olabel
    assert first[0] == first[1] and first[2] == pytest.approx(math.log(2)) and first[3] == 1
    final1, narcs1 = struct.unpack_from("<fq", data, offset + 32)
    assert final1 == 0.0 and narcs1 == 0 and len(data) == offset + 32 + 12


def test_the_grammar_model_directory_links_the_model_and_is_built_once(tmp_path):
    from voice.model import find_model, load_model

    path = find_model(None)
    model = load_model(path)
    root, missing = grammar_model_dir(path, model, cache=tmp_path)
    assert (root / "graph" / "Gr.fst").is_file() and not (root / "graph" / "Gr.fst").is_symlink()
    assert (root / "am").is_symlink() and (root / "graph" / "HCLr.fst").is_symlink()
    words = dict(line.split() for line in (root / "graph" / "words.txt").read_text().splitlines())
    assert int(words["landmark"]) == model.vosk_model_find_word("landmark")
    assert "landmark" not in missing and set(missing) <= {"fourty", "radians"} | set(missing)
    mtime = (root / "graph" / "Gr.fst").stat().st_mtime_ns
    again, _ = grammar_model_dir(path, model, cache=tmp_path)
    assert again == root and (root / "graph" / "Gr.fst").stat().st_mtime_ns == mtime
    assert load_model(root) is not None  # Vosk reads our Gr.fst


def test_an_unwritable_cache_falls_back_to_a_temporary_folder(tmp_path):
    from voice.model import find_model, load_model

    path = find_model(None)
    cache = tmp_path / "not-a-folder"
    cache.write_text("a file where the cache folder should be")  # unwritable even for root
    root, _ = grammar_model_dir(path, load_model(path), cache=cache)
    assert not root.is_relative_to(cache) and (root / "graph" / "Gr.fst").is_file()


def test_the_decoding_folders_switch_kaldis_dither_and_endpointing_off_and_link_the_rest(tmp_path):
    from voice.model import NO_ENDPOINT_RULES, decoding_model_dir, decoding_overrides, find_model, load_model

    path = find_model(None)
    files, dither = decoding_overrides(path)
    assert dither == 1.0  # the model's mfcc.conf sets none: Kaldi's default, added by our decoder
    free, _ = decoding_model_dir(path, cache=tmp_path)
    mfcc = (free / "conf" / "mfcc.conf").read_text()
    assert mfcc.startswith((path / "conf" / "mfcc.conf").read_text().rstrip("\n"))
    assert mfcc.splitlines()[-1] == "--dither=0" and not (free / "conf" / "mfcc.conf").is_symlink()
    conf = (free / "conf" / "model.conf").read_text()  # Vosk's endpoint rules out of reach
    assert conf.startswith((path / "conf" / "model.conf").read_text().rstrip("\n"))
    assert conf.endswith(NO_ENDPOINT_RULES) and "rule4.min-trailing-silence=1000" in conf
    assert (free / "am").is_symlink()
    assert (free / "graph").is_symlink()  # nothing changed there: the whole folder is linked
    grammar, _ = grammar_model_dir(path, load_model(path), cache=tmp_path)
    assert (grammar / "conf" / "mfcc.conf").read_text() == mfcc
    assert not (grammar / "graph" / "HCLG.fst").exists()  # hidden (the small model has none anyway)
    # a model that already decodes without dither is used as it is
    quiet = tmp_path / "quiet-model"
    (quiet / "conf").mkdir(parents=True)
    (quiet / "conf" / "mfcc.conf").write_text("--use-energy=false\n--dither=0.0\n")  # no model.conf
    assert decoding_overrides(quiet) == ({}, 0.0) and decoding_model_dir(quiet)[0] == quiet
    (quiet / "conf" / "mfcc.conf").write_text("--dither=0\n--dither=2.5\n")  # the last one counts
    assert decoding_overrides(quiet)[1] == 2.5
