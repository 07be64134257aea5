"""The graph subcommands: `teachbot show` (draw a task) and `teachbot tasks` (the task library).

Argument parsing stays here; the work is in `graph.store` and `graph.render`. Every subcommand
that reads or writes tasks takes `--tasks DIR` through `add_tasks_argument`.
"""

from __future__ import annotations

import argparse
import sys
import time

from graph.store import TaskLibrary, normalise_name, read_regular, read_task
from graph.vertices import Conditional, Graph

TASKS_ARGUMENT_HELP = ("task library directory (default: $TEACHBOT_TASKS, else "
                       "${XDG_DATA_HOME:-~/.local/share}/teachbot/tasks)")

SHOW_HELP = """\
Draw a task's instruction graph like the paper's Figures 4b and 5b: each vertex shows its id
and ACT: move(dx, dy, dtheta, vt, vr) [STOP condition], ACT: say("..."), ACT: shutdown,
COND: condition, or GOTO id; a Conditional's edges are labelled true and false; START points at
the first vertex and END is where the task finishes. Units: meters, radians, m/s, rad/s.

The picture type follows the --out suffix: .svg and .png run the Graphviz `dot` program,
.dot writes the DOT source. Without --out, the DOT source is printed.

TASK is a name in the task library ("get coffee") or a path to a task file (.json).

examples:
  teachbot show "get coffee" --out coffee.svg
  teachbot show ./follow-the-sign.json --out follow.png
"""

TASKS_HELP = """\
Manage the task library: the directory of saved tasks. A task is saved under the name the user
said ("get coffee", case and spacing do not matter) as a file named by its slug
(get-coffee.json). Saving a task again keeps the previous file as a numbered version
(.versions/get-coffee/1.json, 2.json, ...).

  teachbot tasks                        list the saved tasks (same as `tasks list`); files
                                        that are not loadable tasks are reported on stderr
  teachbot tasks show NAME [--json]     the task's vertices, or its file with --json
  teachbot tasks describe NAME          what the task does, in plain English, and its
                                        numbered steps (the numbers edits by voice use)
  teachbot tasks versions NAME          the kept older versions of a task (number, saved, size)
  teachbot tasks restore NAME VERSION   make kept version VERSION current again (the replaced
                                        one is kept as the newest version)
  teachbot tasks delete NAME            remove a task and its kept versions
  teachbot tasks rename OLD NEW         rename a task (its versions move with it)
  teachbot tasks check FILE...          validate task files, naming any problem's place
  teachbot tasks where                  print the library directory
"""


def add_tasks_argument(parser: argparse.ArgumentParser) -> None:
    """Add `--tasks DIR`; `library_from_args` turns it into a TaskLibrary (env var if unset)."""
    parser.add_argument("--tasks", metavar="DIR", default=None, help=TASKS_ARGUMENT_HELP)


def _add_nested_tasks_argument(parser: argparse.ArgumentParser) -> None:
    # `tasks --tasks DIR list` and `tasks list --tasks DIR` both work: SUPPRESS keeps a
    # sub-action's unset flag from overwriting the value given before the action.
    parser.add_argument("--tasks", metavar="DIR", default=argparse.SUPPRESS,
                        help=TASKS_ARGUMENT_HELP)


def library_from_args(args: argparse.Namespace) -> TaskLibrary:
    """The task library `--tasks` names, else $TEACHBOT_TASKS, else the XDG default."""
    return TaskLibrary(getattr(args, "tasks", None) or None)


