"""The command language's one vocabulary table: keywords, units, defaults (§3.2 Tables 1-2, §4).

The parser (`nlu/parser.py`) spots these words in an utterance, in order, and drops every word
that is not here, as the paper does. The speech grammar (`voice/`) is built from
`grammar_phrases()`, so a keyword added to the table below is heard as soon as it is parsed.

Beyond the paper's keywords, the table holds the words users say for the same things (direction
words like "clockwise", motion verbs like "spin", "head", "back up"; units like feet and inches,
converted), collected from robot-control intent sets (Rhasspy and hassil sentence templates, and
the robot skills written with them: "move 10 feet forward", "turn 45 degrees to your right", "go
back 3 meters"). Words the parser cannot take but that would change a command (a negation, a
unit of time or steps, two directions at once) are listed too, so it asks instead of dropping
them; and the words of several steps in one utterance ("then", "and then", "after that") and of
the task questions and edits ("what does NAME do", "try NAME", "in NAME, after step 3, add ...").

Defaults follow the paper's figures (Figure 4b, 5b): forward moves at vt = 0.5 m/s, vr = 0.5 rad/s,
turns at 0.2 / 0.2; a turn without an angle is 90 degrees; a closed-loop turn is bounded by two
full turns (Figure 5b's -12.5 rad); a closed-loop move without "max" is bounded by 10 meters.
"""

from __future__ import annotations

import math
from enum import StrEnum

from nlu.numbers import number_words


class Keyword(StrEnum):
    """What a recognised word (or phrase) means to the parser."""

    FORWARD = "forward"
    BACKWARD = "backward"
    GO = "go"  # go / move: forward unless a direction says otherwise
    TURN = "turn"
    LEFT = "left"
    RIGHT = "right"
    AROUND = "around"  # "turn around": half a turn
    SAY = "say"  # say / talk, followed by free text
    UNTIL = "until"  # makes the action closed-loop (DoUntil)
    MAX = "max"  # the bound of a closed-loop action ("max 5 meters")
    IF = "if"
    WHILE = "while"
    DO = "do"  # do / repeat: opens a do-while body
    ELSE = "else"
    END = "end"
    LOOP = "loop"
    NOTHING = "nothing"  # "nothing" closes a branch with no steps (an empty else)
    SAVE = "save"
    LOAD = "load"
    RUN = "run"  # run / start NAME; without a name, "run it": the task just taught
    CORRECT = "correct"  # correct / correction NAME: run a task in correction mode (§3.5)
    SHUTDOWN = "shutdown"
    STOP = "stop"
    CONFIRM = "confirm"
    REVERT = "revert"
    CANCEL = "cancel"  # cancel / undo: remove the last step
    LANDMARK = "landmark"
    VISIBLE = "visible"
    NOT = "not"
    FACING = "facing"
    DISTANCE_UNIT = "distance unit"
    ANGLE_UNIT = "angle unit"


