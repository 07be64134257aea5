"""The Say primitive (§3.4): the robot speaks through text-to-speech, and can render WAV files.

The design card's TTS is pyttsx3 with the espeak-ng engine. pyttsx3 2.99's espeak driver drops
the last audio buffer of every utterance (a 2.1 s sentence came out 0.9 s long) and plays through
`aplay`, which Debian's espeak-ng set-up does not have, so by default we drive the same espeak-ng
engine through its command line (`espeak-ng -w FILE` for WAVs, plain `espeak-ng` for the audio
device). `--tts pyttsx3` selects pyttsx3 for whoever has a working one.

Without an audio device, speaking does not fail: the first failure prints one warning and the
speaker goes on with WAV files only (`--say-to DIR`), or silently when there is no DIR.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from graph.errors import TeachbotError

ESPEAK = "espeak-ng"
VOICE = "en-us"
WORDS_PER_MINUTE = 160  # a little slower than espeak's default 175, clearer for Vosk and people


class SpeechError(TeachbotError):
    """Text-to-speech cannot run at all (no espeak-ng, and no pyttsx3)."""


@dataclass(frozen=True)
class Utterance:
    """One sentence the robot said, and the WAV it was rendered to (if any)."""

    text: str
    wav: Path | None = None
    played: bool = False  # went to the audio device


class Speaker(Protocol):
    def say(self, text: str) -> Utterance:
        """Speak `text` (blocking until done); never raises for a missing audio device."""


def _slug(text: str, limit: int = 40) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")[:limit] or "say"


class TextToSpeech:
    """espeak-ng (default) or pyttsx3 to the audio device and/or WAV files in `say_to`.

    device: True (or None) speaks aloud, falling back to WAV-only with one warning when there is
    no audio device; False never tries (`--no-speaker`).
    """

    def __init__(self, say_to: Path | None = None, device: bool | None = True,
                 backend: str = "espeak-ng", warn=None):
        self.say_to = Path(say_to) if say_to else None
        self.device = device
        self.backend = backend
        self._count = 0
        self._lock = threading.Lock()  # the daemon may speak from several threads
        self._warn = warn or (lambda message: print(f"teachbot: warning: {message}", file=sys.stderr))
        if backend == "espeak-ng" and shutil.which(ESPEAK) is None:
            raise SpeechError("espeak-ng is not installed (apt-get install espeak-ng)")
        if backend not in ("espeak-ng", "pyttsx3"):
            raise SpeechError(f"unknown TTS backend {backend!r}; choose espeak-ng or pyttsx3")
        if self.say_to:
            self.say_to.mkdir(parents=True, exist_ok=True)

    def say(self, text: str) -> Utterance:
        with self._lock:
            self._count += 1
            wav = None
            if self.say_to is not None:
                wav = self.say_to / f"{self._count:03d}-{_slug(text)}.wav"
                self._render(text, wav)
            played = False
            if self.device is not False:
                played = self._play(text)
                if not played:
                    self.device = False
                    self._warn("no audio device for speech; " +
                               ("going on with WAV files only" if self.say_to else
                                "going on silently (use --say-to DIR for WAV files)"))
            return Utterance(text, wav, played)

    def _render(self, text: str, wav: Path) -> None:
        tmp = wav.with_suffix(".part.wav")
        if self.backend == "pyttsx3":
            import pyttsx3

            engine = pyttsx3.init("espeak")
            engine.save_to_file(text, str(tmp))
            engine.runAndWait()
        else:
            result = subprocess.run([ESPEAK, "-v", VOICE, "-s", str(WORDS_PER_MINUTE), "-w", str(tmp),
                                     "--", text], capture_output=True, text=True, timeout=60)
            if result.returncode != 0:
                raise SpeechError(f"espeak-ng could not render {text!r}: {result.stderr.strip()}")
        tmp.replace(wav)

    def _play(self, text: str) -> bool:
        try:
            if self.backend == "pyttsx3":
                import pyttsx3

                engine = pyttsx3.init("espeak")
                engine.say(text)
                engine.runAndWait()
                return True
            result = subprocess.run([ESPEAK, "-v", VOICE, "-s", str(WORDS_PER_MINUTE), "--", text],
                                    capture_output=True, text=True, timeout=120)
        except (OSError, RuntimeError, subprocess.TimeoutExpired):
            return False
        # espeak-ng exits 0 even when it cannot open the audio device; it says so on stderr.
        return result.returncode == 0 and "error" not in result.stderr.lower()


@dataclass
class PrintingSpeaker:
    """Prints each sentence as `robot: ...` and passes it on to another speaker (or none)."""

    inner: Speaker | None = None
    stream: object = None

    def say(self, text: str) -> Utterance:
        print(f"robot: {text}", file=self.stream or sys.stdout, flush=True)
        return self.inner.say(text) if self.inner else Utterance(text)
