"""The project's one small exception tree. Each error carries what the user needs to fix it."""


class TeachbotError(Exception):
    """Base of every error teachbot raises on purpose; the CLI prints it without a traceback."""


class GraphFormatError(TeachbotError):
    """A task file or graph is malformed: names the file, the place in it, and what is allowed."""


class TaskNotFoundError(TeachbotError):
    """A task name or path that is not in the task library."""


class VoiceError(TeachbotError):
    """Base of the errors raised by `voice/`."""


class AudioError(VoiceError):
    """Audio that cannot be read or recorded: a missing, empty, corrupt or non-audio file, or a
    sound device that cannot be opened."""


class ModelNotFoundError(VoiceError):
    """No usable Vosk model: the message lists every place that was tried and how to fix it."""


class JSONFormatError(TeachbotError):
    """Text that is not strict JSON. `place` is where ("vertices[2].action.dx", "" for the
    whole text) and `reason` what is wrong; str() is "place: reason"."""

    def __init__(self, reason: str, place: str = "") -> None:
        super().__init__(f"{place}: {reason}" if place else reason)
        self.reason = reason
        self.place = place


class TaskNameError(TeachbotError):
    """A task name that cannot be a library entry (empty, no letters or digits, too long)."""


class TaskExistsError(TeachbotError):
    """A rename onto a task name that is already taken."""


class BuildError(TeachbotError):
    """A builder call that does not fit the open blocks (e.g. "end" with no block open)."""


class RenderError(TeachbotError):
    """A picture could not be drawn (no Graphviz, unknown output type, dot failed)."""


class ParseError(TeachbotError):
    """A command in the wire format that cannot be read (`Command.from_dict`)."""


class SpeechError(VoiceError):
    """Text-to-speech cannot run at all (no espeak-ng, no pyttsx3) or could not render a text."""


class RobotError(TeachbotError):
    """A robot-side failure: the robot is not there, a reply timed out, a request was refused."""


class MessageError(RobotError):
    """A payload that is not a valid message: names the message, the key and what is allowed."""


class WorldError(RobotError):
    """A world file that cannot be loaded: names the file, the place in it, and what is allowed."""


class RobotLostError(RobotError):
    """The robot went away mid-run: its token vanished, or its state or a reply timed out."""


class AssistantError(TeachbotError):
    """Bad input to the assistant (refused with a clear message), or no assistant answers."""


class LessonError(TeachbotError):
    """An autosaved lesson file that cannot be read or replayed."""


class StorageError(TeachbotError):
    """The disk refused a write the daemon needs (a task, the lesson autosave): says which
    folder and why (read-only, full, no permission)."""


class RunStateError(TeachbotError):
    """A run state change the table does not allow (a bug in the daemon, never user input)."""
