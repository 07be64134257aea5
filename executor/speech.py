"""The executor's speaker seam for the Say primitive (§3.4) and the robot's spoken questions in
correction mode (§3.5): a `Speaker` Protocol the runner, the corrector and the daemon speak
through, and its implementations.

- `TextToSpeech` is the real one, `voice.tts.TextToSpeech` (pyttsx3 with espeak-ng rendering
  WAVs, played through PortAudio; `backend="espeak-ng"` renders with the espeak-ng command line
  instead). It lives in voice/ because only voice/ touches sound devices; it is re-exported
  here so the executor's callers import one module.
- `PrintingSpeaker` prints each sentence (`robot: ...`) and hands it on to another speaker.
- Unit tests use scripted speakers of their own (tests/executor_fixtures.py).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Protocol

from api.errors import SpeechError
from voice.tts import Backend, Spoken, TextToSpeech

__all__ = ["Backend", "PrintingSpeaker", "Speaker", "SpeechError", "Spoken", "TextToSpeech"]


class Speaker(Protocol):
    def say(self, text: str) -> Spoken:
        """Speak `text` (blocking until done); never raises for a missing audio device."""


@dataclass
class PrintingSpeaker:
    """Prints each sentence as `robot: ...` and passes it on to another speaker (or none)."""

    inner: Speaker | None = None
    stream: object = None

    def say(self, text: str) -> Spoken:
        print(f"robot: {text}", file=self.stream or sys.stdout, flush=True)
        return self.inner.say(text) if self.inner else Spoken(text)
