"""The teachbot daemon's assistant (issue 6): one conversation, fed by every input, that teaches
tasks, runs them on the robot, corrects them, and answers aloud.

The paper's robot (§3-§5) is taught by speech, confirms each step, runs what it learnt and can be
corrected step by step; here that is one object, `Assistant`, and every input feeds its one
`hear()`: push-to-talk on the terminal, WAV replay, and text or audio sent over zenoh
(executor/assistant.py serves the API). One conversation at a time:

- teaching: utterances go to `nlu.dialogue.Dialogue`; every confirmed step is autosaved
  (executor/lesson.py), so a daemon killed mid-lesson resumes it on restart and says so. When a
  lesson has ended ("stop"), the next teaching command starts a new one;
- "run NAME" runs a saved task (`executor.runner.Executor` in a thread of its own), so "stop" or
  "cancel" stop it at once while it runs: the executor is stopped and the robot's e-stop is
  pulsed (latched until the base is at rest, then released), because a zero cmd_vel alone
  brakes at the base's soft acceleration limit, and "stop" means now;
- "correct NAME" runs it in correction mode (§3.5, Figure 7); the answers ("confirm", "revert",
  the replacement) come from the same inputs, and the reply to each answer is what the robot
  says next. The corrected task is saved as a new version. ("correct NAME" is a parser command;
  wordier forms, "correction mode for NAME", are matched here.)
- every reply is spoken by TTS (executor/speech.py) on a worker thread and published as an
  event; while the robot speaks, `Mouth.busy` is true and the microphone loop drops what it
  records (the robot's own voice must not become a command).
"""

from __future__ import annotations

import queue
import re
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, TextIO

from executor.assistant import (DEFAULT_ASSISTANT, MAX_AUDIO_BYTES, AssistantError, Event,
                                EventKind, Reply, State)
from executor.lesson import Lesson
from executor.runner import Budget, Executor
from executor.speech import Speaker, Utterance
from graph.errors import TeachbotError
from graph.vertices import Graph

# Teaching commands that start a new lesson once the last one has ended.
_TEACHING_KINDS = frozenset({"action", "if", "while", "do", "load", "shutdown"})
_STOP_KINDS = frozenset({"stop", "cancel"})
_CORRECT = re.compile(r"^\s*(?:please\s+)?correct(?:ion)?(?:\s+mode)?(?:\s+(?:for|of))?\s+(?P<name>.+?)"
                      r"[\s.!?]*$", re.IGNORECASE)
_RUN_IT = re.compile(r"^\s*(?:please\s+)?(?:run|do|start)(?:\s+(?:it|this|that|the task|this task))?"
                     r"(?:\s+now)?[\s.!?]*$", re.IGNORECASE)
SPEECH_GUARD_S = 0.3  # audio recorded up to this long after the robot stops speaking is dropped
ESTOP_PULSE_MAX_S = 3.0  # wall s the stop pulse keeps the e-stop latched while waiting for rest
AT_REST_MPS = 0.01


class Mouth:
    """Speaks the robot's sentences through a Speaker, one at a time.

    `speak()` queues a reply and returns at once (the query that asked is answered before the
    sentence is spoken); `say()` speaks now and blocks (a Say action, so the run waits for it).
    `busy` is true while speaking and for SPEECH_GUARD_S after, for the microphone loop.
    """

    def __init__(self, speaker: Speaker | None, guard_s: float = SPEECH_GUARD_S):
        self.speaker = speaker
        self.guard_s = guard_s
        self.spoken: deque[Utterance] = deque(maxlen=500)
        self._queue: queue.Queue = queue.Queue()
        self._lock = threading.Lock()
        self._speaking = 0
        self._quiet_since = 0.0
        self._thread = threading.Thread(target=self._work, name="teachbot-mouth", daemon=True)
        self._thread.start()

    @property
    def busy(self) -> bool:
        with self._lock:
            return (self._speaking > 0 or not self._queue.empty()
                    or time.monotonic() - self._quiet_since < self.guard_s)

    def wait_quiet(self, timeout_s: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while self.busy:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.02)
        return True

    def speak(self, text: str) -> None:
        if self.speaker is not None and text:
            self._queue.put(text)

    def say(self, text: str) -> Utterance:
        if self.speaker is None:
            return Utterance(text)
        with self._lock:
            self._speaking += 1
        try:
            utterance = self.speaker.say(text)
            self.spoken.append(utterance)
            return utterance
        finally:
            with self._lock:
                self._speaking -= 1
                self._quiet_since = time.monotonic()

    def _work(self) -> None:
        while True:
            text = self._queue.get()
            if text is None:
                return
            with self._lock:
                self._speaking += 1
            try:
                self.spoken.append(self.speaker.say(text))
            except TeachbotError as error:
                print(f"teachbot: warning: cannot speak: {error}", file=sys.stderr)
            finally:
                with self._lock:
                    self._speaking -= 1
                    self._quiet_since = time.monotonic()

    def close(self, timeout_s: float = 30.0) -> None:
        self._queue.put(None)
        self._thread.join(timeout_s)


