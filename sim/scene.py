"""The pybullet scene of one world: walls, marker panels, walking people and the robots' bodies.

It owns the pybullet client (DIRECT, or GUI on request) and answers the three questions the
robot process asks of the physical world: where may a base go without passing through
something (`clearance`), what does a camera see (`render`), and, for ground truth only, is a
landmark in view of a camera (`landmark_truth`). A scene holds one robot body or several (a
fleet in one world, `sim.server.WorldServer`): each robot's body is an obstacle to the others
and is in the others' camera frames.
"""

from __future__ import annotations

import math
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pybullet as pb

from api.robot import ROBOT_RADIUS_M, LandmarkTruth, Pose2D, Pose3D, wrap_angle
from sim.camera import NEAR_M, CameraModel, Region
from sim.perception import MARKER_SIZE_M, marker_image, panel_size_m
from sim.render_choice import open_renderer
from sim.world import Mover, World

ROBOT_HEIGHT_M = 0.5  # the base's body; the camera sits above it on a thin mast
PANEL_BACK_M = 0.02  # thickness of the board behind each printed marker face
WALL_RGBA = (0.85, 0.8, 0.7, 1.0)
ROBOT_RGBA = (0.2, 0.2, 0.25, 1.0)
PERSON_RGBA = (0.25, 0.35, 0.6, 1.0)
BOARD_RGBA = (0.5, 0.5, 0.5, 1.0)
# Mostly ambient light: a marker's white quiet zone must render near white, or the detector
# takes the panel's outline for the marker's black border (measured: up to 16 % distance error).
LIGHT = {"lightDirection": (0.3, 0.5, 1.0), "lightAmbientCoeff": 0.8, "lightDiffuseCoeff": 0.2,
         "lightSpecularCoeff": 0.0}


@dataclass
class _Panel:
    landmark_id: int
    face: int  # visual-only textured quad
    board: int  # the board behind it (collision + visual)


class _MoverState:
    """Where a scripted walker is at sim time t: walks, turns in place, pauses (deterministic)."""

    def __init__(self, mover: Mover):
        self.mover = mover
        self.x, self.y = mover.path[0].x, mover.path[0].y
        first_leg = mover.path[1] if len(mover.path) > 1 else mover.path[0]
        self.heading = math.atan2(first_leg.y - self.y, first_leg.x - self.x) if len(mover.path) > 1 else 0.0
        self.target = 1
        self.wait = mover.start_delay + mover.path[0].pause

    def step(self, dt: float) -> None:
        mover = self.mover
        if self.target >= len(mover.path):
            if not mover.loop or len(mover.path) < 2:
                return
            self.target = 0
        if self.wait > 0:
            self.wait -= dt
            return
        goal = mover.path[self.target]
        dx, dy = goal.x - self.x, goal.y - self.y
        distance = math.hypot(dx, dy)
        if distance < 1e-6:
            self.wait = goal.pause
            self.target += 1
            return
        turn = wrap_angle(math.atan2(dy, dx) - self.heading)
        max_turn = mover.turn_rate * dt
        if abs(turn) > 1e-3:  # turn towards the next waypoint first, walking slowly meanwhile
            self.heading = wrap_angle(self.heading + max(-max_turn, min(max_turn, turn)))
            if abs(turn) > math.radians(30):
                return
        step = min(distance, mover.speed * dt)
        self.x += dx / distance * step
        self.y += dy / distance * step


