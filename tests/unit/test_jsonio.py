"""The strict JSON loader (graph/jsonio.py): what `json.loads` lets through is refused by place."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from api.errors import TeachbotError
from api.jsonio import JSONFormatError, loads


@pytest.mark.parametrize("text, place, reason", [
    ('{"text": "forward 1 meter", "text": "run x"}', "", "duplicate key 'text'"),
    ('{"a": [{"b": 1, "b": 2}]}', "a[0]", "duplicate key 'b'"),
    ('{"vx": NaN}', "vx", "NaN is not allowed"),
    ('{"vx": -Infinity}', "vx", "-Infinity is not allowed"),
    ('{"vx": 1e400}', "vx", "the number 1e400 is too large"),
    ('{"vx": ' + "1" * 400 + "}", "vx", "(400 digits) is too large"),
    ('{"vx": -' + "9" * 5000 + "}", "vx", "(5000 digits) is too large"),
    ('{"say": ["ok", "hello \\ud800 world"]}', "say[1]", "lone surrogate U+D800 at character 6"),
    ('{"\\udfff": 1}', "", "a key holds a lone surrogate U+DFFF"),
    ('{"a": 1', "", "truncated JSON"),
    ("{nope", "", "not valid JSON"),
    ("", "", "truncated JSON"),
])
def test_refused_with_place_and_reason(text, place, reason):
    with pytest.raises(JSONFormatError) as caught:
        loads(text)
    assert caught.value.place == place
    assert reason in caught.value.reason
    assert isinstance(caught.value, TeachbotError)
    assert str(caught.value) == (f"{place}: {caught.value.reason}" if place
                                 else caught.value.reason)


def test_depth_size_and_encoding_limits():
    assert loads("[" * 10 + "]" * 10, max_depth=10) == [[[[[[[[[[]]]]]]]]]]
    with pytest.raises(JSONFormatError, match="nested too deeply; the limit is 9 levels"):
        loads("[" * 10 + "]" * 10, max_depth=9)
    with pytest.raises(JSONFormatError, match="nested too deeply"):
        loads("[" * 100_000 + "]" * 100_000)
    with pytest.raises(JSONFormatError, match="is 11 bytes; the limit is 10 bytes"):
        loads(b'{"a": "bc"}', max_bytes=10)
    with pytest.raises(JSONFormatError, match=r"not UTF-8 text \(byte 7\)"):
        loads(b'{"a": "\xff"}')
    with pytest.raises(JSONFormatError, match="must be text or bytes"):
        loads(42)


def test_what_strict_json_keeps():
    text = '{"a": [1, -0.0, 1e308, 0.1, "caf\\u00e9 \\ud83d\\ude00", null, true], "b": {}}'
    assert loads(text) == json.loads(text)
    assert loads(text.encode()) == json.loads(text)
    assert math.copysign(1.0, loads("-0.0")) == -1.0
    assert loads(str(10 ** 300)) == 10 ** 300  # finite as a float: the reader judges its range


json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(), st.floats(allow_nan=False,
                                                                 allow_infinity=False),
              st.text()),
    lambda children: st.one_of(st.lists(children, max_size=4),
                               st.dictionaries(st.text(max_size=5), children, max_size=4)),
    max_leaves=20)


@settings(max_examples=200, deadline=None)
@given(value=json_values)
def test_whatever_json_dumps_writes_loads_back_equal(value):
    text = json.dumps(value, allow_nan=False)
    try:
        loaded = loads(text)
    except JSONFormatError as error:  # only an integer too large for a float is refused
        assert "too large" in error.reason
        return
    assert loaded == value


@settings(max_examples=300, deadline=None)
@given(text=st.text(alphabet=st.characters(blacklist_categories=()), max_size=40)
       | st.binary(max_size=40)
       | st.from_regex(r'\{"[a-z]": (-?[0-9]{1,400}(\.[0-9]+)?([eE][+-]?[0-9]{1,4})?|NaN|'
                       r'-?Infinity|"\\u[dD][89a-fA-F][0-9a-fA-F]{2}")\}', fullmatch=True))
def test_any_input_gives_a_value_of_finite_numbers_and_encodable_text_or_a_format_error(text):
    try:
        value = loads(text)
    except JSONFormatError:
        return
    stack = [value]
    while stack:
        item = stack.pop()
        if isinstance(item, dict):
            stack.extend(item.keys())
            stack.extend(item.values())
        elif isinstance(item, list):
            stack.extend(item)
        elif isinstance(item, str):
            item.encode("utf-8")
        elif isinstance(item, (int, float)) and not isinstance(item, bool):
            assert math.isfinite(float(item))
