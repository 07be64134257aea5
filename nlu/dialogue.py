"""The teaching dialogue (§3.1-3.2, §5): one utterance in, the robot's reply out, the graph built.

The robot confirms each step and asks for the next with the paper's prompts (Figures 4, 5):
"I will go forward for 5 meters. What should I do next?", "What should I do if Landmark 3 is
seen?", "What should I do in the other case?", "What should I do in this loop?", "Loop Ended.
What should I do next?". Input it does not understand gets a request to repeat, and changes
nothing.

Closing blocks (the paper only shows "End If" and "End Loop"; the rest is our design):
- if: the first "end if" (or "else" / "otherwise") closes the if branch and asks "What should I
  do in the other case?", as in Figure 5; the steps that follow form the other case, closed by
  a second "end if" (or "end else"). An immediate "end if" or "nothing" leaves it empty.
- while: "while CONDITION" opens the loop ("What should I do in this loop?"); "end loop" or
  "end while" closes it ("Loop Ended. What should I do next?").
- do-while: "do" (or "repeat", "do the following") opens the body ("What should I do in this
  loop?"); "do while CONDITION" (or "repeat while CONDITION") closes it. A plain "while" inside
  a do body opens a nested while loop.
- "stop" closes every open block and ends the instruction (an unclosed do body runs once).
- "cancel" / "undo" removes the last step, block openers and closers included.
- "save NAME" saves the task so far (open blocks closed in the saved copy) to the task library;
  a task saved under a name is saved again under that name when the instruction ends.
  "load NAME" appends a saved task at the current place (§3.3). "run NAME" is answered here
  (a runner callback can run it; without one the robot says how to). Shutdown is a step.

Continuation (a command cut by a pause): an utterance that is only the tail of a step (a
fragment: "max five meters", "sixty degrees", "from landmark two"; nlu/parser.py), heard within
AMEND_WINDOW_S of the utterance before it, is added to it: the previous utterance's text and the
fragment are parsed again as one. When that is the same kind of step and it takes the fragment's
numbers, the step is replaced (graph and description; "undo" then removes the amended step) and
confirmed with the usual prompt. A previous utterance that was not understood (a slot missing:
"forward until you are 0.5 meters") is completed the same way. Any other fragment is answered with
what is missing and an example of the whole step, and changes nothing.

Several steps in one utterance (a `SEQUENCE`, nlu/parser.py) are taught in order, as if said
one by one, and confirmed in one reply ("I will go forward for 2 meters, then turn left for 90
degrees. What should I do next?"); a block opened last is asked about by its prompt ("What
should I do if Landmark 3 is seen?"). A step the dialogue refuses ("end if" with no if open)
takes back the steps before it: nothing of the utterance is taught. "undo" after a sequence
removes all of its steps.

Saved tasks: "what does NAME do" is answered with the task's description (graph/describe.py);
"in NAME, after step 3, add turn left" (and delete / change / before) edits the saved task by the
description's step numbers (graph/edit.py), saves it as a new version (the library keeps the old
one) and confirms with the edited step's description; the task being taught is edited only once
it is finished and saved. "try NAME" (a dry run) and "run NAME on ROBOT" go to callbacks the
assistant passes in; without them the robot says how to do it. These work after "stop" too.

Did you mean: when the speech recogniser cannot tell two or three commands apart (`options`,
which differ only in a number, a landmark, or say/save), the robot asks ("Did you say 60 or 16
degrees?", "Did you say landmark 3 or landmark 8?", "Should I say hello, or save the task as
hello?") and changes nothing. The next utterance answers it: the number or landmark that picks
one ("sixty", "sixty degrees", "landmark three", typed "60"), "the first one" / "first", "the
second one" / "second", "yes" (the first), "no" (neither: nothing is taught, and the robot asks
for the step again), or one of the commands in full. Any other command drops the question and is
handled as usual ("stop" always is); an answer that is none of these asks the question again.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TextIO

from graph.builder import BlockKind, GraphBuilder
from api.errors import TeachbotError
from graph import edit as task_edit
from graph.describe import describe as describe_task
from graph.vertices import Graph, Move, Predicate, Say, VertexType

from nlu import keywords, replies
from nlu.keywords import Keyword
from nlu.numbers import find_numbers
from nlu.parser import (Amount, AmountKind, Block, Command, CommandKind, EditOp, Fragment,
                        parse, phrase, read_fragment, tokenize)

NEXT = replies.NEXT

# How long after an utterance its tail may still be said on its own, from the moment one was
# heard to the moment the next was (our choice: the robot's longest confirmation, "I will go
# forward until I am 0.1 meters from Landmark 1, at most 10 meters. What should I do next?",
# takes about 7 s to say, and a user may wait for its end before saying "max five meters"; a
# step's tail said later than this is taken as said without its step).
AMEND_WINDOW_S = 12.0

# Steps a fragment can amend: the ones with numbers or a landmark in them.
AMENDABLE_KINDS = frozenset({CommandKind.ACTION, CommandKind.IF, CommandKind.WHILE,
                             CommandKind.DO_WHILE, CommandKind.SEQUENCE})  # a sequence: its last

# Answers to a did-you-mean question: the keyword table's (nlu/keywords.py).
YES_WORDS = frozenset(keywords.ANSWER_YES)
NO_WORDS = frozenset(keywords.ANSWER_NO)
ORDINALS = keywords.ANSWER_ORDINALS
ANSWER_FILLER = keywords.ANSWER_FILLER | keywords.POLITE_WORDS
NEITHER = -100  # the answer "no": none of the options


@dataclass(frozen=True)
class Question:
    """A did-you-mean question waiting for its answer."""

    options: tuple[Command, ...]
    text: str  # "Did you say 60 or 16 degrees?"
    choices: tuple[str, ...]  # the options as short texts: "60 degrees", "16 degrees"
    values: tuple[float, ...] = ()  # the number that tells each option apart (if one does)


@dataclass(frozen=True)
class Turn:
    """One exchange: what the user said (parsed), what the robot answers, what happened."""

    command: Command
    reply: str
    done: bool = False  # the instruction has ended ("stop")
    changed: bool = False  # the graph changed
    saved: Path | None = None  # the file a save wrote
    run: str | None = None  # a task the user asked to run
    choices: tuple[str, ...] = ()  # a did-you-mean question's options, as short texts
    amended: bool = False  # the step replaced the step before it (a continuation)
    # The utterance that teaches this step when heard alone, when that is not what was said
    # (a continuation: the whole step's text; an answer: the chosen option's text).
    taught_text: str | None = None


class Dialogue:
    """A teaching dialogue building one task. See the module docstring for the language."""

    def __init__(self, library=None, name: str | None = None,
                 runner: Callable[[str], str] | None = None,
                 clock: Callable[[], float] = time.monotonic, *,
                 dry_runner: Callable[[str, str | None], str] | None = None,
                 robot_runner: Callable[[str, str], str] | None = None,
                 robots: Sequence[str] = ()) -> None:
        """`library`: a `graph.store.TaskLibrary` for save/load (None: no library).
        `name`: save the finished task under this name (`teach --save NAME`).
        `runner`: called with a task name for "run NAME"; returns the robot's reply.
        `clock`: seconds, for the continuation window (tests inject their own).
        `dry_runner`: called with a task name and a robot name (or None: the default robot) for
        "try NAME"; returns the spoken summary. `robot_runner`: called with a task name and a
        robot name for "run NAME on ROBOT". `robots`: the robot names the parser knows."""
        self.library = library
        self.dry_runner = dry_runner
        self.robot_runner = robot_runner
        self.robots = tuple(robots)
        self.clock = clock
        self.question: Question | None = None  # a did-you-mean question being asked
        self._last_at: float | None = None  # when the last utterance was heard
        self._amendable = False  # the last utterance taught a step a fragment can amend
        self.name = name
        self.runner = runner
        self.builder = GraphBuilder(name)
        self.done = False
        self.turns: list[Turn] = []
        self._steps: list[str] = []  # a description per builder step, for "I removed ..."
        self._groups: list[int] = []  # builder steps per utterance: "undo" takes back one group
        self._final: Graph | None = None

    @property
    def graph(self) -> Graph:
        """The task so far (open ends lead to the end of the task); the final task after stop."""
        return self._final if self._final is not None else self.builder.build()

    def hear(self, text: str, command: Command | None = None, *,
             options: Sequence[Command] = (), now: float | None = None) -> Turn:
        """Take one utterance and answer it. `command`: the utterance already parsed (the voice
        path's `Heard.command`), used as it is; None parses `text`. `options`: the commands the
        recogniser could not tell apart (most likely first): the robot asks which one was
        meant. `now`: when the utterance was heard, in the clock's seconds (None: the clock)."""
        now = self.clock() if now is None else now
        if command is None:
            command = parse(text, robots=self.robots)
        previous = self.turns[-1] if self.turns else None
        within = self._last_at is not None and now - self._last_at <= AMEND_WINDOW_S
        turn = None
        if self.question is not None:
            turn = self._answer(text, command)  # None: not an answer, the question is dropped
        if turn is None:
            if len(options) > 1 and command.understood and command.kind != CommandKind.STOP:
                turn = self._ask(command, tuple(options))
            elif command.understood and command.kind == CommandKind.FRAGMENT and not self.done:
                turn = self._continue(command, previous, within)
            else:
                turn = self._handle(command)
        self._amendable = (turn.changed and turn.command.understood and not turn.done
                           and turn.command.kind in AMENDABLE_KINDS)
        self._last_at = now
        self.turns.append(turn)
        return turn

    def finish(self) -> Turn:
        """End the instruction as "stop" does (e.g. at the end of the input)."""
        if self.done:
            return Turn(parse("stop"), "The instruction is finished.", True)
        return self.hear("stop")

    def _handle(self, command: Command) -> Turn:
        if not command.understood:
            return Turn(command, command.reply, self.done)
        if self.done and command.kind not in AFTER_STOP_KINDS:
            return self._after_stop(command)
        return self._HANDLERS[command.kind](self, command)

    # --- continuation ------------------------------------------------------------------------

    def _continue(self, command: Command, previous: Turn | None, within: bool) -> Turn:
        """A fragment: amend the step before it, or complete what was not understood."""
        fragment = read_fragment(command.text)
        if fragment is None:  # a command of kind fragment whose text is none (from elsewhere)
            return Turn(command, replies.NOT_UNDERSTOOD)
        spoken, example = fragment.spoken(), fragment.example()
        if previous is None or previous.command.kind == CommandKind.FRAGMENT and \
                not previous.changed:
            return Turn(command, replies.fragment_unused(spoken, replies.FRAGMENT_NO_STEP,
                                                         example))
        if not within:
            return Turn(command, replies.fragment_unused(spoken, replies.FRAGMENT_TOO_LATE,
                                                         example))
        before = previous.command
        if before.understood and not self._amendable:
            return Turn(command, replies.fragment_unused(spoken, replies.FRAGMENT_NO_STEP,
                                                         example))
        whole = continued(before, command)
        if whole is None:
            why = replies.fragment_does_not_fit(self._steps[-1]) if before.understood else \
                replies.fragment_does_not_complete(before.text)
            return Turn(command, replies.fragment_unused(spoken, why, example))
        if not before.understood:  # completed: a new step
            return replace(self._handle(whole), taught_text=whole.text)
        self._take_back(self._groups.pop())  # the step, or every step of a sequence
        turn = self._handle(whole)
        if not turn.changed:  # cannot happen for a step of the same kind; keep the old one
            self._handle(before)
            return Turn(command, replies.fragment_unused(
                spoken, replies.fragment_does_not_fit(self._steps[-1]), example))
        return replace(turn, amended=True, taught_text=whole.text)

    # --- did you mean ------------------------------------------------------------------------

    def _ask(self, command: Command, options: tuple[Command, ...]) -> Turn:
        self.question = question(options)
        return Turn(command, self.question.text, self.done, choices=self.question.choices)

    def _answer(self, text: str, command: Command) -> Turn | None:
        """The answer to the pending question, or None when the utterance is another command
        (the question is then dropped)."""
        asked = self.question
        picked = pick(asked, text, command)
        if picked is None:
            if command.understood and command.kind != CommandKind.FRAGMENT:
                self.question = None
                return None
            return Turn(command, f"{replies.WHICH_ONE} {asked.text}", self.done,
                        choices=asked.choices)
        self.question = None
        if picked == NEITHER:
            return Turn(command, replies.NEITHER, self.done)
        chosen = asked.options[picked]
        return replace(self._handle(chosen), taught_text=chosen.text)

    # --- helpers ---------------------------------------------------------------------------

    def _step(self, command: Command, description: str, reply: str) -> Turn:
        self._steps.append(description)
        self._groups.append(1)
        return Turn(command, reply, changed=True)

    def _take_back(self, count: int) -> list[str]:
        """Undo the last `count` builder steps; their descriptions, in the order taught."""
        removed = []
        for _ in range(count):
            if not self.builder.undo():
                break
            removed.append(self._steps.pop())
        return removed[::-1]

    def _save(self, name: str, graph: Graph) -> Path:
        if self.library is None:
            raise TeachbotError("I have no task library to save to")
        return self.library.save(name, Graph(graph.vertices, graph.start, name))

    # --- one handler per command kind ------------------------------------------------------

    def _action(self, command: Command) -> Turn:
        self.builder.add_action(command.action, command.until)
        description = replies.describe(command.action, command.until)
        return self._step(command, description, f"I will {description}. {NEXT}")

    def _if(self, command: Command) -> Turn:
        self.builder.begin_if(command.condition)
        return self._step(command, f"if {replies.condition_state(command.condition)}",
                          replies.if_prompt(command.condition))

    def _while(self, command: Command) -> Turn:
        self.builder.begin_while(command.condition)
        return self._step(command, f"the loop while {replies.condition_state(command.condition)}",
                          replies.IN_LOOP)

    def _do(self, command: Command) -> Turn:
        self.builder.begin_do()
        return self._step(command, "the start of the do loop", replies.IN_LOOP)

    def _do_while(self, command: Command) -> Turn:
        block = self.builder.innermost
        if block is None or block.kind != BlockKind.DO:
            return Turn(command, "There is no do loop to close. To repeat steps, say do, then the "
                                 f"steps, then do while CONDITION. {self._prompt()}")
        self.builder.end_do_while(command.condition)
        return self._step(command, f"do while {replies.condition_state(command.condition)}",
                          replies.LOOP_ENDED)

    def _else(self, command: Command) -> Turn:
        block = self.builder.innermost
        if block is not None and block.kind == BlockKind.IF:
            self.builder.begin_else()
            return self._step(command, "the start of the other case", replies.OTHER_CASE)
        if block is not None and block.kind == BlockKind.ELSE:
            return Turn(command, "We are already in the other case; say end if to close it. "
                                 f"{NEXT}")
        return Turn(command, f"There is no if to give another case to. {self._prompt()}")

    def _end(self, command: Command) -> Turn:
        block = self.builder.innermost
        named = command.block
        if block is None:
            return Turn(command, f"There is no open if or loop to end. {NEXT}")
        if block.kind in (BlockKind.IF, BlockKind.ELSE) and named in (None, Block.IF, Block.ELSE):
            if block.kind == BlockKind.IF:
                self.builder.begin_else()
                return self._step(command, "the start of the other case", replies.OTHER_CASE)
            self.builder.end_if()
            return self._step(command, "the end of the if", f"If ended. {NEXT}")
        if block.kind == BlockKind.WHILE and named in (None, Block.LOOP):
            self.builder.end_while()
            return self._step(command, "the end of the loop", replies.LOOP_ENDED)
        if block.kind == BlockKind.DO:
            return Turn(command, "This loop repeats while a condition holds: say do while "
                                 "CONDITION, for example do while landmark 1 is visible.")
        closer = "end if" if block.kind in (BlockKind.IF, BlockKind.ELSE) else "end loop"
        where = {BlockKind.IF: "in the if branch", BlockKind.ELSE: "in the other case",
                 BlockKind.WHILE: "in a while loop"}[block.kind]
        return Turn(command, f"I am still {where}; say {closer} to close it first.")

    def _shutdown(self, command: Command) -> Turn:
        self.builder.add_action(command.action)
        return self._step(command, "shut down", f"I will shut down. {NEXT}")

    def _stop(self, command: Command) -> Turn:
        self.done = True
        self._final = self.builder.build(close=True)
        count = sum(1 for v in self._final.vertices if v.type != VertexType.GOTO)
        summary = f"with {count} step{'s' if count != 1 else ''}" if count else "with no steps"
        reply = f"OK, the instruction is finished, {summary}."
        saved = None
        if self.name and self.library is None:  # nowhere to save: just name the task
            self._final = Graph(self._final.vertices, self._final.start, self.name)
        elif count and self.name:
            try:
                saved = self._save(self.name, self._final)
                self._final = Graph(self._final.vertices, self._final.start, self.name)
                reply += f" I saved it as {self.name}."
            except TeachbotError as error:
                reply += f" I could not save it: {error}"
        elif count:
            reply += " Say save NAME to keep it."
        return Turn(command, reply, True, saved=saved)

    def _save_command(self, command: Command) -> Turn:
        graph = self.graph if self.done else self.builder.build(close=True)
        if not len(graph):
            return Turn(command, f"There is nothing to save yet. {self._prompt()}", self.done)
        try:
            path = self._save(command.name, graph)
        except TeachbotError as error:
            return Turn(command, f"I could not save the task: {error}. {self._prompt()}",
                        self.done)
        self.name = command.name
        self.builder.name = command.name
        if self.done:
            self._final = Graph(graph.vertices, graph.start, command.name)
            return Turn(command, f"I saved the task as {command.name}.", True, saved=path)
        return Turn(command, f"I saved the task as {command.name}. {NEXT}", saved=path)

    def _load(self, command: Command) -> Turn:
        if self.library is None:
            return Turn(command, f"I have no task library to load from. {NEXT}")
        try:
            graph = self.library.load(command.name)
        except TeachbotError as error:
            return Turn(command, f"I could not load {command.name}: {error} {NEXT}")
        if not len(graph):
            return Turn(command, f"The task {command.name} has no steps. {NEXT}")
        self.builder.append(graph)
        count = len(graph)
        return self._step(command, f"load {command.name}",
                          f"I loaded {command.name}, {count} step{'s' if count != 1 else ''}. "
                          f"{NEXT}")

    def _run(self, command: Command) -> Turn:
        if command.robot is not None:
            if self.robot_runner is not None:
                return Turn(command, self.robot_runner(command.name, command.robot),
                            self.done, run=command.name)
            return Turn(command, self._with_prompt(
                replies.cannot_run_on(command.name, command.robot)), self.done, run=command.name)
        if self.runner is not None:
            return Turn(command, self.runner(command.name), run=command.name)
        return Turn(command, f"I cannot run a task while I am being taught. When we are done, "
                             f"run it with: teachbot run \"{command.name}\". {NEXT}",
                    run=command.name)

    def _correct(self, command: Command) -> Turn:
        return Turn(command, f"I cannot correct a task while I am being taught. When we are done, "
                             f"say correct {command.name}. {NEXT}")

    def _run_it(self, command: Command) -> Turn:
        return Turn(command, f"I cannot run a task while I am being taught. Say stop to finish "
                             f"it, then run it. {NEXT}")

    def _correction(self, command: Command) -> Turn:
        return Turn(command, f"I ask to confirm or revert an action only in correction mode "
                             f"(teachbot run --correct). {NEXT}")

    def _cancel(self, command: Command) -> Turn:
        count = self._groups.pop() if self._groups else 1
        removed = self._take_back(count)
        if not removed:
            return Turn(command, f"There is no step to remove. {NEXT}")
        if len(removed) == 1:
            return Turn(command, f"I removed the last step: {removed[0]}. {self._prompt()}",
                        changed=True)
        return Turn(command, f"I removed the last {len(removed)} steps: {', '.join(removed)}. "
                             f"{self._prompt()}", changed=True)

    # --- several steps in one utterance ----------------------------------------------------

    def _sequence(self, command: Command) -> Turn:
        """Teach the steps in order; one refused takes back the ones before it."""
        groups = len(self._groups)
        phrases: list[str] = []
        notes: list[str] = []
        saved = None
        last: Turn | None = None
        for step in command.steps:
            turn = self._handle(step)
            last = turn
            if step.kind in (CommandKind.SAVE, CommandKind.STOP):
                saved = turn.saved or saved
                if step.kind == CommandKind.SAVE:
                    notes.append(turn.reply.replace(NEXT, "").strip())
                continue
            if not turn.changed:
                self._take_back(sum(self._groups[groups:]))
                del self._groups[groups:]
                return Turn(command, f"{replies.SEQUENCE_REFUSED} {turn.reply}", self.done)
            phrases.append(self._phrase(step))
        taught = sum(self._groups[groups:])
        del self._groups[groups:]
        if taught:
            self._groups.append(taught)
        while phrases and replies.is_opener(phrases[-1]):
            phrases.pop()  # the prompt asks about a block opened last
        for k in range(len(phrases) - 1, 0, -1):  # "end if, end if": an empty other case
            if phrases[k - 1] == "otherwise" and phrases[k] == "end the if":
                del phrases[k - 1]
        said = [f"{replies.steps_sentence(phrases)}."] if phrases else []
        if command.steps[-1].kind == CommandKind.STOP:
            tail = last.reply
        else:
            tail = self._prompt()
        reply = " ".join([*said, *notes, tail])
        return Turn(command, reply, self.done, changed=taught > 0, saved=saved)

    def _phrase(self, step: Command) -> str:
        """A step just taught, as a part of the confirming sentence."""
        if step.kind == CommandKind.END:
            return {"the start of the other case": "otherwise", "the end of the if": "end the if",
                    "the end of the loop": "end the loop"}.get(self._steps[-1], "end the block")
        if step.kind == CommandKind.LOAD:
            return f"do {step.name}"
        return phrase(step)

    # --- saved tasks: describe, edit, dry run, run on a robot ------------------------------

    def _with_prompt(self, text: str) -> str:
        return text if self.done else f"{text} {self._prompt()}"

    def _saved(self, name: str):
        """The saved task `name`, or the reply saying why there is none."""
        if self.library is None:
            return None, "I have no task library to look in."
        try:
            return self.library.load(name), None
        except TeachbotError as error:
            return None, _ended(f"I could not find the task {name}: {error}")

    def _saved_tasks(self):
        """(name, graph) of every readable saved task, for a description's subtasks."""
        for name in self.library.names():
            try:
                yield name, self.library.load(name)
            except TeachbotError:
                continue

    def _describe(self, command: Command) -> Turn:
        graph, problem = self._saved(command.name)
        if graph is None:
            return Turn(command, self._with_prompt(problem), self.done)
        description = describe_task(graph, name=command.name, load=self._saved_tasks)
        return Turn(command, self._with_prompt(description.text), self.done)

    def _edit(self, command: Command) -> Turn:
        name = command.name
        if name is None:
            return Turn(command, self._with_prompt(replies.EDIT_WHICH_TASK), self.done)
        if not self.done and self.name is not None and name == self.name:
            return Turn(command, self._with_prompt(replies.edit_while_teaching(name)), self.done)
        graph, problem = self._saved(name)
        if graph is None:
            return Turn(command, self._with_prompt(problem), self.done)
        edit = command.edit
        before = describe_task(graph, name=name)
        try:
            if edit.op == EditOp.DELETE:
                changed = task_edit.delete(graph, edit.step)
            else:
                fragment = _fragment_graph(edit.command)
                how = {EditOp.INSERT_AFTER: task_edit.insert_after,
                       EditOp.INSERT_BEFORE: task_edit.insert_before,
                       EditOp.REPLACE: task_edit.replace}[edit.op]
                changed = how(graph, edit.step, fragment)
            path = self.library.save(name, Graph(changed.vertices, changed.start, name))
        except TeachbotError as error:
            return Turn(command, self._with_prompt(_ended(f"I could not change {name}: {error}")),
                        self.done)
        after = describe_task(changed, name=name)
        if edit.op == EditOp.DELETE:
            old = before.step(edit.step)
            text = f"I deleted step {edit.step} of {name}" + (f": {old.text}." if old else ".")
        else:
            first = edit.step + 1 if edit.op == EditOp.INSERT_AFTER else edit.step
            count = len(edit.command.steps) if edit.command.kind == CommandKind.SEQUENCE else 1
            if edit.op == EditOp.REPLACE:
                count = 1
            new = [after.step(n) for n in range(first, first + count)]
            said = "; ".join(f"step {s.number} is {s.text}" for s in new if s is not None)
            verb = "changed" if edit.op == EditOp.REPLACE else "added to"
            text = f"I {verb} {name}: now {said}." if said else f"I {verb} {name}."
        return Turn(command, self._with_prompt(f"{text} {replies.EDIT_SAVED}"), self.done,
                    saved=path)

    def _dry_run(self, command: Command) -> Turn:
        if self.dry_runner is not None:
            return Turn(command, self.dry_runner(command.name, command.robot), self.done)
        return Turn(command, self._with_prompt(replies.cannot_dry_run(command.name)), self.done)

    def _goto_step(self, command: Command) -> Turn:
        return Turn(command, self._with_prompt(replies.GOTO_ONLY_CORRECTING), self.done)

    def _after_stop(self, command: Command) -> Turn:
        if command.kind == CommandKind.SAVE:
            return self._save_command(command)
        if self.name:
            return Turn(command, f"The instruction is finished and saved as {self.name}.", True)
        return Turn(command, "The instruction is finished. Say save NAME to keep it.", True)

    def _prompt(self) -> str:
        """The question that fits where we are: a block just opened asks its own, else "next"."""
        last = self.builder.last_op
        block = self.builder.innermost
        if last is None or block is None:
            return NEXT
        if last[0] == "begin_if":
            return replies.if_prompt(block.condition)
        if last[0] == "begin_else":
            return replies.OTHER_CASE
        if last[0] in ("begin_while", "begin_do"):
            return replies.IN_LOOP
        return NEXT

    _HANDLERS = {
        CommandKind.ACTION: _action, CommandKind.IF: _if, CommandKind.WHILE: _while,
        CommandKind.DO: _do, CommandKind.DO_WHILE: _do_while, CommandKind.ELSE: _else,
        CommandKind.END: _end, CommandKind.SHUTDOWN: _shutdown, CommandKind.STOP: _stop,
        CommandKind.SAVE: _save_command, CommandKind.LOAD: _load, CommandKind.RUN: _run,
        CommandKind.CORRECT: _correct, CommandKind.RUN_IT: _run_it,
        CommandKind.CONFIRM: _correction, CommandKind.REVERT: _correction,
        CommandKind.CANCEL: _cancel, CommandKind.SEQUENCE: _sequence,
        CommandKind.DESCRIBE: _describe, CommandKind.EDIT: _edit, CommandKind.DRY_RUN: _dry_run,
        CommandKind.GOTO_STEP: _goto_step,
    }


# Commands about saved tasks, answered after "stop" too (they do not change the task taught).
AFTER_STOP_KINDS = frozenset({CommandKind.DESCRIBE, CommandKind.EDIT, CommandKind.DRY_RUN})


def _ended(text: str) -> str:
    """The text as a sentence that ends with a period (an error's message may have none)."""
    text = text.rstrip()
    return text if text.endswith((".", "?", "!")) else text + "."


def _fragment_graph(command: Command) -> Graph:
    """The graph the builder makes from the new step(s) of an edit (graph/edit.py's fragment):
    one action, several actions in order, or the empty block a check opens."""
    builder = GraphBuilder()
    for step in command.steps if command.kind == CommandKind.SEQUENCE else (command,):
        if step.kind == CommandKind.IF:
            builder.begin_if(step.condition)
        elif step.kind == CommandKind.WHILE:
            builder.begin_while(step.condition)
        else:
            builder.add_action(step.action, step.until)
    return builder.build(close=True)


def continued(before: Command, fragment: Command,
              kinds: frozenset[CommandKind] = AMENDABLE_KINDS) -> Command | None:
    """The utterance `before` with the fragment added, parsed again as one, when that is a step
    of `kinds` holding the fragment's parts and, if `before` was understood, the same kind of
    step (`step_kind`); else None."""
    parts = read_fragment(fragment.text)
    if parts is None or not before.text.strip():
        return None
    whole = parse(f"{before.text} {fragment.text}")
    if not (whole.understood and whole.kind in kinds and takes(whole, parts)):
        return None
    if before.understood and step_kind(whole) != step_kind(before):
        return None
    return whole


def step_kind(command: Command) -> tuple:
    """What kind of step a command teaches, finer than its kind: a say, a straight move, a turn
    (a continuation may only amend a step into one of the same kind)."""
    if command.kind == CommandKind.SEQUENCE:
        return command.kind, tuple(step_kind(step) for step in command.steps)
    action = command.action
    if isinstance(action, Move):
        shape = "turn" if action.dx == 0.0 and action.dy == 0.0 else "move"
        return command.kind, shape, command.until is not None
    return command.kind, type(action).__name__ if action is not None else None


def _matches(amount: Amount, value: float, kind: AmountKind) -> bool:
    """Whether a fragment's amount is `value` (meters or radians, of `kind`)."""
    if amount.kind is None:  # no unit said: meters for a distance, degrees for an angle
        said = amount.said if kind is AmountKind.DISTANCE else math.radians(amount.said)
        return math.isclose(said, value, rel_tol=1e-9, abs_tol=1e-9)
    return amount.kind is kind and math.isclose(amount.value, value, rel_tol=1e-9,
                                                abs_tol=1e-9)


def _move_amount(move: Move) -> tuple[float, AmountKind]:
    if move.dx == 0.0 and move.dy == 0.0:
        return abs(move.dtheta), AmountKind.ANGLE
    return abs(move.dx), AmountKind.DISTANCE


def takes(command: Command, fragment: Fragment) -> bool:
    """Whether the command holds every part of the fragment: its landmark or condition, its
    bound and its amount each where they belong (so a fragment is never read as some other number)."""
    if command.kind == CommandKind.SEQUENCE:  # the tail of its last step
        return takes(command.steps[-1], fragment)
    move = command.action if isinstance(command.action, Move) else None
    condition = command.until or command.condition
    if fragment.landmark is not None and (condition is None
                                          or condition.landmark != fragment.landmark):
        return False
    if fragment.condition is not None and condition != fragment.condition:
        return False
    if fragment.bound is not None:
        if command.until is None or move is None or not _matches(fragment.bound,
                                                                 *_move_amount(move)):
            return False
    if fragment.amount is not None:
        places = []
        if move is not None:  # a closed-loop one's is its bound ("... max" cut before "5 meters")
            places.append(_move_amount(move))
        if condition is not None and condition.value is not None:
            places.append((condition.value, AmountKind.ANGLE
                           if condition.predicate == Predicate.ANGLE else AmountKind.DISTANCE))
        if not any(_matches(fragment.amount, value, kind) for value, kind in places):
            return False
    return True


def _meaning(command: Command) -> dict:
    """A command without the words it was said in."""
    return {k: v for k, v in command.to_dict().items() if k not in ("text", "reply")}


def _said_number(text: str) -> tuple[list, list[str]]:
    words = [t.word for t in tokenize(text)]
    return find_numbers(words), words


def question(options: tuple[Command, ...]) -> Question:
    """The did-you-mean question for commands that differ in a number, a landmark or the
    say/save keyword; the choices are the options as short texts."""
    kinds = [o.kind for o in options]
    if CommandKind.SAVE in kinds and any(isinstance(o.action, Say) for o in options):
        choices = tuple(f"say {o.action.text}" if isinstance(o.action, Say)
                        else f"save the task as {o.name}" if o.kind == CommandKind.SAVE
                        else o.text for o in options)
        return Question(options, f"Should I {_listed(choices, ', or ')}?", choices)
    spans = [_said_number(o.text) for o in options]
    if len({len(numbers) for numbers, _ in spans}) == 1:
        for j in range(len(spans[0][0])):
            values = [numbers[j].value for numbers, _ in spans]
            if len(set(values)) < len(values):
                continue
            said = [replies.number(v) for v in values]
            first_numbers, words = spans[0]
            span = first_numbers[j]
            before = words[span.start - 1] if span.start > 0 else ""
            if keywords.WORDS.get(before) == Keyword.LANDMARK or before == "number":
                choices = tuple(f"landmark {n}" for n in said)
                return Question(options, f"Did you say {_listed(choices, ' or ')}?", choices,
                                tuple(values))
            units = {_unit(w[n[j].end] if n[j].end < len(w) else "") for n, w in spans}
            unit = units.pop() if len(units) == 1 else None
            if unit:
                choices = tuple(replies.quantity(v, unit) for v in values)
                text = f"Did you say {_listed(said, ' or ')} {unit}s?"
            else:
                choices = tuple(said)
                text = f"Did you say {_listed(said, ' or ')}?"
            return Question(options, text, choices, tuple(values))
    choices = tuple(o.text for o in options)
    return Question(options, f"Did you say {_listed(choices, ', or ')}?", choices)


# Each unit word of nlu/keywords.py as the robot names it in a question ("60 or 16 degrees").
UNIT_NAMES = {"meters": "meter", "meter": "meter", "metres": "meter", "metre": "meter",
              "m": "meter", "centimeters": "centimeter", "centimeter": "centimeter",
              "centimetres": "centimeter", "centimetre": "centimeter", "cm": "centimeter",
              "degrees": "degree", "degree": "degree", "deg": "degree", "radians": "radian",
              "radian": "radian", "rad": "radian"}


def _unit(word: str) -> str | None:
    """A unit word as the robot names it ("degree", "meter"), or None."""
    return UNIT_NAMES.get(word)


def _listed(items: Sequence[str], last: str) -> str:
    """ "60 or 16", "60, 16 or 6"."""
    items = list(items)
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + last + items[-1]


def pick(asked: Question, text: str, command: Command) -> int | None:
    """Which option an answer picks (an index, or NEITHER), or None when it picks none."""
    words = [t.word for t in tokenize(text)]
    plain = " ".join(w for w in words if w not in keywords.POLITE_WORDS)
    if plain in YES_WORDS:
        return 0
    if plain in NO_WORDS:
        return NEITHER
    rest = [w for w in words if w not in ANSWER_FILLER]
    if len(rest) == 1 and rest[0] in ORDINALS:  # "the first one", "second"
        index = ORDINALS[rest[0]]
        return index % len(asked.options) if -len(asked.options) <= index < len(asked.options) \
            else None
    if len(rest) == 1 and keywords.WORDS.get(rest[0]) in (Keyword.SAY, Keyword.SAVE):
        verb = "say" if keywords.WORDS[rest[0]] == Keyword.SAY else "save"  # "say it", "save"
        return next((i for i, c in enumerate(asked.choices) if c.startswith(verb + " ")), None)
    if command.understood and command.kind != CommandKind.FRAGMENT:  # an option in full
        meaning = _meaning(command)
        return next((i for i, o in enumerate(asked.options) if _meaning(o) == meaning), None)
    if asked.values:
        numbers, _ = _said_number(" ".join(rest))
        if len(numbers) == 1 and numbers[0].problem is None:
            others = [w for k, w in enumerate(rest)
                      if not numbers[0].start <= k < numbers[0].end]
            if all(keywords.WORDS.get(w) == Keyword.LANDMARK or _unit(w) or w == "number"
                   for w in others):
                value = numbers[0].value
                found = [i for i, v in enumerate(asked.values) if math.isclose(v, value)]
                if found:
                    return found[0]
    return None


def teach(dialogue: Dialogue, utterances: Iterable[str], out: TextIO, echo: bool = True,
          interactive: bool = False) -> list[Turn]:
    """Feed utterances to the dialogue and print the exchange ("User: ..." when `echo`, then
    "Robot: ..."). Blank lines are skipped. The end of the input ends the instruction as "stop"
    does. Interactively, the dialogue ends at "stop" unless the task still needs a name, in
    which case one more line is read (a "save NAME", or anything else to finish)."""
    turns: list[Turn] = []
    for text in utterances:
        if not text.strip():
            if interactive and dialogue.done:
                break
            continue
        if echo:
            print(f"User: {text}", file=out)
        was_done = dialogue.done
        turn = dialogue.hear(text)
        turns.append(turn)
        print(f"Robot: {turn.reply}", file=out, flush=True)
        if interactive and turn.done and (was_done or dialogue.name):
            break
    if not dialogue.done:
        turn = dialogue.finish()
        turns.append(turn)
        print(f"Robot: {turn.reply}", file=out, flush=True)
    return turns
