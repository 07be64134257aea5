"""Where the user's answers come from in correction mode (§3.5, §5.3): one utterance at a time.

`UtteranceSource` is the seam the daemon implements with push-to-talk, WAV replay or
zenoh text; here the sources are the terminal (stdin) and a scripted list (`--answers`).
`next_utterance()` returns None when the source has nothing more to say (end of file, end of
the script): correction mode then ends the run as `stopped`, because a robot should not go on
without the answers it asked for.
"""

from __future__ import annotations

import sys
from collections import deque
from typing import Iterable, Protocol, TextIO


class UtteranceSource(Protocol):
    def next_utterance(self, prompt: str) -> str | None:
        """The user's next utterance after the robot's `prompt`, or None when there is none."""


class ScriptedAnswers:
    """A fixed list of answers, in order (tests, `--answers "revert" "forward 6 meters" ...`)."""

    def __init__(self, answers: Iterable[str]):
        self._answers = deque(answers)
        self.heard: list[str] = []

    def next_utterance(self, prompt: str) -> str | None:
        if not self._answers:
            return None
        answer = self._answers.popleft()
        self.heard.append(answer)
        return answer

    def take_if(self, fits) -> str | None:
        """The next answer if `fits` it (scripted answers are all said already), taken; else None."""
        if self._answers and fits(self._answers[0]):
            return self.next_utterance("")
        return None

    @property
    def remaining(self) -> int:
        return len(self._answers)


class StdinAnswers:
    """Reads one line per answer from a text stream (the terminal by default)."""

    def __init__(self, stream: TextIO | None = None, echo: TextIO | None = None):
        self._stream = stream or sys.stdin
        self._echo = echo or sys.stdout

    def next_utterance(self, prompt: str) -> str | None:
        if self._stream.isatty():
            print("you: ", end="", file=self._echo, flush=True)
        line = self._stream.readline()
        if not line:
            return None
        return line.strip()
