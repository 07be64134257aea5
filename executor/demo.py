"""`teachbot demo`: the README's main job. Teaches the paper's "get coffee" task (Figure 5)
from its typed conversation, prints the dialogue, saves the task and draws its graph.

For now the steps are text only: teach -> save -> draw. Later issues add the voice (the same
conversation spoken), the simulated robot and the executor as further steps of `run_demo`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

TASK_NAME = "get coffee"
DEFAULT_OUT = Path("out/demo")

# Figure 5a, the instruction conversation for the "get coffee" task (user side).
GET_COFFEE = (
    "Move Forward until you are 0.1 meters from Landmark 1 max 5 meters.",
    "Turn right until you are 30 degrees from Landmark 2.",
    "Forward 5 meters",
    "Turn left",
    "If Landmark 3 is visible",
    "Say \"I would like to order a cup of coffee\"",
    "End If",
    "Shutdown",
    "Stop",
)

DEMO_HELP = """\
Run the demonstration: teach the robot the paper's "get coffee" task (Mericli et al. 2014,
Figure 5) from its typed conversation, print the dialogue, save the task as "get coffee" in
the task library, and draw its instruction graph (like Figure 5b) to OUT/get-coffee.svg
(and .dot) with Graphviz.
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    from graph.cli import add_tasks_argument

    parser = subparsers.add_parser(
        "demo", help="teach the paper's \"get coffee\" task, save it and draw it",
        description=DEMO_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", metavar="DIR", type=Path, default=DEFAULT_OUT,
                        help=f"folder for the pictures (default: ./{DEFAULT_OUT})")
    add_tasks_argument(parser)
    parser.set_defaults(func=run_demo)


def run_demo(args: argparse.Namespace) -> int:
    """The demo's steps, in order; each prints what it did."""
    from graph.cli import library_from_args

    library = library_from_args(args)
    print(f"== Teaching \"{TASK_NAME}\" (Figure 5), typed ==")
    dialogue = teach_step(library)
    print("\n== Saved ==")
    saved = [turn.saved for turn in dialogue.turns if turn.saved is not None]
    if not saved:
        print("teachbot: error: the task was not saved", file=sys.stderr)
        return 1
    print(f"\"{TASK_NAME}\" is in the task library: {saved[-1]}")
    print("\n== Drawing ==")
    for picture in draw_step(dialogue.graph, args.out):
        print(f"Drew the instruction graph to {picture}")
    return 0


def teach_step(library, out=None):
    """Teach the Figure 5 conversation, then save it with the paper's Save command (§3.3)."""
    from nlu.dialogue import Dialogue, teach

    dialogue = Dialogue(library)
    teach(dialogue, (*GET_COFFEE, f"Save {TASK_NAME}"), out=out or sys.stdout, echo=True)
    return dialogue


def draw_step(graph, out_dir: Path) -> list[Path]:
    """Draw the graph as SVG and Graphviz source into out_dir."""
    from graph.render import render
    from graph.store import slug

    out_dir.mkdir(parents=True, exist_ok=True)
    stem = slug(TASK_NAME)
    return [render(graph, out_dir / f"{stem}.svg"), render(graph, out_dir / f"{stem}.dot")]
