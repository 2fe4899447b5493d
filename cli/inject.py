"""`gmpcc inject`: simulate a scenario's pedestrians and publish their detections in real time.

    gmpcc inject --scenario headon-2 --seed 0 [--noise-std 0.05] [--rate 20] [--duration 30]
                 [--no-ids] [--t0 UNIX_S] [zenoh flags]

The pedestrians are the scenario's run `seed` (`Scenario.instantiate(seed)`: its pedestrian model,
start jitter, sensor noise of `detection_noise_std_m`, or --noise-std). Reacting pedestrians
(`pedestrian_model: social_force`) are stepped to each tick's scenario time with the latest
robot state received on <ns>/robot/state (none yet, or none for `ROBOT_STALE_S`: no robot), so
they step aside for the real robot; before t0 they stand at their start (extrapolated backwards
along their initial velocities). Each tick k, due at
start + k / rate (a drift-free schedule; missed slots are skipped, not bunched), publishes one
`PedestrianDetections` on <ns>/peds/detections.

Time base: a detection's stamp is the wall time t_w (time.time()) at which its positions are
computed, and the scenario clock is t = t_w - t0. By default t0 is the moment inject starts, so
the scenario's pedestrians are at their start positions then; `--t0 UNIX_S` sets t0 to another
wall time, e.g. the start of a robot's run, so that the pedestrians are where the scenario puts
them at that run's time t (before t0 they are extrapolated backwards along their velocities).
Ids are the pedestrians' indices unless --no-ids (then all -1: the predictor associates).
Runs until Ctrl-C / SIGTERM or --duration seconds after its start; a bad scenario file is refused
at start with the field it got wrong (exit code 2).
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time

import numpy as np

from cli.signals import stop_on_signals
from common import keys
from common.config import ConfigError
from common.messages import PedestrianDetections, RobotState
from common.runtime.session import SessionOptions, add_zenoh_arguments
from common.security import DETECTOR
from sim.scenarios import load_scenario


def _positive(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text}")
    return value


def _non_negative(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text}")
    return value


def _finite(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text}")
    return value


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = ("Time base: detections are stamped with wall time t_w; the pedestrians are at "
                "their scenario positions for t = t_w - t0, t0 = the start of inject unless --t0.")
    p.add_argument("--scenario", required=True, metavar="NAME|FILE",
                   help="built-in scenario (headon-2, random-N) or a scenario YAML file")
    p.add_argument("--seed", type=int, default=0, help="run seed (default %(default)s)")
    p.add_argument("--noise-std", type=_non_negative, default=None, metavar="M",
                   help="detection noise std per axis [m] (default: the scenario's)")
    p.add_argument("--rate", type=_positive, default=20.0, metavar="HZ",
                   help="detection rate [Hz] (default %(default)s)")
    p.add_argument("--duration", type=_positive, default=None, metavar="S",
                   help="stop after S seconds (default: until Ctrl-C / SIGTERM)")
    p.add_argument("--no-ids", action="store_true",
                   help="publish ids -1 (no detector tracks): the predictor associates")
    p.add_argument("--t0", type=_finite, default=None, metavar="UNIX_S",
                   help="wall time [s since the epoch] of scenario time 0 (default: now)")
    add_zenoh_arguments(p, identity=DETECTOR)   # with --certs: whoever publishes detections


# a robot state older than this [s] is no robot: the pedestrians stop reacting to a lost robot
ROBOT_STALE_S = 1.0


class RobotView:
    """The latest robot state received (position [m], velocity [m/s], stamp [s])."""

    def __init__(self):
        self.stamp_s = -math.inf
        self.xy_m = None
        self.vel_mps = None
        self.received = 0

    def add(self, states: list) -> None:
        for s in states:
            self.received += 1
            values = (s.stamp_s, s.x_m, s.y_m, s.heading_rad, s.v_mps)
            if not all(math.isfinite(float(v)) for v in values) or s.stamp_s <= self.stamp_s:
                continue
            self.stamp_s = float(s.stamp_s)
            self.xy_m = np.array([s.x_m, s.y_m], dtype=float)
            self.vel_mps = s.v_mps * np.array([math.cos(s.heading_rad), math.sin(s.heading_rad)])

    def at(self, now_s: float) -> tuple:
        """(xy_m, vel_mps) of the robot, (None, None) if none is known or it is stale."""
        if self.xy_m is None or now_s - self.stamp_s > ROBOT_STALE_S:
            return None, None
        return self.xy_m, self.vel_mps


def detections_at(peds, t_scenario_s: float, stamp_s: float, with_ids: bool) -> PedestrianDetections:
    """The detections message of the pedestrians at scenario time t, stamped stamp_s."""
    pos = peds.detect(t_scenario_s)
    ids = np.arange(peds.count, dtype=np.int64) if with_ids else np.full(peds.count, -1, np.int64)
    return PedestrianDetections(stamp_s=float(stamp_s), ids=ids, positions_m=pos)


def run(args: argparse.Namespace) -> int:
    try:
        scenario = load_scenario(args.scenario)
        if args.noise_std is not None:
            scenario = dataclasses.replace(scenario, detection_noise_std_m=float(args.noise_std))
        peds = scenario.instantiate(args.seed)
    except ConfigError as exc:
        print(f"gmpcc inject: {exc}", file=sys.stderr)
        return 2

    stop, restore_signals = stop_on_signals()
    from common.runtime.client import Client   # zenoh only once the arguments are good
    sent = 0
    try:
        with Client(SessionOptions.from_args(args), args.ns) as client:
            publish = client.publisher(keys.PEDS_DETECTIONS)
            states = client.subscribe(keys.ROBOT_STATE, RobotState)
            robot = RobotView()
            start_mono = time.monotonic()
            t0_s = time.time() if args.t0 is None else args.t0
            print(f"gmpcc inject: {scenario.name} seed {args.seed}: {peds.count} pedestrians "
                  f"({scenario.pedestrian_model}), "
                  f"noise {peds.noise_std_m} m, {args.rate:g} Hz on "
                  f"{keys.key(args.ns, keys.PEDS_DETECTIONS)}, t0 {t0_s:.3f}", file=sys.stderr,
                  flush=True)
            period_s = 1.0 / args.rate
            slot = 0
            while not stop.is_set():
                if args.duration is not None and time.monotonic() - start_mono >= args.duration:
                    break
                stamp_s = time.time()
                robot.add(states.take())
                peds.step(stamp_s - t0_s, *robot.at(stamp_s))   # no-op unless they react
                publish(detections_at(peds, stamp_s - t0_s, stamp_s, not args.no_ids))
                sent += 1
                now = time.monotonic()
                slot = max(slot + 1, math.floor((now - start_mono) / period_s) + 1)
                stop.wait(max(0.0, start_mono + slot * period_s - time.monotonic()))
    finally:
        restore_signals()
    print(f"gmpcc inject: stopped after {sent} messages", file=sys.stderr)
    return 0