class Ears:
    """The voice path (VAD + Vosk, voice/transcriber.py), opened on first use and shared by the
    inputs. Every utterance is recognised on one worker thread of its own: a Transcriber is one
    stream at a time (its decoders then run on their own threads, voice/recogniser.py)."""

    def __init__(self, model: str | None = None, vad=None):
        from concurrent.futures import ThreadPoolExecutor

        self.model = model
        self.vad = vad
        self._transcriber = None
        self._worker = ThreadPoolExecutor(1, thread_name_prefix="teachbot-ears")

    def _open(self):
        if self._transcriber is None:
            from voice.transcriber import Transcriber

            self._transcriber = Transcriber(self.model, vad=self.vad).open()
        return self._transcriber

    def _call(self, method: str, *args, **kwargs):
        return self._worker.submit(lambda: getattr(self._open(), method)(*args, **kwargs)).result()

    def open(self) -> "Ears":
        self._worker.submit(self._open).result()
        return self

    def hear_bytes(self, data: bytes, name: str):
        return self._call("hear_bytes", data, name=name)

    def hear_file(self, path):
        return self._call("hear_file", path)

    def hear_chunks(self, chunks, source: str, on_start=None):
        return self._call("hear_chunks", chunks, source=source, on_start=on_start)

    def close(self) -> None:
        def shut():
            if self._transcriber is not None:
                self._transcriber.__exit__(None, None, None)
                self._transcriber = None

        try:
            self._worker.submit(shut).result()
        except RuntimeError:
            pass  # already closed
        self._worker.shutdown(wait=True)


class _Bridge:
    """Correction mode's utterance source (executor.answers.UtteranceSource) fed by `hear()`.

    The run thread asks (`next_utterance`) and speaks (`spoke`); the conversation side hands in
    one answer and waits for the next turn boundary (the next question, the reviewed action
    starting, or the run ending), returning what the robot said in between.
    """

    def __init__(self):
        self._cv = threading.Condition()
        self._answers: deque[str] = deque()
        self._spoken: list[str] = []
        self._turn = 0
        self.asking = False
        self.closed = False

    def spoke(self, text: str) -> None:
        with self._cv:
            self._spoken.append(text)

    def boundary(self) -> None:
        with self._cv:
            self._turn += 1
            self._cv.notify_all()

    def close(self) -> None:
        with self._cv:
            self.closed = True
            self.asking = False
            self._turn += 1
            self._cv.notify_all()

    def next_utterance(self, prompt: str) -> str | None:
        with self._cv:
            self._turn += 1
            self.asking = True
            self._cv.notify_all()
            while not self._answers and not self.closed:
                self._cv.wait()
            self.asking = False
            return None if self.closed else self._answers.popleft()

    def mark(self) -> int:
        with self._cv:
            return self._turn

    def exchange(self, answer: str | None, timeout_s: float = 600.0,
                 since: int | None = None) -> list[str]:
        """Give `answer` (None: just wait for the first question) and return what was said
        since then (or since the turn `since`, from `mark()`)."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            if since is None:
                self._spoken = []
            start = self._turn if since is None else since
            if answer is not None:
                self._answers.append(answer)
                self._cv.notify_all()
            while self._turn == start and not self.closed:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cv.wait(left)
            return list(self._spoken)


class _ReviewingCorrector:
    """E's Corrector, plus a turn boundary when its review is over (the action starts)."""

    def __init__(self, inner, bridge: _Bridge):
        self.inner, self.bridge = inner, bridge

    def review(self, vertex):
        try:
            return self.inner.review(vertex)
        finally:
            self.bridge.boundary()


