"""Push-to-talk on a terminal: the Speak button of §4, for `teachbot listen` and the daemon."""

from __future__ import annotations

import sys


def wait_for_key(prompt: str) -> bool:
    """The push-to-talk button on a terminal (§4's Speak button): block until Enter or Space
    (True), or q / end of input (False). Piped input counts one line as one press."""
    print(prompt, end="", flush=True, file=sys.stderr)
    if not sys.stdin.isatty():
        line = sys.stdin.readline()
        return bool(line) and line.strip().lower() != "q"
    import termios
    import tty

    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        while True:
            key = sys.stdin.read(1)
            if key in ("", "q", "Q", "\x04"):
                return False
            if key in ("\n", "\r", " "):
                return True
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
        print(file=sys.stderr)
