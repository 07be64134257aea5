"""Allowed numbers and how a wrong value is shown: the one `Range` type and the one describer.

Every contract states its numbers as a Range (the robot API's wire ranges in `api.robot`, a
task's limits in `graph.limits`), checks a value with `value in allowed`, and names a wrong value
in its error with `shown(value)`, so every error reads alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Range:
    """The closed interval low..high of allowed numbers, in `unit` ("" for a count).

    `value in allowed` is true only for an int or float (never a bool) inside it, and only for
    an int when `integer` is set. str() reads "-100 to 100 m"; `interval` reads "[-100, 100] m"
    (the robot API's messages use that form).
    """

    low: float
    high: float
    unit: str = ""
    integer: bool = False  # only ints (not bools, not floats) are allowed

    def __contains__(self, value: Any) -> bool:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False
        if self.integer and not isinstance(value, int):
            return False
        # int/float comparisons are exact in Python, so a 400-digit int is simply too large;
        # NaN compares false and is never in range.
        return self.low <= value <= self.high

    def __str__(self) -> str:
        return f"{plain_number(self.low)} to {plain_number(self.high)}{self._unit}"

    @property
    def interval(self) -> str:
        return f"[{self.low:g}, {self.high:g}]{self._unit}"

    @property
    def _unit(self) -> str:
        return f" {self.unit}" if self.unit else ""


def plain_number(value: float) -> str:
    """A number as a person writes it: "100", "0.001", "25.1327" (six significant digits)."""
    return str(int(value)) if float(value).is_integer() else f"{value:.6g}"


def range_problem(value: Any, allowed: Range) -> str | None:
    """Why `value` is not a number in `allowed` ("... is out of range; allowed: 0 to 999"),
    or None if it is one."""
    if value in allowed:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return (f"must be {'an integer' if allowed.integer else 'a number'}, not "
                f"{shown(value)}; allowed: {allowed}")
    if allowed.integer and not isinstance(value, int):
        return f"must be an integer, not {shown(value)}; allowed: {allowed}"
    return f"{shown(value)} is out of range; allowed: {allowed}"


def shown(value: Any, limit: int = 40) -> str:
    """A received value for an error message, in JSON's words, long ones shortened: "null",
    "the boolean true", "the string 'fast'", "11111...111 (400 digits)", "a list"."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, int):
        digits = str(abs(value)) if abs(value) < 10 ** 4000 else None
        if digits is None:
            return "an integer of more than 4000 digits"
        if len(digits) > limit:
            sign = "-" if value < 0 else ""
            return f"{sign}{digits[:6]}...{digits[-3:]} ({len(digits)} digits)"
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        text = repr(value)
        return f"the string {text if len(text) <= limit else text[:limit - 3] + '...'}"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "an object"
    return type(value).__name__
