"""The graph builder (§3.2, Algorithms 1-2; §3.3 Load): blocks, open ends, append, undo."""

import math

import pytest

from graph.builder import BlockKind, BuildError, GraphBuilder
from graph.store import graph_from_dict, graph_to_dict
from graph.validate import problems
from graph.vertices import Condition, Conditional, Do, DoUntil, GoTo, Graph, Move, Predicate, Say, Shutdown

A, B, C, D = (Say(t) for t in "abcd")
SEEN = {n: Condition(n, Predicate.VISIBLE) for n in range(1, 5)}


def build(builder):
    graph = builder.build()
    assert problems(graph) == []
    assert graph_from_dict(graph_to_dict(graph)) == graph
    return graph


def test_a_sequence_links_each_step_to_the_next_and_starts_at_0():
    b = GraphBuilder("seq")
    assert b.build() == Graph((), None, "seq")
    assert b.add_action(A) == 0
    assert b.add_action(Move(1.0), SEEN[1]) == 1
    assert build(b) == Graph((Do(0, A, (1,)), DoUntil(1, Move(1.0), SEEN[1], (None,))), 0, "seq")


def test_if_without_else_the_false_edge_leads_past_the_block():
    b = GraphBuilder()
    b.begin_if(SEEN[1]); b.add_action(A); b.end_if(); b.add_action(B)
    assert build(b).vertices == (Conditional(0, SEEN[1], (1, 2)), Do(1, A, (2,)), Do(2, B, (None,)))


def test_if_else_both_branches_join_the_next_step():
    b = GraphBuilder()
    b.begin_if(SEEN[1]); b.add_action(A); b.begin_else(); b.add_action(B); b.end_if()
    b.add_action(C)
    assert build(b).vertices == (Conditional(0, SEEN[1], (1, 2)), Do(1, A, (3,)), Do(2, B, (3,)),
                                 Do(3, C, (None,)))


def test_empty_branches():
    b = GraphBuilder()
    b.begin_if(SEEN[1]); b.begin_else(); b.add_action(B); b.end_if(); b.add_action(C)
    assert build(b).vertices == (Conditional(0, SEEN[1], (2, 1)), Do(1, B, (2,)), Do(2, C, (None,)))
    b = GraphBuilder()
    b.begin_if(SEEN[1]); b.add_action(A); b.begin_else(); b.end_if(); b.add_action(C)
    assert build(b).vertices == (Conditional(0, SEEN[1], (1, 2)), Do(1, A, (2,)), Do(2, C, (None,)))


def test_while_heads_the_loop_and_a_goto_closes_it_the_false_edge_leads_on():
    # Not Algorithm 2's child[1] <- v_current: the false edge goes to what follows (Figure 2).
    b = GraphBuilder()
    b.add_action(A); b.begin_while(SEEN[2]); b.add_action(B); b.add_action(C)
    assert b.end_while() == 4
    b.add_action(D)
    assert build(b).vertices == (Do(0, A, (1,)), Conditional(1, SEEN[2], (2, 5)), Do(2, B, (3,)),
                                 Do(3, C, (4,)), GoTo(4, (1,)), Do(5, D, (None,)))


def test_do_while_the_conditional_follows_the_body_and_jumps_back_to_its_first_vertex():
    b = GraphBuilder()
    b.add_action(A); b.begin_do(); b.add_action(B); b.add_action(C)
    assert b.end_do_while(SEEN[3]) == 3
    b.add_action(D)
    assert build(b).vertices == (Do(0, A, (1,)), Do(1, B, (2,)), Do(2, C, (3,)),
                                 Conditional(3, SEEN[3], (4, 5)), GoTo(4, (1,)), Do(5, D, (None,)))


def test_a_do_while_can_start_the_task_and_its_body_can_start_with_a_block():
    b = GraphBuilder()
    b.begin_do(); b.begin_if(SEEN[1]); b.add_action(A); b.end_if(); b.end_do_while(SEEN[2])
    assert build(b).vertices == (Conditional(0, SEEN[1], (1, 2)), Do(1, A, (2,)),
                                 Conditional(2, SEEN[2], (3, None)), GoTo(3, (0,)))


