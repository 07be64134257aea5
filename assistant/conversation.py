"""The teachbot daemon's one conversation: taught tasks, runs them on the robot, corrects them,
and answers aloud (§3-§5). Every input feeds its one `hear()`: push-to-talk, WAV replay, typed
lines, and text or audio over zenoh (assistant/server.py).

- teaching: utterances go to `nlu.dialogue.Dialogue`; every confirmed step is autosaved
  (assistant/lesson.py), so a daemon killed mid-lesson resumes it on restart. When a lesson
  has ended ("stop"), the next teaching command starts a new one. A fragment ("max five
  meters") amends the step before it, from any input; the recogniser's `Heard.options` make the
  dialogue ask which command was meant, and the Reply and its event carry the `choices`;
- "run NAME" runs a saved task in a thread of its own (assistant/runs.py: its life); "run it"
  right after "stop" runs the task just taught. "stop" or "cancel" stop a run from any state at
  once, without waiting for the conversation: the executor is stopped and the robot braked. A
  stop never latches nor releases the e-stop; only `estop()` does, as the user asks. A run is
  refused while the e-stop is latched;
- "correct NAME" runs it in correction mode (§3.5, Figure 7): the answers come from the same
  inputs (assistant/bridge.py), and the corrected task is saved as a new version; "go to step
  5" there moves the walk to that step of the task's description;
- "run NAME on ROBOT" runs it on another robot than the default one (`robot_name`): the robot
  names the parser knows are the default robot's and those whose `alive` token is up. Runs on
  different robots go on at the same time (a robot that runs a task refuses another); a stop
  stops them all, the e-stop latches every robot that runs, and while any runs the state is
  running and the graph shows the run started last that is still live;
- "what does NAME do", "in NAME, after step 3, add ..." are answered by the dialogue
  (graph/describe.py, graph/edit.py; an edit is saved as a new version), and "try NAME" by a
  dry run in a private copy of the world (assistant/runs.py, executor/dryrun.py): no robot
  moves, and the reply says what would happen and what would go wrong;
- every reply is published as an event and spoken (assistant/mouth.py).
"""

from __future__ import annotations

import threading
import time
from typing import Callable

from api.assistant import DEFAULT_ASSISTANT, MAX_AUDIO_BYTES, Reply, State, lone_surrogate
from api.errors import AssistantError, AudioError, TeachbotError
from api.events import (ErrorEvent, Event, GraphEvent, HeardEvent, ReplyEvent, ResumedEvent,
                        StateEvent, StepEvent)
from assistant.ears import Ears
from assistant.lesson import Lesson, StorageError
from assistant.library import GuardedLibrary
from assistant.log import warn
from assistant.mouth import Mouth
from assistant.robot_link import RobotNames
from assistant.runs import Run, Runs, RunState
from executor.runner import Budget
from executor.speech import Speaker
from graph.vertices import Graph
from nlu.parser import Command, CommandKind, parse

# Teaching commands that start a new lesson once the last one has ended.
TEACHING_KINDS = frozenset({CommandKind.ACTION, CommandKind.IF, CommandKind.WHILE, CommandKind.DO,
                            CommandKind.LOAD, CommandKind.SHUTDOWN})
STOP_KINDS = frozenset({CommandKind.STOP, CommandKind.CANCEL})
# Commands about saved tasks: they change no lesson (an edit saves the task it names), so the
# autosave neither records them nor ends with them.
SAVED_TASK_KINDS = frozenset({CommandKind.DESCRIBE, CommandKind.EDIT, CommandKind.DRY_RUN})
NO_SPEECH_REPLY = "I did not hear anything. Please speak after pressing the button."


