"""The ears' grammar names the robots: the spoken names' words are in it, words the speech model
does not know are left out (and logged once per name), and a new name is swapped in."""

from __future__ import annotations

import time

import pytest


@pytest.fixture(scope="module")
def model_and_path():
    from voice.model import decoding_model_dir, find_model, load_model

    path = find_model()
    free_dir, _ = decoding_model_dir(path)
    return load_model(free_dir), path


def grammar_words(root) -> set[str]:
    lines = (root / "graph" / "words.txt").read_text().splitlines()
    return {line.split()[0] for line in lines}


def test_the_grammar_for_robot_names_has_their_spoken_words_and_not_unknown_ones(
        model_and_path, tmp_path):
    from voice.fsg import grammar_model_dir

    model, path = model_and_path
    assert model.vosk_model_find_word("bravo") >= 0 and model.vosk_model_find_word("cobot") < 0
    plain, _ = grammar_model_dir(path, model, cache=tmp_path)
    named, missing = grammar_model_dir(path, model, cache=tmp_path, robots=("bravo", "cobot2"))
    assert "bravo" not in grammar_words(plain)
    assert {"bravo", "two"} <= grammar_words(named)
    assert "cobot" in missing and "cobot" not in grammar_words(named)


def test_unheard_words_names_each_robot_the_model_cannot_say(model_and_path):
    from assistant.ears import unheard_words

    model, _ = model_and_path
    assert unheard_words(("alpha", "bravo", "cobot2"), model) == {"cobot2": ["cobot"]}


def wait_until(condition, timeout_s: float = 300.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.1)
    return True


def test_the_ears_follow_new_names_and_log_an_unhearable_one_once(capsys):
    from assistant.ears import Ears

    names = ["alpha"]
    ears = Ears(robots=("alpha",)).open()
    try:
        first = ears._transcriber.recogniser.grammar_decoders
        assert ears.robots == ("alpha",) and first
        ears.follow(lambda: tuple(names))
        names.append("cobot2")
        assert wait_until(lambda: ears.robots == ("alpha", "cobot2"))
        names.append("bravo")
        assert wait_until(lambda: ears.robots == ("alpha", "bravo", "cobot2"))
        recogniser = ears.open()._transcriber.recogniser  # after the swap (the ears' thread)
        assert recogniser.grammar_decoders is not first
        assert len(recogniser.grammar_decoders) == len(recogniser.leads_ms)
        assert "cobot" in recogniser.missing_words
    finally:
        ears.close()
    err = capsys.readouterr().err
    assert err.count("robot name 'cobot2' cannot be heard: the speech model has no word "
                     "'cobot'") == 1
    assert "robot name 'alpha'" not in err and "robot name 'bravo'" not in err
    assert "the speech grammar hears the robot names alpha, bravo\n" in err  # not cobot2
