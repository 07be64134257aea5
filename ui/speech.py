"""The robot's voice for the web page's "play replies": a text rendered to WAV bytes by the
same TTS the daemon speaks with (voice/tts.py, espeak-ng through pyttsx3's binding, 22 050 Hz
mono 16-bit), so the page sounds like the robot."""

from __future__ import annotations

import tempfile
from pathlib import Path

from api.assistant import MAX_TEXT_CHARS
from api.errors import AssistantError
from voice.tts import Backend, render_wav, speakable


def speech_wav(text: str, backend: Backend = Backend.PYTTSX3) -> bytes:
    """The WAV bytes of `text` said by the robot's voice. AssistantError for a text with
    nothing to say or over MAX_TEXT_CHARS (the API's limit on what is sent); SpeechError when
    the TTS fails."""
    if len(text) > MAX_TEXT_CHARS:
        raise AssistantError(f"speech: the text is {len(text)} characters long; at most "
                             f"{MAX_TEXT_CHARS} are allowed")
    if not speakable(text):
        raise AssistantError("speech: the text has nothing to say; give ?text=WORDS")
    with tempfile.TemporaryDirectory(prefix="teachbot-ui-tts-") as scratch:
        path = Path(scratch) / "speech.wav"
        render_wav(text, path, backend)
        return path.read_bytes()
