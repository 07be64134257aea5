"""A renderer of our own for the sim's worlds: the same frames as TinyRenderer's, several times faster.

The worlds are built of a few kinds of things only (`sim.scene`): walls, boards and counters are
yawed boxes, the robots and the walking people are upright cylinders, and each landmark is a
textured square (the printed marker) on its board. The camera is level (`sim.camera`). So every
image column is one vertical plane through the lens, and each box or cylinder crosses it in one
span of rows at one depth: a ray cast per column and per body (numpy, all at once), the spans
painted far to near, gives the frame with exact occlusion, pixel centres sampled like
TinyRenderer's (point-sampled, K exactly). A marker square is then drawn where its board is the
visible body: its texture warped into the frame (`cv2.warpPerspective`) on a grid of s x s
samples per pixel and averaged, the area integration `sim.camera` does for TinyRenderer with
sub-pixel renders. Shading is TinyRenderer's, with its light, no shadows and no specular term:
each channel floor(floor(255 rgba) (ambient + diffuse max(0, n . l))), on a white background, no
floor drawn.

Everything is read from pybullet each frame (where each body is now, its shape and colour), so
walkers and other robots are drawn where they are. A body around the lens (the robot's own, whose
top is below the view) is not drawn. A scene with anything else (a sphere, a tilted box, a
multi-link body, a mesh that is not a marker face) cannot be drawn: `unsupported()` says why, and
the caller keeps TinyRenderer (`sim.render_choice`), which is also the `fallback` for frames
of a scene that gains such a body later.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import cv2
import numpy as np
import pybullet as pb

from api.robot import Pose2D
from sim.camera import FAR_M, NEAR_M, CameraModel
from sim.perception import marker_image, panel_size_m

BACKGROUND = 255  # TinyRenderer's clear colour, every channel
TEXTURE_CELL_PX = 16  # marker texture resolution: texels per marker cell
# Marker supersampling: s x s samples per pixel, s = SUPERSAMPLE_LEVELS / (marker side, px) within
# [SUPERSAMPLE_MIN, SUPERSAMPLE_MAX] (an edge's coverage comes in steps of 1/s^2 to 1/s of a
# pixel), and one sample per pixel for a marker wider than SUPERSAMPLE_MAX_PX.
SUPERSAMPLE_LEVELS = 72
SUPERSAMPLE_MIN = 2
SUPERSAMPLE_MAX = 8
SUPERSAMPLE_MAX_PX = 160
TILT_TOLERANCE = 1e-6  # quaternion x, y above this: not upright

log = logging.getLogger("teachbot.sim")


@dataclass(frozen=True)
class Marker:
    """A landmark's printed face (a textured quad) and the board it is mounted on (pybullet ids)."""

    face: int
    board: int


@dataclass
class _Shape:
    body: int
    kind: int  # pb.GEOM_BOX or pb.GEOM_CYLINDER
    half: tuple[float, float, float]  # box half extents (x, y, z); cylinder (radius, radius, half length)
    offset: tuple[float, float, float]  # the visual's frame in the body's
    offset_yaw: float
    base: np.ndarray  # floor(255 rgba[:3]), float64


