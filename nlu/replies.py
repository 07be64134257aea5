"""What the robot says: action descriptions, condition phrases and the paper's prompts (§5).

The teaching dialogue confirms each step ("I will turn until I am facing Landmark 1.", Figure 4)
and then asks for the next one with the paper's prompts; the executor's correction mode speaks
the same descriptions ("Go forward for 5 meters.", Figure 7). The words for an action, a
condition and a number are graph/describe.py's, so the description of a saved task says a step
as its confirmation did.
"""

from __future__ import annotations

from graph import limits
from graph.describe import action_phrase as describe  # noqa: F401  (said from here too)
from graph.describe import (condition_goal, condition_state, degrees, landmark,  # noqa: F401
                            meters, number, quantity)
from graph.vertices import Action, Condition

# The paper's prompts (Figures 4, 5, 7).
NEXT = "What should I do next?"
OTHER_CASE = "What should I do in the other case?"
IN_LOOP = "What should I do in this loop?"
LOOP_ENDED = "Loop Ended. What should I do next?"
NOT_UNDERSTOOD = "Sorry, I did not understand. Could you repeat that?"
SHOULD_CONFIRM = "Should I confirm this action or revert it?"
GIVE_REPLACEMENT = "Please give me a new command to replace this with."


# Refusals of numbers out of the task language's ranges (graph/limits.py), said when taught.
def too_far(direction: str) -> str:
    """ "I can only go forward up to 100 meters at a time." """
    return f"I can only go {direction} up to {meters(limits.MAX_MOVE_DISTANCE_M)} at a time."


def too_short(direction: str) -> str:
    return f"I can only go {direction} by at least {meters(limits.MIN_SAID_DISTANCE_M)}."


def too_much_turn() -> str:
    """ "I can only turn up to 1440 degrees at a time." """
    return f"I can only turn up to {degrees(limits.MAX_MOVE_ROTATION_RAD)} at a time."


def too_little_turn() -> str:
    return f"I can only turn by at least {degrees(limits.MIN_SAID_ANGLE_RAD)}."


def negative_distance(direction: str, distance_m: float) -> str:
    """ "A distance cannot be negative; to go backward, say backward 5 meters." """
    other = "backward" if direction == "forward" else "forward"
    return (f"A distance cannot be negative; to go {other}, say {other} "
            f"{meters(distance_m)}.")


def negative_angle(side: str, angle_rad: float) -> str:
    """ "An angle cannot be negative; to turn the other way, say turn right 90 degrees." """
    other = "right" if side == "left" else "left"
    return (f"An angle cannot be negative; to turn the other way, say turn {other} "
            f"{degrees(angle_rad)}.")


NEGATIVE_DISTANCE = "A distance cannot be negative."
NEGATIVE_ANGLE = "An angle cannot be negative."
NEGATIVE_LANDMARK = "A landmark number cannot be negative."
UNKNOWN_LANDMARK = (f"I only know landmarks {int(limits.LANDMARK_ID.low)} to "
                    f"{int(limits.LANDMARK_ID.high)}.")
TOO_FAR_TO_SEE = f"I can only see landmarks up to {meters(limits.LANDMARK_DISTANCE_M.high)} away."
BEARING_LIMIT = (f"A landmark is at most {degrees(limits.LANDMARK_ANGLE_RAD.high)} from where I "
                 "am heading.")
UNSAYABLE = "I can only say printable text. Could you repeat that?"


# Words that would change a command and that the parser cannot take (nlu/parser.py): it asks.
def negation(word: str) -> str:
    """ "I heard don't, and I can only be told what to do. What should I do instead?" """
    return f"I heard {word}, and I can only be told what to do. What should I do instead?"


def unsupported_unit(unit: str, wanted: str, example: str) -> str:
    """ "I cannot go by seconds. Please say it in meters, for example forward 2 meters." """
    return f"I cannot go by {unit}. Please say it in {wanted}, for example {example}."


ONE_LANDMARK = ("I can check only one landmark at a time. Please give me one condition, for "
                "example: if landmark 1 is visible.")
WHICH_WAY_TO_GO = "Should I go forward or backward? Please say one of them."


def straight_only(side: str) -> str:
    """ "I only go straight forward or backward, not left. To turn, say turn left, then ..." """
    return (f"I only go straight forward or backward, not {side}. To turn, say for example "
            f"turn left, then forward 2 meters.")


def which_way_to_turn(said: list[str]) -> str:
    """ "You said left and clockwise. Should I turn left or right?" """
    return f"You said {' and '.join(said)}. Should I turn left or right?"


# Several steps in one utterance (nlu/parser.py).
def sequence_confirmation(phrases: list[str]) -> str:
    """ "I will go forward for 2 meters, then turn left for 90 degrees." """
    return f"{steps_sentence(phrases)}."


