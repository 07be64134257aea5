"""The raster renderer draws what TinyRenderer draws: the same pixels nearly everywhere, the same
landmarks seen, the same poses within a fraction of a percent, occlusion by walls, people and
other robots, and it gives way to TinyRenderer on a world it cannot draw."""

import logging
import math

import numpy as np
import pybullet as pb
import pytest

from api.robot import ROBOT_RADIUS_M, Pose2D, RobotError
from sim.camera import CameraModel
from sim.perception import LandmarkDetector
from sim.render_choice import RASTER, TINY, open_renderer
from sim.scene import LIGHT, ROBOT_HEIGHT_M, ROBOT_RGBA, Scene
from sim.world import load_world, world_from_dict

# landmark 1 straight ahead, 3 m from the body; landmark 2 to the left behind a wall
RANGE_WORLD = {
    "format": "teachbot-world", "version": 1, "name": "render_range",
    "robot": {"x": 0.0, "y": 0.0, "theta_deg": 0},
    "walls": [{"from": [-1.0, 1.2], "to": [1.0, 1.2]}],
    "landmarks": [{"id": 1, "x": 3.25, "y": 0.0, "facing_deg": 180},
                  {"id": 2, "x": 0.0, "y": 2.5, "facing_deg": -90}],
}

VIEWS = {  # world, pose: the bench's views and a few more
    "lab door": ("get_coffee", Pose2D(-1.0, 0.0, 0.0)),
    "wall fills view": ("get_coffee", Pose2D(2.15, 0.0, 0.0)),
    "bend": ("get_coffee", Pose2D(2.15, 0.0, -math.pi / 2)),
    "cafe": ("get_coffee", Pose2D(2.15, -5.0, 0.0)),
    "empty, sign 2 m": ("empty", Pose2D(0.0, 0.0, 0.0)),
    "empty, sign 1 m": ("empty", Pose2D(1.0, 0.0, 0.0)),
    "empty, sign at an angle": ("empty", Pose2D(0.5, 0.6, -0.3)),
    "person's sign": ("follow_sign", None),
}


def _scene(world, width=320, height=240):
    world = world_from_dict(world) if isinstance(world, dict) else load_world(world)
    return Scene(world, CameraModel(width, height))


def _frames(scene, pose):
    tiny = open_renderer(TINY, scene, LIGHT).render(pose)
    raster = open_renderer(RASTER, scene, LIGHT).render(pose)
    return tiny, raster


@pytest.mark.parametrize("size", [(320, 240), (640, 480)], ids=["320x240", "640x480"])
@pytest.mark.parametrize("view", list(VIEWS), ids=list(VIEWS))
def test_the_same_view_gives_the_same_pixels_landmarks_and_poses(view, size):
    world, pose = VIEWS[view]
    scene = _scene(world, *size)
    try:
        pose = pose or scene.world.robot
        tiny, raster = _frames(scene, pose)
        assert raster.shape == tiny.shape and raster.dtype == np.uint8
        differ = np.abs(tiny.astype(int) - raster.astype(int)).max(axis=2) > 8
        assert differ.mean() < 0.04, f"{differ.mean():.1%} of the pixels differ"
        detector = LandmarkDetector(scene.camera)
        seen_tiny = {m.id: m for m in detector.detect(tiny)}
        seen_raster = {m.id: m for m in detector.detect(raster)}
        assert set(seen_raster) == set(seen_tiny)
        truth = {t.id: t for t in scene.landmark_truth(pose)}
        assert {i for i, t in truth.items() if t.in_view} >= set(seen_raster)
        for landmark_id, seen in seen_raster.items():
            true = truth[landmark_id]
            # raster's pose is as close to the truth as TinyRenderer's (which is within ~2 %)
            assert abs(seen.distance - true.distance) < 0.015 * true.distance, (seen, true)
            assert abs(seen.distance - seen_tiny[landmark_id].distance) < 0.03 * true.distance
            assert abs(math.degrees(seen.bearing - true.bearing)) < 0.5, (seen, true)
    finally:
        scene.close()


def test_a_marker_behind_a_wall_is_not_seen_and_round_the_wall_it_is():
    scene = _scene(RANGE_WORLD)
    try:
        detector = LandmarkDetector(scene.camera)
        renderer = open_renderer(RASTER, scene, LIGHT)
        facing_2 = Pose2D(0.0, 0.0, math.pi / 2)  # landmark 2 straight ahead, behind the wall
        assert detector.detect(renderer.render(facing_2)) == []
        assert not scene.landmark_truth(facing_2)[1].in_view
        # from (1.6, 1.0), past the wall's end, landmark 2 is in sight
        round_the_end = Pose2D(1.6, 1.0, math.atan2(2.5 - 1.0, 0.0 - 1.6))
        assert [m.id for m in detector.detect(renderer.render(round_the_end))] == [2]
        # and landmark 1 ahead is seen from the start
        assert [m.id for m in detector.detect(renderer.render(Pose2D(0.0, 0.0, 0.0)))] == [1]
    finally:
        scene.close()