@dataclass
class _Run:
    name: str
    executor: Executor
    bridge: _Bridge | None
    thread: threading.Thread | None = None
    pulse: threading.Thread | None = None  # the e-stop pulse of a "stop"
    started: float = field(default_factory=time.time)


class Assistant:
    """The one conversation of a teachbot daemon. Thread-safe: any input thread may call
    `hear()`, `hear_audio()`, `graph()`, `tasks()` at any time.

    library: graph.store.TaskLibrary. session: a zenoh session for the robot (None: runs
    refused). speaker: TTS for replies and Say (None: silent). ears: the voice path (None: audio
    refused). lesson: the autosave file (None: no autosave). listeners: callables taking each
    Event (the zenoh publisher, the terminal printer). robot: a ready `executor.robot.Robot`
    instead of a ZenohRobot opened on `session` (unit tests).
    """

    def __init__(self, library, *, name: str = DEFAULT_ASSISTANT, robot_name: str = "cobot",
                 session=None, speaker: Speaker | None = None, ears: Ears | None = None,
                 lesson: Lesson | None = None, budget: Budget = Budget(),
                 listeners: list[Callable[[Event], None]] | None = None, robot=None):
        from nlu.dialogue import Dialogue

        self.library = library
        self.name = name
        self.robot_name = robot_name
        self.session = session
        self.mouth = Mouth(speaker)
        self.ears = ears
        self.lesson = lesson
        self.budget = budget
        self.listeners = list(listeners or [])
        self.dialogue = Dialogue(library)
        self.last_trace = None
        self.last_run: _Run | None = None
        self.resumed_steps = 0
        self._run: _Run | None = None
        self._robot = robot  # given: an executor.robot.Robot to use (unit tests); else opened
        self._own_robot = robot is None
        self._lock = threading.RLock()
        self._seq = 0
        self._seq_lock = threading.Lock()
        self._idle = threading.Event()
        self._idle.set()
        self._closed = False

    # -- lifecycle ----------------------------------------------------------------------------
    def open(self) -> "Assistant":
        """Resume an autosaved lesson, if there is one (and say so)."""
        if self.lesson is None:
            return self
        try:
            dialogue, steps = self.lesson.resume(self.library)
        except TeachbotError as error:
            self._emit(EventKind.ERROR, error=f"could not resume the autosaved lesson: {error}")
            print(f"teachbot: warning: could not resume the autosaved lesson ({error}); "
                  f"starting a new one", file=sys.stderr)
            self.lesson.clear()
            return self
        if dialogue is None:
            return self
        with self._lock:
            self.dialogue = dialogue
            self.resumed_steps = dialogue.builder.steps
            last = next((s.reply for s in reversed(steps) if s.kind not in ("save", "stop")), "")
            kept = f"{self.resumed_steps} step{'s' if self.resumed_steps != 1 else ''}"
            if dialogue.done:
                text = (f"I still have the task you finished teaching me, with {kept}. "
                        "Say save NAME to keep it.")
            else:
                text = (f"I resumed the lesson you were teaching me, with {kept} kept. "
                        f"The last one was: {last}")
            self._emit(EventKind.RESUMED, steps=[s.text for s in steps], reply=text)
            self._emit(EventKind.GRAPH, **self._graph_data())
            self._say_reply(text)
        return self

    def close(self) -> None:
        with self._lock:
            self._closed = True
            run = self._run
        if run is not None:
            run.executor.stop("the daemon is shutting down")
            if run.bridge is not None:
                run.bridge.close()
            if run.thread is not None:
                run.thread.join(30)
        self.mouth.close()
        if self._robot is not None and self._own_robot:
            self._robot.__exit__(None, None, None)
            self._robot = None
        if self.ears is not None:
            self.ears.close()

    def __enter__(self) -> "Assistant":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- state ----------------------------------------------------------------------------------
    @property
    def state(self) -> State:
        with self._lock:
            if self._run is not None:
                return State.CORRECTING if self._run.bridge is not None else State.RUNNING
            if self.dialogue.done or not self.dialogue.builder.steps:
                return State.IDLE
            return State.TEACHING

    def _task_name(self) -> str | None:
        if self._run is not None:
            return self._run.name
        return self.dialogue.name

    def wait_idle(self, timeout_s: float = 120.0) -> bool:
        """Block until no task runs (for the demo and tests)."""
        return self._idle.wait(timeout_s)

    # -- events -------------------------------------------------------------------------------
    def _emit(self, kind: EventKind, **data) -> Event:
        with self._seq_lock:
            self._seq += 1
            event = Event(kind, self._seq, data)
            for listener in self.listeners:
                try:
                    listener(event)
                except Exception as error:  # noqa: BLE001 - a listener must not break the talk
                    print(f"teachbot: warning: event listener failed: {error!r}", file=sys.stderr)
        return event

    def _say_reply(self, text: str) -> None:
        self._emit(EventKind.REPLY, text=text, state=str(self.state))
        self.mouth.speak(text)

    # -- the inputs -----------------------------------------------------------------------------
    def hear_audio(self, data: bytes, name: str = "<audio>") -> Reply:
        """One recorded utterance (any audio file's bytes) through VAD + Vosk, then `hear()`."""
        if self.ears is None:
            raise AssistantError("this assistant has no speech recogniser (audio is refused)")
        if not isinstance(data, (bytes, bytearray)) or not data:
            raise AssistantError("audio: empty payload; send the bytes of a WAV (or FLAC/OGG) file")
        if len(data) > MAX_AUDIO_BYTES:
            raise AssistantError(f"audio: {len(data)} bytes is too large (at most {MAX_AUDIO_BYTES})")
        from voice.errors import AudioError

        try:
            heard = self.ears.hear_bytes(bytes(data), name)
        except AudioError as error:
            raise AssistantError(f"audio: {error}") from None
        return self.hear_heard(heard, source=name)

    def hear_heard(self, heard, source: str) -> Reply:
        """An utterance the voice path has already heard (microphone, replay, zenoh audio)."""
        # The moment the utterance was complete: the VAD's end decision, now minus the compute.
        decided = time.time() - heard.compute_s
        details = {"transcript": heard.transcript, "decoder": str(heard.decoder),
                   "confidence": heard.confidence, "alternatives": heard.alternatives,
                   "timing": {"decided": decided, "hangover_s": heard.hangover_s,
                              "compute_s": round(heard.compute_s, 4)}}
        if not heard.utterance.heard_speech:
            text = "I did not hear anything. Please speak after pressing the button."
            self._emit(EventKind.HEARD, text="", source=source, speech=False)
            self._say_reply(text)
            return Reply(text, self.state, None, "", str(heard.decoder), None, [],
                         self._task_name(), {**details["timing"], "ready": time.time()})
        transcript = heard.transcript
        free = heard.free[0].text if getattr(heard, "free", None) else ""
        if not heard.command.understood and free and (_CORRECT.match(free) or _RUN_IT.match(free)):
            # wordier daemon phrases ("correction mode for NAME", "start the task now") that
            # the grammar does not know; the free recogniser heard them
            transcript, details["transcript"], details["decoder"] = free, free, "free"
        return self.hear(transcript, source=source, _details=details)

    def hear(self, text: str, source: str = "text", _details: dict | None = None) -> Reply:
        """One utterance from any input; returns the robot's reply (also spoken and published)."""
        from nlu.parser import parse

        details = dict(_details or {})
        timing = dict(details.pop("timing", None) or {"decided": time.time()})
        if not isinstance(text, str):
            raise AssistantError("an utterance must be text")
        self._emit(EventKind.HEARD, text=text, source=source,
                   **{k: v for k, v in details.items() if k in ("transcript", "decoder", "confidence")})
        command = parse(text)
        with self._lock:
            if self._closed:
                raise AssistantError("the assistant is shutting down")
            run = self._run
            if run is not None and run.bridge is not None and run.bridge.asking:
                exchange = run.bridge  # a correction answer: handled below, without the lock
            else:
                exchange = None
                reply, speak = self._hear_locked(text, command)
        if exchange is not None:
            said = exchange.exchange(text)  # the corrector speaks (and publishes) its sentences
            reply = " ".join(said) or ("Confirmed." if command.kind == "confirm" else "OK.")
            speak = False
        if speak:
            self._say_reply(reply)
        timing["ready"] = time.time()
        return Reply(reply, self.state, command.to_dict(), details.get("transcript"),
                     details.get("decoder"), details.get("confidence"),
                     details.get("alternatives") or [], self._task_name(), timing)

    def _hear_locked(self, text: str, command) -> tuple[str, bool]:
        """The conversation's rules (called with the lock held): (reply, speak it here)."""
        kind = str(command.kind) if command.understood and command.kind is not None else None
        if self._run is not None:
            if kind in _STOP_KINDS:
                self._stop_run(f"the user said {text!r}")
                return f"Stopping {self._run.name}.", True
            if self._run.bridge is not None:
                return ("I am doing the action now. I will ask about the next one; say stop to "
                        "stop me."), True
            return f"I am running {self._run.name}. Say stop to stop me.", True
        correct = _CORRECT.match(text) if not command.understood else None
        if correct:
            return self._start_run(correct.group("name"), correct=True)
        if not command.understood and _RUN_IT.match(text):
            # "run it" right after "stop": the task just taught, saved or not (a daemon phrase;
            # the parser's run needs a name)
            if self.dialogue.done and len(self.dialogue.graph):
                graph = self.dialogue.graph
                return self._start_run(self.dialogue.name or "the new task", correct=False,
                                       graph=graph)
            return "Which task should I run? Say run and its name.", True
        if kind == "run":
            return self._start_run(command.name, correct=False)
        if kind == "correct":
            return self._start_run(command.name, correct=True)
        if kind == "stop" and self._robot is not None:
            self._robot.halt()  # nothing runs, but "stop" always means the wheels too
        if self.dialogue.done and kind in _TEACHING_KINDS:
            self._new_lesson()
        was_done = self.dialogue.done
        turn = self.dialogue.hear(text)
        if self.lesson is not None:
            if turn.done and turn.saved is not None:
                self.lesson.clear()  # finished and in the library: nothing left to lose
            elif turn.changed or turn.saved is not None or (turn.done and not was_done
                                                                 and self.lesson.steps):
                loaded = self.library.load(command.name) if kind == "load" and turn.changed else None
                self.lesson.record(text, turn, loaded)
        if turn.changed or (turn.done and not was_done):
            self._emit(EventKind.GRAPH, **self._graph_data())
        return turn.reply, True

    def _new_lesson(self) -> None:
        from nlu.dialogue import Dialogue

        self.dialogue = Dialogue(self.library)
        if self.lesson is not None:
            self.lesson.clear()

    # -- running --------------------------------------------------------------------------------
    def _open_robot(self):
        from executor.robot import ZenohRobot

        if not self._own_robot:
            return self._robot
        if self._robot is not None:
            try:
                self._robot.latest()
                return self._robot
            except TeachbotError:
                self._robot.close()
                self._robot = None
        if self.session is None:
            raise AssistantError("this assistant has no robot connection")
        from sim import api

        key = api.robot_key(self.robot_name, api.ALIVE)
        if not any(r.ok is not None for r in self.session.liveliness().get(key, timeout=1.0)):
            # fail in a second rather than hold the conversation for ZenohRobot's ready timeout
            raise AssistantError(f"no robot named {self.robot_name!r} answers on {key} (is "
                                 "`teachbot sim` running, and are --connect/--listen right?)")
        self._robot = ZenohRobot(self.session, self.robot_name).open()
        return self._robot

    def _start_run(self, name: str, correct: bool, graph: Graph | None = None) -> tuple[str, bool]:
        from executor.correction import Corrector

        try:
            graph = graph if graph is not None else self.library.load(name)
        except TeachbotError as error:
            return f"I cannot run {name}: {error}", True
        if not len(graph):
            return f"The task {name} has no steps.", True
        try:
            robot = self._open_robot()
        except TeachbotError as error:
            return f"I cannot reach the robot: {error}", True
        task = graph.name or name
        bridge = _Bridge() if correct else None
        corrector = None
        if bridge is not None:
            corrector = _ReviewingCorrector(Corrector(bridge, _CorrectionVoice(self, bridge)), bridge)
        executor = Executor(graph, robot, _SayVoice(self), budget=self.budget,
                            corrector=corrector, observers=[self._on_step])
        run = _Run(task, executor, bridge)
        run.thread = threading.Thread(target=self._run_body, args=(run,), daemon=True,
                                      name=f"teachbot-run-{task}")
        self._run = run
        self._idle.clear()
        self._emit(EventKind.STATE, state=str(self.state), task=task,
                   graph=_graph_json(graph), correct=correct)
        mark = bridge.mark() if bridge is not None else 0
        run.thread.start()
        if bridge is None:
            return f"Running {task}.", True
        # Correction mode: the reply is the robot's first question ("Go forward ... Should I
        # confirm this action or revert it?"), spoken by the corrector itself.
        self._lock.release()
        try:
            said = bridge.exchange(None, since=mark)
        finally:
            self._lock.acquire()
        return " ".join(said) or f"Correcting {task}.", not said

    def _stop_run(self, reason: str) -> None:
        run = self._run
        run.executor.stop(reason)
        robot = self._robot
        if robot is not None:
            run.pulse = threading.Thread(target=_pulse_estop, args=(robot,), daemon=True,
                                         name="teachbot-stop")
            run.pulse.start()
        if run.bridge is not None:
            run.bridge.close()

    def _on_step(self, result) -> None:
        data = {"task": self._run.name if self._run else None,
                "record": result.record.to_dict() if result.record is not None else None}
        if result.record is not None:
            data["current"] = result.record.next
            self._emit(EventKind.STEP, **data)

    def _run_body(self, run: _Run) -> None:
        trace = None
        try:
            trace = run.executor.run()
            if trace.revisions and self.library.exists(run.name):
                saved = self.library.save(run.name, run.executor.graph)
                trace.saved = str(saved)
        except BaseException as error:  # noqa: BLE001 - reported, the daemon goes on
            self._emit(EventKind.ERROR, error=f"the run of {run.name} failed: {error!r}")
        finally:
            if run.bridge is not None:
                run.bridge.close()
            if run.pulse is not None:
                run.pulse.join(ESTOP_PULSE_MAX_S + 1.0)
            if self._own_robot and self._robot is not None:
                # An idle assistant does not follow the robot's 90 messages a second; the next
                # run opens it again (a few ms: the robot is already there).
                self._robot.__exit__(None, None, None)
                self._robot = None
            with self._lock:
                self._run = None
                self.last_run = run
                self.last_trace = trace
            if trace is not None:
                self._emit(EventKind.OUTCOME, task=run.name, outcome=str(trace.outcome),
                           reason=trace.reason, final_pose=trace.final_pose, said=trace.said,
                           wavs=trace.wavs, steps=len(trace.steps), saved=trace.saved,
                           sim_time_s=round(trace.sim_time_s, 3))
                sentence = _outcome_sentence(run.name, trace)
                if sentence:
                    self._say_reply(sentence)
            self._emit(EventKind.STATE, state=str(self.state), task=self._task_name())
            self._idle.set()

    # -- what remote tools ask ------------------------------------------------------------------
    def _graph_data(self) -> dict:
        run = self._run
        if run is not None:
            return {"state": str(self.state), "task": run.name, "source": "run",
                    "graph": _graph_json(run.executor.graph), "current": run.executor.current}
        graph = self.dialogue.graph
        return {"state": str(self.state), "task": self.dialogue.name, "source": "lesson",
                "graph": _graph_json(graph),
                "current": len(graph.vertices) - 1 if graph.vertices else None,
                "depth": self.dialogue.builder.depth, "finished": self.dialogue.done}

    def graph(self) -> dict:
        with self._lock:
            return self._graph_data()

    def tasks(self) -> dict:
        return {"tasks": self.library.names()}

    def task(self, name: str) -> dict:
        from graph.store import graph_to_dict

        graph = self.library.load(name)  # TaskNotFoundError names what exists
        return {"name": graph.name or name, "task": graph_to_dict(graph)}


