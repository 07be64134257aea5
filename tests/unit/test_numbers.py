"""Numbers as digits or words ("zero point one", "one point five", "forty five", "-5", ...)."""

import math

import pytest

from nlu.numbers import NumberSpan, find_numbers, number_words, read_number

CASES = [
    ("0.1", 0.1), ("5", 5.0), ("120", 120.0), (".5", 0.5),
    ("zero", 0.0), ("seven", 7.0), ("twelve", 12.0), ("twenty", 20.0),
    ("zero point one", 0.1), ("one point five", 1.5), ("point five", 0.5),
    ("two point two five", 2.25), ("one point oh five", 1.05), ("zero point twenty five", 0.25),
    ("forty five", 45.0), ("ninety", 90.0), ("one hundred", 100.0), ("a hundred", 100.0),
    ("hundred", 100.0), ("one hundred and twenty", 120.0), ("one hundred twenty", 120.0),
    ("three hundred and sixty", 360.0), ("two thousand three hundred and four", 2304.0),
    ("half", 0.5), ("half a", 0.5), ("one and a half", 1.5), ("two and a half", 2.5),
]


@pytest.mark.parametrize("text,value", CASES, ids=[c[0] for c in CASES])
def test_a_number_reads_whole(text, value):
    words = text.split()
    assert read_number(words, 0) == NumberSpan(value, 0, len(words))


def test_numbers_are_found_in_order_with_their_spans():
    words = "forward zero point one meters from landmark two max five meters".split()
    assert find_numbers(words) == [NumberSpan(0.1, 1, 4), NumberSpan(2.0, 7, 8),
                                   NumberSpan(5.0, 9, 10)]


@pytest.mark.parametrize("text,values", [
    ("five five", [5.0, 5.0]),  # two numbers, not fifty-five
    ("twenty twenty", [20.0, 20.0]),
    ("one hundred and", [100.0]),  # a trailing "and" is not part of the number
    ("oh", []),  # an interjection, not zero
    ("a cup", []),
    ("point", []),
])
def test_word_sequences_that_are_not_one_number(text, values):
    assert [n.value for n in find_numbers(text.split())] == values


def test_number_words_cover_every_reading_word():
    words = set(number_words())
    assert {"zero", "nineteen", "ninety", "hundred", "thousand", "point", "half", "and"} <= words


@pytest.mark.parametrize("text,value", [
    ("-5", -5.0), ("+5", 5.0), ("\u22125", -5.0), ("1,000", 1000.0), ("1,000.25", 1000.25),
    ("1e3", 1000.0), ("2.5e-1", 0.25), ("1e400", math.inf), ("-0", -0.0),
    ("minus five", -5.0), ("negative one point five", -1.5),
])
def test_written_numbers_keep_their_sign_and_exponent(text, value):
    words = text.split()
    span = read_number(words, 0)
    assert span == NumberSpan(value, 0, len(words))
    assert math.copysign(1.0, span.value) == math.copysign(1.0, value)


@pytest.mark.parametrize("text", ["5.5.5", "1,5", "1,0000", "1,,000", "minus -5", "minus 5.5.5"])
def test_a_token_that_is_no_number_has_a_problem_not_a_guess(text):
    span = read_number(text.split(), 0)
    assert span is not None and span.problem and math.isnan(span.value)
