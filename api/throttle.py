"""Reports of one kind, at most one a second per key, none uncounted.

The robot process logs bad messages and the daemon publishes refused queries through a
`Throttle`: a flood of them is still handled one by one, while the log or the event stream gets
one report a second per key. The first one on a key is reported at once; those that follow within
the second are counted, and one report (the last one's text and how many it stands for) follows
when the second is up, or at `close()`.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Callable

REPORT_EVERY_S = 1.0


class Throttle:
    """`throttle(key, text)` calls `report(key, text, count)` at most once a `interval_s` per key
    (`count`: how many texts the report stands for; `text`: the last of them)."""

    def __init__(self, report: Callable[[str, str, int], None], interval_s: float = REPORT_EVERY_S,
                 clock: Callable[[], float] = time.monotonic, timer=threading.Timer):
        self._report, self._interval, self._clock, self._timer = report, interval_s, clock, timer
        self._lock = threading.Lock()
        self._last: dict[str, float] = {}  # key -> when its last report went out
        self._held: dict[str, tuple[int, str]] = {}  # key -> (texts counted, the last one)
        self._timers: dict = {}

    def __call__(self, key: str, text: str) -> None:
        with self._lock:
            wait = self._last.get(key, -math.inf) + self._interval - self._clock()
            if key not in self._held and wait <= 0:
                self._last[key] = self._clock()
            else:
                count, _ = self._held.get(key, (0, text))
                self._held[key] = (count + 1, text)
                if key not in self._timers:
                    timer = self._timer(max(wait, 0.0), self.flush, args=(key,))
                    timer.daemon = True
                    self._timers[key] = timer
                    timer.start()
                return
        self._report(key, text, 1)

    def flush(self, key: str) -> None:
        """Report what was counted on `key` since its last report (the timer calls this)."""
        with self._lock:
            self._timers.pop(key, None)
            count, text = self._held.pop(key, (0, ""))
            if not count:
                return
            self._last[key] = self._clock()
        self._report(key, text, count)

    def close(self) -> None:
        """Report everything still counted, now."""
        with self._lock:
            timers, self._timers = list(self._timers.items()), {}
        for key, timer in timers:
            timer.cancel()
            self.flush(key)