class _SayVoice:
    """The executor's Speaker during a run: Say actions spoken now (blocking) and published."""

    def __init__(self, assistant: Assistant):
        self.assistant = assistant

    def say(self, text: str) -> Utterance:
        self.assistant._emit(EventKind.SAID, text=text)
        return self.assistant.mouth.say(text)


class _CorrectionVoice:
    """The corrector's Speaker: its questions are replies (published, spoken, and handed back to
    whoever answered through the bridge)."""

    def __init__(self, assistant: Assistant, bridge: _Bridge):
        self.assistant, self.bridge = assistant, bridge

    def say(self, text: str) -> Utterance:
        self.bridge.spoke(text)
        self.assistant._emit(EventKind.REPLY, text=text, state=str(State.CORRECTING))
        return self.assistant.mouth.say(text)


def _pulse_estop(robot) -> None:
    """Latch the e-stop until the base is at rest, then release it (unless it was latched
    before: then it stays as the user left it)."""
    try:
        if not hasattr(robot, "estop"):  # a robot without an e-stop: zero velocity is all we have
            robot.halt()
            return
        if robot.latest().state.estop:
            return
        robot.estop(True)
        deadline = time.monotonic() + ESTOP_PULSE_MAX_S
        while time.monotonic() < deadline:
            state = robot.latest().state
            vel = state.vel
            if state.estop and abs(vel.vx) < AT_REST_MPS and abs(vel.vy) < AT_REST_MPS \
                    and abs(vel.wz) < AT_REST_MPS:
                break
            time.sleep(0.01)
        robot.estop(False)
    except TeachbotError:
        pass  # the robot is gone: nothing to stop


