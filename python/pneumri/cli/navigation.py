"""CLI of the robot server: `pneumri serve`."""

from __future__ import annotations

import signal
import sys
import threading

from pneumri.errors import InputError

#: the largest --reach-tolerance-mm [mm]: above a few mm the "reached" target is not the one sent
REACH_TOLERANCE_MM_MAX = 10.0


def register(sub) -> None:
    p = sub.add_parser("serve", help="OpenIGTLink robot server: take targets from the navigation software (3D Slicer) and drive the robot")
    p.add_argument("--robot", default="desai2011", help="built-in robot (desai2011) or a robot TOML file (default: desai2011); docs/navigation.md")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="axis.N.KEY=VALUE", help="override a rig value of axis N, e.g. --set axis.0.hardware.safety.safe_hold_s=0.2 (repeatable)")
    p.add_argument("--backend", choices=["virtual", "comedi"], default="virtual", help="hardware backend (default: virtual, a virtual rig started for the server)")
    p.add_argument("--controller", default="smc1", help="smc1, smc2, smc3, pid, or a controller TOML file (default: smc1)")
    p.add_argument("--controller-set", dest="controller_overrides", action="append", default=[], metavar="KEY=VALUE", help="override a controller parameter, e.g. --controller-set integral_limit_pa=12000 (repeatable)")
    p.add_argument("--igtl-port", type=int, default=18944, help="TCP port of the OpenIGTLink server (default: 18944; 0: a free one)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default: 127.0.0.1, this machine only)")
    p.add_argument("--reach-tolerance-mm", type=float, default=0.5, help="the part of a target no axis can reach that is still accepted [mm] (default: 0.5)")
    p.add_argument("--log", help="MCAP log file of the real-time loop (a START_UP after an emergency writes NAME.2.mcap, ...)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --log file")
    p.add_argument("--live", metavar="[HOST:]PORT", help="stream the loop's log channels to the Foxglove app while it runs, as `pneumri run --live` (HOST default 127.0.0.1; PORT 0: a free one; the URL goes to stderr at each START_UP); docs/rt.md")
    p.set_defaults(func=cmd_serve)


def _check_live(spec: str) -> None:
    """`--live [HOST:]PORT`, checked before anything starts (the loop's own check comes only at START_UP)."""
    host, _, port = spec.rpartition(":")
    if not port.isdigit() or not (0 <= int(port) <= 65535) or (spec.count(":") > 1 and not host.startswith("[")):
        raise InputError(f"--live: got {spec!r}; allowed: [HOST:]PORT with PORT 0..65535 (0: a free one), e.g. 8765 or 127.0.0.1:8765")


def cmd_serve(args) -> int:
    from pneumri import _checks
    from pneumri._output import check_output_file
    from pneumri.navigation.robot import RtRobot, load_robot
    from pneumri.navigation.server import RobotServer

    if not (0 <= args.igtl_port <= 65535):
        raise InputError(f"--igtl-port: got {args.igtl_port}; allowed: a TCP port 0..65535")
    _checks.finite("--reach-tolerance-mm", args.reach_tolerance_mm, 0.0, REACH_TOLERANCE_MM_MAX, unit="mm")
    if args.log is not None:
        check_output_file(args.log, args.overwrite, "--log")
    if args.live is not None:
        _check_live(args.live)
    robot = RtRobot(load_robot(args.robot, args.overrides), backend=args.backend, controller=args.controller,
                    controller_overrides=args.controller_overrides, log=args.log, live=args.live)
    try:
        server = RobotServer(robot, host=args.host, port=args.igtl_port, reach_tolerance_m=args.reach_tolerance_mm * 1e-3)
    except OSError as exc:
        raise InputError(f"--igtl-port: got {args.igtl_port} on {args.host}: cannot listen ({exc.strerror}); allowed: a free TCP port") from None
    host, port = server.address
    # the first line is machine-read (tests, scripts): where to connect
    print(f"pneumri serve: robot {robot.robot.name} ({robot.kinematics.axes} {'axis' if robot.kinematics.axes == 1 else 'axes'}), OpenIGTLink on {host}:{port}", flush=True)

    def stop(*_):
        server.stop()

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    th = threading.Thread(target=server.serve_forever, name="igtl", daemon=True)
    th.start()
    try:
        while th.is_alive():
            th.join(0.1)
            # while the loop runs, its own handler takes SIGINT/SIGTERM (an operator stop)
            if robot.stop_signalled():
                server.stop()
    finally:
        robot.close()
    print("pneumri serve: stopped (safe state, loop ended)", file=sys.stderr)
    return 0
