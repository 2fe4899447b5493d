"""`gmpcc status`: the robot's mission as the robot bridge reports it, and where the robot is.

    gmpcc status [--json] [--timeout S] [zenoh flags]

Prints the next mission/status (the bridge publishes it every second and at every change):
idle, active (progress along the path and the distance left), succeeded, aborted or cancelled
(with the reason); and the robot's position and speed from robot/state. --json: one object
{"mission": {id, state, reason, progress_m, remaining_m, ...}, "robot": {x_m, y_m, heading_rad,
v_mps, stamp_s}}. Exit codes: 0 a status arrived, 3 none within --timeout (no robot bridge).
"""
from __future__ import annotations

import argparse
import sys

from cli.mission_tool import (EXIT_NO_BRIDGE, EXIT_OK, MissionLink, add_timeout_argument,
                              as_json, describe)
from common.runtime.session import add_zenoh_arguments


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_timeout_argument(p, 3.0, "a status (published every second)")
    add_zenoh_arguments(p)


def run(args: argparse.Namespace) -> int:
    with MissionLink(args) as link:
        status = link.next_status(args.timeout)
        if status is None:
            print(f"gmpcc status: no mission status on namespace {args.ns} within "
                  f"{args.timeout:g} s (is a robot bridge running?)", file=sys.stderr)
            return EXIT_NO_BRIDGE
        robot = link.robot_state(0.5)
        if args.json:
            print(as_json(status, robot))
        else:
            print(describe(status))
            if robot is not None:
                print(f"robot at ({robot.x_m:.2f}, {robot.y_m:.2f}), heading "
                      f"{robot.heading_rad:.2f} rad, {robot.v_mps:.2f} m/s")
        return EXIT_OK
