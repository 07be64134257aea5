"""Correction mode's bridge (§3.5, Figure 7): the run thread's corrector asks and speaks, the
conversation hands in the user's answers from the same inputs as everything else."""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import TYPE_CHECKING, Callable

from api.assistant import State
from api.events import ReplyEvent
from assistant.mouth import POLL_S
from executor.speech import Spoken

if TYPE_CHECKING:
    from assistant.conversation import Assistant
    from assistant.runs import Run


class Bridge:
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


class ReviewingCorrector:
    """The Corrector, plus a turn boundary when its review is over (the action starts)."""

    def __init__(self, inner, bridge: Bridge):
        self.inner, self.bridge = inner, bridge

    def review(self, vertex):
        try:
            return self.inner.review(vertex)
        finally:
            self.bridge.boundary()


class CorrectionVoice:
    """The corrector's Speaker: its questions are replies (published, spoken, and handed back to
    whoever answered through the bridge)."""

    def __init__(self, assistant: "Assistant", run: "Run"):
        self.assistant, self.run = assistant, run

    def say(self, text: str) -> Spoken:
        self.run.bridge.spoke(text)
        self.assistant.emit(ReplyEvent(text=text, state=State.CORRECTING))
        return self.assistant.mouth.say(text, interrupted=lambda: not self.run.life.live)
