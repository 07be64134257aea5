"""The daemon's warnings: one line each on stderr, control characters escaped."""

from __future__ import annotations

import sys

from api.assistant import printable


def warn(message: str) -> None:
    print(f"teachbot: warning: {printable(message)}", file=sys.stderr, flush=True)
