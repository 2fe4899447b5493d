"""`gmpcc cancel`: end the robot's current mission; the robot brakes to rest and holds there.

    gmpcc cancel [--timeout S] [--no-wait] [--json] [zenoh flags]

The cancel request is repeated until the robot bridge answers (every 0.5 s, up to --timeout)
with the status it leaves: the mission cancelled, or, when none was running, what there is.
Then, unless --no-wait, it waits until the robot is at rest (the bridge brakes at its emergency
deceleration, 3 m/s^2: at rest within v / 3 s) and prints where. Exit codes: 0 answered (and at
rest), 1 not at rest within --timeout, 3 no robot bridge answered.
"""
from __future__ import annotations

import argparse
import sys
import time

from cli.mission_tool import (EXIT_FAILED, EXIT_NO_BRIDGE, EXIT_OK, MissionLink,
                              add_timeout_argument, as_json, describe, new_id)
from common.messages import Mission
from common.runtime.session import add_zenoh_arguments
from common.security import OPERATOR


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-wait", action="store_true", help="do not wait for the robot at rest")
    p.add_argument("--json", action="store_true", help="print the answer as JSON")
    add_timeout_argument(p, 10.0, "the answer, and then for the robot at rest")
    add_zenoh_arguments(p, identity=OPERATOR)   # with --certs: whoever gives missions


def run(args: argparse.Namespace) -> int:
    msg = Mission(stamp_s=time.time(), id=new_id("cancel"), kind="cancel")
    with MissionLink(args) as link:
        answer = link.request(msg, args.timeout)
        if answer is None:
            print(f"gmpcc cancel: no robot bridge answered on namespace {args.ns} within "
                  f"{args.timeout:g} s", file=sys.stderr)
            return EXIT_NO_BRIDGE
        robot = None
        if not args.no_wait:
            robot = link.wait_at_rest(args.timeout, after_s=answer.stamp_s)
        if args.json:
            print(as_json(answer, robot))
        else:
            rest = ("" if robot is None else
                    f"; robot at rest at ({robot.x_m:.2f}, {robot.y_m:.2f})")
            print(f"gmpcc cancel: {describe(answer)}{rest}")
        if not args.no_wait and robot is None:
            print(f"gmpcc cancel: the robot is not at rest after {args.timeout:g} s",
                  file=sys.stderr)
            return EXIT_FAILED
        return EXIT_OK
