"""What a task may hold: the range of every number and the rules for every text, in one place.

The task file reader (graph/store.py), the parser (nlu/parser.py) and the executor
(executor/runner.py) check against these same limits, so a number the parser accepts is one the
store saves and the runner sends to the robot. Units as in graph/vertices.py: meters, radians,
m/s, rad/s; run budgets in vertices and sim seconds.

The move limits are the robot API's own (sim/api.py refuses a move of more than 100 m or four
full turns); graph/ is below sim/ and does not import it, so they are stated again here.
"""

from __future__ import annotations

import math
import re
import unicodedata
from dataclasses import dataclass
from typing import Any

from graph.vertices import Condition, Move, Predicate


@dataclass(frozen=True)
class Range:
    """The closed interval low..high of allowed values, in `unit` ("" for a count)."""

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
        unit = f" {self.unit}" if self.unit else ""
        return f"{_number(self.low)} to {_number(self.high)}{unit}"


def _number(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else f"{value:.6g}"


# --- moves (Move of §3.4): one vertex's motion ------------------------------------------------
MAX_MOVE_DISTANCE_M = 100.0  # the robot API's limit on |(dx, dy)| of one move
MAX_MOVE_ROTATION_RAD = 8 * math.pi  # the robot API's limit on |dtheta|: four full turns
MOVE_DISTANCE_M = Range(-MAX_MOVE_DISTANCE_M, MAX_MOVE_DISTANCE_M, "m")  # dx, dy
MOVE_ROTATION_RAD = Range(-MAX_MOVE_ROTATION_RAD, MAX_MOVE_ROTATION_RAD, "rad")  # dtheta
# Speed caps: the robot lowers any cap above its own limits (0.75 m/s, 1 rad/s on the sim), so
# these only keep a file's caps sensible for an indoor service robot.
SPEED_CAP_MPS = Range(0.0, 2.0, "m/s")  # vt
TURN_RATE_CAP_RADPS = Range(0.0, 4.0, "rad/s")  # vr

# What a user may say (nlu/parser.py): nothing the replies would round to zero.
MIN_SAID_DISTANCE_M = 0.01  # replies say distances to the centimeter
MIN_SAID_ANGLE_RAD = math.radians(1.0)

# --- conditions (§4): landmarks and what is asked of them -------------------------------------
# ArUco ids; the largest predefined dictionary (ARUCO_ORIGINAL) has 1024 markers, the sim's
# DICT_4X4_50 uses 0..49.
LANDMARK_ID = Range(0, 999, integer=True)  # the robot API's landmark ids (sim/api.py)
LANDMARK_DISTANCE_M = Range(0.0, 100.0, "m")  # a distance condition's value
LANDMARK_ANGLE_RAD = Range(0.0, math.pi, "rad")  # an angle condition's value: a bearing magnitude

# --- a task file's structure ------------------------------------------------------------------
MAX_VERTICES = 100_000  # a 10 MB task file holds about 50,000
VERTEX_ID = Range(0, MAX_VERTICES - 1, integer=True)  # ids, children and start
FORMAT_VERSION = Range(1, 2 ** 31 - 1, integer=True)
MAX_TEXT_CHARS = 10_000  # longest say text
MAX_NAME_CHARS = 200  # longest task name

# --- a run (executor/runner.py Budget) --------------------------------------------------------
RUN_STEPS = Range(1, 1_000_000, integer=True)  # vertices executed
RUN_TIME_S = Range(0.001, 86_400.0, "s")  # sim seconds spent executing: at most a day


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


def move_problem(move: Move) -> tuple[str, str] | None:
    """(key, why) for the first thing `move` may not do, or None if the robot may be sent it.

    Each of dx, dy, dtheta, vt, vr in its range; the displacement |(dx, dy)| at most
    MAX_MOVE_DISTANCE_M; a cap above zero for each part of the motion that moves.
    """
    for key, allowed in (("dx", MOVE_DISTANCE_M), ("dy", MOVE_DISTANCE_M),
                         ("dtheta", MOVE_ROTATION_RAD), ("vt", SPEED_CAP_MPS),
                         ("vr", TURN_RATE_CAP_RADPS)):
        problem = range_problem(getattr(move, key), allowed)
        if problem:
            return key, problem
    distance_m = math.hypot(move.dx, move.dy)
    if distance_m > MAX_MOVE_DISTANCE_M:
        return "dx", (f"the displacement (dx, dy) is {distance_m:.6g} m; allowed: at most "
                      f"{_number(MAX_MOVE_DISTANCE_M)} m")
    if (move.dx or move.dy) and move.vt <= 0:
        return "vt", "is 0 m/s but the move goes somewhere; allowed: above 0 m/s"
    if move.dtheta and move.vr <= 0:
        return "vr", "is 0 rad/s but the move turns; allowed: above 0 rad/s"
    return None


def condition_problem(condition: Condition) -> tuple[str, str] | None:
    """(key, why) for the first value of `condition` out of its range, or None."""
    problem = range_problem(condition.landmark, LANDMARK_ID)
    if problem:
        return "landmark", problem
    allowed = {Predicate.DISTANCE: LANDMARK_DISTANCE_M,
               Predicate.ANGLE: LANDMARK_ANGLE_RAD}.get(condition.predicate)
    if allowed is not None:
        problem = range_problem(condition.value, allowed)
        if problem:
            return "value", problem
    return None


# Unicode categories refused in say texts and names: control characters (ESC, NUL, newline,
# DEL, C1), lone surrogates (not text: they cannot be encoded), line and paragraph separators.
UNPRINTABLE_CATEGORIES = frozenset({"Cc", "Cs", "Zl", "Zp"})
# The same characters as one regex (Cc, Cs, Zl, Zp in that order), for speed on long texts.
_UNPRINTABLE = re.compile("[\x00-\x1f\x7f-\x9f\ud800-\udfff\u2028\u2029]")


def text_problem(text: str, limit: int = MAX_TEXT_CHARS) -> str | None:
    """Why `text` is not one line of printable Unicode text of at most `limit` characters."""
    if len(text) > limit:
        return f"is {len(text)} characters long; the limit is {limit}"
    found = _UNPRINTABLE.search(text)
    if found is None:
        return None
    char = found.group()
    what = "a lone surrogate" if unicodedata.category(char) == "Cs" else "the control character"
    return (f"holds {what} U+{ord(char):04X} at character {found.start()}; allowed: one line "
            "of printable Unicode text")


def printable(text: str) -> str:
    """`text` with every unprintable character (see UNPRINTABLE_CATEGORIES) replaced by U+FFFD."""
    return _UNPRINTABLE.sub("\ufffd", text)


def shown(value: Any, limit: int = 40) -> str:
    """A value for an error message, long numbers shortened ("11111...111 (400 digits)")."""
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