class RasterRenderer:
    """Frames of one camera in one pybullet client (see the module docstring)."""

    name = "raster"

    def __init__(self, camera: CameraModel, client: int, light: Mapping, markers: Mapping[int, Marker],
                 fallback: Callable[[Pose2D], np.ndarray] | None = None):
        self.camera = camera
        self.fallback = fallback
        self._fell_back = False
        self.client = client
        self.markers = dict(markers)
        direction = np.asarray(light.get("lightDirection", (1.0, 1.0, 1.0)), dtype=np.float64)
        self._light = direction / np.linalg.norm(direction)
        self._ambient = float(light.get("lightAmbientCoeff", 0.6))
        self._diffuse = float(light.get("lightDiffuseCoeff", 0.35))
        width, height = camera.width, camera.height
        self._rows = np.arange(height, dtype=np.int16)[:, None]
        self._columns = np.arange(width)
        self._slopes = (self._columns - camera.cx) / camera.fx  # camera x / z of each column
        self._textures: dict[int, np.ndarray] = {}
        self._shapes: list[_Shape] = []
        self._bodies: tuple | None = None  # the bodies the shapes were read from
        self._problem: str | None = None
        self._load_shapes()

    # -- the scene --------------------------------------------------------------------------
    def unsupported(self) -> str | None:
        """Why this scene cannot be drawn here (None: it can)."""
        if self._body_ids() != self._bodies:
            self._load_shapes()
        return self._problem

    def _body_ids(self) -> tuple:
        """Every body and its visual shapes (pybullet reuses a removed body's id)."""
        client = self.client
        bodies = (pb.getBodyUniqueId(i, physicsClientId=client)
                  for i in range(pb.getNumBodies(physicsClientId=client)))
        return tuple((body, pb.getVisualShapeData(body, physicsClientId=client)) for body in bodies)

    def _load_shapes(self) -> None:
        client = self.client
        faces = {marker.face for marker in self.markers.values()}
        shapes, problem = [], None
        bodies = self._body_ids()
        for body, visuals in bodies:
            if pb.getNumJoints(body, physicsClientId=client) > 0:
                problem = problem or f"body {body} has links"
                continue
            tilt = pb.getBasePositionAndOrientation(body, physicsClientId=client)[1]
            if abs(tilt[0]) > TILT_TOLERANCE or abs(tilt[1]) > TILT_TOLERANCE:
                problem = problem or f"body {body} is tilted"
                continue
            if body in faces:
                if len(visuals) != 1 or visuals[0][2] != pb.GEOM_MESH:
                    problem = problem or f"marker face {body} is not one textured quad"
                continue
            for visual in visuals:
                kind, dims, position, orientation, rgba = (visual[2], visual[3], visual[5], visual[6],
                                                           visual[7])
                if abs(orientation[0]) > TILT_TOLERANCE or abs(orientation[1]) > TILT_TOLERANCE:
                    problem = problem or f"body {body}'s shape is tilted"
                    continue
                if kind == pb.GEOM_BOX:
                    half = (dims[0] / 2, dims[1] / 2, dims[2] / 2)
                elif kind == pb.GEOM_CYLINDER:
                    half = (dims[1], dims[1], dims[0] / 2)
                else:
                    problem = problem or f"body {body} has a shape of pybullet geometry type {kind}"
                    continue
                yaw = 2 * math.atan2(orientation[2], orientation[3])
                base = np.floor(255 * np.asarray(rgba[:3], dtype=np.float32)).astype(np.float64)
                shapes.append(_Shape(body, kind, half, tuple(position), yaw, base))
        shapes.sort(key=lambda shape: shape.kind != pb.GEOM_BOX)
        self._shapes, self._problem, self._bodies = shapes, problem, bodies
        self._half = np.array([shape.half for shape in shapes]).reshape(-1, 3)
        self._is_box = np.array([shape.kind == pb.GEOM_BOX for shape in shapes], dtype=bool)
        self._base = np.array([shape.base for shape in shapes]).reshape(-1, 3)
        self._index = {shape.body: k for k, shape in enumerate(shapes)}

    def _placements(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Where each shape is now: footprint centres (N x 2), yaws (N), bottoms and tops (N)."""
        count = len(self._shapes)
        centre, yaw, z0, z1 = np.empty((count, 2)), np.empty(count), np.empty(count), np.empty(count)
        poses = {}
        for k, shape in enumerate(self._shapes):
            if shape.body not in poses:
                poses[shape.body] = pb.getBasePositionAndOrientation(shape.body,
                                                                     physicsClientId=self.client)
            (bx, by, bz), q = poses[shape.body]
            body_yaw = 2 * math.atan2(q[2], q[3])
            cb, sb = math.cos(body_yaw), math.sin(body_yaw)
            ox, oy, oz = shape.offset
            centre[k] = (bx + cb * ox - sb * oy, by + sb * ox + cb * oy)
            yaw[k] = body_yaw + shape.offset_yaw
            z0[k], z1[k] = bz + oz - shape.half[2], bz + oz + shape.half[2]
        return centre, yaw, z0, z1

    def _texture(self, landmark_id: int, lit: float) -> np.ndarray:
        """The marker face shaded as TinyRenderer shades each texel (to a whole grey level), and
        its coverage (255: covered): (H, W, 2) uint8."""
        if landmark_id not in self._textures:
            self._textures[landmark_id] = marker_image(landmark_id, TEXTURE_CELL_PX)
        grey = self._textures[landmark_id]
        return np.dstack([np.floor(grey * lit).astype(np.uint8), np.full_like(grey, 255)])

    def _shade(self, base: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """TinyRenderer's colour of a surface of colour `base` (3,) under normals (..., 3)."""
        lit = self._ambient + self._diffuse * np.maximum(0.0, normals @ self._light)
        return np.floor(base * lit[..., None])

    # -- one frame --------------------------------------------------------------------------
    def render(self, pose: Pose2D) -> np.ndarray:
        """One RGB frame (height x width x 3, uint8) from the robot base pose; by `fallback`
        while the scene holds a body this renderer cannot draw (see `unsupported`)."""
        if self.unsupported() is not None and self.fallback is not None:
            if not self._fell_back:
                log.warning("raster renderer: %s; frames come from the fallback renderer", self._problem)
                self._fell_back = True
            return self.fallback(pose)
        camera = self.camera
        width, height = camera.width, camera.height
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        eye = np.array([pose.x + camera.forward_m * c, pose.y + camera.forward_m * s])
        lens = camera.height_m
        # each column's ray in the floor plane, parametrised by depth along the optical axis
        ray = np.stack([c + self._slopes * s, s - self._slopes * c])  # (2, W)
        shapes = self._shapes
        count = len(shapes)
        centre, yaw, z0, z1 = self._placements()
        relative = eye - centre  # (N, 2)
        cos_yaw, sin_yaw = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        # everything in each body's frame: the lens and the columns' rays
        local = np.stack([cos_yaw[:, 0] * relative[:, 0] + sin_yaw[:, 0] * relative[:, 1],
                          -sin_yaw[:, 0] * relative[:, 0] + cos_yaw[:, 0] * relative[:, 1]], axis=1)
        dx = cos_yaw * ray[0] + sin_yaw * ray[1]  # (N, W)
        dy = -sin_yaw * ray[0] + cos_yaw * ray[1]
        half_x, half_y = self._half[:, 0:1], self._half[:, 1:2]
        lx, ly = local[:, 0:1], local[:, 1:2]
        near = np.full((count, width), np.inf)
        far = np.full((count, width), np.inf)
        nx = np.zeros((count, width))
        ny = np.zeros((count, width))
        boxes, round_ = self._is_box, ~self._is_box
        around = np.where(self._is_box, (np.abs(lx[:, 0]) <= half_x[:, 0]) & (np.abs(ly[:, 0]) <= half_y[:, 0]),
                          np.sum(local * local, axis=1) <= half_x[:, 0] ** 2)  # the lens inside: not drawn
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            if boxes.any():  # slabs: entry at the last slab entered, its face the one hit
                b = boxes
                lo_x, hi_x = _slab(lx[b], half_x[b], dx[b])
                lo_y, hi_y = _slab(ly[b], half_y[b], dy[b])
                t_in, t_out = np.maximum(lo_x, lo_y), np.minimum(hi_x, hi_y)
                hit = t_in <= t_out
                near[b] = np.where(hit, t_in, np.inf)
                far[b] = np.where(hit, t_out, np.inf)
                along_x = lo_x >= lo_y
                nx[b] = np.where(along_x, -np.sign(dx[b]), 0.0)
                ny[b] = np.where(along_x, 0.0, -np.sign(dy[b]))
            if round_.any():  # |local + t d| = radius
                r = round_
                radius = half_x[r]
                a = dx[r] ** 2 + dy[r] ** 2
                bb = 2 * (lx[r] * dx[r] + ly[r] * dy[r])
                disc = bb * bb - 4 * a * (lx[r] ** 2 + ly[r] ** 2 - radius ** 2)
                hit = disc > 0
                root = np.sqrt(np.where(hit, disc, 0.0))
                t_in = np.where(hit, (-bb - root) / (2 * a), np.inf)
                near[r] = t_in
                far[r] = np.where(hit, (-bb + root) / (2 * a), np.inf)
                t_hit = np.where(hit, t_in, 0.0)
                nx[r] = (lx[r] + t_hit * dx[r]) / radius
                ny[r] = (ly[r] + t_hit * dy[r]) / radius
        visible = (near >= NEAR_M) & (near <= FAR_M) & ~around[:, None]
        near = np.where(visible, near, np.inf)
        # the entry faces' normals back in the world frame
        normals = np.stack([cos_yaw * nx - sin_yaw * ny, sin_yaw * nx + cos_yaw * ny, np.zeros_like(nx)],
                           axis=2)
        # a column's bodies behind the nearest one that spans the lens height and every other
        # body's heights (a wall) are hidden whole: drop them
        if count:
            spanning = (z0 <= min(z0.min(), lens)) & (z1 >= max(z1.max(), lens))
            if spanning.any():
                wall = np.min(np.where(spanning[:, None], near, np.inf), axis=0)
                near = np.where(near <= wall, near, np.inf)
        # each pixel holds the index of its colour in `colours` (body k's side in column u at
        # k W + u, its top or bottom at (count + k) W + u, the background at 2 count W + u)
        colours = np.empty((2 * count + 1, width), dtype=np.uint32)
        colours[-1] = _pack(np.full(3, BACKGROUND))
        fx, cy = camera.fx, camera.cy
        if count:
            colours[:count] = _pack(self._shade(self._base[:, None, :], normals))
            caps = np.zeros((count, 3))
            caps[:, 2] = np.where(lens > z1, 1.0, -1.0)
            colours[count:2 * count] = _pack(self._shade(self._base, caps))[:, None]
        index = np.empty((height, width), dtype=np.int32)
        index[:] = 2 * count * width + self._columns
        hits = np.isfinite(near)
        layers = int(hits.sum(axis=0).max()) if count else 0
        order = np.argsort(near, axis=0)
        for layer in range(layers - 1, -1, -1):  # far to near: nearer spans paint over farther ones
            k = order[layer]
            t_in, t_out = near[k, self._columns], far[k, self._columns]
            valid = np.flatnonzero(np.isfinite(t_in))
            if not len(valid):
                continue
            c0, c1 = int(valid[0]), int(valid[-1]) + 1
            k, t_in, t_out = k[c0:c1], t_in[c0:c1], t_out[c0:c1]
            ok = np.isfinite(t_in)
            t_in = np.where(ok, t_in, 1.0)
            lo, hi = z0[k], z1[k]
            side_top = cy - fx * (hi - lens) / t_in
            side_bottom = cy - fx * (lo - lens) / t_in
            capped = (hi < lens) | (lo > lens)
            if capped.any():  # a top seen from above or a bottom from below
                t_out = np.where(ok, t_out, 1.0)
                top = np.where(hi < lens, cy - fx * (hi - lens) / t_out, side_top)
                bottom = np.where(lo > lens, cy - fx * (lo - lens) / t_out, side_bottom)
            else:
                top, bottom = side_top, side_bottom
            # row j (its centre at v = j) is covered when top <= j <= bottom
            first = _rows_from(np.where(ok, top, np.inf), height, np.ceil)
            last = _rows_from(np.where(ok, bottom, -np.inf), height, np.floor)
            r0, r1 = max(0, int(first.min())), min(height, int(last.max()) + 1)
            if r0 >= r1:
                continue
            rows = self._rows[r0:r1]
            code = (k * width + self._columns[c0:c1]).astype(np.int32)
            span = (rows >= first) & (rows <= last)
            if capped.any():
                side = ((rows >= _rows_from(side_top, height, np.ceil))
                        & (rows <= _rows_from(side_bottom, height, np.floor)))
                code = np.where(side, code, code + count * width)
            np.copyto(index[r0:r1, c0:c1], code, where=span)
        packed = np.take(colours.ravel(), index)
        for k in np.flatnonzero(~self._is_box & np.isfinite(near).any(axis=1)):
            self._shade_round(packed, index, int(k), count, centre[k], (z0[k], z1[k]), near[k], eye, ray)
        image = cv2.cvtColor(packed.view(np.uint8).reshape(height, width, 4), cv2.COLOR_RGBA2RGB)
        self._draw_markers(image, index, count, pose, eye)
        return image

    def _shade_round(self, packed: np.ndarray, index: np.ndarray, k: int, count: int, centre: np.ndarray,
                     heights: tuple[float, float], near: np.ndarray, eye: np.ndarray, ray: np.ndarray) -> None:
        """Cylinder k's pixels shaded as TinyRenderer shades its cylinder mesh, whose vertex normals
        point away from the body's centre: interpolated, the normal at a surface point p is
        (p - centre) normalised, on the side and the caps alike (so the side darkens downwards)."""
        camera = self.camera
        width = camera.width
        columns = np.flatnonzero(np.isfinite(near))
        c0, c1 = int(columns[0]), int(columns[-1]) + 1
        shown = index[:, c0:c1] - self._columns[c0:c1]
        side, cap = shown == k * width, shown == (count + k) * width
        mask = side | cap
        rows = np.flatnonzero(mask.any(axis=1))
        if not len(rows):
            return
        r0, r1 = int(rows[0]), int(rows[-1]) + 1
        side, cap, mask = side[r0:r1], cap[r0:r1], mask[r0:r1]
        v = np.arange(r0, r1, dtype=np.float64)[:, None] - camera.cy
        lens = camera.height_m
        t_side = np.where(np.isfinite(near[c0:c1]), near[c0:c1], 0.0)[None, :]
        low, high = heights
        middle = (low + high) / 2
        z_cap = high if lens > high else low  # the cap in view: the top from above, else the bottom
        with np.errstate(divide="ignore", invalid="ignore"):
            t_cap = (lens - z_cap) * camera.fx / v  # where a row meets the cap's plane
        depth = np.where(side, t_side, np.where(cap, t_cap, 0.0)).astype(np.float32)
        px = (eye[0] - centre[0]) + depth * ray[0, c0:c1].astype(np.float32)
        py = (eye[1] - centre[1]) + depth * ray[1, c0:c1].astype(np.float32)
        pz = np.where(side, lens - v * t_side / camera.fx, z_cap).astype(np.float32) - np.float32(middle)
        light = self._light.astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            facing = (px * light[0] + py * light[1] + pz * light[2]) / np.sqrt(px * px + py * py + pz * pz)
        lit = np.float32(self._ambient) + np.float32(self._diffuse) * np.maximum(np.nan_to_num(facing), 0)
        base = self._base[k].astype(np.float32)
        shaded = (np.floor(base[0] * lit).astype(np.uint32) | (np.floor(base[1] * lit).astype(np.uint32) << 8)
                  | (np.floor(base[2] * lit).astype(np.uint32) << 16))
        np.copyto(packed[r0:r1, c0:c1], shaded, where=mask)

    def _draw_markers(self, image: np.ndarray, index: np.ndarray, count: int, pose: Pose2D,
                      eye: np.ndarray) -> None:
        camera = self.camera
        half = panel_size_m() / 2
        for landmark_id, marker in self.markers.items():
            board = self._index.get(marker.board)
            if board is None:
                continue
            (x, y, z), q = pb.getBasePositionAndOrientation(marker.face, physicsClientId=self.client)
            facing = 2 * math.atan2(q[2], q[3])
            normal = np.array([math.cos(facing), math.sin(facing), 0.0])
            if normal[:2] @ (eye - (x, y)) <= 0:
                continue  # seen from behind
            across = np.array([-normal[1], normal[0], 0.0])  # the face's local +y: the viewer's right
            centre = np.array([x, y, z])
            # the quad's corners, as the texture's: top-left, top-right, bottom-right, bottom-left
            corners = np.array([centre + sx * half * across + sz * half * np.array([0.0, 0.0, 1.0])
                                for sx, sz in ((-1, 1), (1, 1), (1, -1), (-1, -1))])
            pixels, depth = camera.project(_to_base(corners, pose))
            if np.any(depth < NEAR_M):
                continue
            u0 = max(0, int(math.floor(pixels[:, 0].min())) - 1)
            v0 = max(0, int(math.floor(pixels[:, 1].min())) - 1)
            u1 = min(camera.width, int(math.ceil(pixels[:, 0].max())) + 2)
            v1 = min(camera.height, int(math.ceil(pixels[:, 1].max())) + 2)
            if u1 <= u0 or v1 <= v0:
                continue
            shown = index[v0:v1, u0:u1] - self._columns[u0:u1]  # (the body each pixel shows) x W
            on_board = (shown == board * camera.width) | (shown == (count + board) * camera.width)
            if not on_board.any():
                continue  # hidden
            side = max(pixels[:, 0].max() - pixels[:, 0].min(), pixels[:, 1].max() - pixels[:, 1].min())
            samples = 1 if side > SUPERSAMPLE_MAX_PX else int(
                min(SUPERSAMPLE_MAX, max(SUPERSAMPLE_MIN, math.ceil(SUPERSAMPLE_LEVELS / max(side, 1.0)))))
            lit = self._ambient + self._diffuse * max(0.0, float(normal @ self._light))
            texture = self._texture(landmark_id, lit)
            size = texture.shape[0]
            source = np.array([[-0.5, -0.5], [size - 0.5, -0.5], [size - 0.5, size - 0.5], [-0.5, size - 0.5]],
                              dtype=np.float32)
            target = ((pixels - (u0, v0) + 0.5) * samples - 0.5).astype(np.float32)
            homography = cv2.getPerspectiveTransform(source, target)
            fine = cv2.warpPerspective(texture, homography, ((u1 - u0) * samples, (v1 - v0) * samples),
                                       flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            if samples > 1:
                fine = cv2.resize(fine, (u1 - u0, v1 - v0), interpolation=cv2.INTER_AREA)
            grey, cover = fine[..., 0], fine[..., 1]
            patch = image[v0:v1, u0:u1]  # a view: drawn in place
            # premultiplied: the texture over what is behind it, where the quad covers part of a pixel
            behind = cv2.multiply(patch, cv2.cvtColor(255 - cover, cv2.COLOR_GRAY2RGB), scale=1 / 255)
            drawn = cv2.add(cv2.cvtColor(grey, cv2.COLOR_GRAY2RGB), behind)
            np.copyto(patch, drawn, where=on_board[..., None])


def _to_base(points: np.ndarray, pose: Pose2D) -> np.ndarray:
    """World points (N x 3) in the frame of a robot base at `pose` (x forward, y left, z up)."""
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    dx, dy = points[:, 0] - pose.x, points[:, 1] - pose.y
    return np.stack([c * dx + s * dy, -s * dx + c * dy, points[:, 2]], axis=1)


def _rows_from(v: np.ndarray, height: int, rounding) -> np.ndarray:
    """Image coordinates v rounded to whole rows, within [-1, height] (int16)."""
    v = np.nan_to_num(v, nan=-1.0, posinf=height, neginf=-1.0)
    return np.clip(rounding(v), -1, height).astype(np.int16)


def _slab(start: np.ndarray, half: np.ndarray, step: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the rays start + t step (per body and column) are inside |x| <= half: t in [lo, hi]
    (a ray parallel to the slab is inside it for every t, or for none)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-half - start) / step, (half - start) / step
    inside = np.abs(start) <= half
    parallel = step == 0
    lo = np.where(parallel, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    hi = np.where(parallel, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    return lo, hi


def _pack(rgb: np.ndarray) -> np.ndarray:
    """Colours (..., 3) in [0, 255] as little-endian RGBX uint32 (a gather moves one word a pixel)."""
    rgb = np.clip(np.asarray(rgb), 0, 255).astype(np.uint32)
    return rgb[..., 0] | (rgb[..., 1] << 8) | (rgb[..., 2] << 16)