def is_opener(phrase: str) -> bool:
    """Does a step phrase open a block ("if Landmark 3 is seen", "repeat", "otherwise")?"""
    return phrase.startswith(("if ", "while ")) or phrase in ("repeat", "otherwise")


def steps_sentence(phrases: list[str]) -> str:
    """Step phrases in a sentence, in order: "I will go forward for 2 meters, then, if Landmark 3
    is seen, say hello"; a sentence that opens with a block: "If Landmark 3 is seen, I will ..."."""
    phrases = list(phrases)
    lead = []
    while phrases and is_opener(phrases[0]):
        lead.append(phrases.pop(0))
    text = ""
    for k, part in enumerate(phrases):
        if k:
            previous = phrases[k - 1]
            text += ", " if is_opener(previous) else ", then, " if is_opener(part) else ", then "
        text += part
    opening = ", ".join(lead)
    if not phrases:
        return opening[:1].upper() + opening[1:]
    if opening:
        return f"{opening[:1].upper()}{opening[1:]}, I will {text}"
    return f"I will {text}"


def part_not_understood(said: str) -> str:
    return f"Sorry, I did not understand the part \"{said}\". Could you repeat that?"


def on_its_own(said: str) -> str:
    return f"Please say \"{said}\" on its own, not together with other steps."


STOP_LAST = "Stop ends the instruction, so please say it last."

# Task questions and edits (nlu/parser.py, nlu/dialogue.py).
SEQUENCE_REFUSED = "I did not teach any of those steps."
EDIT_WHICH_TASK = "Which task should I change? Say for example: in get coffee, delete step 2."
EDIT_SAVED = "I saved it as a new version."
GOTO_ONLY_CORRECTING = ("I go to a step only while correcting a task: say correct NAME, then go "
                        "to step N.")


def edit_while_teaching(name: str) -> str:
    return (f"I am still being taught {name}. Say stop to finish it, then change it by its step "
            "numbers.")


def cannot_dry_run(name: str) -> str:
    return f"I cannot try a task here. Try it with: teachbot run \"{name}\" --dry-run."


def cannot_run_on(name: str, robot: str) -> str:
    return (f"I cannot run a task on {robot} here. Run it with: teachbot run \"{name}\" "
            f"--robot {robot}.")
STEP_NUMBER = "Steps are numbered from 1. Which step do you mean?"


def edit_step_unknown(said: str) -> str:
    return (f"I can add or put in only a step such as forward 2 meters, turn left or say hello, "
            f"and I did not understand \"{said}\".")


def edit_confirmation(op: str, step: int, name: str | None, new: str | None) -> str:
    """ "In get coffee, I will add turn left for 90 degrees after step 3." """
    where = f"In {name}, I" if name else "I"
    if op == "delete":
        return f"{where} will delete step {step}."
    if op == "replace":
        return f"{where} will change step {step} to {new}."
    place = "after" if op == "insert_after" else "before"
    return f"{where} will add {new} {place} step {step}."


def unreadable(written: str) -> str:
    return f"I cannot read the number {written}. Could you say it again?"


# Did you mean (nlu/dialogue.py): an answer that picks nothing, and the answer "no".
WHICH_ONE = "Sorry, I did not catch which one."
NEITHER = "OK, neither. Please say the step again."


# A fragment: only the tail of a step ("max 5 meters"), said on its own (nlu/parser.py).
def fragment_alone(spoken: str, example: str) -> str:
    """ "I heard only the end of a step: at most 5 meters. Say the whole step, for example: ..." """
    return f"I heard only the end of a step: {spoken}. Say the whole step, for example: {example}."


def fragment_unused(spoken: str, why: str, example: str) -> str:
    """A fragment the dialogue could not add to a step; `why` says what is missing."""
    return (f"I heard only the end of a step, {spoken}, {why}. Say the whole step, for "
            f"example: {example}.")


FRAGMENT_NO_STEP = "and there is no step before it to add it to"
FRAGMENT_TOO_LATE = "too long after the last step to add it there"


def fragment_does_not_fit(described: str) -> str:
    return f"and it does not fit the last step ({described})"


def fragment_does_not_complete(text: str) -> str:
    return f"and it does not complete what you said before it (\"{text}\")"


def if_prompt(condition: Condition) -> str:
    """ "What should I do if Landmark 3 is seen?" (Figure 5)."""
    return f"What should I do if {condition_state(condition)}?"


def confirmation(action: Action, until: Condition | None = None) -> str:
    """ "I will go forward for 5 meters." """
    return f"I will {describe(action, until)}."


def sentence(text: str) -> str:
    """Capitalise the first letter and end with a period: "Go forward for 5 meters." """
    return (text[:1].upper() + text[1:]).rstrip(".") + "."
