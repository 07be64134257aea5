"""The robot's mouth: the daemon's replies and Say actions spoken by TTS on one worker thread.

While the robot speaks, `Mouth.busy` is true and the microphone loop drops what it records (the
robot's own voice must not become a command).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

from assistant import log
from executor.speech import Speaker, Spoken

SPEECH_GUARD_S = 0.3  # audio recorded up to this long after the robot stops speaking is dropped
RENEW_AFTER_FAILURES = 3  # sentences failed in a row after which the Mouth makes a new speaker
MAX_WAITING_REPLIES = 8  # replies waiting to be spoken beyond this: the oldest are dropped
POLL_S = 0.02  # wall s between checks of a waiting say() for a stop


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
        self._warn = warn or log.warn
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