# Single words -> keyword. Inflections users actually say are listed explicitly.
WORDS: dict[str, Keyword] = {
    "forward": Keyword.FORWARD, "forwards": Keyword.FORWARD, "straight": Keyword.FORWARD,
    "backward": Keyword.BACKWARD, "backwards": Keyword.BACKWARD, "back": Keyword.BACKWARD,
    "reverse": Keyword.BACKWARD,
    "go": Keyword.GO, "move": Keyword.GO, "drive": Keyword.GO, "going": Keyword.GO,
    "moving": Keyword.GO,
    "drives": Keyword.GO, "driving": Keyword.GO, "head": Keyword.GO, "proceed": Keyword.GO,
    "travel": Keyword.GO, "roll": Keyword.GO, "walk": Keyword.GO,
    "advance": Keyword.FORWARD, "onward": Keyword.FORWARD, "onwards": Keyword.FORWARD,
    "retreat": Keyword.BACKWARD, "backup": Keyword.BACKWARD,
    "turn": Keyword.TURN, "rotate": Keyword.TURN, "turning": Keyword.TURN,
    "rotating": Keyword.TURN, "spin": Keyword.TURN, "spinning": Keyword.TURN,
    "pivot": Keyword.TURN,
    "left": Keyword.LEFT, "right": Keyword.RIGHT, "around": Keyword.AROUND,
    # a turn seen from above: clockwise is to the right (the robot's dtheta < 0)
    "clockwise": Keyword.RIGHT, "counterclockwise": Keyword.LEFT,
    "anticlockwise": Keyword.LEFT,
    "say": Keyword.SAY, "talk": Keyword.SAY,
    "until": Keyword.UNTIL, "till": Keyword.UNTIL,
    "max": Keyword.MAX, "maximum": Keyword.MAX,
    "if": Keyword.IF,
    "while": Keyword.WHILE,
    "do": Keyword.DO, "repeat": Keyword.DO,
    "else": Keyword.ELSE, "otherwise": Keyword.ELSE,
    "end": Keyword.END, "finish": Keyword.END,
    "loop": Keyword.LOOP,
    "nothing": Keyword.NOTHING,
    "save": Keyword.SAVE, "load": Keyword.LOAD, "run": Keyword.RUN, "start": Keyword.RUN,
    "correct": Keyword.CORRECT, "correction": Keyword.CORRECT,
    "shutdown": Keyword.SHUTDOWN,
    "stop": Keyword.STOP,
    "confirm": Keyword.CONFIRM, "confirmed": Keyword.CONFIRM,
    "revert": Keyword.REVERT,
    "cancel": Keyword.CANCEL, "undo": Keyword.CANCEL,
    "landmark": Keyword.LANDMARK, "sign": Keyword.LANDMARK, "marker": Keyword.LANDMARK,
    "tag": Keyword.LANDMARK,
    "visible": Keyword.VISIBLE, "seen": Keyword.VISIBLE, "see": Keyword.VISIBLE,
    "detected": Keyword.VISIBLE,
    "not": Keyword.NOT, "cannot": Keyword.NOT, "invisible": Keyword.NOT,
    "facing": Keyword.FACING, "face": Keyword.FACING, "ahead": Keyword.FACING,
}

# Multi-word phrases, matched before single words (longest first).
PHRASES: dict[tuple[str, ...], Keyword] = {
    ("shut", "down"): Keyword.SHUTDOWN,
    ("at", "most"): Keyword.MAX,
    ("no", "longer"): Keyword.NOT,
    ("in", "front"): Keyword.FACING,
    ("straight", "ahead"): Keyword.FACING,
    ("counter", "clockwise"): Keyword.LEFT,  # "counter-clockwise": the hyphen splits words
    ("anti", "clockwise"): Keyword.LEFT,
    ("back", "up"): Keyword.BACKWARD,
}

# Units. Every number inside the project is meters or radians (§3.4).
DISTANCE_UNITS_M: dict[str, float] = {
    "meters": 1.0, "meter": 1.0, "metres": 1.0, "metre": 1.0, "m": 1.0,
    "centimeters": 0.01, "centimeter": 0.01, "centimetres": 0.01, "centimetre": 0.01, "cm": 0.01,
    "millimeters": 0.001, "millimeter": 0.001, "millimetres": 0.001, "millimetre": 0.001,
    # imperial units, converted (the robot confirms in meters); "in" is no unit: it is a word
    "feet": 0.3048, "foot": 0.3048, "inches": 0.0254, "inch": 0.0254,
    "yards": 0.9144, "yard": 0.9144,
}
ANGLE_UNITS_RAD: dict[str, float] = {
    "degrees": math.pi / 180.0, "degree": math.pi / 180.0, "deg": math.pi / 180.0,
    "radians": 1.0, "radian": 1.0, "rad": 1.0,
    "revolutions": 2.0 * math.pi, "revolution": 2.0 * math.pi,
}
# Words after a number that are units the robot cannot go by: it asks for meters or degrees.
UNSUPPORTED_UNITS = frozenset({"second", "seconds", "sec", "secs", "minute", "minutes", "min",
                               "mins", "hour", "hours", "steps", "paces", "pace", "percent",
                               "times", "miles", "mile", "kilometers", "kilometres",
                               "kilometer", "kilometre", "km"})
