"""Strict JSON: how every teachbot file and message is decoded (task files, lessons, payloads).

`json.loads` accepts what no teachbot file or message should hold: duplicate keys (the last one
silently wins), NaN and Infinity, numbers too large for a float (a 400-digit integer), lone
surrogates from "\\ud800" escapes, and nesting deep enough to exhaust the stack. `loads()`
refuses each with a `JSONFormatError` naming the place (`vertices[2].action.dx`) and the rule.
So every number it returns is an int or a float that is finite as a float, and every string is
encodable Unicode. Ranges and keys are the reader's business (graph/store.py, api/robot.py).
"""

from __future__ import annotations

import json
import math
from typing import Any

from api.errors import JSONFormatError

MAX_BYTES = 10 * 1024 * 1024
MAX_DEPTH = 64  # a task file is 5 levels deep; a payload fewer
_MAX_INT_DIGITS = 309  # 10**309 > the largest float: longer digit strings are never finite


class _Refused:
    """A value the decoder met and the walk after it refuses, once it knows the place."""

    def __init__(self, reason: str) -> None:
        self.reason = reason


class _Duplicated(dict):
    """An object that had a key twice (its reason names the key)."""

    reason = ""


def _parse_int(text: str) -> int | _Refused:
    digits = text.lstrip("-")
    if len(digits) <= _MAX_INT_DIGITS:
        value = int(text)
        try:
            float(value)
            return value
        except OverflowError:
            pass
    shown = text if len(text) <= 20 else f"{text[:7]}...{text[-3:]} ({len(digits)} digits)"
    return _Refused(f"the number {shown} is too large; numbers must be finite (at most about "
                    "1.8e308)")


def _parse_float(text: str) -> float | _Refused:
    value = float(text)
    if math.isfinite(value):
        return value
    shown = text if len(text) <= 20 else f"{text[:7]}...{text[-3:]}"
    return _Refused(f"the number {shown} is too large; numbers must be finite (at most about "
                    "1.8e308)")


def _parse_constant(name: str) -> _Refused:
    return _Refused(f"{name} is not allowed; numbers must be finite")


def _pairs(pairs: list[tuple[str, Any]]) -> dict:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            duplicated = _Duplicated(out)
            shown = repr(key) if len(key) <= 40 else repr(key[:37]) + "..."
            duplicated.reason = f"duplicate key {shown}; each key may appear once in an object"
            return duplicated
        out[key] = value
    return out


def loads(data: str | bytes | bytearray | memoryview, *, max_bytes: int = MAX_BYTES,
          max_depth: int = MAX_DEPTH) -> Any:
    """The value of strict JSON `data` (UTF-8 bytes or text); JSONFormatError if it is not.

    Refused: more than `max_bytes`, not UTF-8, not JSON (or cut short), duplicate keys, NaN,
    Infinity, numbers beyond a float, lone surrogates, nesting deeper than `max_depth`.
    """
    if isinstance(data, (bytes, bytearray, memoryview)):
        raw = bytes(data)
        if len(raw) > max_bytes:
            raise JSONFormatError(f"is {len(raw)} bytes; the limit is {max_bytes} bytes")
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as error:
            raise JSONFormatError(f"not UTF-8 text (byte {error.start})") from None
    elif isinstance(data, str):
        text = data
        if len(text) > max_bytes:
            raise JSONFormatError(f"is {len(text)} characters; the limit is {max_bytes} bytes")
    else:
        raise JSONFormatError(f"must be text or bytes, not {type(data).__name__}")
    try:
        value = json.loads(text, object_pairs_hook=_pairs, parse_int=_parse_int,
                           parse_float=_parse_float, parse_constant=_parse_constant)
    except json.JSONDecodeError as error:
        truncated = error.pos >= len(text.rstrip()) or error.msg.startswith("Unterminated")
        what = "truncated JSON (it ends too early)" if truncated else "not valid JSON"
        raise JSONFormatError(f"{what}: {error.msg} at line {error.lineno} column "
                              f"{error.colno}") from None
    except RecursionError:
        raise JSONFormatError(f"JSON nested too deeply; the limit is {max_depth} levels") \
            from None
    _check(value, max_depth)
    return value


def _check(value: Any, max_depth: int) -> None:
    """Walk the decoded value (iteratively) and raise at the first refused thing, by place."""
    stack: list[tuple[Any, str, int]] = [(value, "", 1)]
    while stack:
        item, place, depth = stack.pop()
        if isinstance(item, _Refused):
            raise JSONFormatError(item.reason, place)
        if isinstance(item, str):
            _check_string(item, place, "string")
        elif isinstance(item, (dict, list)):
            if depth > max_depth:
                raise JSONFormatError(f"JSON nested too deeply; the limit is {max_depth} "
                                      "levels", place)
            if isinstance(item, _Duplicated):
                raise JSONFormatError(item.reason, place)
            if isinstance(item, dict):
                for key in reversed(list(item)):
                    _check_string(key, place, "key")
                    stack.append((item[key], f"{place}.{key}" if place else key, depth + 1))
            else:
                for index in range(len(item) - 1, -1, -1):
                    stack.append((item[index], f"{place}[{index}]", depth + 1))


def _check_string(text: str, place: str, what: str) -> None:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError as error:  # only a lone surrogate cannot be encoded
        raise JSONFormatError(f"a {what} holds a lone surrogate U+{ord(text[error.start]):04X} "
                              f"at character {error.start}; it is not Unicode text",
                              place) from None
