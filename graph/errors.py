"""The project's one small exception tree. Each error carries what the user needs to fix it."""


class TeachbotError(Exception):
    """Base of every error teachbot raises on purpose; the CLI prints it without a traceback."""


class GraphFormatError(TeachbotError):
    """A task file or graph is malformed: names the file, the place in it, and what is allowed."""


class TaskNotFoundError(TeachbotError):
    """A task name or path that is not in the task library."""
