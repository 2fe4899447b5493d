"""The run judge: outcome, task duration, collisions and clearance of a run from the robot's
states against the true pedestrian positions (no transport: usable on recorded states)."""
from __future__ import annotations

import math

import numpy as np

from common.config import WorldConfig
from common.geometry import Polyline
from common.messages import RobotState
from sim.metrics import SUCCESS, TIMEOUT, RunRecord, clearances_m
from sim.scenarios import PedestrianSet, Scenario

class RunObserver:
    """Outcome, task duration, collisions and clearance of a run from the robot's states.

    States are fed in stamp order (`add_state`); a state stamped t is at mission time t - t0.
    Clearance is checked at every state and, where two states are further apart than
    `check_step_s`, at linearly interpolated points in between, against the true pedestrian
    positions `peds.positions(t - t0)`: a collision is a negative clearance (centre distance
    < robot radius + pedestrian radius). Success is the first state past the end of the
    reference path (`Polyline.past_end`), as in the lockstep simulation; timeout is a state at
    or after the time limit without success.
    """

    def __init__(self, peds: PedestrianSet, path_m: np.ndarray, t0_s: float,
                 time_limit_s: float, world: WorldConfig | None = None, check_step_s: float = 0.05):
        world = world or WorldConfig()
        self.peds = peds
        self.path = Polyline(np.asarray(path_m, dtype=float))
        self.t0_s = float(t0_s)
        self.time_limit_s = float(time_limit_s)
        self.r_robot = world.robot.radius_m
        self.r_ped = world.pedestrian_radius_m
        self.check_step_s = float(check_step_s)
        self.times_s: list[float] = []          # mission time of each accepted state
        self.states: list[tuple] = []           # (x, y, heading, v, omega)
        self.min_clearance_m = math.inf
        self.checks = 0
        self.collision_checks = 0
        self.first_collision_s: float | None = None
        self.outcome: str | None = None
        self.duration_s: float | None = None
        self.ignored_before_t0 = 0
        self.out_of_order = 0

    @property
    def done(self) -> bool:
        return self.outcome is not None

    @property
    def last_time_s(self) -> float | None:
        return self.times_s[-1] if self.times_s else None

    def _check(self, t: float, xy: np.ndarray) -> None:
        self.checks += 1
        if self.peds.count == 0:
            return
        c = float(np.min(clearances_m(xy, self.peds.positions(t), self.r_robot, self.r_ped)))
        self.min_clearance_m = min(self.min_clearance_m, c)
        if c < 0.0:
            self.collision_checks += 1
            if self.first_collision_s is None:
                self.first_collision_s = t

    def add_state(self, state: RobotState) -> None:
        if self.done:
            return
        t = float(state.stamp_s) - self.t0_s
        if t < 0.0:
            self.ignored_before_t0 += 1   # the robot is held at rest before the mission
            return
        if self.times_s and t <= self.times_s[-1]:
            self.out_of_order += 1
            return
        xy = np.array([state.x_m, state.y_m])
        if self.times_s:
            t_prev = self.times_s[-1]
            xy_prev = np.asarray(self.states[-1][:2])
            n_between = int(math.ceil((t - t_prev) / self.check_step_s)) - 1
            for j in range(1, n_between + 1):   # a gap (a late state): check in between too
                a = j / (n_between + 1)
                self._check(t_prev + a * (t - t_prev), xy_prev + a * (xy - xy_prev))
        self._check(t, xy)
        self.times_s.append(t)
        self.states.append((state.x_m, state.y_m, state.heading_rad, state.v_mps,
                            state.omega_radps))
        if self.path.past_end(xy):
            self.outcome, self.duration_s = SUCCESS, t
        elif t >= self.time_limit_s:
            self.outcome = TIMEOUT

    def give_up(self, outcome: str = TIMEOUT) -> None:
        """End an unfinished run (no state reached the limit: the bridge stopped publishing)."""
        if not self.done:
            self.outcome = outcome

    def record(self, seed: int, compute_ms_mean: dict | None = None, error: str = "") -> RunRecord:
        return RunRecord(
            seed=int(seed), outcome=self.outcome or TIMEOUT, duration_s=self.duration_s,
            min_clearance_m=float(self.min_clearance_m),
            collided=self.collision_checks > 0, first_collision_s=self.first_collision_s,
            collision_steps=self.collision_checks, compute_ms_mean=dict(compute_ms_mean or {}),
            error=error)

    def run_result(self, scenario: Scenario, method: str, seed: int, record: RunRecord,
                   plans: list | None = None, road_width_m: float | None = None):
        """The run as a `sim.lockstep.RunResult` (what `sim.plots.plot_run`
        draws); pedestrians at the robot states' times."""
        from sim.lockstep import RunResult   # the plotting record shape of the sim

        t = np.asarray(self.times_s, dtype=float)
        peds = (np.stack([self.peds.positions(ti) for ti in t]) if t.size
                else np.zeros((0, self.peds.count, 2)))
        step = float(np.median(np.diff(t))) if t.size > 1 else 0.02
        return RunResult(
            scenario=scenario.name, method=method, seed=int(seed), record=record,
            compute_ms={}, step_s=step, times_s=t,
            robot_states=np.asarray(self.states, dtype=float).reshape(-1, 5),
            ped_positions_m=peds.reshape(t.size, self.peds.count, 2),
            waypoints_m=self.path.points_m.copy(),
            road_width_m=float(road_width_m if road_width_m is not None
                               else scenario.road_width_m),
            robot_radius_m=self.r_robot, ped_radius_m=self.r_ped, plans=list(plans or []))