def register(subparsers: argparse._SubParsersAction) -> None:
    show = subparsers.add_parser(
        "show", help="draw a task's instruction graph (.svg, .png or .dot)",
        description=SHOW_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    show.add_argument("task", metavar="TASK", help="a task name in the library, or a .json path")
    show.add_argument("--out", metavar="FILE",
                      help="where to draw: FILE.svg, FILE.png or FILE.dot (default: print DOT)")
    add_tasks_argument(show)
    show.set_defaults(func=show_command)

    tasks = subparsers.add_parser(
        "tasks", help="saved tasks: list, show, describe, versions, restore, delete, "
                 "rename, check, where",
        description=TASKS_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_nested_tasks_argument(tasks)
    tasks.set_defaults(func=list_command)
    actions = tasks.add_subparsers(dest="tasks_command", metavar="ACTION")

    listing = actions.add_parser("list", help="list the saved tasks, one name per line",
                                 description="List the saved tasks, one name per line.")
    _add_nested_tasks_argument(listing)
    listing.set_defaults(func=list_command)

    shown = actions.add_parser("show", help="print a task's vertices (or its file with --json)",
                               description="Print a task's vertices, one per line, with their "
                                           "edges; --json prints the task file itself.")
    shown.add_argument("name", metavar="NAME", help="the task's name, or a path to a task file")
    shown.add_argument("--json", action="store_true", help="print the task file (JSON)")
    shown.add_argument("--version", type=int, metavar="N",
                       help="show kept older version N (see `tasks versions`)")
    _add_nested_tasks_argument(shown)
    shown.set_defaults(func=show_task_command)

    described = actions.add_parser(
        "describe", help="say what a task does, in plain English, with its numbered steps",
        description="Print what a task does, in plain English read off its graph (as the "
                    "robot answers \"what does NAME do?\"), then its numbered steps, indented "
                    "as they nest: the step numbers that edits by voice use (\"in NAME, after "
                    "step 3, add turn left\"). Saved tasks loaded in it are named.")
    described.add_argument("name", metavar="NAME", help="the task's name, or a path to a task "
                                                        "file")
    described.add_argument("--version", type=int, metavar="N",
                           help="describe kept older version N (see `tasks versions`)")
    _add_nested_tasks_argument(described)
    described.set_defaults(func=describe_command)

    versions = actions.add_parser("versions", help="list a task's kept older versions",
                                  description="List the kept older versions of a task, oldest "
                                              "first: number, when it was saved, its vertices "
                                              "and its file.")
    versions.add_argument("name", metavar="NAME")
    _add_nested_tasks_argument(versions)
    versions.set_defaults(func=versions_command)

    restore = actions.add_parser(
        "restore", help="make a kept older version of a task current again",
        description="Make kept version VERSION of a task (a number from `tasks versions`) the "
                    "current task again. It is saved like a correction: the replaced task is "
                    "kept as the newest version, so no version is lost.")
    restore.add_argument("name", metavar="NAME")
    restore.add_argument("version", type=int, metavar="VERSION")
    _add_nested_tasks_argument(restore)
    restore.set_defaults(func=restore_command)

    delete = actions.add_parser("delete", help="remove a task and its kept versions",
                                description="Remove a task and its kept older versions.")
    delete.add_argument("name", metavar="NAME")
    _add_nested_tasks_argument(delete)
    delete.set_defaults(func=delete_command)

    rename = actions.add_parser("rename", help="rename a task",
                                description="Rename a task; its kept versions move with it. "
                                            "Refused if NEW is already a task.")
    rename.add_argument("old", metavar="OLD")
    rename.add_argument("new", metavar="NEW")
    _add_nested_tasks_argument(rename)
    rename.set_defaults(func=rename_command)

    check = actions.add_parser("check", help="validate task files",
                               description="Validate task files; print 'ok' or the problem, "
                                           "naming the file and place. Exit status 1 if any "
                                           "file is bad.")
    check.add_argument("files", nargs="+", metavar="FILE")
    check.set_defaults(func=check_command)

    where = actions.add_parser("where", help="print the task library directory",
                               description="Print the task library directory in use.")
    _add_nested_tasks_argument(where)
    where.set_defaults(func=lambda args: print(library_from_args(args).root) or 0)


def show_command(args: argparse.Namespace) -> int:
    from graph.render import render, to_dot  # keeps `teachbot --help` free of subprocess work
    library = library_from_args(args)
    graph = read_task(library.resolve(args.task))
    if args.out is None:
        sys.stdout.write(to_dot(graph))
        return 0
    out = render(graph, args.out)
    print(f"drew {graph.name or args.task!r} ({len(graph)} vertices) to {out}")
    return 0


def list_command(args: argparse.Namespace) -> int:
    library = library_from_args(args)
    names, broken = library.scan()
    for name in names:
        print(name)
    for _, reason in broken:
        print(f"teachbot: not a task, skipped: {reason}", file=sys.stderr)
    if not names:
        print(f"no saved tasks in {library.root}", file=sys.stderr)
    return 0


def show_task_command(args: argparse.Namespace) -> int:
    library = library_from_args(args)
    if args.version is not None:
        path = library.version_path(args.name, args.version)
        graph = read_task(path)
    else:
        path = library.resolve(args.name)
        graph = read_task(path)
    if args.json:
        sys.stdout.write(read_regular(path).decode("utf-8"))
        return 0
    print(f"{graph.name or path.stem}: {len(graph)} vertices, start {graph.start} ({path})")
    for line in outline(graph):
        print(line)
    return 0


def describe_command(args: argparse.Namespace) -> int:
    from graph.describe import describe

    library = library_from_args(args)
    path = library.version_path(args.name, args.version) if args.version is not None else \
        library.resolve(args.name)
    graph = read_task(path)
    name = graph.name or path.stem.replace("-", " ")
    sys.stdout.write(describe(graph, name=name, load=lambda: _saved(library)).printed())
    return 0


def _saved(library: TaskLibrary):
    """(name, graph) of every loadable task in the library."""
    from api.errors import TeachbotError

    for name in library.names():
        try:
            yield name, library.load(name)
        except TeachbotError:
            continue


def outline(graph: Graph) -> list[str]:
    """One line per vertex: `4  COND: landmark[3].visible  true -> 5, false -> 6`."""
    from graph.render import label
    lines = []
    for vertex in graph.vertices:
        targets = ["END" if child is None else str(child) for child in vertex.children]
        if isinstance(vertex, Conditional):
            edges = f"true -> {targets[0]}, false -> {targets[1]}"
        else:
            edges = f"-> {targets[0]}"
        text = " ".join(label(vertex).split("\n"))
        lines.append(f"{vertex.id:>3}  {text}  {edges}")
    return lines


def versions_command(args: argparse.Namespace) -> int:
    library = library_from_args(args)
    kept = library.versions(args.name)
    for version in kept:
        saved = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(version.saved_s))
        size = "not loadable" if version.vertices is None else f"{version.vertices} vertices"
        print(f"{version.number}\t{saved}\t{size}\t{version.path}")
    if not kept:
        print(f"{args.name!r} has no older versions", file=sys.stderr)
    return 0


def restore_command(args: argparse.Namespace) -> int:
    library = library_from_args(args)
    before = len(library.versions(args.name))
    path = library.restore(args.name, args.version)
    kept = library.versions(args.name)
    replaced = (f"the replaced one is kept as version {kept[-1].number}" if len(kept) > before
                else "it was the current task already")
    print(f"restored version {args.version} of {normalise_name(args.name)!r} to {path} "
          f"({replaced})")
    return 0


def delete_command(args: argparse.Namespace) -> int:
    library = library_from_args(args)
    path = library.path(args.name)
    library.delete(args.name)
    print(f"deleted {path}")
    return 0


def rename_command(args: argparse.Namespace) -> int:
    path = library_from_args(args).rename(args.old, args.new)
    print(f"renamed to {path}")
    return 0


def check_command(args: argparse.Namespace) -> int:
    from api.errors import TeachbotError
    status = 0
    for file in args.files:
        try:
            graph = read_task(file)
        except TeachbotError as error:
            print(error)
            status = 1
        else:
            print(f"{file}: ok ({len(graph)} vertices)")
    return status
