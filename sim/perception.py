"""Landmark perception from camera frames: ArUco detection and pose, in the robot base frame (§4).

The paper's CoBot runs ar_track_alvar at 30 Hz and converts each tag's 6-DoF pose from the
camera frame to the base frame, "since the users intuitively tend to address the relative
distances and angles with respect to the robot body rather than the sensor itself". We do the
same with OpenCV: `cv2.aruco.ArucoDetector` finds the markers in the rendered image, solvePnP
(IPPE_SQUARE, the marker's known size) gives the camera-frame pose, and the camera mount turns
it into the base frame. Nothing here reads the simulator's ground truth.

Distance is planar, from the robot body's edge (ROBOT_RADIUS_M) to the marker centre; bearing is atan2(y, x) in the base frame, positive to the left.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from api.robot import ROBOT_RADIUS_M, LandmarkObservation, Pose3D
from sim.camera import CameraModel

DICTIONARY = cv2.aruco.DICT_4X4_50  # one dictionary for every landmark; id = landmark number
MAX_MARKER_ID = 49
MARKER_SIZE_M = 0.2  # side of the black square (the white quiet border is outside it)
MARKER_BORDER_CELLS = 1  # white quiet zone around the black square, in marker cells
MARKER_CELLS = 6  # 4x4 data bits plus a one-bit black border on each side
# Edge refinement (see `refine_corners`): each side is measured at EDGE_SAMPLES points spread over
# its middle, across a band EDGE_REACH_PX either side of it, then lines are fitted and intersected.
EDGE_SAMPLES = 9
EDGE_REACH_PX = 1.5
EDGE_STEP_PX = 0.25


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


def refine_corners(gray: np.ndarray, corners: np.ndarray, rounds: int = 3) -> np.ndarray:
    """Sub-pixel marker corners (4 x 2, clockwise from top-left) from the grey levels of its edges.

    Each side of the black square borders the white quiet zone. Across a step edge in an image
    whose pixels integrate light over their area, the normalised darkness d(t) (1 black, 0 white)
    along the outward normal integrates to the edge's offset: the integral of d over [-r, r] is
    r + e. That gives a side's offset at several points away from the corners (where the data
    bits and the other side interfere); a line fitted to them per side, the corners are the
    intersections of adjacent lines. ArUco's own corners come from the thresholded blob, whose
    outline runs through the centres of its boundary pixels, half a pixel inside the true edge,
    and cornerSubPix's few-pixel window at small scales only moves them part of the way (measured
    bias ~0.3-0.5 px of width, +2-4 % of distance at 2-3 m, 320x240); its polygon fit also cuts
    a corner of a small marker now and then (seen: 2.6 px, a 15 % distance error).
    """
    corners = corners.astype(np.float64).copy()
    start = corners.copy()
    # a corner may move this far in all (ArUco's polygon fit cuts a small marker's corner by up
    # to a few px; each round moves an edge by at most EDGE_REACH_PX, so the rounds converge)
    max_move = max(2.0, 0.3 * float(np.min(np.linalg.norm(corners - np.roll(corners, 1, axis=0), axis=1))))
    image = gray.astype(np.float32)
    offsets = np.arange(-EDGE_REACH_PX, EDGE_REACH_PX + 1e-9, EDGE_STEP_PX)
    along = np.linspace(0.2, 0.8, EDGE_SAMPLES)
    for _ in range(rounds):
        ends = np.roll(corners, -1, axis=0)  # side k runs from corner k to corner k + 1
        direction = ends - corners
        direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-9)
        normal = np.stack([direction[:, 1], -direction[:, 0]], axis=1)
        normal *= np.sign(np.sum(normal * (corners - corners.mean(axis=0)), axis=1, keepdims=True))  # outwards
        points = corners[:, None, :] + along[None, :, None] * (ends - corners)[:, None, :]  # (4, n, 2)
        samples = points[:, :, None, :] + offsets[None, None, :, None] * normal[:, None, None, :]
        flat = samples.reshape(-1, len(offsets), 2).astype(np.float32)
        values = cv2.remap(image, flat[..., 0], flat[..., 1], cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REPLICATE).reshape(4, EDGE_SAMPLES, len(offsets))
        black = float(np.median(values[..., 0]))   # one reach inside: the black border
        white = float(np.median(values[..., -1]))  # one reach outside: the quiet zone
        if white - black < 20:
            return corners  # too little contrast to measure: keep ArUco's corners
        darkness = np.clip((white - values) / (white - black), 0.0, 1.0)
        edge = np.trapezoid(darkness, offsets, axis=2) - EDGE_REACH_PX  # (4, n) edge offsets, px
        shifted = points + edge[..., None] * normal[:, None, :]
        mean = shifted.mean(axis=1)  # a line per side: its mean point and principal direction
        line_dir = np.linalg.svd(shifted - mean[:, None, :])[2][:, 0, :]
        # corner k joins side k - 1 and side k: p1 + t d1 = p2 + u d2
        p1, d1 = np.roll(mean, 1, axis=0), np.roll(line_dir, 1, axis=0)
        matrix = np.stack([d1, -line_dir], axis=2)  # (4, 2, 2), columns d1 and -d2
        if np.min(np.abs(np.linalg.det(matrix))) < 1e-6:
            return corners
        t = np.linalg.solve(matrix, (mean - p1)[..., None])[:, 0, 0]
        refined = p1 + t[:, None] * d1
        if not np.all(np.isfinite(refined)) or np.max(np.linalg.norm(refined - start, axis=1)) > max_move:
            return corners  # not a clean square edge (occluded, clipped): keep the last corners
        moved = np.max(np.abs(refined - corners))
        corners = refined
        if moved < 0.01:
            break
    return corners


class LandmarkDetector:
    """Turns one RGB frame into the landmarks it shows, in the robot base frame."""

    def __init__(self, camera: CameraModel, marker_size_m: float = MARKER_SIZE_M, downscale: int = 1):
        """`downscale` > 1: find the markers in the frame shrunk that many times (area mean), then
        refine their corners on the full frame (measured in bench/sim_bench.py; not the default)."""
        self.camera = camera
        self.marker_size_m = marker_size_m
        self.downscale = downscale
        parameters = cv2.aruco.DetectorParameters()
        parameters.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX  # then refine_corners
        # read each bit from 8x8 samples of the unwarped cell (default 4x4): with area-integrated
        # (anti-aliased) frames a 2-3 px cell's blended edges otherwise flip bits (measured:
        # detection at 2 m fell to 50/60 poses and at 3.5-4 m to 2-8/60; with 8: 60/60 and 54/60)
        parameters.perspectiveRemovePixelPerCell = 8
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
        if self.downscale > 1:
            n = self.downscale
            small = cv2.resize(gray, (gray.shape[1] // n, gray.shape[0] // n), interpolation=cv2.INTER_AREA)
            corners, ids, _ = self._detector.detectMarkers(small)
            # small pixel i covers full pixels n i .. n i + n - 1: its centre is at n i + (n - 1) / 2
            corners = [c * n + (n - 1) / 2 for c in corners]
        else:
            corners, ids, _ = self._detector.detectMarkers(gray)
        if ids is None or len(ids) == 0:
            return []
        seen: list[LandmarkObservation] = []
        for marker_corners, marker_id in zip(corners, ids.ravel()):
            image_points = refine_corners(gray, marker_corners.reshape(4, 2))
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
