"""The task library as the conversation uses it (graph.store.TaskLibrary, with the disk's
refusals said in words)."""

from __future__ import annotations

from assistant.lesson import StorageError, why_not_written
from graph.vertices import Graph


class GuardedLibrary:
    """A save the disk refuses (read-only, full) raises StorageError naming the folder and why,
    which the dialogue answers ("I could not save the task: the task folder ... is read-only"),
    and nothing taught changes."""

    def __init__(self, library):
        self._library = library

    def save(self, name: str, graph: Graph):
        try:
            return self._library.save(name, graph)
        except OSError as error:
            raise StorageError(why_not_written(error, self._library.root, "task")) from None

    def __getattr__(self, attr):
        return getattr(self._library, attr)
