"""The executor (§3.4, Algorithm 3): walks an instruction graph from its start vertex on a robot.

It is a stepper: `step()` runs one vertex and returns a `StepResult`; `run()` loops until the
run has an outcome ("go to step 5" in correction mode makes the step run step 5's action
instead, or, when step 5 is a check, run nothing and return no record). Correction mode (a
`Corrector`), tracing, speech and budgets hook in around `step()`, the way py_trees wraps
`tick()` with pre/post handlers. The daemon runs
`run()` in a thread, watches each step through `observers`, and calls `stop()` from another
thread: the current action is aborted at once (the next control tick, or the open-loop move is
cancelled) and the robot is left with zero velocity.

Vertices (Algorithm 3): Do runs Move through the robot's `move` (open loop), Say through TTS, and
Shutdown ends the run (outcome `shutdown`); DoUntil runs a closed-loop controller
(closed_loop.py); Conditional is judged on fresh perception (perception.py); GoTo jumps.

Safety: a budget bounds every run (`Budget`: DEFAULT_MAX_STEPS vertices, DEFAULT_MAX_SIM_TIME_S
seconds of sim time spent executing, so time spent waiting for correction answers does not
count; both within graph/limits.py's RUN_STEPS and RUN_TIME_S); the e-stop, `stop()` and
Ctrl-C end the run `stopped`; a vanished robot ends it `error`. A vertex whose numbers or text
are outside the task language's limits (graph/limits.py: a move of more than 100 m, a speed cap
of 0, NaN, ...) ends the run `error` before anything is sent to the robot, whoever built the
graph. Every way out of `run()` commands zero velocity.
"""

from __future__ import annotations

import math
import re
import threading
from dataclasses import dataclass
from typing import Callable, Iterable

from api.errors import RobotError, RobotLostError, TeachbotError
from api.robot import MoveRequest, MoveStatus
from executor.closed_loop import STALL_S, LoopStatus, run_until
from executor.correction import with_vertex
from executor.perception import VISIBLE_WINDOW_FRAMES, holds
from executor.robot import Robot, pose_dict
from executor.speech import Speaker
from executor.trace import Outcome, StepRecord, StepStatus, Trace
from graph import codec, limits
from graph.vertices import Conditional, Do, DoUntil, GoTo, Graph, Move, Say, Shutdown, Vertex

# A loop goes round at most once a camera frame (its check waits for a fresh one): follow the
# sign, 4 vertices a round, uses 120 steps a sim second while the person stands still, so the
# steps last it the whole time budget.
DEFAULT_MAX_STEPS = 100_000
DEFAULT_MAX_SIM_TIME_S = 600.0
CONDITION_WAIT_S = 0.5  # sim s a Conditional waits at most for a frame taken after it starts
CONDITION_FRESH_FRAMES = 1  # frames taken after the Conditional starts that it waits for


@dataclass(frozen=True)
class Budget:
    """How much one run may do: executed vertices and sim seconds spent executing them.

    max_steps within limits.RUN_STEPS (an int), max_sim_time_s within limits.RUN_TIME_S;
    anything else is refused with a TeachbotError naming the range.
    """

    max_steps: int = DEFAULT_MAX_STEPS
    max_sim_time_s: float = DEFAULT_MAX_SIM_TIME_S

    def __post_init__(self) -> None:
        for what, value, allowed in (("steps", self.max_steps, limits.RUN_STEPS),
                                     ("time", self.max_sim_time_s, limits.RUN_TIME_S)):
            problem = limits.range_problem(value, allowed)
            if problem:
                raise TeachbotError(f"budget: {what} {problem}")
        object.__setattr__(self, "max_sim_time_s", float(self.max_sim_time_s))

    @classmethod
    def parse(cls, text: str) -> "Budget":
        """`steps=N,time=S` (either part may be left out): e.g. "steps=200,time=60"."""
        values = {"steps": DEFAULT_MAX_STEPS, "time": DEFAULT_MAX_SIM_TIME_S}
        ranges = {"steps": limits.RUN_STEPS, "time": limits.RUN_TIME_S}
        for part in filter(None, (p.strip() for p in text.split(","))):
            key, _, value = part.partition("=")
            key, value = key.strip(), value.strip()
            if key not in values or not value:
                raise TeachbotError(f"budget {text!r}: expected steps=N,time=SECONDS, got {part!r}")
            if key == "steps":
                number = int(value) if re.fullmatch(r"[0-9]{1,12}", value) else value
            else:
                try:
                    number = float(value)
                except ValueError:
                    number = value
            problem = limits.range_problem(number, ranges[key])
            if problem:
                raise TeachbotError(f"budget {text!r}: {key} {problem}")
            values[key] = number
        return cls(values["steps"], values["time"])


