"""The Sensing primitive (§3.4, §4): what the robot currently sees, and whether a condition holds.

The executor reads only the robot's `landmarks` stream (perception: ArUco detections in the base
frame), never ground truth. A `Perception` keeps a short window of the latest frames so that a
single missed detection does not flip a condition, as the paper's 30 Hz AR-tag callback would.

Thresholds:
- "visible" in a Conditional: the landmark was seen in at least one of the last
  `VISIBLE_WINDOW_FRAMES` = 5 frames, which at the sim's 30 Hz is the last ~0.17 s of sim time;
  a Conditional waits for that many fresh frames taken after it starts, so it is judged on what
  the robot sees now, not during the motion before.
- distance in a Conditional: holds when distance <= value + `DISTANCE_TOLERANCE_M` (5 cm).
- angle in a Conditional: holds when | |bearing| - value | <= `ANGLE_TOLERANCE_RAD` (5°).
- facing in a Conditional: holds when |bearing| <= `FACING_TOLERANCE_RAD` (5°).
Closed-loop actions (closed_loop.py) stop on tighter thresholds of their own.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from api.robot import LandmarkObservation, Landmarks
from graph.vertices import Condition, Predicate

Frame = Landmarks  # one `landmarks` message: sim time t and every landmark in that camera frame
Sighting = LandmarkObservation

VISIBLE_WINDOW_FRAMES = 5
DISTANCE_TOLERANCE_M = 0.05
ANGLE_TOLERANCE_RAD = math.radians(5.0)
FACING_TOLERANCE_RAD = math.radians(5.0)


@dataclass
class Perception:
    """A sliding window of the latest frames (newest last)."""

    window: int = VISIBLE_WINDOW_FRAMES
    frames: deque = field(default_factory=deque)

    def add(self, frame: Frame) -> None:
        self.frames.append(frame)
        while len(self.frames) > self.window:
            self.frames.popleft()

    @property
    def latest(self) -> Frame | None:
        return self.frames[-1] if self.frames else None

    def seen_now(self, landmark: int) -> Sighting | None:
        """The landmark in the newest frame, or None."""
        return self.latest.get(landmark) if self.frames else None

    def recent(self, landmark: int) -> Sighting | None:
        """The newest sighting of the landmark within the window, or None."""
        for frame in reversed(self.frames):
            s = frame.get(landmark)
            if s is not None:
                return s
        return None


def holds(condition: Condition, perception: Perception) -> bool:
    """Evaluate a Conditional's condition on current perception, with the documented tolerances."""
    s = perception.recent(condition.landmark)
    if condition.predicate == Predicate.VISIBLE:
        result = s is not None
    elif s is None:
        result = False  # a distance or angle of a landmark not seen cannot hold
    elif condition.predicate == Predicate.DISTANCE:
        result = s.distance <= float(condition.value) + DISTANCE_TOLERANCE_M
    elif condition.predicate == Predicate.ANGLE:
        result = abs(abs(s.bearing) - abs(float(condition.value))) <= ANGLE_TOLERANCE_RAD
    elif condition.predicate == Predicate.FACING:
        result = abs(s.bearing) <= FACING_TOLERANCE_RAD
    else:  # pragma: no cover - Predicate is closed
        raise ValueError(f"unknown predicate {condition.predicate!r}")
    return result != condition.negate


def snapshot(perception: Perception) -> Perception:
    """An independent copy (frames are frozen, so copying the window is enough)."""
    return Perception(perception.window, deque(perception.frames))
