"""`teachbot sim`: run the simulated CoBot as its own process, serving the robot API over zenoh."""

from __future__ import annotations

import argparse

from cli.zenoh_args import add_zenoh_arguments

DESCRIPTION = """\
Run a simulated CoBot (pybullet, holonomic base, forward camera, ArUco landmarks) in a world,
serving the teachbot robot API under teachbot/robot/NAME/ over zenoh: cmd_vel, move, brake,
stop, release, reset, state, landmarks, camera, truth, alive. Runs until Ctrl-C or SIGTERM.
"""

EPILOG = """\
examples:
  teachbot sim --world get_coffee            # then, in another terminal: teachbot run ...
  teachbot sim --world follow_sign --speed 4 # 4x faster than real time (timestamps are sim time)
  teachbot sim --world my_world.json --name cobot2 --listen tcp/127.0.0.1:7451
  teachbot sim --secure DIR                  # the robot cobot, with its own certificate
  teachbot sim --secure DIR --name cobot2    # after `teachbot secure add-robot DIR cobot2`
  teachbot sim --world get_coffee --robots cobot1,cobot2  # two robots in one world
  teachbot sim --robots cobot1,cobot2 --connect tcp/ROUTER:7447  # through `teachbot router`
  teachbot sim --list-worlds
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("sim", help="run the simulated robot (pybullet) over zenoh",
                                   description=DESCRIPTION, epilog=EPILOG,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--world", default="empty", metavar="NAME|FILE",
                        help="a shipped world (empty, follow_sign, get_coffee, get_coffee_closed) "
                             "or a world JSON file (default: empty)")
    parser.add_argument("--name", default="cobot",
                        help="robot name: keys live under teachbot/robot/NAME/ (default: "
                             "cobot); with --secure, the robot's identity in DIR, which may "
                             "publish and serve under that name only")
    parser.add_argument("--robots", metavar="NAME,NAME...", default=None,
                        help="several robots in one world, one process: each its own API "
                             "under its name, each an obstacle to the others; a robot starts "
                             "at the world's place named after it, else beside the world's "
                             "start, 1 m apart (replaces --name)")
    parser.add_argument("--speed", type=float, default=1.0, metavar="N",
                        help="run N times faster than real time, at most (default: 1)")
    parser.add_argument("--gui", action="store_true",
                        help="open pybullet's GUI window (needs a display); frames still come "
                             "from the --renderer")
    parser.add_argument("--renderer", default="auto", choices=("auto", "raster", "tiny"),
                        help="camera renderer: raster (our own, fast) or tiny (pybullet's "
                             "TinyRenderer); auto: raster where it can draw the world, else tiny "
                             "(default: auto)")
    parser.add_argument("--width", type=int, default=320,
                        help="camera width in pixels (default: 320)")
    parser.add_argument("--height", type=int, default=240,
                        help="camera height in pixels (default: 240)")
    parser.add_argument("--hfov", type=float, default=75.0, metavar="DEG",
                        help="camera horizontal field of view in degrees (default: 75)")
    parser.add_argument("--list-worlds", action="store_true",
                        help="list the shipped worlds and exit")
    parser.add_argument("--log-level", default="info",
                        choices=("debug", "info", "warning", "error"),
                        help="stderr log level (default: info)")
    add_zenoh_arguments(parser, "Where `teachbot run`, `daemon` and `remote` find this robot.")
    parser.set_defaults(func=run_sim)


def run_sim(args: argparse.Namespace) -> int:
    import logging
    import signal

    from api.robot import RobotError
    from sim.camera import CameraModel
    from sim.world import load_world, world_names

    if args.list_worlds:
        for name in world_names():
            print(name)
        return 0
    logging.basicConfig(level=args.log_level.upper(),
                        format="teachbot sim: %(levelname)s: %(message)s")
    if args.width < 16 or args.height < 16 or not 10 <= args.hfov <= 170:
        raise RobotError("camera needs --width/--height >= 16 and 10 <= --hfov <= 170")
    names = robot_names(args)
    world = load_world(args.world)

    import zenoh

    from sim.server import WorldServer

    zenoh.init_log_from_env_or("error")
    sessions = []
    try:
        if args.secure is None:  # one session serves every robot's keys
            shared = robot_session(args, names[0], first=True)
            sessions = [(name, shared) for name in names]
        else:  # each robot its own identity, so its own session (see robot_session)
            for index, name in enumerate(names):
                sessions.append((name, robot_session(args, name, first=index == 0)))
        server = WorldServer.of(world, sessions, args.speed,
                                CameraModel(args.width, args.height, args.hfov), gui=args.gui,
                                renderer=args.renderer)
        handler = lambda signum, frame: server.stop()  # noqa: E731
        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)
        server.run()
    finally:
        for session in {id(session): session for _, session in sessions}.values():
            session.close()
    return 0


def robot_names(args: argparse.Namespace) -> list[str]:
    """The robots this process serves: --robots, else --name (each name validated)."""
    from api.robot import RobotError, robot_key

    names = [args.name] if args.robots is None else [
        name.strip() for name in args.robots.split(",") if name.strip()]
    if not names or len(set(names)) != len(names):
        raise RobotError(f"--robots needs distinct names, e.g. cobot1,cobot2: got {args.robots!r}")
    for name in names:
        robot_key(name, "alive")  # validates the name
    return names


def robot_session(args: argparse.Namespace, name: str, first: bool):
    """The zenoh session of the robot `name`. Without --secure one session serves every robot
    of the process. With --secure each robot shows its own identity (`robot.<name>`, whose
    grants name its own keys only), so each has a session of its own, as if it were a process
    of its own: the first takes the endpoint flags as given; each other one listens nowhere and
    connects to the first's listeners and to the --connect endpoints (the router). With no
    flags, the set-up's files do that on their own (the others find the robots' port taken, and
    connect there), and its clients listen, so every robot reaches them."""
    from api.security import Role
    from api.session import open_session
    from cli.zenoh_args import endpoints_from_args

    connect, listen = endpoints_from_args(args)
    if args.zenoh_mode == "client":  # every robot's session reaches the router on its own
        return open_session(connect, [], args.zenoh_config, secure=args.secure,
                            role=Role.ROBOT, robot=name, mode=args.zenoh_mode)
    if not first and (connect is not None or listen is not None):
        reach = [e for e in listen or [] if not e.endswith(":0")]
        connect, listen = list(connect or []) + reach, []
    return open_session(connect, listen, args.zenoh_config, secure=args.secure,
                        role=Role.ROBOT, robot=name)
