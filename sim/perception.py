"""Landmark perception from camera frames: ArUco detection and pose, in the robot base frame (§4).

The paper's CoBot runs ar_track_alvar at 30 Hz and converts each tag's 6-DoF pose from the
camera frame to the base frame, "since the users intuitively tend to address the relative
distances and angles with respect to the robot body rather than the sensor itself". We do the
same with OpenCV: `cv2.aruco.ArucoDetector` finds the markers in the rendered image, solvePnP
(IPPE_SQUARE, the marker's known size) gives the camera-frame pose, and the camera mount turns
it into the base frame. Nothing here reads the simulator's ground truth.

Distance is planar, from the robot body's edge (ROBOT_RADIUS_M) to the marker centre (team
contracts §7); bearing is atan2(y, x) in the base frame, positive to the left.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from sim.api import ROBOT_RADIUS_M, LandmarkObservation, Pose3D
from sim.camera import CameraModel

DICTIONARY = cv2.aruco.DICT_4X4_50  # one dictionary for every landmark; id = landmark number
MAX_MARKER_ID = 49
MARKER_SIZE_M = 0.2  # side of the black square (the white quiet border is outside it)
MARKER_BORDER_CELLS = 1  # white quiet zone around the black square, in marker cells
MARKER_CELLS = 6  # 4x4 data bits plus a one-bit black border on each side


def dictionary() -> cv2.aruco.Dictionary:
    return cv2.aruco.getPredefinedDictionary(DICTIONARY)


def marker_image(marker_id: int, cell_px: int = 16) -> np.ndarray:
    """The printed panel face: the marker with a white quiet border (grey uint8, square)."""
    marker = cv2.aruco.generateImageMarker(dictionary(), marker_id, MARKER_CELLS * cell_px, borderBits=1)
    pad = MARKER_BORDER_CELLS * cell_px
    return cv2.copyMakeBorder(marker, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)


def panel_size_m() -> float:
    """The side of the printed face including its quiet border."""
    return MARKER_SIZE_M * (MARKER_CELLS + 2 * MARKER_BORDER_CELLS) / MARKER_CELLS


def rotation_to_quaternion(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """A 3x3 rotation matrix as a unit quaternion (x, y, z, w)."""
    m = rotation
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = (s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s)
    norm = math.sqrt(sum(c * c for c in q))
    return tuple(c / norm for c in q)  # type: ignore[return-value]


class LandmarkDetector:
    """Turns one RGB frame into the landmarks it shows, in the robot base frame."""

    def __init__(self, camera: CameraModel, marker_size_m: float = MARKER_SIZE_M):
        self.camera = camera
        self.marker_size_m = marker_size_m
        parameters = cv2.aruco.DetectorParameters()
        parameters.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        self._detector = cv2.aruco.ArucoDetector(dictionary(), parameters)
        half = marker_size_m / 2
        # IPPE_SQUARE's required corner order: top-left, top-right, bottom-right, bottom-left
        self._object_points = np.array([[-half, half, 0], [half, half, 0], [half, -half, 0],
                                        [-half, -half, 0]], dtype=np.float64)
        self._K = camera.K
        self._distortion = camera.distortion
        self._camera_to_base = camera.camera_to_base()

    def detect(self, rgb: np.ndarray) -> list[LandmarkObservation]:
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        corners, ids, _ = self._detector.detectMarkers(gray)
        if ids is None or len(ids) == 0:
            return []
        seen: list[LandmarkObservation] = []
        for marker_corners, marker_id in zip(corners, ids.ravel()):
            image_points = marker_corners.reshape(4, 2).astype(np.float64)
            found, rvec, tvec = cv2.solvePnP(self._object_points, image_points, self._K,
                                             self._distortion, flags=cv2.SOLVEPNP_IPPE_SQUARE)
            if not found or not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
                # IPPE is degenerate for an exactly fronto-parallel square; SQPnP is not
                found, rvec, tvec = cv2.solvePnP(self._object_points, image_points, self._K,
                                                 self._distortion, flags=cv2.SOLVEPNP_SQPNP)
            if not found or not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
                continue
            camera_pose = np.eye(4)
            camera_pose[:3, :3] = cv2.Rodrigues(rvec)[0]
            camera_pose[:3, 3] = tvec.ravel()
            base_pose = self._camera_to_base @ camera_pose
            x, y, z = base_pose[:3, 3]
            qx, qy, qz, qw = rotation_to_quaternion(base_pose[:3, :3])
            seen.append(LandmarkObservation(
                id=int(marker_id), distance=float(math.hypot(x, y) - ROBOT_RADIUS_M),
                bearing=float(math.atan2(y, x)),
                pose=Pose3D(float(x), float(y), float(z), qx, qy, qz, qw)))
        seen.sort(key=lambda m: m.id)
        return seen
