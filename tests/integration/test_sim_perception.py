"""Perception from rendered frames (ArUco + solvePnP), checked against the sim's ground truth.

The accuracy bound (distance error < 3 %, bearing error < 1 deg over 0.3-3 m), at the
default 320x240 camera, where a 0.2 m marker is only ~13 px wide at 3 m; with each renderer
(the default, raster where it can draw the world, and TinyRenderer, its fallback), and with the
default renderer at 640x480 too.
"""

import json
import math

import pytest


# landmark 1 straight ahead, 3 m from the body; landmark 2 to the left behind a wall
WORLD = {
    "format": "teachbot-world", "version": 1, "name": "perception_range",
    "robot": {"x": 0.0, "y": 0.0, "theta_deg": 0},
    "walls": [{"from": [-1.0, 1.2], "to": [1.0, 1.2], "note": "hides landmark 2"}],
    "landmarks": [{"id": 1, "x": 3.25, "y": 0.0, "facing_deg": 180},
                  {"id": 2, "x": 0.0, "y": 2.5, "facing_deg": -90}],
}


# None: the sim's default renderer (auto: raster on these worlds)
RENDERERS = [pytest.param(None, id="default"), pytest.param("tiny", id="tiny")]


def _args(renderer):
    return [] if renderer is None else ["--renderer", renderer]


@pytest.fixture
def range_world(tmp_path):
    path = tmp_path / "perception_range.json"
    path.write_text(json.dumps(WORLD))
    return path


def _observed_and_true(sim, landmark_id):
    truth = sim.settled_truth()  # at rest, and the frame taken with it
    sim.wait_for(lambda: sim.landmarks.t >= truth.t)
    frame = min(sim.history["landmarks"][-30:], key=lambda m: abs(m.t - truth.t))
    return frame.get(landmark_id), truth.landmark(landmark_id)


@pytest.mark.parametrize("renderer, size", [pytest.param(None, None, id="default"),
                                             pytest.param("tiny", None, id="tiny"),
                                             pytest.param(None, (640, 480), id="default-640x480")])
def test_distance_and_bearing_match_ground_truth_over_the_range(sim_factory, range_world, renderer, size):
    camera = [] if size is None else ["--width", str(size[0]), "--height", str(size[1])]
    sim = sim_factory(world=str(range_world), speed=3, args=_args(renderer) + camera)  # default: 320x240
    checked = []
    for step in (0.0, 0.5, 0.5, 0.5, 0.5, 0.5, 0.2):  # body distance 3.0, 2.5, ..., 0.5, 0.3 m
        if step:
            assert sim.move(dx=step).ok
        for turn in (0.0, math.radians(20), math.radians(-40), math.radians(20)):
            if turn:
                assert sim.move(dtheta=turn, vr=1.0).ok
            seen, truth = _observed_and_true(sim, 1)
            assert truth.in_view and seen is not None, (truth, sim.landmarks)
            assert abs(seen.distance - truth.distance) < 0.03 * truth.distance, (seen, truth)
            assert abs(math.degrees(seen.bearing - truth.bearing)) < 1.0, (seen, truth)
            checked.append(round(truth.distance, 2))
    assert min(checked) <= 0.31 and max(checked) >= 2.99


@pytest.mark.parametrize("renderer", RENDERERS)
def test_landmarks_leave_the_list_outside_the_view_or_behind_a_wall(sim_factory, range_world, renderer):
    sim = sim_factory(world=str(range_world), speed=3, args=_args(renderer))
    seen, truth = _observed_and_true(sim, 1)
    assert seen is not None and truth.in_view
    assert sim.move(dtheta=math.radians(50), vr=1.0).ok  # landmark 1 now 50 deg right: outside the 37.5 deg
    seen, truth = _observed_and_true(sim, 1)
    assert seen is None and not truth.in_view
    assert sim.move(dtheta=math.radians(40), vr=1.0).ok  # facing landmark 2, which the wall hides
    sim.wait_sim_time(0.3)
    assert all(frame.get(2) is None for frame in sim.history["landmarks"][-8:])
    assert sim.truth.landmark(2).in_view is False
    assert abs(sim.truth.landmark(2).bearing) < math.radians(2)  # it is straight ahead, occluded
    # go round the wall's end (it ends at x = 1 m) to (1.6, 1.0) and face landmark 2: it appears
    assert sim.move(dy=-1.6).ok
    assert sim.move(dx=1.0).ok
    assert sim.move(dtheta=math.radians(47), vr=1.0).ok
    seen, truth = _observed_and_true(sim, 2)
    assert truth.in_view and seen is not None, (truth, sim.landmarks)
