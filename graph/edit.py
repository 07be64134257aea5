"""Editing a saved task by step number ("in get coffee, after step 3, add turn left").

Step numbers are those of the task's description (graph/describe.py). An edit works on the
task's blocks (graph/blocks.py) and builds the result again through the builder, so the new
graph is one the user could have taught, and it is checked (graph/validate.py) before it is
returned. The graph given is never changed.

Where a new step goes, by the step it is put next to:
- an action: right after it, or right before it, in the same block;
- a check that opens a block ("if ...", "while ..."): after it is the first step inside the
  block; before it is before the whole block;
- a do-while's closing check ("do it again as long as ..."): after it is after the loop; before
  it is the last step inside the loop.
Deleting a check that opens or closes a block deletes the block with the steps in it. Replacing
a check with a new check ("change step 5 to if landmark 2 is visible") keeps the block and its
steps and changes only the condition; a check cannot be replaced by an action, nor an action by
an open block.

`fragment` is the graph the builder makes from the one new command: one action, or the empty
block a condition opens.
"""

from __future__ import annotations

from dataclasses import replace as replaced

from api.errors import TeachbotError
from graph.blocks import Act, Block, DoWhile, If, Jump, Subtask, While, blocks, build, walk
from graph.describe import describe, step_text
from graph.validate import validate
from graph.vertices import Graph


class EditError(TeachbotError):
    """An edit that cannot be made: no such step, or the result would not be a task."""


def insert_after(graph: Graph, step_number: int, fragment: Graph) -> Graph:
    """`graph` with `fragment`'s steps put right after step `step_number`."""
    return _edit(graph, step_number, fragment, "after")


def insert_before(graph: Graph, step_number: int, fragment: Graph) -> Graph:
    """`graph` with `fragment`'s steps put right before step `step_number`."""
    return _edit(graph, step_number, fragment, "before")


def delete(graph: Graph, step_number: int) -> Graph:
    """`graph` without step `step_number` (a block's check: without the block)."""
    return _edit(graph, step_number, None, "delete")


def replace(graph: Graph, step_number: int, fragment: Graph) -> Graph:
    """`graph` with step `step_number` replaced by `fragment`'s steps (a check by a check)."""
    return _edit(graph, step_number, fragment, "replace")


def _edit(graph: Graph, step_number: int, fragment: Graph | None, how: str) -> Graph:
    sequence = blocks(graph)
    if any(isinstance(block, Jump) for block in walk(sequence)) or \
            build(sequence, graph.name) != graph:
        raise EditError(f"{_called(graph)} is not made of blocks a user teaches (its file was "
                        "written by hand), so it cannot be edited by step number; teach it "
                        "again instead")
    steps = describe(graph).steps
    if isinstance(step_number, bool) or not isinstance(step_number, int) or \
            not 1 <= step_number <= len(steps):
        have = f"steps 1 to {len(steps)}" if len(steps) > 1 else \
            "only step 1" if steps else "no steps"
        raise EditError(f"{_called(graph)} has no step {step_number}; it has {have}")
    new = blocks(fragment) if fragment is not None else ()
    if fragment is not None and not new:
        raise EditError("the new step is empty; say the step to add, for example: turn left")
    vertex = steps[step_number - 1].vertex
    edited = _apply(sequence, vertex, new, how, step_number)
    if not edited:
        raise EditError(f"deleting step {step_number} would leave {_called(graph)} with no "
                        "steps; delete the task instead")
    return validate(build(edited, graph.name), f"{_called(graph)} after the edit")


def _apply(sequence: tuple[Block, ...], vertex: int, new: tuple[Block, ...], how: str,
           number: int) -> tuple[Block, ...]:
    """`sequence` with the edit made at the block whose vertex is `vertex` (found inside)."""
    out: list[Block] = []
    for block in sequence:
        if block.vertex == vertex and not isinstance(block, Subtask):
            out.extend(_at(block, new, how, number))
        else:
            out.append(_within(block, vertex, new, how, number))
    return tuple(out)


def _within(block: Block, vertex: int, new, how: str, number: int) -> Block:
    if isinstance(block, If):
        return replaced(block, then=_apply(block.then, vertex, new, how, number),
                        other=_apply(block.other, vertex, new, how, number))
    if isinstance(block, (While, DoWhile, Subtask)):
        return replaced(block, body=_apply(block.body, vertex, new, how, number))
    return block


def _at(block: Block, new: tuple[Block, ...], how: str, number: int) -> list[Block]:
    """What stands where `block` stood after the edit."""
    if how == "delete":
        return []
    if how == "replace":
        return _replacement(block, new, number)
    if isinstance(block, Act):
        return [block, *new] if how == "after" else [*new, block]
    if isinstance(block, DoWhile):  # its step is the check at the loop's end
        if how == "after":
            return [block, *new]
        return [replaced(block, body=block.body + new)]
    if how == "before":
        return [*new, block]
    if isinstance(block, If):  # after the check: the first step of its if branch
        return [replaced(block, then=new + block.then)]
    return [replaced(block, body=new + block.body)]  # a while


def _replacement(block: Block, new: tuple[Block, ...], number: int) -> list[Block]:
    check = new[0] if len(new) == 1 and isinstance(new[0], (If, While, DoWhile)) and \
        not _has_steps(new[0]) else None
    if isinstance(block, Act):
        if check is not None:
            raise EditError(f"step {number} is an action; it can be changed to another action "
                            f"(for example: change step {number} to forward 2 meters), not to "
                            "a check")
        return list(new)
    if check is None:
        raise EditError(f"step {number} is a check ({step_text(block)}); it can only be "
                        f"changed to another check, for example: change step {number} to if "
                        "landmark 2 is visible")
    return [replaced(block, condition=check.condition)]


def _has_steps(block: Block) -> bool:
    if isinstance(block, If):
        return bool(block.then or block.other)
    return bool(block.body)


def _called(graph: Graph) -> str:
    return graph.name if graph.name else "the task"