def test_nesting_a_while_in_an_else_in_a_do():
    b = GraphBuilder()
    b.begin_do()
    b.begin_if(SEEN[1]); b.add_action(A); b.begin_else()
    b.begin_while(SEEN[2]); b.add_action(B); b.end_while()
    b.end_if()
    b.end_do_while(SEEN[3])
    b.add_action(C)
    assert b.depth == 0
    assert build(b).vertices == (
        Conditional(0, SEEN[1], (1, 2)), Do(1, A, (5,)), Conditional(2, SEEN[2], (3, 5)),
        Do(3, B, (4,)), GoTo(4, (2,)), Conditional(5, SEEN[3], (6, 7)), GoTo(6, (0,)),
        Do(7, C, (None,)))


def test_innermost_block_tells_the_kind_and_branch():
    b = GraphBuilder()
    assert b.innermost is None and b.depth == 0
    b.begin_while(SEEN[1])
    assert (b.innermost.kind, b.innermost.condition, b.innermost.vertex) == (BlockKind.WHILE, SEEN[1], 0)
    b.begin_do()
    assert (b.innermost.kind, b.innermost.vertex) == (BlockKind.DO, None)
    b.begin_if(SEEN[2])
    assert b.innermost.kind == BlockKind.IF and b.innermost.vertex == 1
    b.begin_else()
    assert b.innermost.kind == BlockKind.ELSE
    assert [blk.kind for blk in b.blocks] == [BlockKind.WHILE, BlockKind.DO, BlockKind.ELSE]
    assert b.depth == 3


@pytest.mark.parametrize("steps,message", [
    (lambda b: b.end(), "no open block"),
    (lambda b: b.end_if(), "none, not if"),
    (lambda b: b.end_while(), "none, not while"),
    (lambda b: b.begin_else(), "none, not if"),
    (lambda b: (b.begin_while(SEEN[1]), b.end_if()), "while, not if"),
    (lambda b: (b.begin_if(SEEN[1]), b.end_while()), "if, not while"),
    (lambda b: (b.begin_if(SEEN[1]), b.begin_else(), b.begin_else()), "else, not if"),
    (lambda b: (b.begin_do(), b.end()), "do while CONDITION"),
    (lambda b: b.end_do_while(SEEN[1]), "none, not do"),
    (lambda b: b.add_action(A, SEEN[1]), "only a move"),
])
def test_misuse_raises_build_error_and_changes_nothing(steps, message):
    b = GraphBuilder()
    with pytest.raises(BuildError, match=message):
        steps(b)
    before = (b.steps, b.build())
    with pytest.raises(BuildError):
        steps(GraphBuilder())
    assert (b.steps, b.build()) == before


def test_end_closes_the_innermost_block_of_any_kind():
    b = GraphBuilder()
    b.begin_while(SEEN[1]); b.begin_if(SEEN[2]); b.add_action(A); b.end(); b.end()
    assert b.depth == 0
    assert build(b).vertices[-1] == GoTo(3, (0,))


def test_close_all_closes_every_block_and_an_unclosed_do_body_runs_once():
    b = GraphBuilder()
    b.begin_do(); b.add_action(A); b.begin_while(SEEN[1]); b.begin_if(SEEN[2]); b.add_action(B)
    closed = b.build(close=True)
    assert b.depth == 3  # build(close=True) leaves the builder as it was
    b.close_all()
    assert b.depth == 0
    assert build(b) == closed
    assert closed.vertices == (Do(0, A, (1,)), Conditional(1, SEEN[1], (2, None)),
                               Conditional(2, SEEN[2], (3, 4)), Do(3, B, (4,)), GoTo(4, (1,)))


