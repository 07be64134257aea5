"""What a task may hold: the range of every number and the rules for every text, in one place.

The task file reader (graph/store.py), the parser (nlu/parser.py) and the executor
(executor/runner.py) check against these same limits, so a number the parser accepts is one the
store saves and the runner sends to the robot. Units as in graph/vertices.py: meters, radians,
m/s, rad/s; run budgets in vertices and sim seconds.

The move limits and landmark ids are the robot API's own (`api.robot` refuses a move of more
than 100 m or four full turns). `Range`, `range_problem` and `shown` come from `api.ranges`, so
a task file's errors read like the robot's.
"""

from __future__ import annotations

import math
import re
import unicodedata

from api import robot
from api.ranges import Range, plain_number, range_problem, shown  # noqa: F401 - the task's too
from graph.vertices import Condition, Move, Predicate

# --- moves (Move of §3.4): one vertex's motion ------------------------------------------------
MAX_MOVE_DISTANCE_M = robot.MAX_MOVE_DISTANCE_M  # |(dx, dy)| of one move: 100 m
MAX_MOVE_ROTATION_RAD = robot.MAX_MOVE_ROTATION_RAD  # |dtheta|: four full turns
MOVE_DISTANCE_M = robot.MOVE_DISPLACEMENT_M  # dx, dy
MOVE_ROTATION_RAD = robot.MOVE_ROTATION_RAD  # dtheta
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
LANDMARK_ID = robot.LANDMARK_ID  # the robot API's landmark ids, 0 to 999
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


# The range of each number of a move, and of a condition's value for the predicates that have one
# (meters for distance, radians for angle).
MOVE_RANGES: dict[str, Range] = {"dx": MOVE_DISTANCE_M, "dy": MOVE_DISTANCE_M,
                                 "dtheta": MOVE_ROTATION_RAD, "vt": SPEED_CAP_MPS,
                                 "vr": TURN_RATE_CAP_RADPS}
VALUE_RANGES: dict[Predicate, Range] = {Predicate.DISTANCE: LANDMARK_DISTANCE_M,
                                        Predicate.ANGLE: LANDMARK_ANGLE_RAD}


def move_problem(move: Move) -> tuple[str, str] | None:
    """(key, why) for the first thing `move` may not do, or None if the robot may be sent it.

    Each of dx, dy, dtheta, vt, vr in its range; the displacement |(dx, dy)| at most
    MAX_MOVE_DISTANCE_M; a cap above zero for each part of the motion that moves.
    """
    for key, allowed in MOVE_RANGES.items():
        problem = range_problem(getattr(move, key), allowed)
        if problem:
            return key, problem
    distance_m = math.hypot(move.dx, move.dy)
    if distance_m > MAX_MOVE_DISTANCE_M:
        return "dx", (f"the displacement (dx, dy) is {distance_m:.6g} m; allowed: at most "
                      f"{plain_number(MAX_MOVE_DISTANCE_M)} m")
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
    allowed = VALUE_RANGES.get(condition.predicate)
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
