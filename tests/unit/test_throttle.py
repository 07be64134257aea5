"""Reports at most once a second per key, every one counted (api.throttle.Throttle, as the daemon
reports refused queries and the robot process logs bad messages), on a scripted clock and timer;
and the error event and terminal line of a counted report."""

from __future__ import annotations

from api.events import ErrorEvent
from api.throttle import Throttle
from assistant.printer import event_line

KEY = "teachbot/assistant/teachbot/instruct"
OTHER = "teachbot/assistant/teachbot/stop"


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


class Timers:
    """threading.Timer's shape; each started timer waits here until `fire()`."""

    def __init__(self) -> None:
        self.pending: list = []

    def __call__(self, delay, function, args=()):
        timers = self

        class Timer:
            daemon = False

            def start(self):
                timers.pending.append((delay, function, args, self))

            def cancel(self):
                timers.pending = [p for p in timers.pending if p[3] is not self]

        return Timer()

    def fire(self) -> None:
        pending, self.pending = self.pending, []
        for _, function, args, _ in pending:
            function(*args)


class Report:
    """What one report said: `key`, `error` (the last text) and `count` (None when one)."""

    def __init__(self, key: str, error: str, count: int) -> None:
        self.key, self.error, self.count = key, error, count if count > 1 else None


def reports():
    events: list[Report] = []
    clock, timers = Clock(), Timers()
    throttle = Throttle(lambda *report: events.append(Report(*report)), 1.0, clock, timers)
    return throttle, events, clock, timers


def test_the_first_refusal_is_reported_at_once_and_a_flood_after_it_in_one_event():
    throttle, events, clock, timers = reports()
    throttle(KEY, "instruct: not JSON")
    assert [(e.key, e.error, e.count) for e in events] == [(KEY, "instruct: not JSON", None)]
    for n in range(41):
        clock.now += 0.01
        throttle(KEY, f"instruct: bad {n}")
    assert len(events) == 1 and len(timers.pending) == 1  # one timer for the whole second
    delay = timers.pending[0][0]
    assert 0.0 < delay <= 1.0
    timers.fire()
    assert len(events) == 2
    assert (events[1].key, events[1].count, events[1].error) == (KEY, 41, "instruct: bad 40")


def test_a_refusal_a_second_after_the_last_report_is_reported_at_once():
    throttle, events, clock, timers = reports()
    throttle(KEY, "one")
    clock.now += 1.5
    throttle(KEY, "two")
    assert [e.error for e in events] == ["one", "two"] and not timers.pending
    assert all(e.count is None for e in events)


def test_one_refusal_held_is_reported_without_a_count():
    throttle, events, clock, timers = reports()
    throttle(KEY, "one")
    clock.now += 0.2
    throttle(KEY, "two")
    timers.fire()
    assert [(e.error, e.count) for e in events] == [("one", None), ("two", None)]


def test_a_flood_on_one_key_does_not_hold_back_another_keys_first_refusal():
    throttle, events, clock, timers = reports()
    throttle(KEY, "flood")
    throttle(KEY, "flood")
    throttle(OTHER, "stop: 'estop' must be true")
    assert [(e.key, e.error) for e in events] == [(KEY, "flood"), (OTHER, "stop: 'estop' must be true")]


def test_a_sustained_flood_gives_one_report_a_second_and_counts_every_refusal():
    throttle, events, clock, timers = reports()
    sent = 0
    for second in range(5):
        for _ in range(100):
            throttle(KEY, "bad")
            sent += 1
            clock.now += 0.01  # 100 a second
        timers.fire()
    assert len(events) <= 6
    assert sum(e.count or 1 for e in events) == sent


def test_close_reports_what_is_still_counted():
    throttle, events, clock, timers = reports()
    throttle(KEY, "one")
    throttle(KEY, "two")
    throttle(KEY, "three")
    throttle.close()
    assert [(e.error, e.count) for e in events] == [("one", None), ("three", 2)]
    assert not timers.pending


def test_a_counted_refusal_is_one_error_event_and_one_terminal_line():
    event = ErrorEvent(key=KEY, error="instruct: bad 40", count=41)
    assert event_line(event) == f"teachbot: error: 41 queries refused on {KEY}, the last: instruct: bad 40"
    assert event_line(ErrorEvent(key=KEY, error="two")) == "teachbot: error: two"


def test_the_count_is_on_the_wire_only_when_there_is_one():
    assert ErrorEvent(key=KEY, error="x").to_dict().keys() == {"kind", "seq", "time", "key", "error"}
    wire = ErrorEvent(key=KEY, error="x", count=3).to_dict()
    assert wire["count"] == 3
    assert ErrorEvent.from_dict(wire) == ErrorEvent(key=KEY, error="x", count=3, time=wire["time"])
    assert ErrorEvent(error="the run failed").to_dict().keys() == {"kind", "seq", "time", "error"}
