"""Autosave of the lesson being taught ("state is never lost").

The dialogue's builder is event-sourced (graph/builder.py), so the lesson is persisted the same
way: as the list of utterances that changed it (each confirmed step, an undo, a save that named
the task, the final stop; a step amended by a fragment is its whole text, in the place of the
step it amended), written atomically (graph.store.atomic_write) after every one. A
`load NAME` step keeps the graph it loaded, so resuming rebuilds exactly what was taught even if
the library task has changed since. On restart, `resume()` replays the steps into a fresh
`nlu.dialogue.Dialogue` and the daemon says so.

File: `<state dir>/lessons/<assistant>.json`,
    {"format": "teachbot-lesson", "version": 1, "assistant": NAME, "started": EPOCH_S,
     "steps": [{"text": "forward 5 meters", "kind": "action", "reply": "I will ...",
                "loaded": TASK_JSON|null}, ...]}
The state dir is `--state DIR`, else $TEACHBOT_STATE, else ${XDG_STATE_HOME:-~/.local/state}/teachbot.
A lesson that ended and was saved to the library is removed; one that ended unsaved is kept, so
"save NAME" still works after a restart. A file that cannot be resumed is set aside (renamed
`<assistant>.unreadable-<epoch s>.json`), never deleted. When the disk refuses a write (read-only,
full), the steps stay in memory and the next write that succeeds holds them all.
"""

from __future__ import annotations

import errno
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

from api.errors import LessonError, StorageError
from graph.store import atomic_write, clean_stale_temps, graph_from_dict, graph_to_dict

LESSON_FORMAT = "teachbot-lesson"
LESSON_VERSION = 1


def why_not_written(error: OSError, folder: Path, what: str) -> str:
    """A user's sentence for an OSError met writing in `folder` ("the task folder ... is
    read-only")."""
    if error.errno == errno.EROFS:
        return f"the {what} folder {folder} is read-only"
    if error.errno in (errno.ENOSPC, errno.EDQUOT):
        return f"the disk holding the {what} folder {folder} is full"
    if error.errno in (errno.EACCES, errno.EPERM):
        return f"I have no permission to write in the {what} folder {folder}"
    if error.errno in (errno.ENOTDIR, errno.EEXIST):
        return f"the {what} folder {folder} is not a folder"
    return f"the {what} folder {folder} cannot be written ({error.strerror or error})"


def valid_unicode(text: str) -> str:
    """`text` with each lone surrogate (which no UTF-8 file can hold) replaced by U+FFFD."""
    return text.encode("utf-16", "surrogatepass").decode("utf-16", "replace")


def default_state_dir() -> Path:
    """$TEACHBOT_STATE, else ${XDG_STATE_HOME:-~/.local/state}/teachbot."""
    if os.environ.get("TEACHBOT_STATE"):
        return Path(os.environ["TEACHBOT_STATE"]).expanduser()
    base = os.environ.get("XDG_STATE_HOME")
    root = Path(base) if base and os.path.isabs(base) else Path.home() / ".local" / "state"
    return root / "teachbot"


@dataclass(frozen=True)
class LessonStep:
    """One recorded utterance of the lesson."""

    text: str
    kind: str
    reply: str
    loaded: dict | None = None  # for "load NAME": the task JSON that was appended

    def to_dict(self) -> dict:
        return {"text": self.text, "kind": self.kind, "reply": self.reply, "loaded": self.loaded}

    @classmethod
    def from_dict(cls, data, place: str) -> "LessonStep":
        if not isinstance(data, dict) or not isinstance(data.get("text"), str) or \
                not isinstance(data.get("kind"), str):
            raise LessonError(f"{place}: expected {{\"text\": str, \"kind\": str, ...}}")
        loaded = data.get("loaded")
        if loaded is not None:
            graph_from_dict(loaded, f"{place}.loaded")  # validated now, used on replay
        return cls(valid_unicode(data["text"]), data["kind"],
                   valid_unicode(str(data.get("reply", ""))), loaded)


class _PinnedLibrary:
    """The task library as it was during the lesson, for replay: `load` returns the recorded
    graph, `save` writes nothing (the real save happened when the step was taught)."""

    def __init__(self, library, steps: list[LessonStep]):
        self._library = library
        self._loaded = [s for s in steps if s.loaded is not None]

    def load(self, name: str):
        step = self._loaded.pop(0)
        return graph_from_dict(step.loaded, f"lesson: load {name}")

    def save(self, name: str, graph):
        return self._library.path(name) if self._library is not None else Path(name)

    def __getattr__(self, attr):
        return getattr(self._library, attr)


