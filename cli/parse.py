"""The nlu subcommands: `teachbot parse` (text -> command JSON) and `teachbot teach` (dialogue).

Argument parsing stays here; the work is in `nlu.parser` and `nlu.dialogue`.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import textwrap

from graph import limits
from nlu.parser import Block, CommandKind


def _listed(lead: str, values, last_word: str) -> str:
    """`lead a, b and c.`: the values of an enum in its order, wrapped for --help."""
    words = [str(value) for value in values]
    return textwrap.fill(f"{lead} {', '.join(words[:-1])} {last_word} {words[-1]}.", width=95)


PARSE_HELP = f"""\
Parse typed instructions with the keyword parser (paper §3.2, §4) and print one JSON object
per input, each on its own line: the project's command wire format. With no TEXT, read one
instruction per line from standard input.

  {{"understood": true, "kind": KIND, "vertex": {{"type": "Do"|"DoUntil",
   "action": ACTION, "until": CONDITION}}, "condition": CONDITION, "name": "get coffee",
   "block": BLOCK, "reply": "I will go forward for 5 meters.", "text": "<the input>"}}

Fields that do not apply to the kind are left out: vertex for action and shutdown, condition
for if, while and do_while, name for save, load, run, correct, describe, dry_run and edit,
block for end, robot for run and dry_run ("on cobot 2", with --robot cobot2), edit
{{"op", "step", "command"}} for edit, step for goto_step. Several steps in one utterance
("forward 2 meters then turn left") are kind sequence with "commands", a list of the steps'
own objects.
{_listed("kind is one of", CommandKind, "and")}
{_listed("block (kind end) is one of", Block, "or")}
Input that is not understood prints
{{"understood": false, "reply": "...", "reason": "..."}}; the exit status is still 0.

examples:
  teachbot parse "forward 5 meters" "turn right until you are 30 degrees from landmark 2"
  teachbot parse "forward 2 meters then turn left" "in get coffee, delete step 2"
  teachbot parse --robot cobot1 --robot cobot2 "run get coffee on cobot two"
  printf 'if landmark 3 is visible\\nsay hello\\n' | teachbot parse
"""

def _figure_5_example() -> str:
    """`teachbot teach --save "get coffee" --text ...`: the paper's Figure 5 conversation."""
    from cli.demo import GET_COFFEE, TASK_NAME

    lines = [f"  teachbot teach --save {shlex.quote(TASK_NAME)}"]
    lines += [f"      --text {shlex.quote(text)}" for text in GET_COFFEE]
    return " \\\n".join(lines)


