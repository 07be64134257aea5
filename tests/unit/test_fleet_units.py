"""The parts of a fleet that need no network: the router's config, a client session's config,
where the robots of one world start, and one scene with several robot bodies."""

from __future__ import annotations

import argparse
import json
import math

import pytest

from api.errors import RobotError
from api.robot import Pose2D
from api.router import DEFAULT_ROUTER_PORT, listening, router_config
from api.security import Action, Role, acl_config, allows
from api.session import build_config
from cli.sim import robot_names
from sim.camera import CameraModel
from sim.scene import Scene
from sim.world import FLEET_SPACING_M, load_world, start_poses, world_from_dict


def _get(config, key):
    return json.loads(config.get_json(key))


def test_a_router_listens_on_loopback_by_default_with_no_scouting_or_gossip_connections():
    config = router_config()
    assert _get(config, "mode") == "router"
    assert listening(config) == [f"tcp/127.0.0.1:{DEFAULT_ROUTER_PORT}"]
    assert _get(config, "scouting/multicast/enabled") is False
    assert _get(config, "scouting/gossip/autoconnect") == {"router": [], "peer": []}
    assert _get(config, "connect/endpoints") == []


def test_a_router_listens_where_it_is_told_and_a_config_file_cannot_change_its_mode(tmp_path):
    path = tmp_path / "router.json5"
    path.write_text('{"mode": "peer", "listen": {"endpoints": ["tcp/127.0.0.1:7999"]}}')
    assert listening(router_config(config_file=path)) == ["tcp/127.0.0.1:7999"]
    assert _get(router_config(config_file=path), "mode") == "router"
    assert listening(router_config(["tcp/0.0.0.0:7447"], path)) == ["tcp/0.0.0.0:7447"]


def test_a_router_that_listens_nowhere_is_refused():
    with pytest.raises(RobotError, match="must listen somewhere"):
        router_config([])


def test_a_routers_links_may_carry_what_any_role_sends_and_it_originates_nothing():
    acl = acl_config(["cobot1", "cobot2"])
    policy = next(p for p in acl["policies"] if p["subjects"] == ["router"])
    rules = [r for r in acl["rules"] if r["id"] in policy["rules"]]
    assert rules == [{"id": "router-1", "permission": "allow", "flows": ["ingress"],
                      "messages": [str(a) for a in Action], "key_exprs": ["teachbot/**"]}]
    for action in Action:
        assert not allows(Role.ROUTER, action, "teachbot/robot/cobot2/state")


def test_a_client_listens_nowhere_and_needs_an_endpoint_to_connect_to():
    config = build_config(["tcp/10.0.0.1:7447"], None, mode="client")
    assert _get(config, "mode") == "client"
    assert _get(config, "listen/endpoints") == []
    assert _get(config, "connect/endpoints") == ["tcp/10.0.0.1:7447"]
    with pytest.raises(RobotError, match="needs --connect"):
        build_config(None, None, mode="client")
    with pytest.raises(RobotError, match="peer .* or client"):
        build_config(["tcp/10.0.0.1:7447"], None, mode="router")


def test_robots_of_one_world_start_beside_each_other_or_at_their_own_places():
    world = load_world("get_coffee")
    poses = start_poses(world, ["cobot1", "cobot2", "cobot3"])
    start = world.robot
    assert poses[0] == start
    assert poses[1] == Pose2D(start.x, start.y + FLEET_SPACING_M, start.theta)  # to its left
    assert poses[2] == Pose2D(start.x, start.y - FLEET_SPACING_M, start.theta)  # to its right
    assert start_poses(world, ["counter"]) == [world.places["counter"]]


def test_robot_names_come_from_robots_or_name_and_must_differ():
    def names(robots=None, name="cobot"):
        return robot_names(argparse.Namespace(robots=robots, name=name))

    assert names() == ["cobot"]
    assert names("cobot1, cobot2") == ["cobot1", "cobot2"]
    with pytest.raises(RobotError, match="distinct names"):
        names("cobot1,cobot1")
    with pytest.raises(RobotError):
        names("cobot/1")


@pytest.fixture
def fleet_scene():
    world = world_from_dict({"format": "teachbot-world", "version": 1, "name": "two",
                             "robot": {"x": 0, "y": 0}}, "two robots")
    scene = Scene(world, CameraModel(), robots=start_poses(world, ["a", "b"]))
    yield scene
    scene.close()


def test_each_robot_body_is_an_obstacle_to_the_others(fleet_scene):
    assert fleet_scene.robot_count == 2
    assert fleet_scene.clearance(Pose2D(0, 0, 0), index=0) > 0
    assert fleet_scene.clearance(Pose2D(0, 0.4, 0), index=0) > 0  # 0.1 m between the bodies
    assert fleet_scene.clearance(Pose2D(0, 0.9, 0), index=0) < 0  # into robot b
    fleet_scene.set_robot(Pose2D(0, 0, 0), 0)  # a clearance check leaves the body where it looked
    assert fleet_scene.clearance(Pose2D(0, 0.1, 0), index=1) < 0  # b into robot a


def test_a_robot_is_in_the_other_robots_camera_frame(fleet_scene):
    empty = fleet_scene.render(Pose2D(-2.0, 5.0, 0.0))  # looking at nothing
    facing_b = fleet_scene.render(Pose2D(-2.0, 1.0, 0.0))  # b is 2 m ahead
    centre = (slice(100, 200), slice(140, 180))
    assert facing_b[centre].mean() < empty[centre].mean() - 30, "the robot body is dark"
    assert not math.isnan(float(facing_b.mean()))


def test_every_networked_subcommand_can_join_a_router_as_a_client():
    from cli.main import build_parser

    parser = build_parser()
    for command in (["sim"], ["daemon"], ["run", "get coffee"], ["remote", "stop"]):
        args = parser.parse_args([*command, "--mode", "client", "--connect", "tcp/10.0.0.1:7447"])
        assert args.zenoh_mode == "client" and args.connect == ["tcp/10.0.0.1:7447"], command
    router = parser.parse_args(["router", "--listen", "tcp/0.0.0.0:7447"])
    assert router.listen == ["tcp/0.0.0.0:7447"] and router.secure is None
