"""The robot's camera for the web page: frames polled from the robot's `camera` key, each with
the landmarks the project's detector (sim/perception.py `LandmarkDetector`, ArUco) finds in it
boxed and numbered, re-encoded as JPEG and fanned out to the page's `/ws/camera` clients.

The box is the detected marker pose projected back into the frame through the same pinhole
model the detector used (sim/camera.py `CameraModel.project`), so it is drawn where the
detector saw the marker's corners. The frame's size gives the model; the field of view is the
sim's default. Polling runs only while someone watches, at up to RATE_HZ.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

import cv2
import numpy as np

from api import robot as api
from api.errors import RobotError
from api.robot import LandmarkObservation
from sim.camera import CameraModel
from sim.perception import MARKER_SIZE_M, LandmarkDetector
from ui.hub import Hub

RATE_HZ = 20.0  # frames asked for per second (the sim renders 30)
IN_FLIGHT = 3  # camera queries open at once
QUERY_TIMEOUT_S = 2.0
JPEG_QUALITY = 85
BOX_COLOUR = (40, 220, 40)  # BGR
LABEL_COLOUR = (255, 255, 255)


def rotation(pose) -> np.ndarray:
    """The 3x3 rotation of a unit quaternion pose (qx, qy, qz, qw)."""
    x, y, z, w = pose.qx, pose.qy, pose.qz, pose.qw
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def marker_corners(camera: CameraModel, landmark: LandmarkObservation,
                   size_m: float = MARKER_SIZE_M) -> np.ndarray | None:
    """The image corners (4 x 2 pixels) of a detected marker, from its base-frame pose; None
    when a corner is behind the camera."""
    half = size_m / 2
    square = np.array([[-half, half, 0], [half, half, 0], [half, -half, 0], [-half, -half, 0]])
    pose = landmark.pose
    points = square @ rotation(pose).T + np.array([pose.x, pose.y, pose.z])
    pixels, depth = camera.project(points)
    if not np.all(depth > 0) or not np.all(np.isfinite(pixels)):
        return None
    return pixels


class Annotator:
    """Detects the landmarks in a JPEG frame and draws them boxed and numbered."""

    def __init__(self):
        self._detectors: dict[tuple[int, int], tuple[CameraModel, LandmarkDetector]] = {}

    def _detector(self, width: int, height: int) -> tuple[CameraModel, LandmarkDetector]:
        if (width, height) not in self._detectors:
            camera = CameraModel(width=width, height=height)
            self._detectors[(width, height)] = (camera, LandmarkDetector(camera))
        return self._detectors[(width, height)]

    def annotate(self, jpeg: bytes) -> tuple[bytes, list[int]]:
        """The frame with its landmarks drawn, as JPEG, and the ids found; ValueError when
        `jpeg` is not an image."""
        image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        if image is None:
            raise ValueError("the camera frame is not a JPEG image")
        height, width = image.shape[:2]
        camera, detector = self._detector(width, height)
        found = detector.detect(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
        scale = max(0.4, width / 640)
        for landmark in found:
            corners = marker_corners(camera, landmark)
            if corners is None:
                continue
            box = np.round(corners).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(image, [box], True, BOX_COLOUR, max(1, round(2 * scale)), cv2.LINE_AA)
            text = str(landmark.id)
            x, y = int(corners[:, 0].min()), int(corners[:, 1].min())
            (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
            top = max(0, y - h - base - 2)
            cv2.rectangle(image, (x, top), (x + w + 4, top + h + base + 2), BOX_COLOUR, -1)
            cv2.putText(image, text, (x + 2, top + h + 1), cv2.FONT_HERSHEY_SIMPLEX, scale,
                        LABEL_COLOUR, 1, cv2.LINE_AA)
        ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        if not ok:
            raise ValueError("the annotated frame could not be encoded")
        return encoded.tobytes(), [landmark.id for landmark in found]


class CameraFeed:
    """Polls the chosen robot's camera while `hub` has clients, and publishes annotated JPEG
    frames (bytes) to it. `robot()` names the robot, `alive(name)` says whether its token is
    there. `error` is the last reason no frame came (None while frames come).

    IN_FLIGHT pollers keep that many queries open at once, paced together at `rate_hz`: a
    frame's round trip (the robot answers between its physics steps) is then not the frame
    rate's bound. A frame asked for before the last one published is dropped, so the page
    never goes back in time.
    """

    def __init__(self, session, hub: Hub, robot: Callable[[], str],
                 alive: Callable[[str], bool], rate_hz: float = RATE_HZ):
        self.session = session
        self.hub = hub
        self.robot = robot
        self.alive = alive
        self.period_s = 1.0 / rate_hz
        self.error: str | None = None
        self.frames = 0  # frames published (for tests and logs)
        self._lock = threading.Lock()
        self._next_s = 0.0  # when the next query may go out
        self._shown_s = 0.0  # when the newest frame published was asked for
        self._closed = threading.Event()
        self._threads: list[threading.Thread] = []

    def open(self) -> "CameraFeed":
        self._threads = [threading.Thread(target=self._loop, name=f"teachbot-ui-camera-{n}",
                                          daemon=True) for n in range(IN_FLIGHT)]
        for thread in self._threads:
            thread.start()
        return self

    def close(self) -> None:
        self._closed.set()
        for thread in self._threads:
            thread.join(timeout=5.0)

    def _fail(self, message: str) -> None:
        with self._lock:
            if message == self.error:
                return
            self.error = message
        self.hub.publish({"type": "error", "error": message})

    def _slot(self) -> float:
        """Wait for this poller's turn; the moment it was given."""
        with self._lock:
            now = time.monotonic()
            at = max(self._next_s, now)
            self._next_s = at + self.period_s
        self._closed.wait(max(0.0, at - time.monotonic()))
        return at

    def _loop(self) -> None:
        annotator = Annotator()  # one each: OpenCV's detector is not shared between threads
        while not self._closed.is_set():
            if self.hub.clients == 0:
                self._closed.wait(0.1)
                continue
            name = self.robot()
            if not self.alive(name):
                self._fail(f"no robot named {name!r} is running (its alive token is absent): "
                           "start `teachbot sim`, or choose another robot")
                self._closed.wait(0.25)
                continue
            asked = self._slot()
            if self._closed.is_set():
                return
            try:
                frame = annotator.annotate(self._jpeg(name))[0]
            except (ValueError, RobotError) as error:
                self._fail(f"robot {name!r}: {error}")
                self._closed.wait(0.25)
                continue
            except Exception as error:  # noqa: BLE001 - said to the page; the poller goes on
                self._fail(f"robot {name!r}: the camera failed: {error!r}")
                self._closed.wait(0.25)
                continue
            with self._lock:
                if asked < self._shown_s:
                    continue  # a newer frame is out already
                self._shown_s = asked
                self.error = None
                self.frames += 1
            self.hub.publish(frame)

    def _jpeg(self, name: str) -> bytes:
        key = api.robot_key(name, api.CAMERA)
        for reply in self.session.get(key, timeout=QUERY_TIMEOUT_S):
            if reply.ok is None:
                raise ValueError(f"the camera refused: "
                                 f"{reply.err.payload.to_bytes().decode('utf-8', 'replace')}")
            return reply.ok.payload.to_bytes()
        raise ValueError(f"no camera frame on {key} within {QUERY_TIMEOUT_S:g} s")