def _cylinder(scene, x, y, radius, height, rgba):
    visual = pb.createVisualShape(pb.GEOM_CYLINDER, radius=radius, length=height, rgbaColor=rgba,
                                  physicsClientId=scene.client)
    return pb.createMultiBody(0, -1, visual, basePosition=(x, y, height / 2), physicsClientId=scene.client)


def test_another_robot_or_a_person_in_front_of_a_marker_hides_it():
    scene = _scene(RANGE_WORLD)
    try:
        detector = LandmarkDetector(scene.camera)
        renderer = open_renderer(RASTER, scene, LIGHT)
        ahead = Pose2D(0.0, 0.0, 0.0)
        assert [m.id for m in detector.detect(renderer.render(ahead))] == [1]
        person = _cylinder(scene, 1.5, 0.0, 0.2, 1.7, (0.25, 0.35, 0.6, 1.0))  # added after the start
        tiny = open_renderer(TINY, scene, LIGHT).render(ahead)
        raster = renderer.render(ahead)
        assert detector.detect(raster) == [] and detector.detect(tiny) == []
        differ = np.abs(tiny.astype(int) - raster.astype(int)).max(axis=2) > 8
        assert differ.mean() < 0.02  # the person is shaded as TinyRenderer shades it
        pb.removeBody(person, physicsClientId=scene.client)
        # a second robot, short: the marker 0.8 m up stays in sight over it, its top is drawn
        _cylinder(scene, 1.5, 0.0, ROBOT_RADIUS_M, ROBOT_HEIGHT_M, ROBOT_RGBA)
        tiny = open_renderer(TINY, scene, LIGHT).render(ahead)
        raster = renderer.render(ahead)
        assert [m.id for m in detector.detect(raster)] == [1]
        u, v = scene.camera.width // 2, scene.camera.height - 1  # straight down the view: its body
        assert np.abs(raster[v, u].astype(int) - tiny[v, u].astype(int)).max() <= 2
        assert raster[v, u].max() < 128
        differ = np.abs(tiny.astype(int) - raster.astype(int)).max(axis=2) > 8
        assert differ.mean() < 0.02
    finally:
        scene.close()


def test_the_robots_own_body_is_not_drawn():
    scene = _scene("empty")
    try:
        pose = scene.world.robot
        scene.set_robot(pose)
        raster = open_renderer(RASTER, scene, LIGHT).render(pose)
        tiny = open_renderer(TINY, scene, LIGHT).render(pose)
        differ = np.abs(tiny.astype(int) - raster.astype(int)).max(axis=2) > 8
        assert differ.mean() < 0.01
    finally:
        scene.close()


def test_auto_takes_raster_and_falls_back_to_tiny_on_a_world_it_cannot_draw(caplog):
    scene = _scene("get_coffee")
    try:
        with caplog.at_level(logging.INFO, logger="teachbot.sim"):
            assert open_renderer("auto", scene, LIGHT).name == RASTER
        assert "camera renderer: raster" in caplog.text
        raster = open_renderer("auto", scene, LIGHT)
        sphere = pb.createVisualShape(pb.GEOM_SPHERE, radius=0.2, physicsClientId=scene.client)
        pb.createMultiBody(0, -1, sphere, basePosition=(1.0, 0.0, 0.8), physicsClientId=scene.client)
        caplog.clear()
        with caplog.at_level(logging.INFO, logger="teachbot.sim"):
            assert open_renderer("auto", scene, LIGHT).name == TINY
        assert "raster cannot draw this world" in caplog.text and "geometry type" in caplog.text
        with pytest.raises(RobotError, match="--renderer tiny"):
            open_renderer(RASTER, scene, LIGHT)
        # a raster renderer opened before the sphere came hands its frames to TinyRenderer
        pose = scene.world.robot
        frame = raster.render(pose)
        assert np.array_equal(frame, open_renderer(TINY, scene, LIGHT).render(pose))
        with pytest.raises(RobotError, match="unknown renderer 'egl'"):
            open_renderer("egl", scene, LIGHT)
    finally:
        scene.close()
