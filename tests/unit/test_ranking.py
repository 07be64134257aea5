"""The choice among the recognisers' hypotheses (nlu/ranking.py), on scripted N-best lists."""

from __future__ import annotations

import math

from nlu.hypotheses import Hypothesis, Word
from nlu.parser import CommandKind, parse
from nlu.ranking import (DOUBT_RATIO, MAX_OPTIONS, ROUNDER_DOUBT_RATIO, Decoder, askable, choose,
                         roundness, vote)


def words(text, start=0.0, step=0.3):
    return tuple(Word(w, start + i * step, start + (i + 1) * step)
                 for i, w in enumerate(text.split()))


def hyp(text, score=100.0, start=0.0):
    return Hypothesis(words(text, start), score)


def test_grammar_command_is_used_and_misheard_numbers_are_repaired_from_the_n_best():
    c = choose([hyp("turn right until you are thirty degrees from landmark to", 101),
                hyp("turn right until you are thirty degrees from landmark two", 100)],
               [hyp("turn right until you're thirty degrees from landmark to")])
    assert c.decoder == Decoder.GRAMMAR and c.transcript.endswith("landmark two")
    assert 0 < c.confidence < 0.5  # the repaired hypothesis was the runner-up


def test_out_of_vocabulary_speech_is_not_understood_even_if_forced_onto_grammar_words():
    mostly_unk = choose([hyp("[unk] [unk] turn [unk] [unk]")], [hyp("i'd like to return the book")])
    assert not mostly_unk.command.understood
    # forced words fit the audio badly: the free hypothesis scores far higher (measured ~40/s)
    forced = choose([hyp("while tag eleven is visible", 100.0)], [hyp("what time is it", 150.0)])
    assert forced.transcript == "what time is it" and forced.decoder == Decoder.FREE
    assert not forced.command.understood
    # a command the free recogniser merely misheard fits about as well: the grammar is trusted
    noisy = choose([hyp("forward six meters", 100.0)], [hyp("home with me", 101.0)])
    assert noisy.command.understood


def test_say_payload_with_unknown_words_comes_from_the_free_recogniser():
    c = choose([hyp("say [unk] [unk] closed today")], [hyp("say the kitchen is closed today")])
    assert c.decoder == Decoder.GRAMMAR_FREE and c.transcript == "say the kitchen is closed today"
    # the free recogniser misheard the keyword: its words after the grammar's "say" are spliced on
    c = choose([hyp("say [unk] [unk]")], [Hypothesis(words("so the kitchen", 0.0), 50.0)])
    assert c.transcript == "say the kitchen"
    # every payload word known to the grammar: kept as heard, pronoun I restored
    c = choose([hyp("say i would like to order a cup of coffee")],
               [hyp("so you would like to order a cup of coffee")])
    assert c.decoder == Decoder.GRAMMAR
    assert c.transcript == "say I would like to order a cup of coffee"


def test_a_keyword_the_free_recogniser_heard_without_a_name_is_no_command():
    # "hello there" (espeak-ng en-us): the free recogniser's own hypotheses with "load" name no
    # task, so no lower-ranked "the load air" is taken and nothing is spliced on
    grammar = [Hypothesis((Word("load", 0.33, 0.75), Word("[unk]", 0.81, 1.2)), 95.7)]
    free = [hyp("the load their", 98.9), hyp("the load there", 98.9), hyp("the load air", 97.9)]
    c = choose(grammar, free)
    assert not c.command.understood
    # with a name it is the free recogniser's most likely hypothesis that heard the keyword
    free = [hyp("the low their", 99.0), hyp("the load get coffee", 98.0), hyp("the load air", 97.9)]
    assert choose(grammar, free).command.name == "get coffee"


def test_the_payload_keyword_is_the_one_both_recognisers_heard():
    # "say" and "save" differ by a consonant: the grammar's runner-up "say", which the free
    # recogniser heard throughout, beats its "save" that the free recogniser never heard
    grammar = [hyp("save [unk] load [unk]", 142.4), hyp("say [unk] load named [unk]", 140.8)]
    free = [hyp("say the kitchen is closed today", 120.0), hyp("say lucky is closed today", 119.0)]
    c = choose(grammar, free)
    assert c.transcript == "say the kitchen is closed today" and c.decoder == Decoder.GRAMMAR_FREE
    # ... but not a "say" the grammar holds below MIN_ALTERNATIVE_SHARE (here e^-6 = 0.25 %)
    grammar = [hyp("save as [unk] [unk]", 142.4), hyp("say [unk] [unk]", 136.4)]
    c = choose(grammar, [hyp("say as get coffee", 120.0)])
    assert c.command.kind == CommandKind.SAVE
    # and when they agree nothing changes
    c = choose([hyp("save as [unk]", 142.4), hyp("say [unk]", 141.0)],
               [hyp("save as lunch", 120.0)])
    assert c.transcript == "save as lunch"


def test_nothing_heard_is_nothing():
    c = choose([], [])
    assert c.transcript == "" and c.decoder == Decoder.NONE and c.confidence is None


