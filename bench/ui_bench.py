"""Benchmark of the web page in headless Chromium: push-to-talk through the browser's
microphone, events reaching the page, and the camera's frame rate in the page.

Real processes, as in the browser tests (tests/ui_fixtures.py `open_stack`): `python -m cli
sim` (empty world), `teachbot daemon` (with the recogniser), `teachbot ui`, and Chromium whose
fake microphone plays a Figure 5 fixture ("Turn left") once per push. Each push holds the page's
button for the fixture's length plus --hold-extra seconds, as a user who lets go a little after
speaking; one push before them opens the page's audio (AudioContext, worklet) and is not
counted. It prints:

- end of speech → reply shown in the page: from the moment the page received the last voiced
  block of the recording (its own clock) to the moment the reply is in the conversation; and
  from the release of the button to the reply shown (p50, p95, max; ms);
- event → page: from an assistant event's `time` (the daemon's clock, the same host) to the
  moment the page shows it (every event shown during the bench);
- camera frames/s in the page: frames shown over --fps-window seconds, with the robot still and
  while it runs the task taught by the pushes (turning).

    .venv/bin/python bench/ui_bench.py [--pushes 10] [--hold-extra 0.5] [--fps-window 10]
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO))

from percentiles import percentile  # noqa: E402  (bench/percentiles.py)
from ui_fixtures import fixture_seconds, open_stack  # noqa: E402  (tests/ui_fixtures.py)

FIXTURE = "clean/fig5_04__en-us_180.flac"  # "Turn left"
REPLY = "I will turn left for 90 degrees."


def frames_per_second(browser, window_s: float) -> float:
    start, t0 = browser.measured()["frames"], time.monotonic()
    time.sleep(window_s)
    return (browser.measured()["frames"] - start) / (time.monotonic() - t0)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pushes", type=int, default=10)
    parser.add_argument("--hold-extra", type=float, default=0.5,
                        help="seconds the button is held after the fixture's end")
    parser.add_argument("--fps-window", type=float, default=10.0)
    args = parser.parse_args()
    # SIGTERM ends the bench through its clean-up, which stops the processes it started
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))

    started = time.monotonic()
    with open_stack(world="empty", microphone=FIXTURE) as stack:
        browser = stack.browser
        browser.wait(lambda: browser.js("return document.body.dataset.assistant === 'up' && "
                                        "document.body.dataset.robot === 'up'"), what="the system up")
        hold_s = fixture_seconds(FIXTURE) + args.hold_extra
        for push in range(args.pushes + 1):  # the first opens the page's audio: not counted
            before = len(browser.measured()["pushes"])
            browser.hold("#ptt", hold_s)
            browser.wait(lambda: len(browser.measured()["pushes"]) > before, what="the push's reply")
            last = browser.measured()["pushes"][-1]
            if last["reply"] is None or REPLY not in last["reply"]:
                print(f"push {push}: unexpected reply {last['reply']!r} (heard {last['transcript']!r}; "
                      f"recorded {last['seconds']:.2f} s, the microphone opened "
                      f"{last['opened'] - last['press']} ms after the press)")
        pushes = browser.measured()["pushes"][1:]
        speech_ms = [p["replyShown"] - p["speechEnd"] for p in pushes if p["speechEnd"] is not None]
        release_ms = [p["replyShown"] - p["release"] for p in pushes]

        still_fps = frames_per_second(browser, args.fps_window)
        browser.type("stop")
        browser.type("run it")
        browser.wait(lambda: "moving" in browser.text("#robot-state"), what="the run to start")
        running_fps = frames_per_second(browser, args.fps_window)
        browser.type("stop")
        event_ms = [(e["shown"] - e["time"]) * 1000 for e in browser.measured()["events"]
                    if e["time"] is not None]

    print(f"ui bench: {len(pushes)} pushes of {FIXTURE} held {hold_s:.2f} s, "
          f"{len(event_ms)} events, {time.monotonic() - started:.0f} s in all")
    print(f"{'measure':46s} {'p50':>8s} {'p95':>8s} {'max':>8s}")
    for label, values in (("end of speech -> reply shown (ms)", speech_ms),
                          ("release -> reply shown (ms)", release_ms),
                          ("event -> page (ms)", event_ms)):
        print(f"{label:46s} {percentile(values, 0.5):8.1f} {percentile(values, 0.95):8.1f} "
              f"{max(values, default=float('nan')):8.1f}")
    print(f"{'camera frames/s in the page, robot still':46s} {still_fps:8.1f}")
    print(f"{'camera frames/s in the page, robot turning':46s} {running_fps:8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