# Words that say what not to do ("don't turn left", "never stop"): the robot asks what to do
# instead rather than drop them ("don't" is tokenized "don not"). Before a command's keyword;
# after it, "not" belongs to a condition ("if landmark 3 is not visible").
NEGATIONS = frozenset({"don", "dont", "never", "not", "cannot", "mustn", "shouldn"})
NEGATIONS_SAID = ("don't", "do not", "never")  # as the speech grammar hears them before a step
DEGREE_SIGN = "°"  # the tokenizer reads "30°" as "30 degrees"

# Several steps in one utterance (nlu/parser.py): the utterance is split at these words, and at
# "and" between two whole commands ("go forward 2 meters and turn right 30 degrees").
SEQUENCE_SEPARATORS = ("and then", "and after that", "after that", "then", "afterwards",
                       "and afterwards")
SEQUENCE_AND = "and"

# The task questions and edits (nlu/parser.py): "what does NAME do", "describe NAME", "try NAME",
# "dry run NAME", "what would NAME do", "go to step 5", "in NAME, after step 3, add turn left",
# "in NAME, delete step 2", "in NAME, change step 3 to forward 6 meters", "run NAME on ROBOT".
DESCRIBE_OPENERS = (("what", "does"), ("what", "is"), ("describe",), ("explain",),
                    ("tell", "me", "about"))
DESCRIBE_CLOSER = "do"  # "what does NAME do"
DRY_RUN_OPENERS = (("dry", "run"), ("try",), ("test",), ("simulate",), ("rehearse",),
                   ("what", "would"))
DRY_RUN_CLOSER = "do"  # "what would NAME do"
GOTO_VERBS = ("go", "jump", "skip", "move")
GOTO_WORDS = ("back", "to", "on")  # "go back to step 2", "skip on to step 4"
STEP_WORD = "step"
EDIT_IN = ("in", "for")  # "in get coffee, ...": the task an edit changes
EDIT_PLACES = {"after": "insert_after", "before": "insert_before"}
EDIT_ADD = ("add", "insert", "put", "do")
EDIT_DELETE = ("delete", "remove", "drop")
EDIT_REPLACE = ("change", "replace")
EDIT_REPLACE_LINKS = ("to", "with", "by", "into")
ROBOT_LINK = "on"  # "run get coffee on cobot 2"

# Words that introduce a task name after save / load / run ("save the task as get coffee").
NAME_FILLER = frozenset({"as", "the", "this", "that", "it", "task", "called", "named", "my"})
POLITE_WORDS = frozenset({"please", "now", "thanks", "thank", "you"})
# "run it", "do it", "start", "run this task now": run the task just taught. One of these verbs,
# then nothing but one of these objects (and polite words); only "start" may stand alone ("do"
# alone opens a do loop, and "run" alone asks for a task name).
RUN_IT_VERBS = ("run", "do", "start")
RUN_IT_OBJECTS = ("it", "this", "that", "the task", "this task")
RUN_IT_ALONE = "start"
# Words between "correct" and the task name: "correction mode for NAME", "correction of NAME".
CORRECTION_MODE = "mode"
CORRECTION_LINKS = ("for", "of")
# Words that point at something rather than name it: a task name made only of these, NAME_FILLER
# and POLITE_WORDS is no name ("load their", "run those", like "load that").
POINTING_WORDS = frozenset({"their", "there", "these", "those", "them", "here", "its", "his", "her",
                            "our", "your", "a", "an"})

# Answers to a did-you-mean question (nlu/dialogue.py), after polite words are dropped; besides
# these, the number or landmark that picks an option, "say" / "save", or an option in full.
# (Not in grammar_phrases(): the speech grammar offers them as answers of their own.)
ANSWER_YES = ("yes", "yeah", "yep", "yes please", "correct", "that one")  # the first option
ANSWER_NO = ("no", "nope", "neither", "none", "no neither", "neither of them", "none of them",
             "no none of them", "no neither of them")  # none of them