def test_the_grammar_readings_of_the_frame_shifts_vote():
    nine, eight = "turn until landmark nine is ahead", "turn until landmark eight is ahead"
    free = [hyp("don't feel landmark idea of head", 150.0)]
    choice, index = vote([[hyp(eight, 172.6), hyp(nine, 171.0)], [hyp(nine, 170.0)],
                          [hyp(nine, 171.3)]],
                         free)
    assert choice.transcript == nine and index == 1  # two of three: the first of them
    choice, index = vote([[hyp(eight)], [hyp("turn until landmark six is ahead")], [hyp(nine)]],
                         free)
    assert choice.transcript == eight and index == 0  # no majority: the unshifted reading
    choice, index = vote([], [hyp("go forward two meters")])  # no grammar recogniser
    assert choice.decoder == Decoder.FREE and choice.transcript == "go forward two meters"
    # a reading that heard nothing (the grammar recogniser exists) never passes a free command
    choice, index = vote([[], [], []], [hyp("go forward two meters")])
    assert not choice.command.understood


def test_each_text_is_parsed_once_and_the_choice_carries_its_command(monkeypatch):
    parsed = []
    monkeypatch.setattr("nlu.ranking.parse", lambda text: parsed.append(text) or parse(text))
    grammar = [hyp("turn right until you are thirty degrees from landmark to", 101),
               hyp("turn right until you are thirty degrees from landmark two", 100)]
    free = [hyp("turn right until you're thirty degrees from landmark to")]
    choice, _ = vote([grammar, grammar[::-1], grammar], free)
    assert choice.transcript.endswith("landmark two")
    assert choice.command == parse(choice.transcript) and choice.command.understood
    assert parsed and len(parsed) == len(set(parsed))  # no text twice, over all three readings


def test_a_run_it_or_correction_only_the_free_recogniser_heard_is_taken_from_it():
    # wordier than the grammar's sentences: the grammar heard nothing it can parse
    grammar = [hyp("[unk] [unk] [unk] [unk] [unk]")]
    for said, kind in [("correction mode for get coffee", CommandKind.CORRECT),
                       ("please start the task now", CommandKind.RUN_IT)]:
        choice, _ = vote([grammar], [hyp(said)])
        assert choice.command.kind == kind
        assert (choice.transcript, choice.decoder) == (said, Decoder.FREE)
    # only from its first word on: "the correct get coffee" is no request
    choice, _ = vote([grammar], [hyp("i think that is correct get coffee")])
    assert not choice.command.understood


def shares(*pairs):
    """A grammar N-best with these shares of its probability mass: [(text, share), ...]."""
    return [hyp(text, math.log(share)) for text, share in pairs]


def test_a_number_the_readings_hold_nearly_as_well_as_the_chosen_one_is_asked_about():
    sixty, sixteen = "turn right sixty degrees", "turn right sixteen degrees"
    readings = [shares((sixteen, 0.55), (sixty, 0.45)), shares((sixty, 0.5), (sixteen, 0.5)),
                shares((sixteen, 0.6), (sixty, 0.4))]
    choice, _ = vote(readings, [hyp("the right sixteen degrees")])
    assert choice.command == parse(sixteen)  # the most likely stays the chosen command
    assert [o.text for o in choice.options] == [sixteen, sixty]
    # clearly ahead (the rival holds less than ROUNDER_DOUBT_RATIO of its support, the ratio for
    # a rounder rival such as sixty): no question
    readings = [shares((sixteen, 0.9), (sixty, 0.1))] * 3
    choice, _ = vote(readings, [hyp("the right sixteen degrees")])
    assert choice.command == parse(sixteen) and choice.options == ()
    assert 0.1 / 0.9 < ROUNDER_DOUBT_RATIO < DOUBT_RATIO


def test_a_rival_less_round_than_the_chosen_number_is_not_asked_about():
    sixty, sixteen = "turn right sixty degrees", "turn right sixteen degrees"
    assert roundness(parse(sixty)) > roundness(parse(sixteen))
    readings = [shares((sixty, 0.55), (sixteen, 0.45)), shares((sixteen, 0.5), (sixty, 0.5)),
                shares((sixty, 0.6), (sixteen, 0.4))]
    choice, _ = vote(readings, [hyp("the right sixty degrees")])
    assert choice.command == parse(sixty) and choice.options == ()
    # as round as each other (landmarks, "five" / "eight" meters is not): asked
    facing = "turn until you are facing landmark {}"
    nine, eight = facing.format("nine"), facing.format("eight")
    readings = [shares((nine, 0.55), (eight, 0.45))] * 3
    choice, _ = vote(readings, [])
    assert [o.until.landmark for o in choice.options] == [9, 8]
    assert roundness(parse("forward five meters")) > roundness(parse("forward eight meters"))
    assert roundness(parse("forward half a meter")) > \
        roundness(parse("forward zero point eight meters"))