def test_undo_removes_the_last_step_of_any_kind():
    b = GraphBuilder()
    assert b.undo() is False
    b.add_action(A); b.begin_if(SEEN[1]); b.add_action(B); b.begin_else(); b.add_action(C)
    b.end_if()
    assert b.undo() and b.innermost.kind == BlockKind.ELSE  # end_if undone
    assert b.undo() and len(b) == 3  # C removed
    assert b.undo() and b.innermost.kind == BlockKind.IF  # begin_else undone
    b.add_action(D)
    assert b.build().vertices == (Do(0, A, (1,)), Conditional(1, SEEN[1], (2, None)),
                                  Do(2, B, (3,)), Do(3, D, (None,)))
    while b.undo():
        pass
    assert b.build() == Graph() and b.steps == 0 and b.depth == 0


def test_undo_gives_the_same_graph_as_never_having_taken_the_step():
    def program(b, extra):
        b.begin_do(); b.add_action(A); b.begin_while(SEEN[1]); b.add_action(B)
        if extra:
            b.end_while()
    with_step, without = GraphBuilder("t"), GraphBuilder("t")
    program(with_step, True); program(without, False)
    with_step.undo()
    assert with_step.build() == without.build()
    assert with_step.innermost == without.innermost


SUB = Graph((Conditional(0, SEEN[4], (1, 2)), Do(1, Say("hi"), (None,)), Do(2, Shutdown(), (None,))),
            0, "greet")


def test_append_is_the_union_plus_one_edge_with_ids_renumbered():
    b = GraphBuilder("composed")
    b.add_action(A); b.add_action(B)
    assert b.append(SUB) == 2
    assert build(b).vertices == (Do(0, A, (1,)), Do(1, B, (2,)), Conditional(2, SEEN[4], (3, 4)),
                                 Do(3, Say("hi"), (None,)), Do(4, Shutdown(), (None,)))


def test_after_append_the_next_step_follows_every_end_of_the_loaded_task():
    b = GraphBuilder()
    b.append(SUB); b.add_action(C)
    assert build(b).vertices[1:] == (Do(1, Say("hi"), (3,)), Do(2, Shutdown(), (3,)),
                                     Do(3, C, (None,)))


def test_append_composes_loops_inside_blocks_and_into_empty_builders():
    loop = GraphBuilder("loop")
    loop.begin_while(SEEN[1]); loop.add_action(A); loop.end_while()
    loop_graph = loop.build()
    b = GraphBuilder()
    b.begin_do(); b.append(loop_graph); b.append(loop_graph); b.end_do_while(SEEN[2])
    graph = build(b)
    assert graph.vertices == (
        Conditional(0, SEEN[1], (1, 3)), Do(1, A, (2,)), GoTo(2, (0,)),
        Conditional(3, SEEN[1], (4, 6)), Do(4, A, (5,)), GoTo(5, (3,)),
        Conditional(6, SEEN[2], (7, None)), GoTo(7, (0,)))
    empty = GraphBuilder()
    assert empty.append(Graph()) is None and empty.build() == Graph()
    assert empty.undo() and not empty.undo()


def test_undo_of_an_append_removes_the_whole_loaded_task():
    b = GraphBuilder()
    b.add_action(A); b.append(SUB)
    assert b.undo()
    assert b.build().vertices == (Do(0, A, (None,)),)


def test_figure_5b_built_by_hand():
    b = GraphBuilder("get coffee")
    b.add_action(Move(5, 0, 0, 0.5, 0.5), Condition(1, Predicate.DISTANCE, 0.1))
    b.add_action(Move(0, 0, -4 * math.pi, 0.2, 0.2), Condition(2, Predicate.ANGLE, math.radians(30)))
    b.add_action(Move(5, 0, 0, 0.5, 0.5)); b.add_action(Move(0, 0, math.pi / 2, 0.2, 0.2))
    b.begin_if(Condition(3, Predicate.VISIBLE)); b.add_action(Say("coffee")); b.begin_else()
    b.add_action(Shutdown()); b.close_all()
    graph = build(b)
    assert [v.children for v in graph.vertices] == [(1,), (2,), (3,), (4,), (5, 6), (None,), (None,)]
