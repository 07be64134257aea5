"""Which renderer makes a robot's camera frames, chosen once when the scene is built.

Two renderers draw the same frames (`docs/perception.md` compares them): `raster`
(`sim.render_raster`, our own, several times faster) and `tiny` (pybullet's TinyRenderer,
`sim.camera`). "auto" takes raster when it can draw every body of the world and TinyRenderer
otherwise; the choice, and why, is logged. pybullet's EGL renderer plugin was measured too and is
not offered: on Mesa's software driver it is slower than TinyRenderer on one core, lights the
scene its own way, and draws no marker faces (it cannot load a mesh given as vertices).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Protocol

import numpy as np
import pybullet as pb

from api.robot import Pose2D, RobotError
from sim.camera import CameraModel
from sim.render_raster import Marker, RasterRenderer

AUTO = "auto"
RASTER = "raster"
TINY = "tiny"
RENDERERS = (AUTO, RASTER, TINY)

log = logging.getLogger("teachbot.sim")


class Renderer(Protocol):
    name: str

    def render(self, pose: Pose2D) -> np.ndarray:
        """One RGB frame (height x width x 3, uint8) from the robot base pose."""


class TinyRenderer:
    """pybullet's TinyRenderer, with the marker panels area-integrated (`sim.camera`)."""

    name = TINY

    def __init__(self, scene, light: Mapping, camera: CameraModel | None = None):
        self.scene = scene
        self.light = dict(light)
        self.camera = camera or scene.camera

    def render(self, pose: Pose2D) -> np.ndarray:
        scene = self.scene
        return self.camera.render(pb, scene.client, pose.x, pose.y, pose.theta, light=self.light,
                                  integrate=scene.panel_regions(pose))


def open_renderer(choice: str, scene, light: Mapping, camera: CameraModel | None = None) -> Renderer:
    """The renderer `choice` (one of RENDERERS) for `camera` (default: the scene's) in `scene`
    (a `sim.scene.Scene`: its client and marker panels); "raster" on a world it cannot draw is
    an error, "auto" then falls back to TinyRenderer."""
    if choice not in RENDERERS:
        raise RobotError(f"unknown renderer {choice!r}; choose one of {', '.join(RENDERERS)}")
    camera = camera or scene.camera
    if choice == TINY:
        log.info("camera renderer: tiny (pybullet's TinyRenderer), as asked")
        return TinyRenderer(scene, light, camera)
    markers = {landmark_id: Marker(panel.face, panel.board) for landmark_id, panel in scene.panels.items()}
    tiny = TinyRenderer(scene, light, camera)
    raster = RasterRenderer(camera, scene.client, light, markers, fallback=tiny.render)
    problem = raster.unsupported()
    if problem is None:
        log.info("camera renderer: raster (our own)%s", ", as asked" if choice == RASTER else "")
        return raster
    if choice == RASTER:
        raise RobotError(f"the raster renderer cannot draw this world: {problem}; use --renderer tiny")
    log.info("camera renderer: tiny (pybullet's TinyRenderer): raster cannot draw this world (%s)", problem)
    return tiny