def test_a_rounder_rival_is_asked_about_at_a_lower_ratio_and_an_as_round_one_is_not():
    nine, five, eight = "forwards nine meters", "forwards five meters", "forwards eight meters"
    assert roundness(parse(five)) > roundness(parse(nine)) == roundness(parse(eight))
    # a third of the chosen command's support: below DOUBT_RATIO, above ROUNDER_DOUBT_RATIO
    assert ROUNDER_DOUBT_RATIO < 0.25 / 0.75 < DOUBT_RATIO
    choice, _ = vote([shares((nine, 0.75), (five, 0.25))] * 3, [hyp("forwards nine meter")])
    assert choice.command == parse(nine)
    assert [o.text for o in choice.options] == [nine, five]
    # "eight" is no rounder than "nine": the same support asks nothing
    choice, _ = vote([shares((nine, 0.75), (eight, 0.25))] * 3, [hyp("forwards nine meter")])
    assert choice.command == parse(nine) and choice.options == ()
    # a rounder rival still has to hold ROUNDER_DOUBT_RATIO of the support
    choice, _ = vote([shares((nine, 0.92), (five, 0.08))] * 3, [hyp("forwards nine meter")])
    assert choice.command == parse(nine) and choice.options == ()


def test_roundness_counts_the_amounts_as_spoken_not_in_meters_or_radians():
    # 30 centimeters is 0.3 meters, but people say "thirty": a multiple of 15
    thirty, fifty, eight = (parse(f"forward {n} centimeters") for n in ("thirty", "fifty", "eight"))
    assert roundness(thirty) > roundness(fifty) > roundness(eight)
    assert roundness(parse("forward fifty centimeters")) == roundness(parse("forward fifty meters"))
    assert roundness(parse("forward fifty centimeters")) > \
        roundness(parse("forward zero point five meters"))
    # landmark numbers are names: "landmark twelve" is no less round than "landmark one"
    assert roundness(parse("while landmark twelve is visible")) == \
        roundness(parse("while landmark one is visible")) == 0
    assert roundness(parse("forward until you are one meter from landmark three max five meters")) \
        == roundness(parse("forward one meter")) + roundness(parse("forward five meters"))


def test_landmarks_and_bounds_are_numbers_too_and_at_most_three_options_are_offered():
    said = "forward until you are one meter from landmark {} max five meters"
    readings = [shares((said.format("three"), 0.35), (said.format("eight"), 0.33),
                       (said.format("two"), 0.32))] * 3
    choice, _ = vote(readings, [])
    assert len(choice.options) == MAX_OPTIONS == 3
    assert [o.until.landmark for o in choice.options] == [3, 8, 2]
    readings = [shares(("forward five meters max eight meters", 0.5),
                       ("forward five meters max nine meters", 0.5))]
    assert len(vote(readings, [])[0].options) in (0, 2)  # whatever parses, never one option


def test_commands_that_differ_in_a_word_are_not_asked_about():
    # a direction is a word, not a number (the wire format's sign); so is "not"
    for a, b in [("turn right sixty degrees", "turn left sixty degrees"),
                 ("turn right until landmark three is visible",
                  "turn right until landmark three is not visible"),
                 ("forward two meters", "backward two meters"),
                 ("forward two meters", "turn right two degrees")]:
        choice, _ = vote([shares((a, 0.5), (b, 0.5))], [])
        assert choice.command.understood and choice.options == (), (a, b)


def test_say_or_save_with_the_same_text_is_asked_about_when_both_recognisers_are_torn():
    grammar = [shares(("say [unk]", 0.5), ("save as [unk]", 0.5))] * 3
    free = shares(("say hello", 0.5), ("save as hello", 0.5))
    choice, _ = vote(grammar, free)
    assert [o.to_dict()["kind"] for o in choice.options] in (["action", "save"],
                                                             ["save", "action"])
    assert choice.options[0] == choice.command
    said = {o.action.text if o.kind == CommandKind.ACTION else o.name for o in choice.options}
    assert said == {"hello"}
    # the free recogniser heard "say" throughout: clearly a say command
    choice, _ = vote(grammar, shares(("say hello", 0.9), ("so hello", 0.1)))
    assert choice.command.to_dict()["vertex"]["action"]["text"] == "hello"
    assert choice.options == ()


def test_a_choice_that_is_not_understood_asks_nothing():
    choice, _ = vote([shares(("[unk] [unk] [unk]", 1.0))], [hyp("what time is it")])
    assert not choice.command.understood and choice.options == ()


def test_askable_is_the_same_command_but_for_numbers_or_say_and_save():
    assert askable(parse("turn right 60 degrees"), parse("turn right 16 degrees"))
    assert askable(parse("while landmark 3 is visible"), parse("while landmark 8 is visible"))
    assert askable(parse("say hello"), parse("save the task as hello"))
    assert askable(parse("save as hello"), parse("say hello"))
    assert not askable(parse("say hello"), parse("save as goodbye"))
    assert not askable(parse("turn right 60 degrees"), parse("turn right 60 degrees"))
    assert not askable(parse("turn right 60 degrees"), parse("turn left 16 degrees"))
    assert not askable(parse("if landmark 3 is visible"), parse("while landmark 3 is visible"))
    assert not askable(parse("turn right 60 degrees"), parse("what time is it"))
