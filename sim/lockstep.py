"""The lockstep simulation: the service nodes on one in-process `Bus`, advanced in simulated time.

One run of a scenario with a method and a seed:

- every node (robot bridge, predictor, planners) is the same `Node` the service runs, built by its
  `build_node`, wrapped in a `BusContext` and ticked whenever it is due at its own `rate_hz`;
- the pedestrians are the scenario's model (sim/pedestrians.py); a reacting model is stepped at
  every base step with the true robot position and velocity of the previous step;
- the simulation gives the robot bridge the scenario's reference path as a mission at t = 0
  (`Scenario.mission`, end 'pass'), which the bridge publishes; it publishes the pedestrians'
  detections
  (`PedestrianSet.detect`) on `peds/detections` at `detection_rate_hz` (20 Hz), or with
  `oracle_predictions` the true constant-velocity futures on `peds/predictions` instead;
- the base step is the greatest common divisor of every period, at most `max_step_s` (0.05 s);
  at every base step the true robot state (read from the bridge's simulated robot) is judged
  against the true pedestrians by `sim.judge.RunJudge`, the judge of real-time missions too: a
  centre distance below robot radius + pedestrian radius is a collision (the run goes on, as
  the paper counts runs with collisions), and against the scenario's static obstacles (the
  robot's disc overlapping one is an obstacle collision); the obstacles reach the planners in
  the mission's reference path;
- the run succeeds at the first step at which the robot is past the end of the reference path (or
  past the scenario's `success_x_m`) and times out at the scenario's time limit.

Order inside one step at time t: the robot bridge integrates the robot up to t and publishes its
state; the simulation checks collisions and success at t and publishes detections; then the
predictor, the guidance planner and the MPCC (or another controller) tick in that order, so a
command computed at t from the state at t is applied from t on, the synchronous loop of the paper's
simulation. Wall time of each planner tick is recorded as that component's compute time.

Everything but the compute times is a function of (scenario, method, seed, configuration).
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from common import keys
from common.config import WorldConfig, bounded
from common.messages import PedestrianDetections, PedestrianPredictions
from common.runtime.node import Bus, BusContext, Node
from services.robot_bridge.config import load_config as load_bridge_config
from services.robot_bridge.driver import SimDriver
from services.robot_bridge.node import RobotBridgeNode
from services.robot_bridge.sim_robot import SimulatedRobot
from sim.judge import RunJudge, RunResult
from sim.methods import Planners, build_service_node
from sim.scenarios import BENCHMARK_BRIDGE_OPTIONS, Scenario

# Nodes whose tick time is not a planner's compute time (the bridge only integrates the robot).
_NOT_TIMED = ("robot_bridge",)


@dataclass(frozen=True)
class SimOptions:
    """Options of a lockstep run (not of the world: that is `WorldConfig`)."""

    oracle_predictions: bool = False        # true constant-velocity futures instead of the Kalman predictor
    through_codec: bool = False             # encode and decode every message on the bus
    detection_rate_hz: float = bounded(20.0, 0.1, 1000.0)
    oracle_rate_hz: float = bounded(20.0, 0.1, 1000.0)
    oracle_dt_s: float = bounded(0.05, 0.001, 1.0)     # step of oracle predictions
    oracle_steps: int = bounded(120, 1, 2000)          # 6 s: the guidance horizon (N_PRM, Table I)
    max_step_s: float = bounded(0.05, 0.001, 0.05)     # EXPERIMENTS.md: simulation step <= 0.05 s
    record_stride: int = bounded(0, 0, 10_000)         # keep every N-th plan/guidance message (0: none)


def base_step_s(rates_hz: list[float], max_step_s: float) -> float:
    """The largest step [s] that divides every period 1/rate and is at most max_step_s.

    Periods are taken as fractions with denominators up to 10^6 (exact for rates like 20, 50,
    15 Hz); e.g. rates 20 and 50 Hz give 0.01 s, 10 Hz alone with max 0.05 gives 0.05 s.
    """
    periods = [Fraction(1, 1) / Fraction(r).limit_denominator(1_000_000) for r in rates_hz]
    periods = [p.limit_denominator(1_000_000) for p in periods]
    g = periods[0]
    for p in periods[1:]:
        g = Fraction(math.gcd(g.numerator * p.denominator, p.numerator * g.denominator),
                     g.denominator * p.denominator)
    cap = Fraction(max_step_s).limit_denominator(1_000_000)
    if g > cap:
        g = g / math.ceil(g / cap)
    return float(g)


class LockstepSim:
    """A scenario, a method and its nodes; `run(seed)` executes one run (nodes reset first)."""

    def __init__(self, scenario: Scenario, method: str, world: WorldConfig | None = None,
                 options: SimOptions | None = None, config_paths: dict | None = None,
                 planners: Planners | None = None, overrides: dict | None = None):
        self.scenario = scenario
        self.method = method
        self.options = options or SimOptions()
        self.config_paths = dict(config_paths or {})
        base = world or WorldConfig()
        # the scenario's road is the world's road in this run
        self.world = dataclasses.replace(base, road_width_m=scenario.road_width_m)
        self.overrides = dict(overrides or {})   # service name -> {field: value} for build_node
        self.planners = planners or Planners(method, self.world, self.config_paths, self.overrides)
        self.contexts: dict[str, BusContext] = {}
        self._own: list[Node] = []    # this run's bridge and predictor (the planners are shared)

    def _bridge_and_predictor(self) -> list[Node]:
        """A fresh robot bridge (robot at the path's start, heading along it, at rest;
        EXPERIMENTS.md: (0, 0), heading 0) and a fresh predictor, unless the oracle predicts."""
        x_m, y_m, heading_rad = self.scenario.start_pose()
        config = load_bridge_config(self.config_paths.get("robot_bridge"),
                                    **{**BENCHMARK_BRIDGE_OPTIONS,
                                       **self.overrides.get("robot_bridge", {})})
        # the simulation owns the simulated robot (the truth it judges) and hands it to the bridge
        self.robot = SimulatedRobot(self.world.robot, x_m, y_m, heading_rad, 0.0,
                                    max_substep_s=config.max_substep_s)
        nodes = [RobotBridgeNode(config, self.world, SimDriver(self.robot))]
        if not self.options.oracle_predictions:
            nodes.append(build_service_node("predictor", self.config_paths.get("predictor"),
                                            self.world, **self.overrides.get("predictor", {})))
        return nodes

    @property
    def nodes(self) -> dict[str, Node]:
        """The nodes of the current (or last) run by name."""
        return {n.name: n for n in self._own + self.planners.nodes}

    def _close_own(self) -> None:
        for n in self._own:
            n.close()
        self._own = []

    def close(self) -> None:
        self._close_own()
        self.planners.close()

    def run(self, seed: int, stop_at_s: float | None = None) -> RunResult:
        """One run with seed `seed`; `stop_at_s` ends it early (for plots of one instant)."""
        opt, world = self.options, self.world
        self.planners.reset(seed)
        peds = self.scenario.instantiate(seed, world)
        bus = Bus(through_codec=opt.through_codec)
        self._close_own()
        self._own = self._bridge_and_predictor()
        nodes = self._own + list(self.planners.nodes)
        self.contexts = {n.name: BusContext(n, bus) for n in nodes}
        bus.publish(keys.MISSION_GOAL, self.scenario.mission(world.v_ref_mps))  # taken at t = 0
        robot = self.robot

        rates = [n.rate_hz for n in nodes]
        rates.append(opt.oracle_rate_hz if opt.oracle_predictions else opt.detection_rate_hz)
        step = base_step_s(rates, opt.max_step_s)
        every = {n.name: max(1, round(1.0 / (n.rate_hz * step))) for n in nodes}
        sense_every = max(1, round(1.0 / ((opt.oracle_rate_hz if opt.oracle_predictions
                                           else opt.detection_rate_hz) * step)))
        last_step = int(math.floor(self.scenario.time_limit_s / step + 1e-9))
        if stop_at_s is not None:
            last_step = min(last_step, int(math.floor(stop_at_s / step + 1e-9)))

        plans, guidance = [], []
        if opt.record_stride > 0:
            counter = {"plan": 0, "guidance": 0}

            def keep(kind, store):
                def cb(msg):
                    if counter[kind] % opt.record_stride == 0:
                        store.append((float(msg.stamp_s), msg))
                    counter[kind] += 1
                return cb
            bus.subscribe(keys.MPCC_PLAN, keep("plan", plans))
            bus.subscribe(keys.GUIDANCE_TRAJECTORIES, keep("guidance", guidance))

        order = [n.name for n in nodes]    # bridge, predictor, guidance, mpcc / controller
        compute: dict[str, list] = {name: [] for name in order if name not in _NOT_TIMED}
        ids = np.arange(peds.count, dtype=np.int64)
        # no interpolation: the true state is judged at every base step (<= max_step_s)
        judge = RunJudge(peds, self.scenario.waypoints_m, self.scenario.time_limit_s, world,
                         obstacles=self.scenario.static_obstacles,
                         success_x_m=self.scenario.success_x_m)
        robot_xy, robot_vel = None, None    # the robot as the pedestrians last saw it

        for k in range(last_step + 1):
            t = round(k * step, 9)   # no float drift in the stamps (k * 0.01 exactly)
            for ctx in self.contexts.values():
                ctx.now_s = t   # message arrival times are stamped with the current time
            if k % every["robot_bridge"] == 0:
                self.contexts["robot_bridge"].tick(t)
            truth = robot.state(t)
            # reacting pedestrians move from the last step to t seeing the robot of that step
            peds.step(t, robot_xy, robot_vel)
            robot_xy = np.array([truth.x_m, truth.y_m])
            robot_vel = truth.v_mps * np.array([math.cos(truth.heading_rad),
                                                math.sin(truth.heading_rad)])
            judge.observe(t, (truth.x_m, truth.y_m, truth.heading_rad, truth.v_mps,
                              truth.omega_radps))
            if judge.done or k == last_step:
                break
            if k % sense_every == 0:
                if opt.oracle_predictions:
                    bus.publish(keys.PEDS_PREDICTIONS, self._oracle(peds, t, ids))
                else:
                    bus.publish(keys.PEDS_DETECTIONS, PedestrianDetections(
                        stamp_s=t, ids=ids, positions_m=peds.detect(t)))
            for name in order[1:]:
                if k % every[name] == 0:
                    t0 = time.perf_counter()
                    self.contexts[name].tick(t)
                    compute[name].append((time.perf_counter() - t0) * 1e3)
                    # times inside the tick (T-MPC: each planner's solve, `mpcc_solve`)
                    parts = getattr(self.contexts[name].node, "tick_timings_ms", None)
                    for comp, values in (parts() if parts is not None else {}).items():
                        compute.setdefault(comp, []).extend(values)

        compute_ms = {name: np.asarray(v, dtype=float) for name, v in compute.items()}
        bridge = self.contexts["robot_bridge"].node
        record = dataclasses.replace(
            judge.record(seed, {n: float(np.mean(v)) for n, v in compute_ms.items() if v.size}),
            safety_ticks=bridge.safety_interventions, bridge_ticks=bridge.ticks)
        return judge.run_result(self.scenario, self.method, seed, record, compute_ms=compute_ms,
                                step_s=step, plans=plans, guidance=guidance,
                                road_width_m=world.road_width_m)

    def _oracle(self, peds, t: float, ids: np.ndarray) -> PedestrianPredictions:
        opt = self.options
        pos = peds.futures(t, opt.oracle_dt_s, opt.oracle_steps)
        n, k = pos.shape[0], pos.shape[1]
        return PedestrianPredictions(
            stamp_s=t, dt_s=opt.oracle_dt_s, radius_m=float(self.world.pedestrian_radius_m),
            ids=ids, positions_m=pos, velocities_mps=peds.velocities_mps.copy(),
            covariances_m2=np.zeros((n, k, 2, 2)))


def run_once(scenario: Scenario, method: str, seed: int, *, world: WorldConfig | None = None,
             options: SimOptions | None = None, config_paths: dict | None = None,
             overrides: dict | None = None,
             stop_at_s: float | None = None) -> tuple[RunResult, LockstepSim]:
    """Build a simulation, run it once, return the result and the simulation (nodes inspectable)."""
    sim = LockstepSim(scenario, method, world, options, config_paths, overrides=overrides)
    return sim.run(seed, stop_at_s=stop_at_s), sim