def _graph_json(graph: Graph) -> dict:
    from graph.store import graph_to_dict

    return graph_to_dict(graph)


def _outcome_sentence(name: str, trace) -> str:
    outcome = str(trace.outcome)
    if outcome == "completed":
        return f"I finished {name}."
    if outcome == "shutdown":
        return ""  # the task itself ended with Shutdown: the robot says nothing more (§3.1)
    if outcome == "stopped":
        return "I stopped."
    if outcome == "budget":
        return f"I stopped {name}: {trace.reason}."
    return f"I could not finish {name}: {trace.reason}."


def print_events(stream: TextIO | None = None) -> Callable[[Event], None]:
    """A listener that prints the conversation as it happens (heard / robot / step lines)."""

    def listener(event: Event) -> None:
        out = stream or sys.stdout
        d = event.data
        if event.kind is EventKind.HEARD and d.get("text"):
            decoder = f" [{d['decoder']}]" if d.get("decoder") else ""
            print(f"heard ({d.get('source')}){decoder}: {d['text']}", file=out, flush=True)
        elif event.kind is EventKind.REPLY:
            print(f"robot: {d['text']}", file=out, flush=True)
        elif event.kind is EventKind.SAID:
            print(f"robot (say): {d['text']}", file=out, flush=True)
        elif event.kind is EventKind.STEP and d.get("record"):
            r = d["record"]
            what = r.get("action") or r.get("condition") or {}
            kind = what.get("primitive") or what.get("predicate") or ""
            print(f"  [{r['t_start']:8.2f} s] vertex {r['vertex']} {r['type']} {kind} -> "
                  f"{r['result']}", file=out, flush=True)
        elif event.kind is EventKind.OUTCOME:
            print(f"  outcome: {d['outcome']} ({d['reason']})", file=out, flush=True)
        elif event.kind is EventKind.ERROR:
            print(f"teachbot: error: {d.get('error')}", file=out, flush=True)

    return listener