class Assistant:
    """The one conversation of a teachbot daemon. Thread-safe: any input thread may call
    `hear()`, `hear_audio()`, `estop()`, `graph()`, `tasks()` at any time.

    library: graph.store.TaskLibrary. session: a zenoh session for the robot (None: runs
    refused). speaker: TTS for replies and Say (None: silent); renew_speaker: makes a new one if
    it keeps failing. ears: the voice path (None: audio refused). lesson: the autosave file
    (None: no autosave). listeners: callables taking each Event (the zenoh publisher, the
    terminal printer). robot: a ready `executor.robot.Robot` instead of a ZenohRobot opened on
    `session` (unit tests). dry_world: the world of dry runs (a name or a file; None: the one
    the robot's sim names, else the empty world).

    Locks: `_lock` serialises the conversation (dialogue, lesson, starting a run); the runs'
    own lock only guards which run is current and is never held while waiting, so a stop never
    waits for the conversation.
    """

    def __init__(self, library, *, name: str = DEFAULT_ASSISTANT, robot_name: str = "cobot",
                 session=None, speaker: Speaker | None = None, ears: Ears | None = None,
                 lesson: Lesson | None = None, budget: Budget = Budget(),
                 listeners: list[Callable[[Event], None]] | None = None, robot=None,
                 renew_speaker: Callable[[], Speaker] | None = None,
                 clock: Callable[[], float] = time.monotonic, dry_world=None):
        self.clock = clock  # the dialogue's, for the continuation window (tests inject theirs)
        self.library = GuardedLibrary(library)
        self.name = name
        self.mouth = Mouth(speaker, renew=renew_speaker)
        self.ears = ears
        self.lesson = lesson
        self.listeners = list(listeners or [])
        self.resumed_steps = 0
        self.runs = Runs(self, session, robot_name, robot, budget, dry_world=dry_world)
        self.robot_names = RobotNames(session, robot_name)
        self._latched: set[str] = set()  # robots whose e-stop this assistant latched
        self.dialogue = self._new_dialogue()
        self._lock = threading.RLock()
        self._seq = 0
        self._seq_lock = threading.Lock()
        self._closed = False

    # -- lifecycle ----------------------------------------------------------------------------
    def open(self) -> "Assistant":
        """Follow the robots' names (the ears' grammar too); resume an autosaved lesson, if
        there is one (and say so)."""
        self.robot_names.open()
        if isinstance(self.ears, Ears):
            self.ears.follow(self.robot_names.names)
        if self.lesson is None:
            return self
        try:
            dialogue, steps = self.lesson.resume(self.library)
        except TeachbotError as error:
            try:
                aside = self.lesson.set_aside()
                kept = f"; it is kept as {aside}" if aside else ""
            except StorageError as failure:
                kept = f"; {failure}"
            self.emit(ErrorEvent(error=f"could not resume the autosaved lesson: {error}"))
            warn(f"could not resume the autosaved lesson ({error}){kept}; starting a new one")
            return self
        if dialogue is None:
            return self
        with self._lock:
            dialogue.clock = self.clock
            self.dialogue = self._wired(dialogue)
            self.resumed_steps = dialogue.builder.steps
            last = next((s.reply for s in reversed(steps)
                         if s.kind not in (CommandKind.SAVE, CommandKind.STOP)), "")
            kept = f"{self.resumed_steps} step{'s' if self.resumed_steps != 1 else ''}"
            if dialogue.done:
                text = (f"I still have the task you finished teaching me, with {kept}. "
                        "Say save NAME to keep it.")
            else:
                text = (f"I resumed the lesson you were teaching me, with {kept} kept. "
                        f"The last one was: {last}")
            self.emit(ResumedEvent(steps=[s.text for s in steps], reply=text))
            self.emit(self._graph_event())
            self.say_reply(text)
        return self

    def close(self) -> None:
        self._closed = True
        self.runs.close()
        self.mouth.close()
        with self._lock:
            self.runs.close_links()
        self.robot_names.close()
        if self.ears is not None:
            self.ears.close()

    def __enter__(self) -> "Assistant":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- state ----------------------------------------------------------------------------------
    @property
    def state(self) -> State:
        run = self.runs.current()  # while any run goes on, the one started last that is live
        if run is not None:
            return State.CORRECTING if run.bridge is not None else State.RUNNING
        if self.dialogue.done or not self.dialogue.builder.steps:
            return State.IDLE
        return State.TEACHING

    @property
    def run_state(self) -> RunState | None:
        """The current run's state (None: no run), e.g. for the soak's stuck-state count."""
        run = self.runs.current()
        return run.life.state if run is not None else None

    @property
    def last_run(self) -> Run | None:
        return self.runs.last_run

    @property
    def last_trace(self):
        return self.runs.last_trace

    def task_name(self) -> str | None:
        run = self.runs.current()
        return run.name if run is not None else self.dialogue.name

    def wait_idle(self, timeout_s: float = 120.0) -> bool:
        """Block until no task runs (for the demo and tests)."""
        return self.runs.wait_idle(timeout_s)

    # -- events -------------------------------------------------------------------------------
    def emit(self, event: Event) -> Event:
        """Number `event` and hand it to every listener (one that fails is logged)."""
        with self._seq_lock:
            self._seq += 1
            event = event.numbered(self._seq)
            for listener in self.listeners:
                try:
                    listener(event)
                except Exception as error:  # noqa: BLE001 - a listener must not break the talk
                    warn(f"event listener failed: {error!r}")
        return event

    def say_reply(self, text: str, choices: tuple[str, ...] = ()) -> None:
        self.emit(ReplyEvent(text=text, state=self.state, choices=list(choices)))
        self.mouth.speak(text)

    # -- the inputs -----------------------------------------------------------------------------
    def hear_audio(self, data: bytes, name: str = "<audio>", source: str | None = None) -> Reply:
        """One recorded utterance (any audio file's bytes) through VAD + Vosk, then `hear()`.
        `name` prefixes the audio's errors; `source` (default: `name`) is who sent it, as its
        HeardEvent says."""
        if self.ears is None:
            raise AssistantError("this assistant has no speech recogniser (audio is refused)")
        if not isinstance(data, (bytes, bytearray)) or not data:
            raise AssistantError("audio: empty payload; send the bytes of a WAV (or FLAC/OGG) file")
        if len(data) > MAX_AUDIO_BYTES:
            raise AssistantError(f"audio: {len(data)} bytes is too large (at most {MAX_AUDIO_BYTES})")
        try:
            heard = self.ears.hear_bytes(bytes(data), name)
        except AudioError as error:
            raise AssistantError(f"audio: {error}") from None
        return self.hear_heard(heard, source=source or name)

    def hear_heard(self, heard, source: str) -> Reply:
        """An utterance the voice path has already heard and parsed (microphone, replay, zenoh
        audio): its command is used as it is."""
        # The moment the utterance was complete: the VAD's end decision, now minus the compute.
        decided = time.time() - heard.compute_s
        timing = {"decided": decided, "hangover_s": heard.hangover_s,
                  "compute_s": round(heard.compute_s, 4)}
        if not heard.utterance.heard_speech:
            self.emit(HeardEvent(text="", source=source, speech=False))
            self.say_reply(NO_SPEECH_REPLY)
            return Reply(reply=NO_SPEECH_REPLY, state=self.state, transcript="",
                         decoder=str(heard.decoder), task=self.task_name(),
                         timing={**timing, "ready": time.time()})
        heard_as = HeardEvent(text=heard.transcript, source=source, transcript=heard.transcript,
                              decoder=str(heard.decoder), confidence=heard.confidence)
        return self._hear(heard.transcript, self._on_robot(heard.transcript, heard.command),
                          heard_as, timing,
                          alternatives=heard.alternatives,
                          options=heard.options)

    def hear(self, text: str, source: str = "text") -> Reply:
        """One typed utterance from any input; returns the robot's reply (also spoken and
        published). "stop" and "cancel" stop a run here at once, before the conversation's
        lock."""
        if not isinstance(text, str):
            raise AssistantError("an utterance must be text")
        bad = lone_surrogate(text)
        if bad is not None:
            raise AssistantError(f"the utterance is not valid Unicode: character {bad} is a lone "
                                 f"surrogate ({text[bad]!r})")
        return self._hear(text, None, HeardEvent(text=text, source=source),
                          {"decided": time.time()})

    def _hear(self, text: str, command: Command | None, heard: HeardEvent, timing: dict,
              alternatives: list | None = None, options: tuple[Command, ...] = ()) -> Reply:
        if self._closed:
            raise AssistantError("the assistant is shutting down")
        self.emit(heard)
        command = command if command is not None else parse(text,
                                                            robots=self.robot_names.names())
        kind = command.kind if command.understood else None
        turn = None
        stopped = self.runs.interrupt(f"the user said {text!r}") if kind in STOP_KINDS else []
        if stopped:
            reply, speak = self._stop_reply(stopped, text)
        else:
            with self._lock:
                if self._closed:
                    raise AssistantError("the assistant is shutting down")
                run = self.runs.current()
                exchange = late = None
                if run is not None and run.bridge is not None and run.bridge.asking:
                    exchange = run.bridge  # a correction answer: handled below, without the lock
                elif run is not None and run.bridge is not None and kind is CommandKind.FRAGMENT:
                    late = run  # it may continue the replacement being said: below
                else:
                    reply, speak, turn = self._hear_locked(text, command, kind, options)
            if late is not None:
                said = self._continue_revision(late, text)
                if said is not None:
                    reply, speak = said, False
                elif late.bridge.asking:  # too late for the revision: the next question's answer
                    said = late.bridge.exchange(text)
                    reply, speak = " ".join(said) or "OK.", False
                else:
                    with self._lock:
                        reply, speak, turn = self._hear_locked(text, command, kind, options)
            elif exchange is not None:
                said = exchange.exchange(text)  # the corrector speaks (and publishes) its sentences
                reply = " ".join(said) or ("Confirmed." if kind is CommandKind.CONFIRM else "OK.")
                speak = False
        choices = turn.choices if turn is not None else ()
        if speak:
            self.say_reply(reply, choices)
        timing["ready"] = time.time()
        # A continuation's command is the whole amended step; an answer's, the option chosen.
        understood = turn.command if turn is not None else command
        return Reply(reply=reply, state=self.state, command=understood.to_dict(),
                     transcript=heard.transcript, decoder=heard.decoder,
                     confidence=heard.confidence, alternatives=alternatives or [],
                     task=self.task_name(), timing=timing, choices=list(choices))

    def _continue_revision(self, run: Run, text: str) -> str | None:
        """A fragment heard in correction mode while the robot says "Action revised. ...": the
        corrector continues the replacement with it before the action runs; what the robot
        said then, or None when it came too late (the action runs) or there is no corrector."""
        corrector = getattr(run.executor, "corrector", None)
        corrector = getattr(corrector, "inner", corrector)  # the ReviewingCorrector's Corrector
        if not hasattr(corrector, "offer"):
            return None
        mark = run.bridge.mark()  # before `revising` is read: its review's end comes after
        if not corrector.revising:
            return None
        corrector.offer(text)
        said = run.bridge.exchange(None, timeout_s=30.0, since=mark)
        if corrector.withdraw(text):
            return None
        return said[-1] if said else None

    def _stop_reply(self, runs: list[Run], text: str) -> tuple[str, bool]:
        """The reply to the stop that stopped `runs` (already stopped, the current one last:
        nothing waits here but a correction question's answer)."""
        bridge = runs[-1].bridge
        if len(runs) == 1 and bridge is not None and bridge.asking:
            said = bridge.exchange(text, timeout_s=30.0)  # "Ending the run."
            if said:
                return " ".join(said), False
        if len(runs) > 1:
            names = " and ".join(f"{run.name} on {run.robot_name}" for run in runs)
            return f"Stopping {names}.", True
        run = runs[0]
        if run.life.state is RunState.ENDED:
            return f"I stopped {run.name}.", True
        return f"Stopping {run.name}.", True

    def _hear_locked(self, text: str, command: Command, kind: CommandKind | None,
                     options: tuple[Command, ...] = ()) -> tuple[str, bool, object]:
        """The conversation's rules (called with the lock held): (reply, speak it here, the
        dialogue's Turn or None)."""
        run = self.runs.current()
        if run is not None:
            if kind in STOP_KINDS:  # a run that started after this stop was first looked at
                self.runs.interrupt(f"the user said {text!r}")
                return f"Stopping {run.name}.", True, None
            if kind is CommandKind.RUN and all(r.bridge is None for r in self.runs.active()):
                # another robot may run a task beside this one (a busy robot refuses it)
                return (*self._start_run(command.name, correct=False,
                                         robot=getattr(command, "robot", None)), None)
            if not run.life.live:
                return f"I am stopping {run.name}; say that again in a moment.", True, None
            if run.bridge is not None:
                return ("I am doing the action now. I will ask about the next one; say stop to "
                        "stop me."), True, None
            return f"I am running {run.name}. Say stop to stop me.", True, None
        if kind in (CommandKind.RUN_IT, CommandKind.RUN, CommandKind.CORRECT):
            self.dialogue.question = None  # a full command drops a did-you-mean question
        if kind is CommandKind.RUN_IT:
            # right after "stop": the task just taught, saved or not
            if self.dialogue.done and len(self.dialogue.graph):
                return (*self._start_run(self.dialogue.name or "the new task", correct=False,
                                         graph=self.dialogue.graph), None)
            return "Which task should I run? Say run and its name.", True, None
        if kind is CommandKind.RUN:
            return (*self._start_run(command.name, correct=False,
                                     robot=getattr(command, "robot", None)), None)
        if kind is CommandKind.CORRECT:
            return (*self._start_run(command.name, correct=True), None)
        if kind is CommandKind.STOP:
            self.runs.brake()  # nothing runs, but "stop" always means the wheels too
        if self.dialogue.done and kind in TEACHING_KINDS and self.dialogue.question is None \
                and all(o.kind in TEACHING_KINDS for o in options if o.understood):
            self._new_lesson()  # (a question between a step and a save stays in this lesson)
        was_done = self.dialogue.done
        turn = self.dialogue.hear(text, command, options=options)
        reply = turn.reply
        if self.lesson is not None and turn.command.kind not in SAVED_TASK_KINDS:
            try:
                if turn.done and turn.saved is not None:
                    self.lesson.clear()  # finished and in the library: nothing left to lose
                elif turn.changed or turn.saved is not None or (turn.done and not was_done
                                                                     and self.lesson.steps):
                    loaded = self.library.load(turn.command.name) \
                        if turn.command.kind is CommandKind.LOAD and turn.changed else None
                    self.lesson.record(text, turn, loaded)
            except StorageError as error:
                warn(str(error))
                reply = f"{reply} ({error}; I keep the lesson in memory.)"
        if turn.changed or (turn.done and not was_done):
            self.emit(self._graph_event())
        return reply, True, turn

    def _start_run(self, name: str, correct: bool, graph: Graph | None = None,
                   robot: str | None = None) -> tuple[str, bool]:
        """Start a run (with the conversation's lock held, released while correction mode
        waits for its first question), on robot `robot` (None: the default robot)."""
        return self.runs.start(name, correct, graph, unlocked=self._unlocked, robot_name=robot)

    def _on_robot(self, text: str, command: Command) -> Command:
        """The recogniser's command, or the transcript parsed again with the robot names that
        are up when it names one of them ("run get coffee on cobot 2")."""
        names = self.robot_names.names()
        if command is None or len(names) < 2:
            return command
        if command.understood and command.kind not in (CommandKind.RUN, CommandKind.DRY_RUN):
            return command
        again = parse(text, robots=names)
        if again.understood and getattr(again, "robot", None) is not None:
            return again
        return command

    def _new_dialogue(self):
        from nlu.dialogue import Dialogue

        return self._wired(Dialogue(self.library, clock=self.clock))

    def _wired(self, dialogue):
        """`dialogue` answering "try NAME" with a dry run, and "run NAME on ROBOT"."""
        dialogue.dry_runner = self.runs.dry_run
        dialogue.robot_runner = lambda name, robot: self._start_run(name, False, robot=robot)[0]
        return dialogue

    def _unlocked(self, wait: Callable[[], list[str]]) -> list[str]:
        self._lock.release()
        try:
            return wait()
        finally:
            self._lock.acquire()

    def _new_lesson(self) -> None:
        self.dialogue = self._new_dialogue()
        if self.lesson is not None:
            try:
                self.lesson.clear()
            except StorageError as error:
                warn(str(error))

    # -- the e-stop -----------------------------------------------------------------------------
    def estop(self, latched: bool) -> dict:
        """Latch (True) or release (False) the robot's e-stop, as the user asked, and wait until
        the robot shows it: the default robot's, and that of every robot a run is on (a release
        also releases the other robots this assistant latched). Latching also stops the runs
        (each executor sees its robot's latch)."""
        runs = self.runs.active()
        links = [run.link for run in reversed(runs)  # the moving robots first
                 if run.link is not None and run.link is not self.runs.link]
        links = list(dict.fromkeys(links)) + [self.runs.link]
        if not latched:
            links += [self.runs.links[name] for name in sorted(self._latched)
                      if self.runs.links.get(name) not in links]
        failed = None
        for link in links:  # every robot, even after one fails: the others still get it
            try:
                link.estop(latched)
            except TeachbotError as error:
                failed = failed or error
                continue
            if latched:
                self._latched.add(link.name)
            else:
                self._latched.discard(link.name)
        if failed is not None:
            raise failed
        text = "The e-stop is latched." if latched else "The e-stop is released."
        self.emit(ReplyEvent(text=text, state=self.state))
        return {"estop": latched, "reply": text}

    # -- what remote tools ask ------------------------------------------------------------------
    def _graph_event(self) -> GraphEvent:
        from graph.store import graph_to_dict

        run = self.runs.current()
        if run is not None:
            executor = run.executor
            graph = executor.graph if executor is not None else run.graph
            return GraphEvent(state=self.state, task=run.name, source="run",
                              graph=graph_to_dict(graph),
                              current=executor.current if executor is not None else graph.start,
                              run_state=str(run.life.state), robot=run.robot_name)
        graph = self.dialogue.graph
        return GraphEvent(state=self.state, task=self.dialogue.name, source="lesson",
                          graph=graph_to_dict(graph),
                          current=len(graph.vertices) - 1 if graph.vertices else None,
                          depth=self.dialogue.builder.depth, finished=self.dialogue.done)

    def graph(self) -> dict:
        with self._lock:
            return self._graph_event().data

    def tasks(self) -> dict:
        return {"tasks": self.library.names()}

    def task(self, name: str) -> dict:
        """The saved task `name`, as `tasks/<name>` serves it. `name` is looked up as a name in
        the library only (graph.store.TaskLibrary.find): a path ("/abs/x.json", "../x") gets
        the error of an unknown name, which lists the saved tasks."""
        from graph.store import graph_to_dict

        graph = self.library.load(name)
        return {"name": graph.name or name, "task": graph_to_dict(graph)}

    # -- the runs' events ---------------------------------------------------------------------
    def run_started(self, run: Run, graph_json: dict, correct: bool) -> None:
        self.emit(StateEvent(state=self.state, task=run.name, graph=graph_json, correct=correct,
                             robot=run.robot_name))

    def run_stepped(self, run: Run, result) -> None:
        if result.record is not None:
            self.emit(StepEvent(task=run.name, record=result.record.to_dict(),
                                current=result.record.next, robot=run.robot_name))

    def run_ended(self, run: Run) -> None:
        """`run` ended: the state now (running while another run goes on), and its robot."""
        self.emit(StateEvent(state=self.state, task=self.task_name(), robot=run.robot_name))