TEACH_HELP = f"""\
Teach the robot a task by typing instructions, one per line, as in the paper's Figures 4
and 5; the robot answers each one ("I will go forward for 5 meters. What should I do next?")
and builds the instruction graph. "Stop" ends the instruction.

Several steps may be said at once: "forward 2 meters then turn left", "say hello and then
stop" (undo takes them all back). Saved tasks: "what does get coffee do", "try get coffee" (a
dry run in --world), "in get coffee, after step 3, add turn left", "in get coffee, delete step
2", "in get coffee, change step 3 to forward 6 meters" (saved as a new version).
Commands: forward/backward/go/move N meters [until CONDITION [max N meters]];
turn [left|right] [N degrees|radians] [until CONDITION]; say TEXT; if CONDITION ... end if
(the first "end if" or "else" opens the other case, the second closes it; "nothing" leaves it
empty); while CONDITION ... end loop; do ... do while CONDITION; load NAME (appends a saved
task); save NAME; cancel/undo (removes the last step); shutdown; stop.
Conditions: landmark N is visible / is not visible / you see landmark N;
you are X meters from landmark N; you are X degrees from landmark N; landmark N is ahead.
Numbers are said in words or written (five, 0.5, 1,000, 2.5e1) and taken as said: a move goes
{limits.MIN_SAID_DISTANCE_M:g} to {limits.MAX_MOVE_DISTANCE_M:g} meters and a turn \
{math.degrees(limits.MIN_SAID_ANGLE_RAD):g} to {math.degrees(limits.MAX_MOVE_ROTATION_RAD):g} \
degrees at a time, landmarks are {limits.LANDMARK_ID},
a distance to a landmark is at most {limits.LANDMARK_DISTANCE_M.high:g} meters, an angle at most \
{math.degrees(limits.LANDMARK_ANGLE_RAD.high):g} degrees.
Anything else (a negative number too) is refused when taught, and the robot says the limit.

The task is saved only when asked: "save NAME" in the dialogue, or --save NAME (saves the
finished task at "stop"). A task saved under a name during the dialogue is saved again, under
the same name, when the instruction ends.

examples:
  teachbot teach
  teachbot teach --save "go ahead" --text "forward 2 meters" --text "turn left" --text stop
  # Figure 5: the "get coffee" task that `teachbot run "get coffee"` runs in world get_coffee
{_figure_5_example()}
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    parse_parser = subparsers.add_parser(
        "parse", help="parse typed instructions into command JSON (one object per line)",
        description=PARSE_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    parse_parser.add_argument("text", nargs="*", metavar="TEXT",
                              help="instructions to parse; read from stdin when none are given")
    _add_robot_argument(parse_parser)
    parse_parser.set_defaults(func=parse_command)

    teach_parser = subparsers.add_parser(
        "teach", help="teach a task by typed dialogue (stdin, or --text)",
        description=TEACH_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    teach_parser.add_argument("--save", metavar="NAME",
                              help="save the finished task under NAME in the task library")
    teach_parser.add_argument("--text", action="append", metavar="UTTERANCE",
                              help="an utterance (repeatable); with --text, stdin is not read")
    teach_parser.add_argument("--world", metavar="NAME",
                              help="the world a dry run (\"try NAME\") runs in (default: empty)")
    _add_robot_argument(teach_parser)
    _add_tasks_argument(teach_parser)
    teach_parser.set_defaults(func=teach_command)


def _add_robot_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", action="append", default=[], metavar="NAME",
                        help="a robot name \"run NAME on ROBOT\" may name (repeatable)")


def _add_tasks_argument(parser: argparse.ArgumentParser) -> None:
    from cli.tasks import add_tasks_argument
    add_tasks_argument(parser)


def parse_command(args: argparse.Namespace) -> int:
    from nlu.parser import parse

    lines = args.text if args.text else (line.rstrip("\r\n") for line in sys.stdin)
    for line in lines:
        if not args.text and not line.strip():
            continue
        print(json.dumps(parse(line, robots=args.robot).to_dict()), flush=True)
    return 0


def teach_command(args: argparse.Namespace) -> int:
    from cli.tasks import library_from_args
    from nlu.dialogue import Dialogue, teach

    library = library_from_args(args)
    dialogue = Dialogue(library, name=args.save, robots=args.robot,
                        dry_runner=_dry_runner(library, args.world))
    interactive = not args.text and sys.stdin.isatty()
    if args.text:
        utterances = iter(args.text)
    else:
        utterances = (line.rstrip("\r\n") for line in sys.stdin)
    if interactive:
        print("Teach me a task, one instruction per line (\"stop\" ends it, Ctrl-D quits). "
              "What should I do first?", flush=True)
    teach(dialogue, utterances, out=sys.stdout, echo=not interactive, interactive=interactive)
    return 0


def _dry_runner(library, world: str | None):
    """ "try NAME" while teaching: the saved task in a private copy of `world`, from its start;
    the reply is the dry run's summary and warnings (the robot does not move)."""
    def run(name: str, robot: str | None) -> str:
        from api.errors import TeachbotError
        from executor.dryrun import dry_run, world_for

        try:
            graph = library.load(name)
            tasks = lambda: ((n, library.load(n)) for n in library.names())  # noqa: E731
            result = dry_run(graph, world=world_for(world), library=tasks, name=name)
        except TeachbotError as error:
            return f"I could not try {name}: {error}"
        return " ".join([result.summary, *result.warnings])
    return run