@dataclass(frozen=True)
class StepResult:
    """What one `step()` did: the record of the vertex run (None if nothing ran), and the run's
    outcome once it has one."""

    record: StepRecord | None
    outcome: Outcome | None = None
    reason: str = ""

    @property
    def finished(self) -> bool:
        return self.outcome is not None


class _Abort(Exception):
    """Internal: the current step was interrupted; carries the run's outcome."""

    def __init__(self, outcome: Outcome, reason: str):
        super().__init__(reason)
        self.outcome, self.reason = outcome, reason


class Executor:
    """Runs `graph` on `robot`. One Executor is one run; it is not reusable.

    speaker: where Say goes (None: Say is recorded in the trace but not spoken).
    corrector: an executor.correction.Corrector for correction mode, or None.
    observers: callables receiving each StepResult (daemon events, progress printing).
    """

    def __init__(self, graph: Graph, robot: Robot, speaker: Speaker | None = None, *,
                 budget: Budget = Budget(), corrector=None,
                 observers: Iterable[Callable[[StepResult], None]] = ()):
        self.graph = graph
        self.robot = robot
        self.speaker = speaker
        self.budget = budget
        self.corrector = corrector
        self.observers = list(observers)
        self.current: int | None = graph.start
        self.trace = Trace(task=graph.name, robot=getattr(robot, "name", "robot"))
        self._stop_reason: str | None = None
        self._step_t0: float | None = None
        self._lock = threading.Lock()

    # -- control from other threads ---------------------------------------------------------
    def stop(self, reason: str = "stop requested") -> None:
        """Abort the run at once (thread-safe): the outcome becomes `stopped`."""
        self._stop_reason = reason
        self.robot.wake()

    @property
    def outcome(self) -> Outcome | None:
        return self.trace.outcome

    @property
    def finished(self) -> bool:
        return self.trace.outcome is not None

    # -- the stepper --------------------------------------------------------------------------
    def _why_abort(self, t_now: float | None = None,
                   estop: bool = False) -> tuple[Outcome, str] | None:
        if self._stop_reason is not None:
            return Outcome.STOPPED, self._stop_reason
        if estop:
            return Outcome.STOPPED, "the robot's e-stop is latched"
        if t_now is not None and self._step_t0 is not None and \
                self.trace.sim_time_s + (t_now - self._step_t0) >= self.budget.max_sim_time_s:
            return Outcome.BUDGET, f"sim-time budget of {self.budget.max_sim_time_s:g} s used up"
        return None

    def _interrupted(self) -> bool:
        state = self.robot.latest().state
        return self._why_abort(state.t, state.estop) is not None

    def _raise_abort(self, otherwise: str = "interrupted") -> None:
        state = self.robot.latest().state
        why = self._why_abort(state.t, state.estop)
        raise _Abort(*(why or (Outcome.STOPPED, otherwise)))

    def _finish(self, outcome: Outcome, reason: str) -> None:
        with self._lock:
            if self.trace.outcome is not None:
                return
            self.trace.outcome, self.trace.reason = outcome, reason
        try:
            self.robot.halt()
            self.trace.final_pose = pose_dict(self.robot.latest().state.pose)
        except RobotError:
            pass  # the robot is gone: nothing to command, no pose to read

    def _emit(self, result: StepResult) -> StepResult:
        for observer in self.observers:
            observer(result)
        return result

    def step(self) -> StepResult:
        """Run the current vertex (or finish the run). Never raises for an expected outcome."""
        if self.finished:
            return StepResult(None, self.trace.outcome, self.trace.reason)
        try:
            return self._emit(self._step())
        except _Abort as abort:
            self._finish(abort.outcome, abort.reason)
        except RobotLostError as error:
            self._finish(Outcome.ERROR, str(error))
        except RobotError as error:
            self._finish(Outcome.ERROR, f"robot error: {error}")
        except KeyboardInterrupt:
            self._finish(Outcome.STOPPED, "interrupted (Ctrl-C)")
        except BaseException as error:
            self._finish(Outcome.ERROR, f"internal error: {error!r}")
            raise
        return self._emit(StepResult(None, self.trace.outcome, self.trace.reason))

    def run(self) -> Trace:
        """Step until the run has an outcome; always leaves zero velocity commanded."""
        try:
            while not self.step().finished:
                pass
        finally:
            if not self.finished:  # only an exception escaping step() gets here
                self._finish(Outcome.ERROR, "the run ended abnormally")
            try:
                self.robot.halt()
            except RobotError:
                pass
        return self.trace

    def _step(self) -> StepResult:
        if self.current is None:
            self._finish(Outcome.COMPLETED, "reached the end of the task")
            return StepResult(None, self.trace.outcome, self.trace.reason)
        state = self.robot.latest().state
        why = self._why_abort(None, state.estop)
        if why is None and len(self.trace.steps) >= self.budget.max_steps:
            why = Outcome.BUDGET, f"step budget of {self.budget.max_steps} steps used up"
        if why is None and self.trace.sim_time_s >= self.budget.max_sim_time_s:
            why = Outcome.BUDGET, f"sim-time budget of {self.budget.max_sim_time_s:g} s used up"
        if why is not None:
            raise _Abort(*why)
        vertex = self.graph[self.current]
        if self.corrector is not None and isinstance(vertex, (Do, DoUntil)):
            self.robot.halt()
            review = self._review(vertex)
            goto = getattr(review, "goto", None)
            if goto is not None:  # "go to step N" (correction mode): this vertex does not run
                self.current = goto
                if review.vertex.id != goto:
                    return StepResult(None)  # a check there: judged at the next step()
            vertex = review.vertex
        t_start = self.robot.latest().state.t
        self._step_t0 = t_start
        try:
            status, next_id, detail = self._execute(vertex)
        finally:
            t_end = self.robot.latest().state.t if not isinstance(vertex, GoTo) else t_start
            self.trace.sim_time_s += max(0.0, t_end - t_start)
            self._step_t0 = None
        parts = codec.encode_vertex(vertex)
        record = StepRecord(
            step=len(self.trace.steps), vertex=vertex.id, type=str(vertex.type), result=status,
            t_start=round(t_start, 4), t_end=round(t_end, 4),
            pose=pose_dict(self.robot.latest().state.pose), next=next_id,
            action=parts.get("action"), until=parts.get("until"),
            condition=parts.get("condition"), detail=detail)
        self.trace.steps.append(record)
        self.current = next_id
        if status is StepStatus.SHUTDOWN:
            self._finish(Outcome.SHUTDOWN, f"vertex {vertex.id} shut the task down")
        return StepResult(record, self.trace.outcome, self.trace.reason)

    def _review(self, vertex: Do | DoUntil):
        review = self.corrector.review(vertex)
        if review.revised:  # (the vertex revised may be another one, after "go to step N")
            old = self.graph[review.vertex.id]
            self.trace.revisions.append({"vertex": old.id, "old": codec.encode_vertex(old),
                                         "new": codec.encode_vertex(review.vertex)})
            self.graph = with_vertex(self.graph, review.vertex)
        if review.stop_reason:
            raise _Abort(Outcome.STOPPED, review.stop_reason)
        return review

    def _execute(self, vertex: Vertex) -> tuple[StepStatus, int | None, str]:
        problem = _limits_problem(vertex)
        if problem:
            raise _Abort(Outcome.ERROR, f"vertex {vertex.id}: {problem}; nothing was sent to "
                                        "the robot")
        if isinstance(vertex, GoTo):
            return StepStatus.JUMPED, vertex.target, ""
        if isinstance(vertex, Conditional):
            return self._judge(vertex)
        action = vertex.action
        if isinstance(vertex, DoUntil):
            carry = self.corrector is None and self._closed_loop_may_follow(vertex)
            result = run_until(self.robot, action, vertex.until, self._interrupted, carry=carry)
            if result.status is LoopStatus.INTERRUPTED:
                self._raise_abort()
            if result.status is LoopStatus.BLOCKED and self._stop_reason is not None:
                raise _Abort(Outcome.STOPPED, self._stop_reason)  # the stop came first and decides
            if result.status is LoopStatus.BLOCKED:
                raise _Abort(Outcome.ERROR, f"vertex {vertex.id}: the robot is blocked: it made no "
                                            f"progress for {STALL_S:g} s while driving (after "
                                            f"{result.travelled_m:.2f} m); stopped in front of it")
            status = StepStatus.HELD if result.status is LoopStatus.HELD else StepStatus.BOUND
            return status, vertex.children[0], (f"travelled {result.travelled_m:.3f} m, turned "
                                                f"{math.degrees(result.turned_rad):.1f} deg")
        self.robot.halt()  # a carried closed-loop velocity ends before any open-loop action
        if isinstance(action, Shutdown):
            return StepStatus.SHUTDOWN, None, ""
        if isinstance(action, Say):
            self.trace.said.append(action.text)
            if self.speaker is not None:
                spoken = self.speaker.say(action.text)
                if getattr(spoken, "wav", None):
                    self.trace.wavs.append(str(spoken.wav))
            return StepStatus.SAID, vertex.children[0], ""
        if isinstance(action, Move):
            return self._move(vertex, action)
        raise TeachbotError(f"vertex {vertex.id}: unknown action {action!r}")

    def _judge(self, vertex: Conditional) -> tuple[StepStatus, int | None, str]:
        """Decide a fork on frames taken after it starts (at most CONDITION_WAIT_S sim s)."""
        perception = self.robot.wait_frames(self.robot.latest().state.t, CONDITION_FRESH_FRAMES,
                                            self._interrupted, CONDITION_WAIT_S,
                                            window=VISIBLE_WINDOW_FRAMES)
        if perception is None:
            self._raise_abort()
        landmark = vertex.condition.landmark
        seen = perception.recent(landmark)
        if seen:
            detail = (f"landmark {seen.id}: distance {seen.distance:.3f} m, bearing "
                      f"{math.degrees(seen.bearing):.1f} deg")
        else:
            detail = f"landmark {landmark} not seen in {len(perception.frames)} frames"
        if holds(vertex.condition, perception):
            return StepStatus.TRUE, vertex.children[0], detail
        return StepStatus.FALSE, vertex.children[1], detail

    def _closed_loop_may_follow(self, vertex: DoUntil) -> bool:
        """True when, through jumps and either branch of conditionals, the next action may be
        another closed-loop one: then this one hands its velocity on instead of braking at its
        bound (Figure 4's loop would otherwise stop and start every 0.2 m and fall behind)."""
        todo, seen = list(vertex.children), set()
        while todo:
            vertex_id = todo.pop()
            if vertex_id is None or vertex_id in seen:
                continue
            seen.add(vertex_id)
            nxt = self.graph[vertex_id]
            if isinstance(nxt, DoUntil):
                return True
            if isinstance(nxt, (GoTo, Conditional)):
                todo.extend(nxt.children)
        return False

    def _move(self, vertex: Do, action: Move) -> tuple[StepStatus, int | None, str]:
        request = MoveRequest(action.dx, action.dy, action.dtheta, action.vt, action.vr)
        reply = self.robot.move(request, self._interrupted)
        if reply.status is MoveStatus.DONE:
            return StepStatus.DONE, vertex.children[0], ""
        if self._stop_reason is not None:
            # the stop came first and decides: however the robot answered the move after it
            # (commander_lost when the brake's lease renewal reaches it before the brake)
            raise _Abort(Outcome.STOPPED, self._stop_reason)
        if reply.status is MoveStatus.CANCELLED:  # we cancelled it (stop, budget), or someone else
            self._raise_abort("another command took over the move")
        if reply.status is MoveStatus.ESTOPPED:
            raise _Abort(Outcome.STOPPED, f"the robot's e-stop stopped the move ({reply.error})")
        raise _Abort(Outcome.ERROR, f"vertex {vertex.id}: the move {reply.status}: {reply.error}")


def _limits_problem(vertex: Vertex) -> str | None:
    """What in `vertex` is outside the task language's limits (graph/limits.py), or None."""
    action = vertex.action if isinstance(vertex, (Do, DoUntil)) else None
    if isinstance(action, Move):
        problem = limits.move_problem(action)
        if problem:
            return f"the move's {problem[0]} {problem[1]}"
    if isinstance(action, Say):
        problem = limits.text_problem(action.text) if isinstance(action.text, str) else \
            "is not text"
        if problem:
            return f"the say text {problem}"
    condition = vertex.until if isinstance(vertex, DoUntil) else \
        vertex.condition if isinstance(vertex, Conditional) else None
    if condition is not None:
        problem = limits.condition_problem(condition)
        if problem:
            return f"the condition's {problem[0]} {problem[1]}"
    return None

