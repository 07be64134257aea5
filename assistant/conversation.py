"""The teachbot daemon's assistant: one conversation, fed by every input, that teaches
tasks, runs them on the robot, corrects them, and answers aloud.

The paper's robot (§3-§5) is taught by speech, confirms each step, runs what it learnt and can be
corrected step by step; here that is one object, `Assistant`, and every input feeds its one
`hear()`: push-to-talk on the terminal, WAV replay, and text or audio sent over zenoh
(executor/assistant.py serves the API). One conversation at a time:

- teaching: utterances go to `nlu.dialogue.Dialogue`; every confirmed step is autosaved
  (executor/lesson.py), so a daemon killed mid-lesson resumes it on restart and says so. When a
  lesson has ended ("stop"), the next teaching command starts a new one. A save the disk
  refuses (read-only, full) is answered with the reason, and the lesson is kept;
- "run NAME" runs a saved task (`executor.runner.Executor` in a thread of its own). The run's
  life is explicit (`RunState`, `TRANSITIONS`): starting (the robot is being reached, the thread
  not started yet) -> running -> stopping -> ended. "stop" or "cancel" stop it from any state
  at once, without waiting for the conversation: the executor is stopped and the robot braked
  (its own brake when it has one, else zero velocity). A stop never latches nor releases the
  e-stop, so the software can never release an e-stop the user latched; only an explicit
  release does (`estop(False)`, the API's `stop` leaf, `teachbot remote --release`). A run is
  refused while the e-stop is latched, and a run the e-stop ended says so;
- "correct NAME" runs it in correction mode (§3.5, Figure 7); the answers ("confirm", "revert",
  the replacement) come from the same inputs, and the reply to each answer is what the robot
  says next. The corrected task is saved as a new version. ("correct NAME" is a parser command;
  wordier forms, "correction mode for NAME", are matched here.)
- every reply is spoken by TTS (executor/speech.py) on one worker thread (`Mouth`) and
  published as an event; while the robot speaks, `Mouth.busy` is true and the microphone loop
  drops what it records (the robot's own voice must not become a command).
"""

from __future__ import annotations

import re
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Callable, TextIO

from api.assistant import AssistantError, DEFAULT_ASSISTANT, MAX_AUDIO_BYTES, Reply, State, lone_surrogate, printable
from api.events import Event, EventKind
from assistant.lesson import Lesson, StorageError, why_not_written
from executor.robot import RobotLostError
from executor.runner import Budget, Executor
from executor.speech import Speaker, Spoken
from executor.trace import Outcome, Trace
from api.errors import RunStateError, TeachbotError
from graph.vertices import Graph

# Teaching commands that start a new lesson once the last one has ended.
_TEACHING_KINDS = frozenset({"action", "if", "while", "do", "load", "shutdown"})
_STOP_KINDS = frozenset({"stop", "cancel"})
_CORRECT = re.compile(r"^\s*(?:please\s+)?correct(?:ion)?(?:\s+mode)?(?:\s+(?:for|of))?\s+(?P<name>.+?)"
                      r"[\s.!?]*$", re.IGNORECASE)
_RUN_IT = re.compile(r"^\s*(?:please\s+)?(?:run|do|start)(?:\s+(?:it|this|that|the task|this task))?"
                     r"(?:\s+now)?[\s.!?]*$", re.IGNORECASE)
SPEECH_GUARD_S = 0.3  # audio recorded up to this long after the robot stops speaking is dropped
RENEW_AFTER_FAILURES = 3  # sentences failed in a row after which the Mouth makes a new speaker
MAX_WAITING_REPLIES = 8  # replies waiting to be spoken beyond this: the oldest are dropped
POLL_S = 0.02  # wall s between checks of a waiting say() for a stop
ESTOP_CONFIRM_S = 5.0  # wall s the daemon waits for the robot to show an e-stop change
ROBOT_LOST = "robot lost"  # the outcome event of a run whose robot went away
ESTOP_LATCHED_REPLY = "The e-stop is latched; release it first (teachbot remote --release)."
ESTOP_SENTENCE = "I stopped: the e-stop was pressed."


