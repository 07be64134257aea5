"""The robot's forward-facing RGB camera: intrinsics, mount, and TinyRenderer frames (§4).

The paper's CoBot recognises AR tags in its camera images; ours renders what a camera on a mast
at the base centre would see, with pybullet's CPU TinyRenderer (no display needed), and hands the
frame to `sim.perception`. The pinhole model is exact and documented so perception can use it:

    fx = fy = (width / 2) / tan(hfov / 2),  cx = width / 2,  cy = height / 2

in OpenCV's pixel convention (pixel (i, j) has its centre at u = i, v = j). With the default hfov
of 75 deg at 4:3 the vertical field of view is 60 deg. The camera frame is OpenCV's: z out of the
lens, x right, y down. `sim.render_raster` draws the same frames from the same model several
times faster, and is the default where it can draw the world (`sim.render_choice` picks one at
start-up); the TinyRenderer frames here are the reference and the fallback.

Two properties of TinyRenderer make a naive frame disagree with that model, and both are handled
here rather than in perception:
- Pixel centres. TinyRenderer samples pixel column i at viewport x = i and row j at viewport y = j
  (y up), then flips the image vertically, so with pybullet's symmetric projection matrix the
  principal point is at (W/2, H/2 - 1), one row off (measured: every marker corner 1.0 px high).
  We build the OpenGL projection matrix from K instead, so the frame matches K exactly.
- Point sampling. A real camera's pixel integrates the light over its area; TinyRenderer samples
  one point per pixel, so an edge's position is quantised to a whole pixel and carries no sub-pixel
  information (at 3 m a 0.2 m marker is 13 px wide: +-1 px of width is +-8 % of distance). The
  image regions given to `render(..., integrate=...)` (the scene passes the marker panels'
  footprints) are rendered again with several samples per pixel and averaged: area integration,
  i.e. the same camera, just without the aliasing. Elsewhere the frame stays point-sampled.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

DEFAULT_WIDTH = 320
DEFAULT_HEIGHT = 240
DEFAULT_HFOV_DEG = 75.0
CAMERA_HEIGHT_M = 0.8  # lens height above the floor, on a mast at the base centre
CAMERA_FORWARD_M = 0.0  # lens offset forward of the base centre
NEAR_M = 0.05
FAR_M = 30.0
# Area integration of a region: the mean of n renders, each sampling every pixel once at its own
# sub-pixel offset, the offsets an n-rooks pattern (every row and column of an n x n grid used
# once, as in GPUs' rotated-grid anti-aliasing): an edge's coverage then comes in n steps for n
# samples instead of n*n. n = INTEGRATION_LEVELS / (region side, px), within [2, 8], so an edge's
# coverage step (1/n px) is at most 1/72 of the marker's size whatever its distance (cost: n
# small renders, each ~0.2-0.4 ms of scene overhead plus its textured pixels). Regions wider than
# INTEGRATION_MAX_PX (a marker closer than ~0.45 m, already ~60 px wide) stay point-sampled.
INTEGRATION_LEVELS = 72
INTEGRATION_MIN_SAMPLES = 2
INTEGRATION_MAX_SAMPLES = 8
INTEGRATION_MAX_PX = 64
ROOK_ROWS = {2: (0, 1), 3: (0, 2, 1), 4: (1, 3, 0, 2), 5: (0, 2, 4, 1, 3), 6: (2, 5, 1, 4, 0, 3),
             7: (0, 3, 6, 2, 5, 1, 4), 8: (0, 3, 6, 1, 4, 7, 2, 5)}


@dataclass(frozen=True)
class Region:
    """A rectangle of image pixels [u0, u0 + width) x [v0, v0 + height) (columns, rows)."""

    u0: int
    v0: int
    width: int
    height: int


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera mounted on the robot base, looking straight ahead (level)."""

    width: int = DEFAULT_WIDTH
    height: int = DEFAULT_HEIGHT
    hfov_deg: float = DEFAULT_HFOV_DEG
    height_m: float = CAMERA_HEIGHT_M  # above the floor
    forward_m: float = CAMERA_FORWARD_M  # in front of the base centre

    @property
    def fx(self) -> float:
        """Focal length in pixels (square pixels: fy = fx)."""
        return (self.width / 2) / math.tan(math.radians(self.hfov_deg) / 2)

    @property
    def cx(self) -> float:
        return self.width / 2

    @property
    def cy(self) -> float:
        return self.height / 2

    @property
    def vfov_deg(self) -> float:
        return math.degrees(2 * math.atan((self.height / 2) / self.fx))

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the standard name of the intrinsic matrix
        """The 3x3 intrinsic matrix (OpenCV convention)."""
        return np.array([[self.fx, 0.0, self.cx],
                         [0.0, self.fx, self.cy],
                         [0.0, 0.0, 1.0]])

    @property
    def distortion(self) -> np.ndarray:
        """No lens distortion: the renderer is an ideal pinhole."""
        return np.zeros(5)

    def camera_to_base(self) -> np.ndarray:
        """4x4 transform from the OpenCV camera frame to the base frame (x fwd, y left, z up)."""
        transform = np.eye(4)
        # camera z (forward) -> base x; camera x (right) -> base -y; camera y (down) -> base -z
        transform[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
        transform[:3, 3] = (self.forward_m, 0.0, self.height_m)
        return transform

    def project(self, points_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N x 2, u right, v down) and depths (N, m along the optical axis) of base-frame
        points (N x 3)."""
        base_to_camera = np.linalg.inv(self.camera_to_base())
        points = np.asarray(points_base, dtype=np.float64) @ base_to_camera[:3, :3].T + base_to_camera[:3, 3]
        depth = points[:, 2]
        safe = np.where(depth > 1e-9, depth, np.nan)
        pixels = np.stack([self.fx * points[:, 0] / safe + self.cx,
                           self.fx * points[:, 1] / safe + self.cy], axis=1)
        return pixels, depth

    def projection_matrix(self, pb=None, region: Region | None = None,
                          offset: tuple[float, float] = (0.0, 0.0)) -> list[float]:
        """The OpenGL projection matrix (column-major, as pybullet takes it) under which a
        TinyRenderer image matches K: of the whole frame, or of `region`, each pixel (i, j)
        sampled at (u, v) = (i + offset[0], j + offset[1]).

        TinyRenderer's column c of a w-wide image sees ndc x = 2c / w - 1; its row r (after the
        vertical flip) sees ndc y = 1 - 2 (r + 1) / h. Solving ndc = P00 x/z - P02 (and the same
        in y, with y up) for those sample positions gives the four terms below.
        """
        region = region or Region(0, 0, self.width, self.height)
        w, h = region.width, region.height
        first_u = region.u0 + offset[0]  # u of the first column's samples
        first_v = region.v0 + offset[1]
        p00 = 2 * self.fx / w
        p11 = 2 * self.fx / h
        p02 = 1 + (2 / w) * (first_u - self.cx)
        p12 = 2 / h - 1 - (2 / h) * (first_v - self.cy)
        a = -(FAR_M + NEAR_M) / (FAR_M - NEAR_M)
        b = -2 * FAR_M * NEAR_M / (FAR_M - NEAR_M)
        # column-major: [col0 | col1 | col2 | col3]
        return [p00, 0.0, 0.0, 0.0,
                0.0, p11, 0.0, 0.0,
                p02, p12, a, -1.0,
                0.0, 0.0, b, 0.0]

    @staticmethod
    def integration_samples(region: Region) -> int:
        """How many sub-pixel samples per pixel `region` is integrated with (1: point-sampled)."""
        side = max(region.width, region.height)
        if side > INTEGRATION_MAX_PX:
            return 1
        return max(INTEGRATION_MIN_SAMPLES, min(INTEGRATION_MAX_SAMPLES, math.ceil(INTEGRATION_LEVELS / side)))

    @staticmethod
    def integration_offsets(samples: int) -> list[tuple[float, float]]:
        """Sub-pixel sample offsets (pixels, in [-1/2, 1/2)) of an n-rooks pattern: sample k in
        column k and row ROOK_ROWS[n][k] (well spread, not a diagonal where n allows)."""
        rows = ROOK_ROWS[samples]
        return [((k + 0.5) / samples - 0.5, (row + 0.5) / samples - 0.5) for k, row in enumerate(rows)]

    def view_matrix(self, pb, x: float, y: float, theta: float) -> list[float]:
        """The OpenGL view matrix for a robot base at (x, y, theta) in the world."""
        c, s = math.cos(theta), math.sin(theta)
        eye = (x + self.forward_m * c, y + self.forward_m * s, self.height_m)
        target = (eye[0] + c, eye[1] + s, self.height_m)
        return pb.computeViewMatrix(cameraEyePosition=eye, cameraTargetPosition=target,
                                    cameraUpVector=(0.0, 0.0, 1.0))

    def render(self, pb, client: int, x: float, y: float, theta: float, light: dict | None = None,
               integrate: Iterable[Region] = ()) -> np.ndarray:
        """One RGB frame (height x width x 3, uint8) from the robot base pose (x, y, theta).

        TinyRenderer in DIRECT mode, no shadows, no segmentation mask. The `integrate` regions
        (up to INTEGRATION_MAX_PX on a side) are re-rendered at `integration_samples` sub-pixel
        offsets and averaged (area integration, see the module docstring); `light` is passed to
        getCameraImage (lightDirection etc.).
        """
        view = self.view_matrix(pb, x, y, theta)
        image = self._render(pb, client, view, self.width, self.height, self.projection_matrix(), light)
        for region in integrate:
            samples = self.integration_samples(region)
            if samples < 2:
                continue
            total = np.zeros((region.height, region.width, 3), dtype=np.float32)
            for offset in self.integration_offsets(samples):
                total += self._render(pb, client, view, region.width, region.height,
                                      self.projection_matrix(region=region, offset=offset), light)
            image[region.v0:region.v0 + region.height, region.u0:region.u0 + region.width] = np.rint(
                total / samples).astype(np.uint8)
        return image

    @staticmethod
    def _render(pb, client: int, view, width: int, height: int, projection, light) -> np.ndarray:
        _, _, rgba, _, _ = pb.getCameraImage(
            width, height, view, projection, shadow=0, renderer=pb.ER_TINY_RENDERER,
            flags=pb.ER_NO_SEGMENTATION_MASK, physicsClientId=client, **(light or {}))
        return np.array(np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3])