class Lesson:
    """The autosave file of one assistant's lesson."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.steps: list[LessonStep] = []
        self.started = time.time()
        clean_stale_temps(self.path.parent)  # what a daemon killed mid-write left behind

    @classmethod
    def for_assistant(cls, name: str, state_dir: Path | None = None) -> "Lesson":
        return cls(Path(state_dir or default_state_dir()) / "lessons" / f"{name}.json")

    # -- writing ------------------------------------------------------------------------------
    def record(self, text: str, turn, loaded=None) -> None:
        """Append one step (a Turn that changed the lesson or named it) and save at once.
        StorageError when the disk refuses: the step is kept in memory all the same.

        A step taught from other words than `text` (a continuation: the whole step; a
        did-you-mean answer: the option chosen) is recorded by those words, and an amended
        step replaces the step it amends, so the lesson replays to the same graph."""
        kind = str(turn.command.kind) if turn.command.kind is not None else "unknown"
        taught = getattr(turn, "taught_text", None) or text
        step = LessonStep(valid_unicode(taught), kind, valid_unicode(turn.reply),
                          graph_to_dict(loaded) if loaded is not None else None)
        if getattr(turn, "amended", False) and self.steps:
            self.steps[-1] = step
        else:
            self.steps.append(step)
        self._write()

    def clear(self) -> None:
        """The lesson is over (saved) or a new one starts: forget the old steps. StorageError
        when the old file cannot be removed (it is then emptied on the next write)."""
        self.steps = []
        self.started = time.time()
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass
        except OSError as error:
            raise StorageError(f"cannot remove the old lesson: "
                               f"{why_not_written(error, self.path.parent, 'lesson')}") from None

    def set_aside(self) -> Path | None:
        """Rename an unreadable lesson file out of the way (kept for the user); its new path."""
        self.steps = []
        aside = self.path.with_name(f"{self.path.stem}.unreadable-{int(time.time())}.json")
        try:
            os.replace(self.path, aside)
        except FileNotFoundError:
            return None
        except OSError as error:
            raise StorageError(f"cannot set the unreadable lesson aside: "
                               f"{why_not_written(error, self.path.parent, 'lesson')}") from None
        return aside

    def _write(self) -> None:
        data = {"format": LESSON_FORMAT, "version": LESSON_VERSION,
                "assistant": self.path.stem, "started": self.started,
                "steps": [s.to_dict() for s in self.steps]}
        try:
            atomic_write(self.path, (json.dumps(data, indent=1) + "\n").encode())
        except OSError as error:
            raise StorageError(f"I could not autosave the lesson: "
                               f"{why_not_written(error, self.path.parent, 'lesson')}") from None

    # -- reading ------------------------------------------------------------------------------
    def read(self) -> list[LessonStep]:
        """The steps in the file (empty when there is none); LessonError if it is unreadable."""
        try:
            raw = self.path.read_bytes()
        except FileNotFoundError:
            return []
        except OSError as error:
            raise LessonError(f"{self.path}: cannot read: {error.strerror}") from None
        try:
            data = json.loads(raw)  # our own file; lone surrogates of older files become U+FFFD below
        except ValueError as error:
            raise LessonError(f"{self.path}: not JSON ({error})") from None
        if not isinstance(data, dict) or data.get("format") != LESSON_FORMAT:
            raise LessonError(f"{self.path}: not a teachbot lesson file")
        if not isinstance(data.get("version"), int) or data["version"] > LESSON_VERSION:
            raise LessonError(f"{self.path}: lesson version {data.get('version')!r} is newer "
                              f"than this teachbot reads ({LESSON_VERSION})")
        steps = data.get("steps")
        if not isinstance(steps, list):
            raise LessonError(f"{self.path}: 'steps' must be a list")
        self.started = float(data.get("started") or time.time())
        return [LessonStep.from_dict(s, f"{self.path}: steps[{i}]") for i, s in enumerate(steps)]

    def resume(self, library):
        """Replay the saved steps into a new Dialogue: (dialogue, steps) or (None, []) when
        there is no lesson. The dialogue ends up using `library` for later saves and loads."""
        from nlu.dialogue import Dialogue

        steps = self.read()
        if not steps:
            return None, []
        dialogue = Dialogue(_PinnedLibrary(library, steps))
        for index, step in enumerate(steps):
            turn = dialogue.hear(step.text)
            if not (turn.changed or turn.saved or turn.done):
                raise LessonError(f"{self.path}: step {index} ({step.text!r}) does not replay "
                                  f"(the dialogue answered {turn.reply!r})")
        dialogue.library = library
        self.steps = steps
        return dialogue, steps