def _warn(message: str) -> None:
    print(f"teachbot: warning: {printable(message)}", file=sys.stderr, flush=True)


@dataclass
class _Sentence:
    text: str
    reply: bool  # a reply (speak(): may be dropped when too many wait) or a Say (say(): never)
    done: threading.Event = field(default_factory=threading.Event)
    utterance: Spoken | None = None


class Mouth:
    """Speaks the robot's sentences through a Speaker, one at a time, on a worker thread.

    `speak()` queues a reply and returns at once (the query that asked is answered before the
    sentence is spoken); `say()` queues a sentence and waits until it is spoken (a Say action:
    the run waits for it) or until `interrupted()` is true (a stop: the sentence is still
    spoken, the run does not wait for it). `busy` is true while sentences wait or are spoken and
    for `guard_s` after, for the microphone loop. When more than MAX_WAITING_REPLIES replies
    wait (a flood of queries), the oldest are dropped: a robot answering a minute late helps
    nobody.

    The worker survives any error of the speaker (logged; the next sentence is spoken). After
    RENEW_AFTER_FAILURES failures in a row it makes a new speaker with `renew()`, if given; a
    worker that has died is started again by the next sentence.
    """

    def __init__(self, speaker: Speaker | None, guard_s: float = SPEECH_GUARD_S,
                 renew: Callable[[], Speaker] | None = None,
                 warn: Callable[[str], None] | None = None):
        self.speaker = speaker
        self.renew = renew
        self.guard_s = guard_s
        self.spoken: deque[Spoken] = deque(maxlen=500)
        self.failures = 0  # sentences the speaker failed on
        self.renewals = 0  # speakers made anew
        self.restarts = 0  # workers started again
        self.dropped = 0  # replies dropped unspoken (too many waiting)
        self._warn = warn or _warn
        self._cv = threading.Condition()
        self._waiting: deque[_Sentence | None] = deque()
        self._speaking = 0
        self._quiet_since = 0.0
        self._failing = 0
        self._closed = False
        self._thread = self._worker()

    def _worker(self) -> threading.Thread:
        thread = threading.Thread(target=self._work, name="teachbot-mouth", daemon=True)
        thread.start()
        return thread

    def _ensure_worker(self) -> None:
        with self._cv:
            if self._closed or self._thread.is_alive():
                return
            self.restarts += 1
            self._thread = self._worker()
        self._warn("the speech worker had stopped; started it again")

    @property
    def busy(self) -> bool:
        with self._cv:
            return (self._speaking > 0 or bool(self._waiting)
                    or time.monotonic() - self._quiet_since < self.guard_s)

    def wait_quiet(self, timeout_s: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while self.busy:
            if time.monotonic() > deadline:
                return False
            time.sleep(POLL_S)
        return True

    def _queue(self, sentence: _Sentence | None) -> None:
        with self._cv:
            self._waiting.append(sentence)
            replies = [s for s in self._waiting if s is not None and s.reply]
            for old in replies[:max(0, len(replies) - MAX_WAITING_REPLIES)]:
                self._waiting.remove(old)
                old.done.set()
                self.dropped += 1
            self._cv.notify_all()
        if sentence is not None:
            self._ensure_worker()

    def speak(self, text: str) -> None:
        if self.speaker is not None and text and not self._closed:
            self._queue(_Sentence(text, reply=True))

    def say(self, text: str, interrupted: Callable[[], bool] | None = None) -> Spoken:
        if self.speaker is None or self._closed:
            return Spoken(text)
        sentence = _Sentence(text, reply=False)
        self._queue(sentence)
        while not sentence.done.wait(POLL_S):
            if interrupted is not None and interrupted():
                return Spoken(text)
            if self._closed:
                return Spoken(text)
            self._ensure_worker()
        return sentence.utterance or Spoken(text)

    def _work(self) -> None:
        while True:
            with self._cv:
                while not self._waiting:
                    self._cv.wait()
                sentence = self._waiting.popleft()
                if sentence is None:
                    return
                self._speaking += 1
            try:
                sentence.utterance = self._say_one(sentence.text)
            finally:
                with self._cv:
                    self._speaking -= 1
                    self._quiet_since = time.monotonic()
                sentence.done.set()

    def _say_one(self, text: str) -> Spoken | None:
        try:
            utterance = self.speaker.say(text)
        except BaseException as error:  # noqa: BLE001 - any engine error: this sentence is lost
            self.failures += 1
            self._failing += 1
            self._warn(f"cannot speak {text[:80]!r}: {error!r}")
            if self._failing >= RENEW_AFTER_FAILURES and self.renew is not None:
                self._renew()
            return None
        self._failing = 0
        self.spoken.append(utterance)
        return utterance

    def _renew(self) -> None:
        try:
            speaker = self.renew()
        except Exception as error:  # noqa: BLE001 - keep the old one and try again later
            self._warn(f"cannot make a new speaker: {error!r}")
            return
        self.speaker, self._failing = speaker, 0
        self.renewals += 1
        self._warn(f"made a new speaker after {RENEW_AFTER_FAILURES} failures in a row")

    def close(self, timeout_s: float = 30.0) -> None:
        self._closed = True
        self._queue(None)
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

    def __init__(self, interrupted: Callable[[], bool] = lambda: False):
        self.interrupted = interrupted  # true: a question waiting for an answer gets none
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
                self._cv.wait(POLL_S)
                if not self._answers and self.interrupted():
                    break  # the e-stop latched or the robot went: the review ends unanswered
            self.asking = False
            return self._answers.popleft() if self._answers and not self.closed else None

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
    """The Corrector, plus a turn boundary when its review is over (the action starts)."""

    def __init__(self, inner, bridge: _Bridge):
        self.inner, self.bridge = inner, bridge

    def review(self, vertex):
        try:
            return self.inner.review(vertex)
        finally:
            self.bridge.boundary()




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
class _Run:
    name: str
    graph: Graph
    bridge: _Bridge | None
    life: RunLife = field(default_factory=RunLife)
    executor: Executor | None = None  # set while STARTING, before the thread may start
    robot: object | None = None
    thread: threading.Thread | None = None
    started: float = field(default_factory=time.time)


class _GuardedLibrary:
    """The task library as the conversation uses it: a save the disk refuses (read-only, full)
    raises StorageError naming the folder and why, which the dialogue answers ("I could not save
    the task: the task folder ... is read-only"), and nothing taught changes."""

    def __init__(self, library):
        self._library = library

    def save(self, name: str, graph: Graph):
        try:
            return self._library.save(name, graph)
        except OSError as error:
            raise StorageError(why_not_written(error, self._library.root, "task")) from None

    def __getattr__(self, attr):
        return getattr(self._library, attr)


def _estopped_or_gone(robot) -> bool:
    """True when `robot` (None: not reached yet) has its e-stop latched or is gone."""
    if robot is None:
        return False
    try:
        return robot.latest().state.estop
    except TeachbotError:
        return True


def brake(robot) -> None:
    """Bring the robot to rest now without touching its e-stop: the robot's own brake when it
    has one (which also renews its lease), then zero velocity (which also cancels a move)."""
    if robot is None:
        return
    try:
        stop_hard = getattr(robot, "brake", None)
        if callable(stop_hard):
            stop_hard()  # first, so the move is answered "cancelled by a brake command"
        robot.halt()
    except Exception:  # noqa: BLE001 - the robot is gone or its connection is closing: a stop
        pass  # is never refused for it (a closed connection moves nothing)


class Assistant:
    """The one conversation of a teachbot daemon. Thread-safe: any input thread may call
    `hear()`, `hear_audio()`, `estop()`, `graph()`, `tasks()` at any time.

    library: graph.store.TaskLibrary. session: a zenoh session for the robot (None: runs
    refused). speaker: TTS for replies and Say (None: silent); renew_speaker: makes a new one if
    it keeps failing. ears: the voice path (None: audio refused). lesson: the autosave file
    (None: no autosave). listeners: callables taking each Event (the zenoh publisher, the
    terminal printer). robot: a ready `executor.robot.Robot` instead of a ZenohRobot opened on
    `session` (unit tests).

    Locks: `_lock` serialises the conversation (dialogue, lesson, starting a run); `_run_lock`
    only guards which run is current and is never held while waiting, so a stop never waits
    for the conversation.
    """

    def __init__(self, library, *, name: str = DEFAULT_ASSISTANT, robot_name: str = "cobot",
                 session=None, speaker: Speaker | None = None, ears: Ears | None = None,
                 lesson: Lesson | None = None, budget: Budget = Budget(),
                 listeners: list[Callable[[Event], None]] | None = None, robot=None,
                 renew_speaker: Callable[[], Speaker] | None = None):
        from nlu.dialogue import Dialogue

        self.library = _GuardedLibrary(library)
        self.name = name
        self.robot_name = robot_name
        self.session = session
        self.mouth = Mouth(speaker, renew=renew_speaker)
        self.ears = ears
        self.lesson = lesson
        self.budget = budget
        self.listeners = list(listeners or [])
        self.dialogue = Dialogue(self.library)
        self.last_trace = None
        self.last_run: _Run | None = None
        self.resumed_steps = 0
        self._run: _Run | None = None
        self._robot = robot  # given: an executor.robot.Robot to use (unit tests); else opened
        self._own_robot = robot is None
        self._lock = threading.RLock()
        self._run_lock = threading.Lock()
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
            try:
                aside = self.lesson.set_aside()
                kept = f"; it is kept as {aside}" if aside else ""
            except StorageError as failure:
                kept = f"; {failure}"
            self._emit(EventKind.ERROR, error=f"could not resume the autosaved lesson: {error}")
            _warn(f"could not resume the autosaved lesson ({error}){kept}; starting a new one")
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
        self._closed = True
        run = self._interrupt("the daemon is shutting down")
        if run is not None and run.thread is not None and run.thread.is_alive():
            run.thread.join(30)
        self.mouth.close()
        with self._lock:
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
    def _current(self) -> _Run | None:
        with self._run_lock:
            return self._run

    @property
    def state(self) -> State:
        run = self._current()
        if run is not None:
            return State.CORRECTING if run.bridge is not None else State.RUNNING
        if self.dialogue.done or not self.dialogue.builder.steps:
            return State.IDLE
        return State.TEACHING

    @property
    def run_state(self) -> RunState | None:
        """The current run's state (None: no run), e.g. for the soak's stuck-state count."""
        run = self._current()
        return run.life.state if run is not None else None

    def _task_name(self) -> str | None:
        run = self._current()
        return run.name if run is not None else self.dialogue.name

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
                    _warn(f"event listener failed: {error!r}")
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
        from api.errors import AudioError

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
        """One utterance from any input; returns the robot's reply (also spoken and published).

        "stop" and "cancel" stop a run here at once, before the conversation's lock."""
        from nlu.parser import parse

        details = dict(_details or {})
        timing = dict(details.pop("timing", None) or {"decided": time.time()})
        if not isinstance(text, str):
            raise AssistantError("an utterance must be text")
        bad = lone_surrogate(text)
        if bad is not None:
            raise AssistantError(f"the utterance is not valid Unicode: character {bad} is a lone "
                                 f"surrogate ({text[bad]!r})")
        if self._closed:
            raise AssistantError("the assistant is shutting down")
        self._emit(EventKind.HEARD, text=text, source=source,
                   **{k: v for k, v in details.items() if k in ("transcript", "decoder", "confidence")})
        command = parse(text)
        kind = str(command.kind) if command.understood and command.kind is not None else None
        stopped = self._interrupt(f"the user said {text!r}") if kind in _STOP_KINDS else None
        if stopped is not None:
            reply, speak = self._stop_reply(stopped, text)
        else:
            with self._lock:
                if self._closed:
                    raise AssistantError("the assistant is shutting down")
                run = self._current()
                if run is not None and run.bridge is not None and run.bridge.asking:
                    exchange = run.bridge  # a correction answer: handled below, without the lock
                else:
                    exchange = None
                    reply, speak = self._hear_locked(text, command, kind)
            if exchange is not None:
                said = exchange.exchange(text)  # the corrector speaks (and publishes) its sentences
                reply = " ".join(said) or ("Confirmed." if kind == "confirm" else "OK.")
                speak = False
        if speak:
            self._say_reply(reply)
        timing["ready"] = time.time()
        return Reply(reply, self.state, command.to_dict(), details.get("transcript"),
                     details.get("decoder"), details.get("confidence"),
                     details.get("alternatives") or [], self._task_name(), timing)

    def _stop_reply(self, run: _Run, text: str) -> tuple[str, bool]:
        """The reply to the stop that stopped `run` (already stopped: nothing waits here but a
        correction question's answer)."""
        bridge = run.bridge
        if bridge is not None and bridge.asking:
            said = bridge.exchange(text, timeout_s=30.0)  # "Ending the run."
            if said:
                return " ".join(said), False
        if run.life.state is RunState.ENDED:
            return f"I stopped {run.name}.", True
        return f"Stopping {run.name}.", True

    def _hear_locked(self, text: str, command, kind: str | None) -> tuple[str, bool]:
        """The conversation's rules (called with the lock held): (reply, speak it here)."""
        run = self._current()
        if run is not None:
            if kind in _STOP_KINDS:  # a run that started after this stop was first looked at
                self._interrupt(f"the user said {text!r}")
                return f"Stopping {run.name}.", True
            if not run.life.live:
                return f"I am stopping {run.name}; say that again in a moment.", True
            if run.bridge is not None:
                return ("I am doing the action now. I will ask about the next one; say stop to "
                        "stop me."), True
            return f"I am running {run.name}. Say stop to stop me.", True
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
        if kind == "stop":
            brake(self._robot)  # nothing runs, but "stop" always means the wheels too
        if self.dialogue.done and kind in _TEACHING_KINDS:
            self._new_lesson()
        was_done = self.dialogue.done
        turn = self.dialogue.hear(text)
        reply = turn.reply
        if self.lesson is not None:
            try:
                if turn.done and turn.saved is not None:
                    self.lesson.clear()  # finished and in the library: nothing left to lose
                elif turn.changed or turn.saved is not None or (turn.done and not was_done
                                                                     and self.lesson.steps):
                    loaded = self.library.load(command.name) if kind == "load" and turn.changed \
                        else None
                    self.lesson.record(text, turn, loaded)
            except StorageError as error:
                _warn(str(error))
                reply = f"{reply} ({error}; I keep the lesson in memory.)"
        if turn.changed or (turn.done and not was_done):
            self._emit(EventKind.GRAPH, **self._graph_data())
        return reply, True

    def _new_lesson(self) -> None:
        from nlu.dialogue import Dialogue

        self.dialogue = Dialogue(self.library)
        if self.lesson is not None:
            try:
                self.lesson.clear()
            except StorageError as error:
                _warn(str(error))

    # -- the e-stop -----------------------------------------------------------------------------
    def estop(self, latched: bool) -> dict:
        """Latch (True) or release (False) the robot's e-stop, as the user asked, and wait until
        the robot shows it. Latching also stops a run (the executor sees the latch)."""
        if self.session is not None:
            from cli.remote import set_estop

            confirmed = set_estop(self.session, self.robot_name, latched, ESTOP_CONFIRM_S)
        elif callable(getattr(self._robot, "estop", None)):
            self._robot.estop(latched)
            confirmed = self._robot.latest().state.estop == latched
        else:
            raise AssistantError("this assistant has no robot connection")
        if not confirmed:
            raise AssistantError(f"robot {self.robot_name!r} did not confirm the e-stop change "
                                 f"within {ESTOP_CONFIRM_S:g} s (is `teachbot sim` running?)")
        text = "The e-stop is latched." if latched else "The e-stop is released."
        self._emit(EventKind.REPLY, text=text, state=str(self.state))
        return {"estop": latched, "reply": text}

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
        from api import robot as api

        key = api.robot_key(self.robot_name, api.ALIVE)
        if not any(r.ok is not None for r in self.session.liveliness().get(key, timeout=1.0)):
            # fail in a second rather than hold the conversation for ZenohRobot's ready timeout
            raise AssistantError(f"no robot named {self.robot_name!r} answers on {key} (is "
                                 "`teachbot sim` running, and are --connect/--listen right?)")
        self._robot = ZenohRobot(self.session, self.robot_name).open()
        return self._robot

    def _release_robot(self) -> None:
        """An idle assistant does not follow the robot's 90 messages a second; the next run
        opens it again (a few ms: the robot is already there)."""
        if self._own_robot and self._robot is not None:
            robot, self._robot = self._robot, None
            try:
                robot.__exit__(None, None, None)
            except Exception as error:  # noqa: BLE001 - the session may be closing
                _warn(f"closing the robot connection failed: {error!r}")

    def _start_run(self, name: str, correct: bool, graph: Graph | None = None) -> tuple[str, bool]:
        """Start a run (called with the conversation's lock held). The run is current from the
        start (STARTING), so a stop finds it while the robot is still being reached."""
        try:
            graph = graph if graph is not None else self.library.load(name)
        except TeachbotError as error:
            return f"I cannot run {name}: {error}", True
        if not len(graph):
            return f"The task {name} has no steps.", True
        task = graph.name or name
        run = _Run(task, graph, None)
        if correct:
            run.bridge = _Bridge(lambda: _estopped_or_gone(run.robot))
        with self._run_lock:
            self._run = run
        self._idle.clear()
        try:
            robot = self._open_robot()
            latched = robot.latest().state.estop
        except TeachbotError as error:
            self._end_run(run, None)
            return f"I cannot reach the robot: {error}", True
        except BaseException:
            self._end_run(run, None)
            raise
        if latched:
            self._end_run(run, None)
            return ESTOP_LATCHED_REPLY, True
        try:
            return self._launch(run, robot, correct)
        except BaseException:
            if run.thread is None or run.thread.ident is None:  # no thread will end the run
                self._end_run(run, None)
            raise

    def _launch(self, run: _Run, robot, correct: bool) -> tuple[str, bool]:
        from executor.correction import Corrector

        bridge = run.bridge
        corrector = None
        if bridge is not None:
            corrector = _ReviewingCorrector(Corrector(bridge, _CorrectionVoice(self, run)), bridge)
        run.robot = robot
        run.executor = Executor(run.graph, robot, _SayVoice(self, run), budget=self.budget,
                                corrector=corrector,
                                observers=[lambda result: self._on_step(run, result)])
        run.thread = threading.Thread(target=self._run_body, args=(run,), daemon=True,
                                      name=f"teachbot-run-{run.name}")
        if not run.life.advance(RunState.RUNNING):  # a stop came while the run was starting
            trace = Trace(task=run.name, robot=getattr(robot, "name", "robot"),
                          outcome=Outcome.STOPPED,
                          reason=f"stopped before it started: {run.life.reason}")
            self._end_run(run, trace, sentence="")
            return f"I stopped {run.name} before it started.", True
        self._emit(EventKind.STATE, state=str(self.state), task=run.name,
                   graph=_graph_json(run.graph), correct=correct)
        mark = bridge.mark() if bridge is not None else 0
        try:
            run.thread.start()
        except RuntimeError as error:  # no thread can be started (out of resources)
            trace = Trace(task=run.name, robot=getattr(robot, "name", "robot"),
                          outcome=Outcome.ERROR, reason=f"the run could not start: {error}")
            self._end_run(run, trace)
            return f"I could not start {run.name}: {error}", True
        if bridge is None:
            return f"Running {run.name}.", True
        # Correction mode: the reply is the robot's first question ("Go forward ... Should I
        # confirm this action or revert it?"), spoken by the corrector itself.
        self._lock.release()
        try:
            said = bridge.exchange(None, since=mark)
        finally:
            self._lock.acquire()
        return " ".join(said) or f"Correcting {run.name}.", not said

    def _interrupt(self, reason: str) -> _Run | None:
        """Stop the current run at once, whatever its state; the run (None: nothing runs).
        Never waits: the executor's stop and the brake are a flag and two messages."""
        run = self._current()
        if run is None:
            return None
        if run.life.stop(reason):
            executor = run.executor  # read after the stop: a run starting now sees the stop
            if executor is not None:
                executor.stop(reason)
            if run.bridge is not None and not run.bridge.asking:
                run.bridge.close()  # a question asked now gets no answer: the review ends
        brake(run.robot if run.robot is not None else self._robot)
        return run

    def _on_step(self, run: _Run, result) -> None:
        if result.record is not None:
            self._emit(EventKind.STEP, task=run.name, record=result.record.to_dict(),
                       current=result.record.next)

    def _run_body(self, run: _Run) -> None:
        trace = None
        sentence = None
        try:
            trace = run.executor.run()
            if trace.revisions and self.library.exists(run.name):
                try:
                    trace.saved = str(self.library.save(run.name, run.executor.graph))
                except TeachbotError as error:
                    sentence = f"I could not save the corrected {run.name}: {error}."
        except BaseException as error:  # noqa: BLE001 - reported, the daemon goes on
            self._emit(EventKind.ERROR, error=f"the run of {run.name} failed: {error!r}")
        finally:
            self._end_run(run, trace, sentence)

    def _end_run(self, run: _Run, trace: Trace | None, sentence: str | None = None) -> None:
        """The run is over: ENDED, no longer current, its outcome published and spoken (unless
        `sentence` is ""). Always leaves the assistant idle and usable."""
        try:
            if run.bridge is not None:
                run.bridge.close()
            lost = trace is not None and trace.outcome is Outcome.ERROR and _lost(run.robot)
            self._release_robot()
        except BaseException as error:  # noqa: BLE001 - the run must end all the same
            _warn(f"ending the run of {run.name}: {error!r}")
            lost = False
        finally:
            run.life.advance(RunState.ENDED)
            with self._run_lock:
                if self._run is run:
                    self._run = None
                self.last_run = run
                self.last_trace = trace
        try:
            if trace is not None:
                outcome = ROBOT_LOST if lost else str(trace.outcome)
                self._emit(EventKind.OUTCOME, task=run.name, outcome=outcome,
                           reason=trace.reason, final_pose=trace.final_pose, said=trace.said,
                           wavs=trace.wavs, steps=len(trace.steps), saved=trace.saved,
                           sim_time_s=round(trace.sim_time_s, 3))
                if sentence is None:
                    sentence = _outcome_sentence(run, trace, lost)
                if sentence:
                    self._say_reply(sentence)
                self._emit(EventKind.STATE, state=str(self.state), task=self._task_name())
        finally:
            if self._current() is None:
                self._idle.set()

    # -- what remote tools ask ------------------------------------------------------------------
    def _graph_data(self) -> dict:
        run = self._current()
        if run is not None:
            executor = run.executor
            graph = executor.graph if executor is not None else run.graph
            return {"state": str(self.state), "task": run.name, "source": "run",
                    "graph": _graph_json(graph),
                    "current": executor.current if executor is not None else graph.start,
                    "run_state": str(run.life.state)}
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
    """The executor's Speaker during a run: Say actions spoken now and published; the run waits
    for the sentence unless it is stopped."""

    def __init__(self, assistant: Assistant, run: _Run):
        self.assistant, self.run = assistant, run

    def say(self, text: str) -> Spoken:
        self.assistant._emit(EventKind.SAID, text=text)
        return self.assistant.mouth.say(text, interrupted=lambda: not self.run.life.live)


class _CorrectionVoice:
    """The corrector's Speaker: its questions are replies (published, spoken, and handed back to
    whoever answered through the bridge)."""

    def __init__(self, assistant: Assistant, run: _Run):
        self.assistant, self.run = assistant, run

    def say(self, text: str) -> Spoken:
        self.run.bridge.spoke(text)
        self.assistant._emit(EventKind.REPLY, text=text, state=str(State.CORRECTING))
        return self.assistant.mouth.say(text, interrupted=lambda: not self.run.life.live)


def _lost(robot) -> bool:
    """True when the robot has gone away (its token vanished, its state stopped)."""
    if robot is None:
        return False
    try:
        robot.latest()
    except RobotLostError:
        return True
    except TeachbotError:
        return False
    return False


def _graph_json(graph: Graph) -> dict:
    from graph.store import graph_to_dict

    return graph_to_dict(graph)


def _outcome_sentence(run: _Run, trace: Trace, lost: bool = False) -> str:
    name, outcome = run.name, str(trace.outcome)
    if lost:
        return (f"I lost the robot during {name}: {trace.reason}. When it is back, say run "
                f"{name} again.")
    if outcome == "completed":
        return f"I finished {name}."
    if outcome == "shutdown":
        return ""  # the task itself ended with Shutdown: the robot says nothing more (§3.1)
    if outcome == "stopped":
        if run.life.reason is None and "e-stop" in trace.reason:
            return ESTOP_SENTENCE  # nobody said stop: the e-stop did it
        return "I stopped."
    if outcome == "budget":
        return f"I stopped {name}: {trace.reason}."
    return f"I could not finish {name}: {trace.reason}."


def print_events(stream: TextIO | None = None) -> Callable[[Event], None]:
    """A listener that prints the conversation as it happens (heard / robot / step lines). Text
    from users and the robot is printed with control characters escaped (one event, one line)."""

    def listener(event: Event) -> None:
        out = stream or sys.stdout
        d = event.data
        p = printable
        if event.kind is EventKind.HEARD and d.get("text"):
            decoder = f" [{p(d['decoder'])}]" if d.get("decoder") else ""
            print(f"heard ({p(d.get('source'))}){decoder}: {p(d['text'])}", file=out, flush=True)
        elif event.kind is EventKind.REPLY:
            print(f"robot: {p(d['text'])}", file=out, flush=True)
        elif event.kind is EventKind.SAID:
            print(f"robot (say): {p(d['text'])}", file=out, flush=True)
        elif event.kind is EventKind.STEP and d.get("record"):
            r = d["record"]
            what = r.get("action") or r.get("condition") or {}
            kind = what.get("primitive") or what.get("predicate") or ""
            print(f"  [{r['t_start']:8.2f} s] vertex {r['vertex']} {r['type']} {kind} -> "
                  f"{p(r['result'])}", file=out, flush=True)
        elif event.kind is EventKind.OUTCOME:
            print(f"  outcome: {d['outcome']} ({p(d['reason'])})", file=out, flush=True)
        elif event.kind is EventKind.ERROR:
            print(f"teachbot: error: {p(d.get('error'))}", file=out, flush=True)

    return listener