ANSWER_ORDINALS = {"first": 0, "second": 1, "third": 2, "last": -1}  # "the first one", "second"
# Words around an answer that do not change it ("the second one", "i said sixty").
ANSWER_FILLER = frozenset({"the", "one", "i", "said", "meant", "mean", "did", "it", "was", "is",
                           "option", "choice"})

# Defaults from the paper's figures (Figure 4b, 5b).
FORWARD_VT_MPS = 0.5  # m/s, translational speed of forward/backward moves
FORWARD_VR_RADPS = 0.5  # rad/s, rotational speed of forward/backward moves
TURN_VT_MPS = 0.2  # m/s, translational speed of turns
TURN_VR_RADPS = 0.2  # rad/s, rotational speed of turns
DEFAULT_TURN_RAD = math.radians(90.0)  # "turn left" without an angle
TURN_AROUND_RAD = math.pi  # "turn around"
CLOSED_LOOP_TURN_BOUND_RAD = 4.0 * math.pi  # two full turns (Figure 5b: -12.5 rad)
CLOSED_LOOP_MOVE_BOUND_M = 10.0  # a closed-loop move without "max" goes at most 10 meters

# Words that commonly sit between the keywords; the speech grammar needs them to hear whole
# sentences ("move forward until you are 0.1 meters from landmark 1 max 5 meters").
FILLER_WORDS = (
    "you", "are", "i", "am", "is", "the", "a", "an", "for", "to", "your", "from", "of", "and",
    "then", "please", "by", "in", "this", "case", "other", "next", "when", "can", "again",
    "on", "it", "as", "task", "called", "named", "following", "more", "away", "no", "longer",
    "at", "most", "front", "shut", "down", "half", "would", "like", "order", "cup", "coffee",
    "hello", "get", "sign", "follow", "what", "should", "could", "have",
    "after", "that", "afterwards", "does", "would", "step", "me", "about",
)

# Phrases of the command language, as a user says them (for the speech grammar).
COMMAND_PHRASES = (
    "move forward", "go forward", "go backward", "turn left", "turn right", "turn around",
    "until you are", "until you see", "meters from landmark", "degrees from landmark",
    "is visible", "is not visible", "is seen", "is ahead", "you are facing", "do while",
    "repeat while", "end if", "end else", "end while", "end loop", "do the following",
    "save as", "shut down", "at most",
    "and then", "after that", "what does", "what would", "dry run", "go to step", "tell me about",
    "after step", "before step", "delete step", "remove step", "change step", "replace step",
)


def grammar_phrases() -> list[str]:
    """Every word and phrase of the command language, for a grammar-constrained recogniser.

    Keywords, direction words, units, number words, and the filler words that commonly occur
    in commands. Sorted and without duplicates.
    """
    items: set[str] = set(WORDS)
    items.update(" ".join(phrase) for phrase in PHRASES)
    items.update(DISTANCE_UNITS_M)
    items.update(ANGLE_UNITS_RAD)
    items.update(number_words())
    items.update(NAME_FILLER)
    items.update(POLITE_WORDS)
    items.update(RUN_IT_VERBS)
    items.update(RUN_IT_OBJECTS)
    items.update((CORRECTION_MODE, *CORRECTION_LINKS))
    items.update(FILLER_WORDS)
    items.update(COMMAND_PHRASES)
    items.update(SEQUENCE_SEPARATORS)
    items.update(NEGATIONS_SAID)
    items.update(u for u in UNSUPPORTED_UNITS if len(u) > 4)  # said, not written ("secs")
    for opener in (*DESCRIBE_OPENERS, *DRY_RUN_OPENERS):
        items.add(" ".join(opener))
    items.update((DESCRIBE_CLOSER, DRY_RUN_CLOSER, STEP_WORD, ROBOT_LINK, *GOTO_VERBS,
                  *GOTO_WORDS, *EDIT_IN, *EDIT_PLACES, *EDIT_ADD, *EDIT_DELETE, *EDIT_REPLACE,
                  *EDIT_REPLACE_LINKS))
    return sorted(items)
