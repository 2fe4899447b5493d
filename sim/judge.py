"""The run judge: outcome, task duration, collisions and clearance of a run from the robot's
states against the true pedestrian positions (no transport: usable on recorded states).

One judge for every kind of run: `RunJudge` is fed states in run time (the lockstep simulation
feeds the true robot state at every base step); `RunObserver` is the same judge fed
`RobotState` messages stamped in wall time, as a real-time mission receives them. `RunResult`
is the record of a judged run (trajectories, compute samples) that `sim.plots.plot_run` draws.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from common.config import WorldConfig
from common.geometry import Polyline
from common.messages import RobotState
from common.world import Obstacle, clearance_m
from sim.metrics import (INTIMATE_ZONE_M, PERSONAL_ZONE_M, SUCCESS, TIMEOUT, RunRecord,
                         clearances_m, is_collision)
from sim.scenarios import PedestrianSet, Scenario


@dataclass
class RunResult:
    """One run: its compact record, compute samples, and the trajectories to plot it.

    `times_s` (T,), `robot_states` (T, 5) = [x_m, y_m, heading_rad, v_mps, omega_rad/s] and
    `ped_positions_m` (T, n, 2) are sampled at every judged state; `plans` holds (stamp_s,
    MpccPlan) of the MPCC plans and `guidance` (stamp_s, GuidanceTrajectories) kept for plots.
    """

    scenario: str
    method: str
    seed: int
    record: RunRecord
    compute_ms: dict
    step_s: float
    times_s: np.ndarray
    robot_states: np.ndarray
    ped_positions_m: np.ndarray
    waypoints_m: np.ndarray
    road_width_m: float
    robot_radius_m: float
    ped_radius_m: float
    plans: list = field(default_factory=list)
    guidance: list = field(default_factory=list)


class RunJudge:
    """Outcome, task duration, collisions and clearance of a run from the robot's states.

    States are fed in run-time order (`observe(t_s, state)`, t = 0 at the run's start).
    Clearance is checked at every state against the true pedestrian positions
    `peds.positions(t)`: a collision is a negative clearance (centre distance < robot radius +
    pedestrian radius, `sim.metrics.is_collision`). With `check_step_s`, where two states are
    further apart than that, it is also checked at linearly interpolated points in between (a
    late state must not hide a collision); without it (the lockstep simulation, whose states
    come at every base step) only at the states. Success is the first state past the end of
    the reference path (`Polyline.past_end`), or past x = `success_x_m` [m] when given;
    timeout is a state at or after the time limit without success. A collision with a static
    obstacle (`obstacles`, common.world) is the robot's disc overlapping it at a checked point
    (`obstacle_collision`), judged apart from the pedestrians'. Per interval between states it
    also adds up the time with a pedestrian within the intimate and personal zones (judged at
    the interval's end), the distance travelled and the absolute change of heading.
    """

    def __init__(self, peds: PedestrianSet, path_m: np.ndarray, time_limit_s: float,
                 world: WorldConfig | None = None, check_step_s: float | None = None,
                 obstacles: tuple[Obstacle, ...] = (), success_x_m: float | None = None):
        world = world or WorldConfig()
        self.success_x_m = None if success_x_m is None else float(success_x_m)
        self.peds = peds
        self.obstacles = tuple(obstacles)
        self.min_obstacle_clearance_m = math.inf
        self.obstacle_collision_checks = 0
        self.waypoints_m = np.asarray(path_m, dtype=float)
        self.path = Polyline(self.waypoints_m)
        self.time_limit_s = float(time_limit_s)
        self.r_robot = world.robot.radius_m
        self.r_ped = world.pedestrian_radius_m
        self.check_step_s = None if check_step_s is None else float(check_step_s)
        self.times_s: list[float] = []          # run time [s] of each accepted state
        self.states: list[tuple] = []           # (x_m, y_m, heading_rad, v_mps, omega_radps)
        self.ped_positions_m: list[np.ndarray] = []   # (n, 2) true positions at each state
        self.min_clearance_m = math.inf
        self.checks = 0
        self.collision_checks = 0
        self.first_collision_s: float | None = None
        self.outcome: str | None = None
        self.duration_s: float | None = None
        self.out_of_order = 0
        self.intimate_s = 0.0         # time with a pedestrian's edge within the zones of the
        self.personal_s = 0.0         # robot's edge (counted over the interval up to a state)
        self.path_length_m = 0.0
        self.heading_change_rad = 0.0

    @property
    def done(self) -> bool:
        return self.outcome is not None

    @property
    def last_time_s(self) -> float | None:
        return self.times_s[-1] if self.times_s else None

    def _check(self, t_s: float, xy_m: np.ndarray, peds_xy_m: np.ndarray | None = None) -> float:
        """Check the robot at xy against the pedestrians at t; returns the smallest clearance."""
        self.checks += 1
        if self.obstacles:
            gap = float(clearance_m(self.obstacles, xy_m, self.r_robot)[0])
            self.min_obstacle_clearance_m = min(self.min_obstacle_clearance_m, gap)
            if gap < 0.0:
                self.obstacle_collision_checks += 1
        if self.peds.count == 0:
            return math.inf
        peds_xy_m = self.peds.positions(t_s) if peds_xy_m is None else peds_xy_m
        clear = clearances_m(xy_m, peds_xy_m, self.r_robot, self.r_ped)
        smallest = float(np.min(clear))
        self.min_clearance_m = min(self.min_clearance_m, smallest)
        if is_collision(clear):
            self.collision_checks += 1
            if self.first_collision_s is None:
                self.first_collision_s = t_s
        return smallest

    def observe(self, t_s: float, state: tuple) -> None:
        """Judge the robot's `state` (x_m, y_m, heading_rad, v_mps, omega_radps) at run time
        `t_s` [s]; ignored once the run is judged, or if not later than the last state."""
        if self.done:
            return
        if self.times_s and t_s <= self.times_s[-1]:
            self.out_of_order += 1
            return
        xy = np.array([state[0], state[1]])
        if self.check_step_s is not None and self.times_s:
            t_prev = self.times_s[-1]
            xy_prev = np.asarray(self.states[-1][:2])
            n_between = int(math.ceil((t_s - t_prev) / self.check_step_s)) - 1
            for j in range(1, n_between + 1):   # a gap (a late state): check in between too
                a = j / (n_between + 1)
                self._check(t_prev + a * (t_s - t_prev), xy_prev + a * (xy - xy_prev))
        peds_xy = self.peds.positions(t_s)
        smallest = self._check(t_s, xy, peds_xy)
        if self.times_s:
            dt = t_s - self.times_s[-1]
            self.intimate_s += dt if smallest < INTIMATE_ZONE_M else 0.0
            self.personal_s += dt if smallest < PERSONAL_ZONE_M else 0.0
            prev = self.states[-1]
            self.path_length_m += math.hypot(xy[0] - prev[0], xy[1] - prev[1])
            turn = (state[2] - prev[2] + math.pi) % (2.0 * math.pi) - math.pi
            self.heading_change_rad += abs(turn)
        self.times_s.append(t_s)
        self.states.append(tuple(state))
        self.ped_positions_m.append(peds_xy)
        if self.path.past_end(xy) or (self.success_x_m is not None
                                      and xy[0] > self.success_x_m):
            self.outcome, self.duration_s = SUCCESS, t_s
        elif t_s >= self.time_limit_s:
            self.outcome = TIMEOUT

    def give_up(self, outcome: str = TIMEOUT) -> None:
        """End an unfinished run (no state reached the limit: the robot stopped reporting, or
        the run was stopped early)."""
        if not self.done:
            self.outcome = outcome

    def record(self, seed: int, compute_ms_mean: dict | None = None, error: str = "") -> RunRecord:
        """The run's compact record (an unfinished run is a timeout)."""
        return RunRecord(
            seed=int(seed), outcome=self.outcome or TIMEOUT, duration_s=self.duration_s,
            min_clearance_m=float(self.min_clearance_m),
            collided=self.collision_checks > 0, first_collision_s=self.first_collision_s,
            collision_steps=self.collision_checks, compute_ms_mean=dict(compute_ms_mean or {}),
            error=error, obstacle_collision=self.obstacle_collision_checks > 0,
            min_obstacle_clearance_m=float(self.min_obstacle_clearance_m),
            intimate_s=self.intimate_s, personal_s=self.personal_s,
            path_length_m=self.path_length_m, heading_change_rad=self.heading_change_rad)

    def run_result(self, scenario: Scenario | str, method: str, seed: int, record: RunRecord, *,
                   compute_ms: dict | None = None, step_s: float | None = None,
                   plans: list | None = None, guidance: list | None = None,
                   road_width_m: float | None = None) -> RunResult:
        """The judged run as a `RunResult`: the states and the pedestrians at their times.
        `step_s` [s] defaults to the median time between states."""
        t = np.asarray(self.times_s, dtype=float)
        if step_s is None:
            step_s = float(np.median(np.diff(t))) if t.size > 1 else 0.02
        name = scenario if isinstance(scenario, str) else scenario.name
        if road_width_m is None:
            road_width_m = scenario.road_width_m
        return RunResult(
            scenario=name, method=method, seed=int(seed), record=record,
            compute_ms=dict(compute_ms or {}), step_s=float(step_s), times_s=t,
            robot_states=np.asarray(self.states, dtype=float).reshape(t.size, 5),
            ped_positions_m=np.asarray(self.ped_positions_m, dtype=float).reshape(
                t.size, self.peds.count, 2),
            waypoints_m=self.waypoints_m.copy(), road_width_m=float(road_width_m),
            robot_radius_m=self.r_robot, ped_radius_m=self.r_ped,
            plans=list(plans or []), guidance=list(guidance or []))


class RunObserver(RunJudge):
    """The run judge fed `RobotState` messages of a real-time run (`add_state`).

    A state stamped t (wall time) is at run time t - t0; states before t0 are not part of the
    run (the robot is held at rest before the mission). Clearance is also checked between
    states further apart than `check_step_s` [s].
    """

    def __init__(self, peds: PedestrianSet, path_m: np.ndarray, t0_s: float,
                 time_limit_s: float, world: WorldConfig | None = None, check_step_s: float = 0.05,
                 obstacles: tuple[Obstacle, ...] = (), success_x_m: float | None = None):
        super().__init__(peds, path_m, time_limit_s, world, check_step_s, obstacles, success_x_m)
        self.t0_s = float(t0_s)
        self.ignored_before_t0 = 0

    def add_state(self, state: RobotState) -> None:
        if self.done:
            return
        t = float(state.stamp_s) - self.t0_s
        if t < 0.0:
            self.ignored_before_t0 += 1   # the robot is held at rest before the mission
            return
        self.observe(t, (state.x_m, state.y_m, state.heading_rad, state.v_mps,
                         state.omega_radps))
