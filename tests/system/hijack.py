"""The hijack of issue 11, measured: a rogue session publishes well-formed robot/cmd at 100 Hz
while the MPCC drives, and an observer counts the robot/state samples whose applied command is
the rogue's (the bridge applies the newest command it accepted, so a sample carrying the rogue's
acceleration and turn rate is a sample the rogue held the robot in).

    python -m tests.system.hijack [--rogue-certs DIR --rogue-identity guidance] \
        [--certs DIR] [-e ENDPOINT ...] [--duration 3.2]

The rogue's command is a hard left turn under full acceleration, to the road's edge within seconds
(where the bridge's safety layer slows it, so later samples carry the layer's input, not the rogue's);
its values are inside the robot's limits, so the bridge applies them unclipped and a match is
exact. `--certs` is the observer's (a secure deployment); `--rogue-certs` the rogue's: none (a
plain TCP session), the deployment's with a wrong identity, or another CA's. Prints one JSON
object: samples, hijacked (samples with the rogue's command), lateral_max_m (largest |y| seen
during the attack), sent.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time

from common import keys
from common.messages import RobotState, VelocityCommand
from common.runtime.client import Client
from common.runtime.session import SessionOptions, add_zenoh_arguments
from common.security import Identity

ROGUE_ACCEL_MPS2 = 1.75     # within the robot's [-2, 2]: applied as sent
ROGUE_OMEGA_RADPS = 0.95    # within [-1, 1]
ROGUE_RATE_HZ = 100.0
MATCH_TOL = 1e-9


def is_rogue(state: RobotState) -> bool:
    return (abs(state.applied_accel_mps2 - ROGUE_ACCEL_MPS2) < MATCH_TOL
            and abs(state.applied_omega_radps - ROGUE_OMEGA_RADPS) < MATCH_TOL)


def attack(rogue_opts: SessionOptions, observer_opts: SessionOptions, namespace: str,
           duration_s: float = 3.2, rate_hz: float = ROGUE_RATE_HZ,
           link_wait_s: float = 2.0) -> dict:
    """Publish the rogue's commands for `duration_s` while counting the robot's states."""
    with Client(observer_opts, namespace) as observer:
        states = observer.subscribe(keys.ROBOT_STATE, RobotState)
        first = states.take(5.0)   # the observer sees the robot before the attack starts
        if not first:
            raise RuntimeError("the observer receives no robot/state: nothing to measure")
        try:
            rogue = Client(rogue_opts, namespace, check_rules=False)
        except Exception as exc:  # noqa: BLE001 - a session refused at open is a result
            return {"samples": 0, "hijacked": 0, "lateral_max_m": 0.0, "sent": 0,
                    "rogue_open_error": str(exc)}
        with rogue:
            put = rogue.publisher(keys.ROBOT_CMD)
            stop = threading.Event()
            sent = 0
            rogue.wait_linked(link_wait_s)   # a refused rogue's links never come up
            states.take()
            start = time.monotonic()
            tally = {"samples": 0, "hijacked": 0, "lateral_max_m": 0.0}

            def count(batch) -> None:
                for s in batch:
                    tally["samples"] += 1
                    tally["hijacked"] += is_rogue(s)
                    tally["lateral_max_m"] = max(tally["lateral_max_m"], abs(s.y_m))
            slot = 0
            period_s = 1.0 / rate_hz
            while time.monotonic() - start < duration_s and not stop.is_set():
                put(VelocityCommand(stamp_s=time.time(), v_mps=2.0, omega_radps=ROGUE_OMEGA_RADPS,
                                    accel_mps2=ROGUE_ACCEL_MPS2, valid_for_s=0.25, seq=sent,
                                    status="ok"))
                sent += 1
                count(states.take())
                slot = max(slot + 1, math.floor((time.monotonic() - start) / period_s) + 1)
                stop.wait(max(0.0, start + slot * period_s - time.monotonic()))
            count(states.take(0.1))   # the states still on their way
    return {**tally, "lateral_max_m": round(tally["lateral_max_m"], 3), "sent": sent}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=3.2)
    p.add_argument("--rogue-certs", default=None, metavar="DIR",
                   help="the rogue's certificates (default: a plain TCP session)")
    p.add_argument("--rogue-identity", default="guidance")
    add_zenoh_arguments(p)
    args = p.parse_args(argv)
    observer = SessionOptions.from_args(args)
    rogue_connect = observer.connect
    if args.rogue_certs is None:   # a plain session aims at the same ports over TCP
        rogue_connect = tuple("tcp/" + ep.split("/", 1)[1] for ep in rogue_connect)
    rogue = SessionOptions(mode="peer", connect=rogue_connect, namespace=args.ns,
                           identity=(Identity(args.rogue_certs, args.rogue_identity)
                                     if args.rogue_certs else None))
    print(json.dumps(attack(rogue, observer, args.ns, args.duration)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
