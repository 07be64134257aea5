"""What a task does, in plain English read off its graph ("What does get coffee do?").

`describe(graph)` reads the graph's blocks (graph/blocks.py) and says them in order, nested as
the graph is, with no vertex ids:

    In get coffee, first I go forward until I am 0.1 meters from Landmark 1, at most 5 meters.
    Then I turn right until I am 30 degrees from Landmark 2. ... Then, if Landmark 3 is seen,
    I say I would like to order a cup of coffee. Otherwise, I shut down.

Its `steps` are the numbered steps the description says, in the order it says them: every
action, and every check that opens or closes a block (the "if", the "while", a do-while's
"again as long as"). Edits by voice ("in get coffee, delete step 2", graph/edit.py) use these
numbers. A saved task loaded into this one (§3.3) is found when `load` offers the library's
tasks, and said by its name ("I do follow the sign: ...").

The words for one action or condition are the ones the robot confirms a step with while it is
taught ("I will go forward for 5 meters.", Figures 4, 5, 7); they live here, below the dialogue
(nlu/replies.py), so that both say a step the same way.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, replace

from graph.blocks import Act, Block, DoWhile, If, Subtask, While, blocks, same_steps, walk
from graph.vertices import Action, Condition, Graph, Move, Predicate, Say, Shutdown

# The bound of a closed-loop turn taught without one ("turn until landmark 1 is ahead"): two
# full turns (Figure 5b's -12.5 rad). Said without "at most", as the robot confirms it.
SEARCH_TURN_RAD = 4.0 * math.pi
MIN_SUBTASK_STEPS = 2  # a saved task of one step is not looked for inside others


@dataclass(frozen=True)
class Step:
    """One numbered step of a description."""

    number: int  # 1-based, in the order the description says the steps
    vertex: int  # the vertex id it is in the graph
    text: str  # the step on its own: "go forward for 5 meters", "if Landmark 3 is seen"
    depth: int  # how many blocks it is inside (0: the task's own sequence)


@dataclass(frozen=True)
class Description:
    text: str  # the whole description, sentences in one paragraph (to be spoken)
    steps: list[Step]
    outline: list[str]  # the numbered steps, one a line, indented by depth, with "otherwise:"

    def step(self, number: int) -> Step | None:
        return self.steps[number - 1] if 1 <= number <= len(self.steps) else None

    def printed(self) -> str:
        """The text, a blank line and the outline (`teachbot tasks describe` prints this)."""
        return self.text + "\n\n" + "".join(line + "\n" for line in self.outline)


Library = Mapping[str, Graph] | Callable[[], Iterable[tuple[str, Graph]]]


def describe(graph: Graph, *, name: str | None = None, load: Library | None = None) -> Description:
    """The plain-English description of `graph` (named `name`, else the graph's own name).

    `load`: the saved tasks that may be loaded in it, as {name: graph} or a callable yielding
    (name, graph) pairs; a run of steps that is one of them is said as that task.
    """
    name = name if name is not None else graph.name
    sequence = blocks(graph)
    if load is not None:
        sequence = _find_subtasks(sequence, _tasks(load, name), whole=False)
    writer = _Writer(sequence)
    return Description(writer.paragraph(sequence, name), writer.steps, writer.lines)


# --- the words for one action or condition ---------------------------------------------------

def number(value: float) -> str:
    """A number as the robot says it: 5, 0.1, 1.25 (at most two decimals, no trailing zeros)."""
    if not math.isfinite(value) or abs(value) >= 1e15:
        return f"{value:g}"
    rounded = round(value, 2)
    if rounded == int(rounded):
        return str(int(rounded))
    return f"{rounded:.2f}".rstrip("0")


def quantity(value: float, unit: str) -> str:
    """"5 meters", "1 meter", "30 degrees"."""
    text = number(value)
    return f"{text} {unit}" if text == "1" else f"{text} {unit}s"


def meters(value_m: float) -> str:
    return quantity(abs(value_m), "meter")


def degrees(angle_rad: float) -> str:
    return quantity(abs(math.degrees(angle_rad)), "degree")


def landmark(number_: int) -> str:
    return f"Landmark {number_}"


def condition_state(condition: Condition) -> str:
    """The condition as a state of the world: "Landmark 3 is seen", "I am 0.5 meters from
    Landmark 1", "I am not facing Landmark 2"."""
    name = landmark(condition.landmark)
    negation = " not" if condition.negate else ""
    if condition.predicate == Predicate.VISIBLE:
        return f"{name} is{negation} seen"
    if condition.predicate == Predicate.DISTANCE:
        return f"I am{negation} {meters(condition.value or 0.0)} from {name}"
    if condition.predicate == Predicate.ANGLE:
        return f"I am{negation} {degrees(condition.value or 0.0)} from {name}"
    return f"I am{negation} facing {name}"


def condition_goal(condition: Condition) -> str:
    """The condition as the goal of a closed-loop action, after "until": "I see Landmark 1",
    "I am 0.1 meters from Landmark 1", "I am facing Landmark 1"."""
    if condition.predicate == Predicate.VISIBLE:
        name = landmark(condition.landmark)
        return f"I no longer see {name}" if condition.negate else f"I see {name}"
    return condition_state(condition)


def action_phrase(action: Action, until: Condition | None = None) -> str:
    """The action in words, lower-case start, no final period: "go forward for 5 meters",
    "turn left for 90 degrees", "turn until I am facing Landmark 1", "go forward until I am
    0.1 meters from Landmark 1, at most 5 meters", "say hello", "shut down"."""
    if isinstance(action, Say):
        return f"say {action.text}"
    if isinstance(action, Shutdown):
        return "shut down"
    if isinstance(action, Move):
        return _move_phrase(action, until)
    return str(action)


def _move_phrase(move: Move, until: Condition | None) -> str:
    straight = move.dy == 0.0 and move.dtheta == 0.0
    turning = move.dx == 0.0 and move.dy == 0.0 and move.dtheta != 0.0
    if straight and move.dx != 0.0:
        direction = "forward" if move.dx > 0 else "backward"
        if until is None:
            return f"go {direction} for {meters(move.dx)}"
        return f"go {direction} until {condition_goal(until)}, at most {meters(move.dx)}"
    if turning:
        side = "left" if move.dtheta > 0 else "right"
        if until is None:
            return f"turn {side} for {degrees(move.dtheta)}"
        # A closed-loop turn to the left is the default search turn, said without a side
        # ("I will turn until I am facing Landmark 1.", Figure 4).
        text = "turn" if move.dtheta > 0 else "turn right"
        text += f" until {condition_goal(until)}"
        if not math.isclose(abs(move.dtheta), SEARCH_TURN_RAD):
            text += f", at most {degrees(move.dtheta)}"
        return text
    if move.dx == 0.0 and move.dy == 0.0 and move.dtheta == 0.0:
        return "stay where I am" if until is None else f"wait until {condition_goal(until)}"
    parts = []
    if move.dx:
        parts.append(f"{meters(move.dx)} {'forward' if move.dx > 0 else 'backward'}")
    if move.dy:
        parts.append(f"{meters(move.dy)} {'left' if move.dy > 0 else 'right'}")
    text = "move " + " and ".join(parts) if parts else "move"
    if move.dtheta:
        text += f" turning {degrees(move.dtheta)} {'left' if move.dtheta > 0 else 'right'}"
    if until is not None:
        text += f" until {condition_goal(until)}"
    return text


def sentence(text: str) -> str:
    """Capitalise the first letter and end with a period: "Go forward for 5 meters." """
    text = text.strip()
    return (text[:1].upper() + text[1:]).rstrip(".") + "."


def step_text(block: Block) -> str:
    """A step on its own, as `Step.text` says it."""
    if isinstance(block, Act):
        return action_phrase(block.action, block.until)
    if isinstance(block, If):
        return f"if {condition_state(block.condition)}"
    if isinstance(block, While):
        return f"while {condition_state(block.condition)}"
    if isinstance(block, DoWhile):
        return f"do it again as long as {condition_state(block.condition)}"
    return ""


# --- the description ------------------------------------------------------------------------

class _Writer:
    """Numbers the steps in the order the text says them, and writes the text."""

    def __init__(self, sequence: tuple[Block, ...]):
        self.steps: list[Step] = []
        self.lines: list[str] = []
        self._numbers: dict[int, int] = {}  # vertex -> step number
        self._number(sequence, 0)

    def _add(self, block: Block, depth: int) -> None:
        number_ = len(self.steps) + 1
        self.steps.append(Step(number_, block.vertex, step_text(block), depth))
        self._numbers[block.vertex] = number_
        self.lines.append(f"{number_:>3}. {'  ' * depth}{step_text(block)}")

    def _mark(self, text: str, depth: int) -> None:
        self.lines.append(f"     {'  ' * depth}{text}")

    def _number(self, sequence, depth: int) -> None:
        for block in sequence:
            if isinstance(block, DoWhile):
                self._mark("do this:", depth)
                self._number(block.body, depth + 1)
                self._add(block, depth)
            elif isinstance(block, (Act, If, While)):
                self._add(block, depth)
                if isinstance(block, If):
                    self._number(block.then, depth + 1)
                    if block.other:
                        self._mark("otherwise:", depth)
                        self._number(block.other, depth + 1)
                elif isinstance(block, While):
                    self._number(block.body, depth + 1)
            elif isinstance(block, Subtask):
                self._mark(f"{block.name}:", depth)
                self._number(block.body, depth + 1)
            else:
                target = self._numbers.get(block.target)
                self._mark(f"go on from step {target}" if target else "start over", depth)

    def paragraph(self, sequence: tuple[Block, ...], name: str | None) -> str:
        if not sequence:
            return f"{name} has no steps." if name else "The task has no steps."
        sentences = []
        for index, block in enumerate(sequence):
            lead = "" if len(sequence) == 1 else "first" if index == 0 else "then"
            if index == 0 and name:
                lead = f"in {name}, {lead}".rstrip(", ").rstrip()
            clause, after = self._clause(block, top=True)
            joiner = ", " if lead and not clause.startswith("I ") else " "
            sentences.append(sentence(f"{lead}{joiner}{clause}" if lead else clause))
            sentences.extend(sentence(s) for s in after)
        return " ".join(sentences)

    def _clause(self, block: Block, top: bool = False) -> tuple[str, list[str]]:
        """The block as one clause, and (at the top level) the sentences that follow it."""
        if isinstance(block, Act):
            return f"I {action_phrase(block.action, block.until)}", []
        if isinstance(block, If):
            head = f"if {condition_state(block.condition)}, {self._body(block.then)}"
            if not block.other:
                return head, []
            other = f"otherwise, {self._body(block.other)}"
            return (head, [other]) if top else (f"{head}; {other}", [])
        if isinstance(block, While):
            return f"while {condition_state(block.condition)}, {self._body(block.body)}", []
        if isinstance(block, DoWhile):
            return (f"I do this: {self._body(block.body)}; and I do it again as long as "
                    f"{condition_state(block.condition)}"), []
        if isinstance(block, Subtask):
            return f"I do {block.name}: {self._body(block.body)}", []
        target = self._numbers.get(block.target)
        return (f"I go on from step {target}" if target else "I start over"), []

    def _body(self, sequence) -> str:
        if not sequence:
            return "I do nothing"
        return ", then ".join(self._clause(block)[0] for block in sequence)


# --- saved tasks loaded into this one ---------------------------------------------------------

def _tasks(load: Library, own: str | None) -> list[tuple[str, tuple[Block, ...]]]:
    pairs = load.items() if isinstance(load, Mapping) else load()
    found = []
    for task_name, graph in pairs:
        if task_name == own:
            continue
        sequence = blocks(graph)
        if sum(1 for _ in _steps_in(sequence)) >= MIN_SUBTASK_STEPS:
            found.append((task_name, sequence))
    found.sort(key=lambda pair: -sum(1 for _ in _steps_in(pair[1])))  # the largest first
    return found


def _steps_in(sequence):
    return (b for b in walk(sequence) if isinstance(b, (Act, If, While, DoWhile)))


def _find_subtasks(sequence: tuple[Block, ...], tasks, whole: bool = True) -> tuple[Block, ...]:
    """`sequence` with every run of blocks that is a saved task's whole sequence put in a
    Subtask (inner sequences too); without `whole`, not the whole sequence (a task saved twice
    under two names is not said as doing the other)."""
    if not tasks:
        return sequence
    out: list[Block] = []
    index = 0
    while index < len(sequence):
        match = next(((task_name, len(body)) for task_name, body in tasks
                      if (whole or len(body) < len(sequence))
                      and same_steps(tuple(sequence[index:index + len(body)]), body)), None)
        if match is not None:
            task_name, length = match
            out.append(Subtask(task_name, tuple(sequence[index:index + length])))
            index += length
            continue
        out.append(_inside(sequence[index], tasks))
        index += 1
    return tuple(out)


def _inside(block: Block, tasks) -> Block:
    if isinstance(block, If):
        return replace(block, then=_find_subtasks(block.then, tasks),
                       other=_find_subtasks(block.other, tasks))
    if isinstance(block, (While, DoWhile)):
        return replace(block, body=_find_subtasks(block.body, tasks))
    return block
