"""The robot's forward-facing RGB camera: intrinsics, mount, and TinyRenderer frames (§4).

The paper's CoBot recognises AR tags in its camera images; ours renders what a camera on a mast
at the base centre would see, with pybullet's CPU TinyRenderer (no display needed), and hands the
frame to `sim.perception`. The pinhole model is exact and documented so perception can use it:

    fx = fy = (width / 2) / tan(hfov / 2),  cx = width / 2,  cy = height / 2

(measured against TinyRenderer: with cx = width / 2 the bearing of a marker straight ahead comes
out unbiased). With the default hfov of 75 deg at 4:3 the vertical field of
view is 60 deg. The camera frame is OpenCV's: z out of the lens, x right, y down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DEFAULT_WIDTH = 320
DEFAULT_HEIGHT = 240
DEFAULT_HFOV_DEG = 75.0
CAMERA_HEIGHT_M = 0.8  # lens height above the floor, on a mast at the base centre
CAMERA_FORWARD_M = 0.0  # lens offset forward of the base centre
NEAR_M = 0.05
FAR_M = 30.0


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
    def vfov_deg(self) -> float:
        return math.degrees(2 * math.atan((self.height / 2) / self.fx))

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the standard name of the intrinsic matrix
        """The 3x3 intrinsic matrix (OpenCV convention)."""
        return np.array([[self.fx, 0.0, self.width / 2],
                         [0.0, self.fx, self.height / 2],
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

    def projection_matrix(self, pb) -> list[float]:
        return pb.computeProjectionMatrixFOV(fov=self.vfov_deg, aspect=self.width / self.height,
                                             nearVal=NEAR_M, farVal=FAR_M)

    def view_matrix(self, pb, x: float, y: float, theta: float) -> list[float]:
        """The OpenGL view matrix for a robot base at (x, y, theta) in the world."""
        c, s = math.cos(theta), math.sin(theta)
        eye = (x + self.forward_m * c, y + self.forward_m * s, self.height_m)
        target = (eye[0] + c, eye[1] + s, self.height_m)
        return pb.computeViewMatrix(cameraEyePosition=eye, cameraTargetPosition=target,
                                    cameraUpVector=(0.0, 0.0, 1.0))

    def render(self, pb, client: int, x: float, y: float, theta: float) -> np.ndarray:
        """One RGB frame (height x width x 3, uint8) from the robot base pose (x, y, theta).

        TinyRenderer in DIRECT mode, no shadows, no segmentation mask: what a camera needs and
        no more (the cheapest settings, see bench/sim_bench.py).
        """
        _, _, rgba, _, _ = pb.getCameraImage(
            self.width, self.height, self.view_matrix(pb, x, y, theta), self.projection_matrix(pb),
            shadow=0, renderer=pb.ER_TINY_RENDERER,
            flags=pb.ER_NO_SEGMENTATION_MASK, physicsClientId=client)
        image = np.asarray(rgba, dtype=np.uint8).reshape(self.height, self.width, 4)
        return image[:, :, :3]
