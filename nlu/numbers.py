"""Numbers in utterances, as digits ("0.1", "120", "-5", "1,000", "2.5e1") or words ("zero point
one", "forty five", "one hundred and twenty", "a hundred", "half a meter", "one and a half",
"minus five").

Speech recognisers write numbers as words, typists as digits; both must mean the same (§4: the
parser takes "the nearest numerical value" next to a keyword). This module finds the numbers in
a list of lower-case tokens and says which tokens each one spans, so the parser can skip them.
A number is read as written: its sign and exponent are kept, and a token that looks like a
number but is not one ("5.5.5", "1,5") is a `NumberSpan` with a `problem`, never a guess.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

UNITS = {
    "zero": 0, "oh": 0, "one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6,
    "seven": 7, "eight": 8, "nine": 9,
}
TEENS = {
    "ten": 10, "eleven": 11, "twelve": 12, "thirteen": 13, "fourteen": 14, "fifteen": 15,
    "sixteen": 16, "seventeen": 17, "eighteen": 18, "nineteen": 19,
}
TENS = {
    "twenty": 20, "thirty": 30, "forty": 40, "fourty": 40, "fifty": 50, "sixty": 60,
    "seventy": 70, "eighty": 80, "ninety": 90,
}
SCALES = {"hundred": 100, "thousand": 1000}
HALF = "half"
POINT = "point"
# Sign words before a number. They are read from typed text; the speech grammar does not offer
# them (number_words()), as no taught motion is negative.
SIGN_WORDS = {"minus": -1.0, "negative": -1.0}
MINUS_SIGNS = "-\u2212"  # hyphen-minus and U+2212 MINUS SIGN

# A token the tokenizer reads as written digits (nlu/parser.py), well formed or not.
SIGN = r"[+\-\u2212]"
DIGITS_BODY = r"(?:[0-9][0-9.,]*[0-9]|[0-9]|\.[0-9]+)(?:[eE][+\-]?[0-9]+)?"
DIGITS_TOKEN = f"{SIGN}?{DIGITS_BODY}"
_DIGITS = re.compile(DIGITS_TOKEN)
# A well-formed written number: digits with an optional fraction, or digits grouped in threes
# by commas ("1,000"); an optional exponent.
_WRITTEN = re.compile(r"(?P<sign>[+\-\u2212]?)"
                      r"(?P<body>[0-9]+(?:\.[0-9]+)?|\.[0-9]+"
                      r"|[0-9]{1,3}(?:,[0-9]{3})+(?:\.[0-9]+)?)"
                      r"(?P<exponent>[eE][+\-]?[0-9]+)?")


@dataclass(frozen=True)
class NumberSpan:
    """A number found in the tokens: its value and the token range [start, end) it covers.

    `problem` says why a token that looks like a number cannot be read (its value is then NaN).
    `value` may be negative, or infinite for digits beyond a float ("1e400").
    """

    value: float
    start: int
    end: int
    problem: str | None = None


def read_written(word: str) -> tuple[float, str | None]:
    """A number written in digits -> (value, None), or (NaN, why it cannot be read)."""
    match = _WRITTEN.fullmatch(word)
    if match is None:
        return math.nan, (f"the number {word!r} is not one I can read (write it like 1.5, "
                          "1,000 or 1e3)")
    value = float(match["body"].replace(",", "") + (match["exponent"] or ""))
    return (-value if match["sign"] and match["sign"] in MINUS_SIGNS else value), None


def number_words() -> list[str]:
    """Every word this module reads as (part of) a number, for the speech grammar."""
    return sorted({*UNITS, *TEENS, *TENS, *SCALES, HALF, POINT, "and", "a"} - {"oh"})


def _is_number_word(word: str) -> bool:
    return word in UNITS or word in TEENS or word in TENS or word in SCALES


def _read_words(tokens: list[str], i: int) -> tuple[float, int] | None:
    """Read a whole number in words from tokens[i:], e.g. "one hundred and twenty"."""
    n = len(tokens)
    start = i
    total = 0
    current = 0
    last: str | None = None  # class of the last word read: unit, teen, tens, hundred, thousand
    while i < n:
        word = tokens[i]
        if word == "a" and last is None and i + 1 < n and tokens[i + 1] in SCALES:
            current = 1  # "a hundred"
            last = "unit"
        elif word in UNITS and word != "oh" and last in (None, "tens", "hundred", "thousand"):
            current += UNITS[word]
            last = "unit"
        elif word in TEENS and last in (None, "hundred", "thousand"):
            current += TEENS[word]
            last = "teen"
        elif word in TENS and last in (None, "hundred", "thousand"):
            current += TENS[word]
            last = "tens"
        elif word == "hundred" and last in (None, "unit", "teen", "tens") and current < 100:
            current = (current or 1) * 100
            last = "hundred"
        elif word == "thousand" and last in (None, "unit", "teen", "tens", "hundred"):
            total += (current or 1) * 1000
            current = 0
            last = "thousand"
        elif (word == "and" and last in ("hundred", "thousand") and i + 1 < n
              and (tokens[i + 1] in UNITS or tokens[i + 1] in TEENS or tokens[i + 1] in TENS)):
            pass  # "one hundred and twenty"
        else:
            break
        i += 1
    if i == start or last is None:
        return None
    return float(total + current), i


def _read_fraction(tokens: list[str], i: int) -> tuple[str, int]:
    """Read the digits after "point": "point one five" -> "15"; "point twenty five" -> "25"."""
    digits = ""
    n = len(tokens)
    while i < n:
        word = tokens[i]
        if word in UNITS:
            digits += str(UNITS[word])
        elif word in TENS:
            digits += str(TENS[word] // 10)
            if i + 1 < n and tokens[i + 1] in UNITS and tokens[i + 1] not in ("zero", "oh"):
                digits += str(UNITS[tokens[i + 1]])
                i += 1
            else:
                digits += "0"
        elif word in TEENS:
            digits += str(TEENS[word])
        elif word.isascii() and word.isdigit():
            digits += word
        else:
            break
        i += 1
    return digits, i


def read_number(tokens: list[str], i: int) -> NumberSpan | None:
    """The number starting exactly at tokens[i], or None if no number starts there."""
    n = len(tokens)
    if i >= n:
        return None
    word = tokens[i]
    if _DIGITS.fullmatch(word):
        value, problem = read_written(word)
        return NumberSpan(value, i, i + 1, problem)
    if word in SIGN_WORDS:  # "minus five"
        number = read_number(tokens, i + 1)
        if number is None:
            return None
        if number.problem or tokens[i + 1] in SIGN_WORDS or tokens[i + 1][:1] in "+" + MINUS_SIGNS:
            return NumberSpan(math.nan, i, number.end,
                              f"{word} {tokens[i + 1]} is not a number I can read")
        return NumberSpan(SIGN_WORDS[word] * number.value, i, number.end)
    if word == HALF:  # "half a meter", "half"
        end = i + 1
        if end < n and tokens[end] in ("a", "an"):
            end += 1
        return NumberSpan(0.5, i, end)
    if word == POINT:  # "point five"
        digits, end = _read_fraction(tokens, i + 1)
        if digits:
            return NumberSpan(float("0." + digits), i, end)
        return None
    if word == "oh":  # "oh" alone is an interjection, not a zero
        return None
    whole = _read_words(tokens, i)
    if whole is None:
        return None
    value, end = whole
    if end < n and tokens[end] == POINT:
        digits, after = _read_fraction(tokens, end + 1)
        if digits:
            return NumberSpan(float(f"{int(value)}.{digits}"), i, after)
    # "one and a half"
    if end + 2 < n and tokens[end] == "and" and tokens[end + 1] == "a" and tokens[end + 2] == HALF:
        return NumberSpan(value + 0.5, i, end + 3)
    return NumberSpan(value, i, end)


def find_numbers(tokens: list[str]) -> list[NumberSpan]:
    """Every number in the tokens, left to right, without overlaps."""
    found: list[NumberSpan] = []
    i = 0
    while i < len(tokens):
        span = read_number(tokens, i)
        if span is None:
            i += 1
        else:
            found.append(span)
            i = span.end
    return found


def is_number_token(word: str) -> bool:
    """Whether a single token can be part of a number (digits or a number word)."""
    return bool(_DIGITS.fullmatch(word)) or _is_number_word(word) or word in (HALF, POINT)
