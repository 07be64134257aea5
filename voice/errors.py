"""The voice package's errors, part of the project's one exception tree (`graph.errors`).

Each carries what the user needs to fix it: the file, what was tried, what is allowed. An
utterance that was heard but not understood is *not* an error: it is a `Heard` value whose
command says `understood: false` (STYLE.md: an expected outcome is a value).
"""

from __future__ import annotations

from graph.errors import TeachbotError


class VoiceError(TeachbotError):
    """Base of the errors raised by `voice/`."""


class AudioError(VoiceError):
    """Audio that cannot be read or recorded: a missing, empty, corrupt or non-audio file, or a
    sound device that cannot be opened."""


class ModelNotFoundError(VoiceError):
    """No usable Vosk model: the message lists every place that was tried and how to fix it."""
