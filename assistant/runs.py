"""One run's life: where it is (RunState), the moves allowed (TRANSITIONS), the run object, the
speaker its Say actions use, the sentence its outcome is answered with, and `Runs`, which
starts, stops and ends the assistant's runs: at most one per robot, on the default robot or on
a robot named ("run get coffee on cobot2": one robot link per robot name used), several at once
on different robots, each with its own executor, link, thread and outcome; and answers dry runs
("try get coffee", executor/dryrun.py: a private world, the robots do not move).

A run is starting (the robot is being reached, the thread not started yet) -> running ->
stopping -> ended. A stop may come at any moment, from any thread, and wins: `RunLife` changes
state only along the table, a run stopped while starting never starts, and a run stopped while
its move is under way ends stopped however the robot answers that move. A user's stop stops
every run at once; a robot lost ends only the run on it.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, Callable

from api.errors import RunStateError, TeachbotError
from api.events import ErrorEvent, OutcomeEvent, SaidEvent
from assistant.bridge import Bridge, CorrectionVoice, ReviewingCorrector
from assistant.log import warn
from assistant.robot_link import (RobotLink, brake, estopped_or_gone, lost, robot_answers,
                                  whereabouts)
from executor.runner import Budget, Executor
from executor.speech import Spoken
from executor.trace import Outcome, Trace
from graph.vertices import Graph

if TYPE_CHECKING:
    from assistant.conversation import Assistant

ROBOT_LOST = "robot lost"  # the outcome event of a run whose robot went away
DRY_RUN_FIND_S = 1.0  # wall s a dry run looks for its robot's pose before using the world's start
ESTOP_SENTENCE = "I stopped: the e-stop was pressed."
ESTOP_LATCHED_REPLY = "The e-stop is latched; release it first (teachbot remote --release)."


class RunState(StrEnum):
    """Where one run is in its life. Only ENDED lets the assistant take a new run."""

    STARTING = "starting"  # the robot is being reached; the run's thread is not started yet
    RUNNING = "running"  # the run's thread executes the task
    STOPPING = "stopping"  # stopped (executor stopped, robot braked); the thread winds down
    ENDED = "ended"  # the outcome is out; the assistant is idle again


TRANSITIONS: dict[RunState, frozenset[RunState]] = {
    RunState.STARTING: frozenset({RunState.RUNNING, RunState.STOPPING, RunState.ENDED}),
    RunState.RUNNING: frozenset({RunState.STOPPING, RunState.ENDED}),
    RunState.STOPPING: frozenset({RunState.ENDED}),
    RunState.ENDED: frozenset(),
}


class RunLife:
    """One run's state, changed only along TRANSITIONS (thread-safe). A stop may come from any
    thread at any time: `advance()` returns False when a stop or the end came first."""

    def __init__(self):
        self._lock = threading.Lock()
        self.state = RunState.STARTING
        self.reason: str | None = None  # why it was stopped (the first stop's reason)
        self.history: list[tuple[RunState, float]] = [(RunState.STARTING, time.monotonic())]

    def advance(self, to: RunState) -> bool:
        with self._lock:
            if to in TRANSITIONS[self.state]:
                self.state = to
                self.history.append((to, time.monotonic()))
                return True
            if self.state in (RunState.STOPPING, RunState.ENDED):
                return False
            allowed = ", ".join(sorted(TRANSITIONS[self.state])) or "nothing"
            raise RunStateError(f"run state {self.state} -> {to} is not allowed; from "
                                f"{self.state} a run goes to {allowed}")

    def stop(self, reason: str) -> bool:
        """Move to STOPPING (True), or False when the run is already stopping or over."""
        with self._lock:
            if RunState.STOPPING not in TRANSITIONS[self.state]:
                return False
            self.state = RunState.STOPPING
            self.reason = reason
            self.history.append((RunState.STOPPING, time.monotonic()))
            return True

    @property
    def live(self) -> bool:
        """True while the run runs (not stopping, not over)."""
        return self.state in (RunState.STARTING, RunState.RUNNING)

    @property
    def since(self) -> float:
        """Monotonic s of the last change."""
        return self.history[-1][1]


@dataclass
class Run:
    name: str  # what the replies call it: the task's own name, else the name it was asked by
    graph: Graph
    bridge: Bridge | None
    task: str | None = None  # the library name it was asked by: a correction is saved there
    life: RunLife = field(default_factory=RunLife)
    executor: Executor | None = None  # set while STARTING, before the thread may start
    robot: object | None = None
    thread: threading.Thread | None = None
    started: float = field(default_factory=time.time)
    link: RobotLink | None = None  # the connection to the robot it runs on

    @property
    def robot_name(self) -> str | None:
        """The name of the robot it runs on."""
        return self.link.name if self.link is not None else None


class SayVoice:
    """The executor's Speaker during a run: Say actions spoken now and published; the run waits
    for the sentence unless it is stopped."""

    def __init__(self, assistant: "Assistant", run: Run):
        self.assistant, self.run = assistant, run

    def say(self, text: str) -> Spoken:
        self.assistant.emit(SaidEvent(text=text, robot=self.run.robot_name))
        return self.assistant.mouth.say(text, interrupted=lambda: not self.run.life.live)


def outcome_sentence(run: Run, trace: Trace, lost: bool = False) -> str:
    name, outcome = run.name, trace.outcome
    if lost:
        return (f"I lost the robot during {name}: {trace.reason}. When it is back, say run "
                f"{name} again.")
    if outcome is Outcome.COMPLETED:
        return f"I finished {name}."
    if outcome is Outcome.SHUTDOWN:
        return ""  # the task itself ended with Shutdown: the robot says nothing more (§3.1)
    if outcome is Outcome.STOPPED:
        if run.life.reason is None and "e-stop" in trace.reason:
            return ESTOP_SENTENCE  # nobody said stop: the e-stop did it
        return "I stopped."
    if outcome is Outcome.BUDGET:
        return f"I stopped {name}: {trace.reason}."
    return f"I could not finish {name}: {trace.reason}."


class Runs:
    """The assistant's runs: at most one per robot, several at once on different robots,
    started by the conversation, stopped by anyone at any time (`interrupt()` never waits, and
    stops them all), each ended by its own thread.

    `current()` is the most recently started run that is still live (else the most recent one
    still stopping): the one the graph shows and the replies name. `assistant` is told what
    happens (`run_started`, `run_stepped`, `run_ended`, `emit`, `say_reply`); `link` is the
    default robot's connection, `links` every robot's used so far; `_lock` only guards which
    runs there are. `dry_world`: the world of dry runs (a World, a
    name or a file; None: the one the robot's sim names, else executor.dryrun.DEFAULT_WORLD)."""

    def __init__(self, assistant: "Assistant", session, robot_name: str, robot, budget: Budget,
                 dry_world=None):
        self.assistant = assistant
        self.session = session
        self.link = RobotLink(session, robot_name, robot)
        self.links: dict[str, RobotLink] = {robot_name: self.link}
        self.budget = budget
        self.dry_world = dry_world
        self.last_run: Run | None = None
        self.last_trace: Trace | None = None
        self.last_dry_run = None  # the last executor.dryrun.DryRunResult
        self._dry_cancel = threading.Event()  # set by a stop: the dry run under way ends
        self._runs: list[Run] = []  # the runs not ended yet, in the order they started
        self._lock = threading.Lock()
        self._idle = threading.Event()
        self._idle.set()

    def current(self) -> Run | None:
        """The most recently started run that is live, else the latest still stopping."""
        with self._lock:
            live = [run for run in self._runs if run.life.live]
            return live[-1] if live else (self._runs[-1] if self._runs else None)

    def active(self) -> list[Run]:
        """Every run not ended yet, in the order they started."""
        with self._lock:
            return list(self._runs)

    def wait_idle(self, timeout_s: float) -> bool:
        return self._idle.wait(timeout_s)

    def close(self) -> None:
        for run in self.interrupt("the daemon is shutting down"):
            if run.thread is not None and run.thread.is_alive():
                run.thread.join(30)

    def brake(self) -> None:
        for link in list(self.links.values()):
            brake(link.robot)

    def link_for(self, robot_name: str | None) -> RobotLink:
        """The connection to robot `robot_name` (None: the default robot), made once."""
        if robot_name is None or robot_name == self.link.name:
            return self.link
        if robot_name not in self.links:
            self.links[robot_name] = RobotLink(self.session, robot_name)
        return self.links[robot_name]

    def close_links(self) -> None:
        for link in list(self.links.values()):
            link.close()

    def start(self, name: str, correct: bool, graph: Graph | None,
              unlocked: Callable[[Callable[[], list[str]]], list[str]],
              robot_name: str | None = None) -> tuple[str, bool]:
        """Start a run: (the reply, speak it). The run is current from the start (STARTING), so
        a stop finds it while the robot is still being reached. `unlocked(wait)` calls `wait`
        without the conversation's lock (correction mode waits there for its first question).
        `robot_name`: the robot to run on (None: the default robot); a robot that runs a task
        already is refused (the reply says what it runs)."""
        try:
            graph = graph if graph is not None else self.assistant.library.load(name)
        except TeachbotError as error:
            return f"I cannot run {name}: {error}", True
        if not len(graph):
            return f"The task {name} has no steps.", True
        link = self.link_for(robot_name)
        run = Run(graph.name or name, graph, None, task=name, link=link)
        if correct:
            run.bridge = Bridge(lambda: estopped_or_gone(run.robot))
        with self._lock:
            busy = next((other for other in self._runs if other.link is link), None)
            if busy is None:
                self._runs.append(run)
                self._idle.clear()
        if busy is not None:
            on = "" if link is self.link else f" on {link.name}"
            if not busy.life.live:
                return f"I am stopping {busy.name}{on}; say that again in a moment.", True
            return f"I am running {busy.name}{on}. Say stop to stop me.", True
        try:
            robot = link.open()
            latched = robot.latest().state.estop
        except TeachbotError as error:
            self._end(run, None)
            return f"I cannot reach the robot: {error}", True
        except BaseException:
            self._end(run, None)
            raise
        if latched:
            self._end(run, None)
            return ESTOP_LATCHED_REPLY, True
        try:
            return self._launch(run, robot, correct, unlocked)
        except BaseException:
            if run.thread is None or run.thread.ident is None:  # no thread will end the run
                self._end(run, None)
            raise

    def _launch(self, run: Run, robot, correct: bool, unlocked) -> tuple[str, bool]:
        from executor.correction import Corrector
        from graph.store import graph_to_dict

        bridge = run.bridge
        corrector = None
        if bridge is not None:
            corrector = ReviewingCorrector(Corrector(bridge, CorrectionVoice(self.assistant, run),
                                                     graph=run.graph), bridge)
        run.robot = robot
        run.executor = Executor(run.graph, robot, SayVoice(self.assistant, run), budget=self.budget,
                                corrector=corrector,
                                observers=[lambda result: self.assistant.run_stepped(run, result)])
        run.thread = threading.Thread(target=self._body, args=(run,), daemon=True,
                                      name=f"teachbot-run-{run.name}")
        if not run.life.advance(RunState.RUNNING):  # a stop came while the run was starting
            trace = Trace(task=run.name, robot=getattr(robot, "name", "robot"),
                          outcome=Outcome.STOPPED,
                          reason=f"stopped before it started: {run.life.reason}")
            self._end(run, trace, sentence="")
            return f"I stopped {run.name} before it started.", True
        self.assistant.run_started(run, graph_to_dict(run.graph), correct)
        mark = bridge.mark() if bridge is not None else 0
        try:
            run.thread.start()
        except RuntimeError as error:  # no thread can be started (out of resources)
            trace = Trace(task=run.name, robot=getattr(robot, "name", "robot"),
                          outcome=Outcome.ERROR, reason=f"the run could not start: {error}")
            self._end(run, trace)
            return f"I could not start {run.name}: {error}", True
        if bridge is None:
            on = f" on {run.link.name}" if run.link is not None and run.link is not self.link \
                else ""
            return f"Running {run.name}{on}.", True
        # Correction mode: the reply is the robot's first question ("Go forward ... Should I
        # confirm this action or revert it?"), spoken by the corrector itself.
        said = unlocked(lambda: bridge.exchange(None, since=mark))
        return " ".join(said) or f"Correcting {run.name}.", not said

    def dry_run(self, name: str, robot_name: str | None = None) -> str:
        """"Try NAME": the saved task run in a private copy of the world from the robot's pose
        (executor/dryrun.py); the spoken summary, then its warnings. No robot moves."""
        from executor.dryrun import dry_run, world_for

        self._dry_cancel.clear()  # from here on a stop ends it, also while the robot is looked for
        library = self.assistant.library
        try:
            graph = library.load(name)
        except TeachbotError as error:
            return f"I cannot try {name}: {error}"
        if not len(graph):
            return f"The task {name} has no steps."
        link = self.link_for(robot_name)
        pose = named = None
        try:
            if link.session is not None:
                if robot_answers(link.session, link.name, DRY_RUN_FIND_S):
                    pose, named = whereabouts(link.session, link.name)
            elif link.robot is not None:
                pose = link.robot.latest().state.pose
        except TeachbotError as error:
            warn(f"the dry run of {name} starts from the world's start: {error}")
        try:
            world = world_for(self.dry_world, named)
            result = dry_run(graph, world=world, pose=pose, budget=self.budget, name=name,
                             library=lambda: _saved_tasks(library),
                             cancel=self._dry_cancel.is_set)
        except TeachbotError as error:
            return f"I cannot try {name}: {error}"
        self.last_dry_run = result
        if result.trace.outcome is Outcome.STOPPED:
            return f"I stopped trying {name}."
        if not result.warnings:
            return result.summary
        return f"{result.summary} Watch out: {' '.join(result.warnings)}"

    def interrupt(self, reason: str) -> list[Run]:
        """Stop every run at once, whatever its state; the runs, the current one last (empty:
        nothing runs). Never waits: each executor's stop and brake are a flag and two messages.
        A dry run under way is stopped too."""
        self._dry_cancel.set()
        current = self.current()
        runs = self.active()
        for run in runs:
            if run.life.stop(reason):
                executor = run.executor  # read after the stop: a run starting now sees the stop
                if executor is not None:
                    executor.stop(reason)
                if run.bridge is not None and not run.bridge.asking:
                    run.bridge.close()  # a question asked now gets no answer: the review ends
        for run in runs:
            brake(run.robot if run.robot is not None else run.link.robot)
        return [run for run in runs if run is not current] + ([current] if current else [])

    def _body(self, run: Run) -> None:
        trace = None
        sentence = None
        library = self.assistant.library
        try:
            trace = run.executor.run()
            if trace.revisions and run.task is not None and library.exists(run.task):
                try:
                    trace.saved = str(library.save(run.task, run.executor.graph))
                except TeachbotError as error:
                    sentence = f"I could not save the corrected {run.name}: {error}."
        except BaseException as error:  # noqa: BLE001 - reported, the daemon goes on
            self.assistant.emit(ErrorEvent(error=f"the run of {run.name} failed: {error!r}"))
        finally:
            self._end(run, trace, sentence)

    def _end(self, run: Run, trace: Trace | None, sentence: str | None = None) -> None:
        """The run is over: ENDED, no longer current, its outcome published and spoken (unless
        `sentence` is ""). Always leaves the assistant idle and usable."""
        try:
            if run.bridge is not None:
                run.bridge.close()
            gone = trace is not None and trace.outcome is Outcome.ERROR and lost(run.robot)
            (run.link or self.link).release()
        except BaseException as error:  # noqa: BLE001 - the run must end all the same
            warn(f"ending the run of {run.name}: {error!r}")
            gone = False
        finally:
            run.life.advance(RunState.ENDED)
            with self._lock:
                if run in self._runs:
                    self._runs.remove(run)
                self.last_run = run
                self.last_trace = trace
        try:
            if trace is not None:
                self.assistant.emit(OutcomeEvent(
                    task=run.name, outcome=ROBOT_LOST if gone else str(trace.outcome),
                    reason=trace.reason, final_pose=trace.final_pose, said=trace.said,
                    wavs=trace.wavs, steps=len(trace.steps), saved=trace.saved,
                    sim_time_s=round(trace.sim_time_s, 3), robot=run.robot_name))
                if sentence is None:
                    sentence = outcome_sentence(run, trace, gone)
                if sentence:
                    self.assistant.say_reply(sentence)
                self.assistant.run_ended(run)
        finally:
            with self._lock:
                if not self._runs:
                    self._idle.set()


def _saved_tasks(library):
    """(name, graph) of every loadable saved task (a dry run's steps are named as described)."""
    for name in library.names():
        try:
            yield name, library.load(name)
        except TeachbotError:
            continue
