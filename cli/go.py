"""`gmpcc go`: give the robot a mission (a goal or a path) and, with --wait, follow it to its end.

    gmpcc go --to X,Y [--speed MPS] [--width M] [--time-limit S] [--end stop|pass] [--wait]
    gmpcc go --path FILE.yaml [...]

--to: the straight segment from where the robot is when the bridge takes the mission to (X, Y)
[m]. --path: a YAML file `waypoints_m: [[x, y], ...]` (at least two distinct), optionally
`road_width_m` and `v_ref_mps` (the flags win). Unset values take the robot bridge's defaults
(6 m road, 2 m/s, a 600 s limit). End 'stop' (default): the robot comes to rest within 0.3 m of
the end point and holds there; 'pass': it drives on and the mission succeeds once past the end.
A new mission replaces the running one; `gmpcc cancel` stops it, `gmpcc status` shows it.

The mission is checked here first (finite numbers, two distinct waypoints, ranges), then by the
bridge (the same checks, from the robot's position, and its geofence): a refused mission is
reported with the reason, and the running one goes on. The request is repeated until the bridge
answers (every 0.5 s, up to --timeout). Exit codes: 0 the mission was taken (with --wait: it
succeeded); 1 with --wait it was aborted or cancelled (the reason is printed); 2 bad arguments
or refused; 3 no robot bridge answered, or its status stopped during --wait; 130 interrupted
during --wait (the mission goes on).
"""
from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from cli.mission_tool import (ENDED, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_NO_BRIDGE, EXIT_OK,
                              EXIT_REFUSED, MissionLink, add_timeout_argument, as_json, describe,
                              new_id)
from common.config import ConfigError, WorldConfig, bounded, load_yaml
from common.messages import MISSION_ENDS, Mission
from common.runtime.session import add_zenoh_arguments
from common.security import OPERATOR
from services.robot_bridge.mission import check_mission

STATUS_LOST_S = 5.0     # --wait: no status of the mission for this long means the bridge is gone


@dataclass(frozen=True)
class PathFile:
    """A `gmpcc go --path` file."""

    waypoints_m: list[tuple[float, float]]
    road_width_m: float | None = bounded(None, 0.0, 100.0)
    v_ref_mps: float | None = bounded(None, 0.0, 20.0)


def _point(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres, got {text!r}") from None
    return x, y


def add_arguments(p: argparse.ArgumentParser) -> None:
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--to", type=_point, metavar="X,Y", help="goal position [m]")
    where.add_argument("--path", metavar="FILE.yaml", help="path file (waypoints_m: [[x, y], ...])")
    p.add_argument("--speed", type=float, default=None, metavar="MPS",
                   help="preferred speed [m/s] (default: the bridge's, 2)")
    p.add_argument("--width", type=float, default=None, metavar="M",
                   help="road width [m] (default: the bridge's, 6)")
    p.add_argument("--time-limit", type=float, default=None, metavar="S",
                   help="abort after S seconds (default: the bridge's, 600)")
    p.add_argument("--end", choices=MISSION_ENDS, default="stop",
                   help="stop: at rest at the end point; pass: drive past it (default %(default)s)")
    p.add_argument("--id", default=None, help="the mission's id (default: a fresh one)")
    p.add_argument("--wait", action="store_true",
                   help="follow the mission to its end; exit 0 only if it succeeded")
    p.add_argument("--json", action="store_true", help="print the final status as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress lines while waiting")
    add_timeout_argument(p, 10.0, "the bridge's answer")
    add_zenoh_arguments(p, identity=OPERATOR)   # with --certs: whoever gives missions


def build_mission(args: argparse.Namespace) -> Mission:
    """The mission the arguments describe, checked as far as possible without the robot
    (ConfigError names what is wrong)."""
    width, speed = args.width, args.speed
    if args.path is not None:
        spec = load_yaml(PathFile, args.path)
        waypoints = np.asarray(spec.waypoints_m, dtype=float).reshape(-1, 2)
        width = spec.road_width_m if width is None else width
        speed = spec.v_ref_mps if speed is None else speed
        kind, goal = "path", np.zeros(2)
    else:
        kind, goal, waypoints = "goal", np.asarray(args.to, dtype=float), np.zeros((0, 2))
    msg = Mission(stamp_s=time.time(), id=args.id or new_id("go"), kind=kind,
                  waypoints_m=waypoints, goal_m=goal, road_width_m=float(width or 0.0),
                  v_ref_mps=float(speed or 0.0), time_limit_s=float(args.time_limit or 0.0),
                  end=args.end)
    for name, value in (("--speed", args.speed), ("--width", args.width),
                        ("--time-limit", args.time_limit)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ConfigError(name, f"must be a positive number, got {value}")
    reason = check_mission(msg, WorldConfig())
    if reason:
        raise ConfigError("", f"bad mission: {reason}")
    return msg


def run(args: argparse.Namespace) -> int:
    try:
        msg = build_mission(args)
    except ConfigError as exc:
        print(f"gmpcc go: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr, flush=True))
    try:
        with MissionLink(args) as link:
            answer = link.request(msg, args.timeout, stop)
            if answer is None:
                print(f"gmpcc go: no robot bridge answered on namespace {args.ns} within "
                      f"{args.timeout:g} s", file=sys.stderr)
                return EXIT_INTERRUPTED if stop.is_set() else EXIT_NO_BRIDGE
            if answer.state == "refused":
                print(f"gmpcc go: refused: {answer.reason}", file=sys.stderr)
                return EXIT_REFUSED
            if args.wait:
                say(f"gmpcc go: {describe(answer)}")
            final = shown = answer
            while args.wait and final.state not in ENDED:
                status = link.next_status(STATUS_LOST_S, stop, msg.id)
                if status is None:
                    if stop.is_set():
                        say(f"gmpcc go: interrupted; mission {msg.id} goes on "
                            "(gmpcc cancel stops it)")
                        return EXIT_INTERRUPTED
                    print(f"gmpcc go: no status of mission {msg.id} for {STATUS_LOST_S:g} s",
                          file=sys.stderr)
                    return EXIT_NO_BRIDGE
                final = status
                if final.state not in ENDED and abs(final.progress_m - shown.progress_m) >= 0.05:
                    say(f"gmpcc go: {describe(final)}")
                    shown = final
            robot = None
            if args.wait:   # where it stopped: the bridge holds it at rest once a mission ends
                robot = link.wait_at_rest(3.0, after_s=final.stamp_s) or link.robot_state(0.5)
            if args.json:
                print(as_json(final, robot))
            else:
                where = ("" if robot is None else f"; robot at ({robot.x_m:.2f}, "
                         f"{robot.y_m:.2f}), {robot.v_mps:.2f} m/s")
                print(f"gmpcc go: {describe(final)}{where}")
            if not args.wait:
                return EXIT_OK
            return EXIT_OK if final.state == "succeeded" else EXIT_FAILED
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
