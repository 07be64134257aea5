"""Refused queries are reported as error events at most once a second per key, and every one
is counted (assistant.server.RefusalReports), on a scripted clock and timer."""

from __future__ import annotations

from api.events import ErrorEvent
from assistant.printer import event_line
from assistant.server import RefusalReports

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


def reports():
    events: list[ErrorEvent] = []
    clock, timers = Clock(), Timers()
    return RefusalReports(events.append, 1.0, clock, timers), events, clock, timers


def test_the_first_refusal_is_reported_at_once_and_a_flood_after_it_in_one_event():
    refusals, events, clock, timers = reports()
    refusals.refused(KEY, "instruct: not JSON")
    assert events == [ErrorEvent(key=KEY, error="instruct: not JSON", time=events[0].time)]
    for n in range(41):
        clock.now += 0.01
        refusals.refused(KEY, f"instruct: bad {n}")
    assert len(events) == 1 and len(timers.pending) == 1  # one timer for the whole second
    delay = timers.pending[0][0]
    assert 0.0 < delay <= 1.0
    timers.fire()
    assert len(events) == 2
    assert (events[1].key, events[1].count, events[1].error) == (KEY, 41, "instruct: bad 40")
    assert event_line(events[1]) == f"teachbot: error: 41 queries refused on {KEY}, the last: instruct: bad 40"


def test_a_refusal_a_second_after_the_last_report_is_reported_at_once():
    refusals, events, clock, timers = reports()
    refusals.refused(KEY, "one")
    clock.now += 1.5
    refusals.refused(KEY, "two")
    assert [e.error for e in events] == ["one", "two"] and not timers.pending
    assert all(e.count is None for e in events)


def test_one_refusal_held_is_reported_without_a_count():
    refusals, events, clock, timers = reports()
    refusals.refused(KEY, "one")
    clock.now += 0.2
    refusals.refused(KEY, "two")
    timers.fire()
    assert [(e.error, e.count) for e in events] == [("one", None), ("two", None)]
    assert event_line(events[1]) == "teachbot: error: two"


def test_a_flood_on_one_key_does_not_hold_back_another_keys_first_refusal():
    refusals, events, clock, timers = reports()
    refusals.refused(KEY, "flood")
    refusals.refused(KEY, "flood")
    refusals.refused(OTHER, "stop: 'estop' must be true")
    assert [(e.key, e.error) for e in events] == [(KEY, "flood"), (OTHER, "stop: 'estop' must be true")]


def test_a_sustained_flood_gives_one_report_a_second_and_counts_every_refusal():
    refusals, events, clock, timers = reports()
    sent = 0
    for second in range(5):
        for _ in range(100):
            refusals.refused(KEY, "bad")
            sent += 1
            clock.now += 0.01  # 100 a second
        timers.fire()
    assert len(events) <= 6
    assert sum(e.count or 1 for e in events) == sent


def test_close_reports_what_is_still_counted():
    refusals, events, clock, timers = reports()
    refusals.refused(KEY, "one")
    refusals.refused(KEY, "two")
    refusals.refused(KEY, "three")
    refusals.close()
    assert [(e.error, e.count) for e in events] == [("one", None), ("three", 2)]
    assert not timers.pending


def test_the_count_is_on_the_wire_only_when_there_is_one():
    assert ErrorEvent(key=KEY, error="x").to_dict().keys() == {"kind", "seq", "time", "key", "error"}
    wire = ErrorEvent(key=KEY, error="x", count=3).to_dict()
    assert wire["count"] == 3
    assert ErrorEvent.from_dict(wire) == ErrorEvent(key=KEY, error="x", count=3, time=wire["time"])
    assert ErrorEvent(error="the run failed").to_dict().keys() == {"kind", "seq", "time", "error"}