class Scene:
    """A world built in its own pybullet client."""

    def __init__(self, world: World, camera: CameraModel, gui: bool = False,
                 robots: list[Pose2D] | None = None, renderer: str = "auto"):
        """`robots`: the start pose of each robot body (default: one, at the world's start);
        `renderer`: how their cameras' frames are drawn (`sim.render_choice.RENDERERS`)."""
        self.world = world
        self.camera = camera
        self.client = pb.connect(pb.GUI if gui else pb.DIRECT)
        if gui:
            pb.configureDebugVisualizer(pb.COV_ENABLE_GUI, 0, physicsClientId=self.client)
        self._textures = Path(tempfile.mkdtemp(prefix="teachbot-markers-"))
        self.obstacles: list[int] = []
        self.panels: dict[int, _Panel] = {}
        for wall in world.walls:
            self._add_wall(wall)
        for landmark in world.landmarks:
            self._add_panel(landmark.id, landmark.x, landmark.y, landmark.z, landmark.facing)
        self.movers: list[tuple[_MoverState, int]] = []
        for mover in world.movers:
            state = _MoverState(mover)
            body = self._cylinder(mover.radius, mover.height, PERSON_RGBA)
            self.obstacles.append(body)
            if mover.sign_id is not None:
                self._add_panel(mover.sign_id, state.x, state.y, mover.sign_z, state.heading + math.pi)
            self.movers.append((state, body))
            self._place_mover(state, body)
        # pybullet holds every texture it loaded; the files go now, so a killed sim leaves none
        shutil.rmtree(self._textures, ignore_errors=True)
        starts = robots or [world.robot]
        self.robots = [self._cylinder(ROBOT_RADIUS_M, ROBOT_HEIGHT_M, ROBOT_RGBA) for _ in starts]
        self.robot = self.robots[0]
        for index, pose in enumerate(starts):
            self.set_robot(pose, index)
        # one renderer for every robot's camera (they share the camera model); it leaves out the
        # body around the lens it renders from, and draws the other robots
        self.renderer = open_renderer(renderer, self, LIGHT)

    @property
    def robot_count(self) -> int:
        return len(self.robots)

    # -- building ---------------------------------------------------------------------------
    def _box(self, half_extents, position, yaw, rgba, collide=True) -> int:
        visual = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half_extents, rgbaColor=rgba,
                                      physicsClientId=self.client)
        collision = (pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half_extents,
                                             physicsClientId=self.client) if collide else -1)
        return pb.createMultiBody(0, collision, visual, basePosition=position,
                                  baseOrientation=pb.getQuaternionFromEuler((0, 0, yaw)),
                                  physicsClientId=self.client)

    def _cylinder(self, radius: float, height: float, rgba) -> int:
        visual = pb.createVisualShape(pb.GEOM_CYLINDER, radius=radius, length=height, rgbaColor=rgba,
                                      physicsClientId=self.client)
        collision = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=radius, height=height,
                                            physicsClientId=self.client)
        return pb.createMultiBody(0, collision, visual, basePosition=(0, 0, height / 2),
                                  physicsClientId=self.client)

    def _add_wall(self, wall) -> None:
        cx, cy = wall.centre
        body = self._box((wall.length / 2, wall.thickness / 2, wall.height / 2),
                         (cx, cy, wall.height / 2), wall.yaw, WALL_RGBA)
        self.obstacles.append(body)

    def _add_panel(self, landmark_id: int, x: float, y: float, z: float, facing: float) -> None:
        path = self._textures / f"marker_{landmark_id}.png"
        cv2.imwrite(str(path), cv2.cvtColor(marker_image(landmark_id), cv2.COLOR_GRAY2BGR))
        half = panel_size_m() / 2
        # a one-sided quad whose face looks along local +x; uv chosen so the marker is upright
        face_visual = pb.createVisualShape(
            pb.GEOM_MESH, vertices=[[0, -half, -half], [0, half, -half], [0, half, half], [0, -half, half]],
            indices=[0, 1, 2, 0, 2, 3], uvs=[[0, 0], [1, 0], [1, 1], [0, 1]], normals=[[1, 0, 0]] * 4,
            physicsClientId=self.client)
        face = pb.createMultiBody(0, -1, face_visual, physicsClientId=self.client)
        pb.changeVisualShape(face, -1, rgbaColor=(1, 1, 1, 1),
                             textureUniqueId=pb.loadTexture(str(path), physicsClientId=self.client),
                             physicsClientId=self.client)
        board = self._box((PANEL_BACK_M / 2, half * 1.05, half * 1.05), (0, 0, 0), 0.0, BOARD_RGBA)
        panel = _Panel(landmark_id, face, board)
        self.panels[landmark_id] = panel
        self.obstacles.append(board)
        self._place_panel(panel, x, y, z, facing)

    def _place_panel(self, panel: _Panel, x: float, y: float, z: float, facing: float) -> None:
        orientation = pb.getQuaternionFromEuler((0, 0, facing))
        back = PANEL_BACK_M / 2 + 0.001
        pb.resetBasePositionAndOrientation(panel.face, (x, y, z), orientation, physicsClientId=self.client)
        pb.resetBasePositionAndOrientation(
            panel.board, (x - back * math.cos(facing), y - back * math.sin(facing), z), orientation,
            physicsClientId=self.client)

    def _place_mover(self, state: _MoverState, body: int) -> None:
        mover = state.mover
        pb.resetBasePositionAndOrientation(body, (state.x, state.y, mover.height / 2),
                                           pb.getQuaternionFromEuler((0, 0, state.heading)),
                                           physicsClientId=self.client)
        if mover.sign_id is not None:
            offset = mover.radius + PANEL_BACK_M + 0.002
            self._place_panel(self.panels[mover.sign_id], state.x - offset * math.cos(state.heading),
                              state.y - offset * math.sin(state.heading), mover.sign_z,
                              state.heading + math.pi)

    # -- running ----------------------------------------------------------------------------
    def step_movers(self, dt: float) -> None:
        for state, body in self.movers:
            state.step(dt)
            self._place_mover(state, body)

    def reset_movers(self) -> list:
        """Every walker back at the start of its path, as when the world was loaded; returns
        where they were (for `place_movers`)."""
        before = self.movers
        self.place_movers([(_MoverState(state.mover), body) for state, body in before])
        return before

    def place_movers(self, movers: list) -> None:
        self.movers = movers
        for state, body in movers:
            self._place_mover(state, body)

    def set_robot(self, pose: Pose2D, index: int = 0) -> None:
        """Put robot body `index` at `pose`."""
        pb.resetBasePositionAndOrientation(self.robots[index], (pose.x, pose.y, ROBOT_HEIGHT_M / 2),
                                           pb.getQuaternionFromEuler((0, 0, pose.theta)),
                                           physicsClientId=self.client)

    def clearance(self, pose: Pose2D, margin: float = 0.05, index: int = 0) -> float:
        """Smallest signed distance (m) from robot body `index` at `pose` to any obstacle or
        other robot body (< 0: penetrating), capped at `margin`. The body is left at `pose`."""
        self.set_robot(pose, index)
        body_of = self.robots[index]
        nearest = margin
        for body in [*self.obstacles, *(b for b in self.robots if b != body_of)]:
            for point in pb.getClosestPoints(body_of, body, margin, physicsClientId=self.client):
                nearest = min(nearest, point[8])
        return nearest

    def render(self, pose: Pose2D) -> np.ndarray:
        """The camera frame from base pose `pose`, by the renderer chosen at start-up
        (`sim.render_choice`: raster, or TinyRenderer with the marker panels area-integrated)."""
        return self.renderer.render(pose)

    def panel_regions(self, pose: Pose2D, margin_px: int = 2) -> list[Region]:
        """The image rectangles covered by the black marker squares that face the camera from
        `pose`, grown by `margin_px` (the corner refinement looks 1.5 px beyond the edges)."""
        camera = self.camera
        half = MARKER_SIZE_M / 2
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        eye = np.array([pose.x + camera.forward_m * c, pose.y + camera.forward_m * s])
        regions = []
        for x, y, z, facing in self.landmark_poses().values():
            normal = np.array([math.cos(facing), math.sin(facing)])
            if normal @ (eye - (x, y)) <= 0:
                continue  # seen from behind: the board, no marker
            along = np.array([-normal[1], normal[0]]) * half
            corners = [(x + sx * along[0], y + sx * along[1], z + sz * half)
                       for sx in (-1, 1) for sz in (-1, 1)]
            base = np.array([(c * (cx - pose.x) + s * (cy - pose.y),
                              -s * (cx - pose.x) + c * (cy - pose.y), cz) for cx, cy, cz in corners])
            pixels, depth = camera.project(base)
            if np.any(depth < NEAR_M):
                continue  # beside or behind the lens
            u0 = max(0, int(math.floor(pixels[:, 0].min())) - margin_px)
            v0 = max(0, int(math.floor(pixels[:, 1].min())) - margin_px)
            u1 = min(camera.width, int(math.ceil(pixels[:, 0].max())) + margin_px + 1)
            v1 = min(camera.height, int(math.ceil(pixels[:, 1].max())) + margin_px + 1)
            if u1 - u0 >= 4 and v1 - v0 >= 4:
                regions.append(Region(u0, v0, u1 - u0, v1 - v0))
        return regions

    def landmark_poses(self) -> dict[int, tuple[float, float, float, float]]:
        """Every landmark's true marker centre (x, y, z) and facing (rad), world frame."""
        poses = {}
        for landmark_id, panel in self.panels.items():
            (x, y, z), q = pb.getBasePositionAndOrientation(panel.face, physicsClientId=self.client)
            poses[landmark_id] = (x, y, z, pb.getEulerFromQuaternion(q)[2])
        return poses

    def landmark_truth(self, robot: Pose2D) -> list[LandmarkTruth]:
        """Ground truth for every landmark, with whether the camera can see it from `robot`."""
        camera = self.camera
        eye = (robot.x + camera.forward_m * math.cos(robot.theta),
               robot.y + camera.forward_m * math.sin(robot.theta), camera.height_m)
        truths = []
        for landmark_id, (x, y, z, facing) in sorted(self.landmark_poses().items()):
            dx, dy = x - robot.x, y - robot.y
            c, s = math.cos(robot.theta), math.sin(robot.theta)
            bx, by = c * dx + s * dy, -s * dx + c * dy  # in the base frame
            forward = bx - camera.forward_m
            in_view = False
            if forward > 0.05:
                h = math.degrees(math.atan2(abs(by), forward))
                v = math.degrees(math.atan2(abs(z - camera.height_m), forward))
                faces_camera = math.cos(facing) * (eye[0] - x) + math.sin(facing) * (eye[1] - y) > 0
                if h < camera.hfov_deg / 2 and v < camera.vfov_deg / 2 and faces_camera:
                    hit = pb.rayTest(eye, (x, y, z), physicsClientId=self.client)[0]
                    in_view = hit[0] in (-1, self.panels[landmark_id].board) or hit[2] > 0.995
            qx, qy, qz, qw = pb.getQuaternionFromEuler((0, 0, facing))
            truths.append(LandmarkTruth(landmark_id, Pose3D(x, y, z, qx, qy, qz, qw),
                                        math.hypot(bx, by) - ROBOT_RADIUS_M, math.atan2(by, bx), in_view))
        return truths

    def close(self) -> None:
        try:
            pb.disconnect(physicsClientId=self.client)
        except pb.error:
            pass
        shutil.rmtree(self._textures, ignore_errors=True)
