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
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from graph.builder import BlockKind, GraphBuilder
from api.errors import TeachbotError
from graph.vertices import Graph, VertexType

from nlu import replies
from nlu.parser import Block, Command, CommandKind, parse

NEXT = replies.NEXT


@dataclass(frozen=True)
class Turn:
    """One exchange: what the user said (parsed), what the robot answers, what happened."""

    command: Command
    reply: str
    done: bool = False  # the instruction has ended ("stop")
    changed: bool = False  # the graph changed
    saved: Path | None = None  # the file a save wrote
    run: str | None = None  # a task the user asked to run


class Dialogue:
    """A teaching dialogue building one task. See the module docstring for the language."""

    def __init__(self, library=None, name: str | None = None,
                 runner: Callable[[str], str] | None = None) -> None:
        """`library`: a `graph.store.TaskLibrary` for save/load (None: no library).
        `name`: save the finished task under this name (`teach --save NAME`).
        `runner`: called with a task name for "run NAME"; returns the robot's reply."""
        self.library = library
        self.name = name
        self.runner = runner
        self.builder = GraphBuilder(name)
        self.done = False
        self.turns: list[Turn] = []
        self._steps: list[str] = []  # a description per builder step, for "I removed ..."
        self._final: Graph | None = None

    @property
    def graph(self) -> Graph:
        """The task so far (open ends lead to the end of the task); the final task after stop."""
        return self._final if self._final is not None else self.builder.build()

    def hear(self, text: str, command: Command | None = None) -> Turn:
        """Take one utterance and answer it. `command`: the utterance already parsed (the voice
        path's `Heard.command`), used as it is; None parses `text`."""
        if command is None:
            command = parse(text)
        if not command.understood:
            turn = Turn(command, command.reply, self.done)
        elif self.done:
            turn = self._after_stop(command)
        else:
            turn = self._HANDLERS[command.kind](self, command)
        self.turns.append(turn)
        return turn

    def finish(self) -> Turn:
        """End the instruction as "stop" does (e.g. at the end of the input)."""
        if self.done:
            return Turn(parse("stop"), "The instruction is finished.", True)
        return self.hear("stop")

    # --- helpers ---------------------------------------------------------------------------

    def _step(self, command: Command, description: str, reply: str) -> Turn:
        self._steps.append(description)
        return Turn(command, reply, changed=True)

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
        if not self.builder.undo():
            return Turn(command, f"There is no step to remove. {NEXT}")
        removed = self._steps.pop()
        return Turn(command, f"I removed the last step: {removed}. {self._prompt()}",
                    changed=True)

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
        CommandKind.CANCEL: _cancel,
    }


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
