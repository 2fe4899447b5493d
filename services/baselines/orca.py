"""ORCA (optimal reciprocal collision avoidance, van den Berg et al. 2011) as a baseline method.

The optional `pyrvo` package (RVO2 bindings) computes the holonomic ORCA velocity of the robot
among the pedestrians, with the road edges as static obstacles; `unicycle_command` turns it into
the robot's (accel, omega) command: heading control towards the velocity's direction with the
omega limit, speed along the heading. Install it with `pip install --no-deps pyrvo` (its metadata
declares a large simulator dependency, ir-sim, that it never imports); the `orca` extra of
pyproject.toml names it.

The pedestrians are fed to ORCA as agents at their predicted (filtered) positions and velocities,
the same information the MPCC gets. They do not react to the robot, while ORCA assumes that every
agent takes half of the avoidance; the robot's radius is therefore inflated by `safety_margin_m`.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass

import numpy as np

from common.config import WorldConfig, bounded
from common.geometry import Polyline, road_edges
from common.messages import PedestrianPredictions, ReferencePath, RobotState, VelocityCommand
from common.registry import MethodUnavailable
from services.baselines.pursuit import carrot_velocity, unicycle_command


@dataclass(frozen=True)
class OrcaConfig:
    """ORCA parameters (RVO2's names, SI units) and the unicycle tracking gains."""

    rate_hz: float = bounded(20.0, 1.0, 1000.0)
    neighbor_dist_m: float = bounded(10.0, 0.1, 100.0)
    max_neighbors: int = bounded(16, 1, 256)
    time_horizon_s: float = bounded(3.0, 0.1, 30.0)        # look-ahead against agents
    time_horizon_obst_s: float = bounded(1.0, 0.05, 30.0)  # look-ahead against the road edges
    safety_margin_m: float = bounded(0.15, 0.0, 2.0)       # robot radius inflation (non-reactive peds)
    lookahead_m: float = bounded(1.5, 0.05, 20.0)          # preferred velocity: towards this point of the path
    heading_gain_per_s: float = bounded(3.0, 0.0, 100.0)
    speed_gain_per_s: float = bounded(4.0, 0.0, 100.0)


def load_pyrvo():
    """The `pyrvo` module, or MethodUnavailable with the install hint."""
    try:
        return importlib.import_module("pyrvo")
    except ImportError:
        raise MethodUnavailable(
            "method 'orca' needs the optional package pyrvo: pip install --no-deps pyrvo "
            "(or pip install -e '.[orca]' --no-deps pyrvo)") from None


def _signed_area(poly) -> float:
    """Shoelace signed area [m^2]: positive for a counter-clockwise polygon."""
    x = np.array([p[0] for p in poly])
    y = np.array([p[1] for p in poly])
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


class Orca:
    """ORCA towards a carrot on the reference path: `step(state, predictions, path, now_s)` gives
    the unicycle command [m/s, rad/s, m/s^2] that tracks ORCA's collision-free velocity."""

    def __init__(self, world: WorldConfig, config: OrcaConfig | None = None):
        self._rvo = load_pyrvo()
        self.config = config or OrcaConfig()
        self.world = world
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        self._sim = None
        self._path_msg: ReferencePath | None = None
        self._path: Polyline | None = None

    def _simulator(self, path_msg: ReferencePath):
        """A fresh RVO2 simulator with the road edges of this path as obstacles."""
        c, r = self.config, self.world.robot
        sim = self._rvo.RVOSimulator(1.0 / c.rate_hz, c.neighbor_dist_m, c.max_neighbors,
                                     c.time_horizon_s, c.time_horizon_obst_s,
                                     r.radius_m + c.safety_margin_m, r.v_max_mps)
        half = path_msg.road_width_m / 2.0
        thick_m = 0.2   # the edges are thin walls just outside the road
        # the end segments extend 50 m so that the walls enclose the robot beyond the path's ends
        for side, n, inner_a, inner_b in road_edges(self._path.points_m, half, 50.0):
            outer_a, outer_b = inner_a + side * thick_m * n, inner_b + side * thick_m * n
            poly = [inner_a, inner_b, outer_b, outer_a]
            if _signed_area(poly) < 0:   # RVO2 wants counter-clockwise polygons
                poly = poly[::-1]
            sim.add_obstacle([tuple(map(float, p)) for p in poly])
        sim.process_obstacles()
        sim.add_agent((0.0, 0.0), c.neighbor_dist_m, c.max_neighbors, c.time_horizon_s,
                      c.time_horizon_obst_s, r.radius_m + c.safety_margin_m, r.v_max_mps,
                      (0.0, 0.0))   # agent 0: the robot
        return sim

    @staticmethod
    def _parking(agent: int) -> tuple[float, float]:
        """Where a spare agent waits: far from everything and from each other [m]."""
        return (1.0e5 + 100.0 * agent, 1.0e5)

    def step(self, state: RobotState, preds: PedestrianPredictions | None,
             path_msg: ReferencePath, now_s: float) -> VelocityCommand:
        """One ORCA step at `now_s` [s] (the simulator's time step is 1 / rate_hz)."""
        if path_msg is not self._path_msg:
            self._path_msg, self._path = path_msg, Polyline(path_msg.waypoints_m)
            self._sim = self._simulator(path_msg)
        c, r = self.config, self.world.robot
        sim = self._sim
        # RVO2's clear_agents leaves freed agents in its k-d tree (use after free, results that
        # depend on earlier runs): agents are created once and reused, spare ones parked far away
        v_robot = (state.v_mps * np.cos(state.heading_rad), state.v_mps * np.sin(state.heading_rad))
        me = 0
        sim.set_agent_position(me, (float(state.x_m), float(state.y_m)))
        sim.set_agent_velocity(me, tuple(map(float, v_robot)))
        pref = carrot_velocity(state, self._path, c.lookahead_m, path_msg.v_ref_mps)
        sim.set_agent_pref_velocity(me, tuple(map(float, pref)))
        n = preds.count if preds is not None else 0
        while sim.get_num_agents() < n + 1:
            sim.add_agent(self._parking(sim.get_num_agents()), c.neighbor_dist_m, c.max_neighbors,
                          c.time_horizon_s, c.time_horizon_obst_s, 0.01, 0.0, (0.0, 0.0))
        if n:
            # the pedestrians at now, by the predictions' constant velocity from their stamp
            now = preds.positions_at(np.array([now_s]))[:, 0, :]
        for a in range(1, sim.get_num_agents()):
            if a <= n:
                p, v = now[a - 1], preds.velocities_mps[a - 1]
                sim.set_agent_position(a, (float(p[0]), float(p[1])))
                sim.set_agent_velocity(a, (float(v[0]), float(v[1])))
                sim.set_agent_pref_velocity(a, (float(v[0]), float(v[1])))
                sim.set_agent_radius(a, float(preds.radius_m))
                sim.set_agent_max_speed(a, float(np.linalg.norm(v)) + 1e-3)
            else:
                sim.set_agent_position(a, self._parking(a))
                sim.set_agent_velocity(a, (0.0, 0.0))
                sim.set_agent_pref_velocity(a, (0.0, 0.0))
                sim.set_agent_max_speed(a, 0.0)
        sim.do_step()
        vel = sim.get_agent_velocity(me)
        return unicycle_command(state, np.array([vel.x, vel.y]), r, c.heading_gain_per_s,
                                c.speed_gain_per_s, now_s, 5.0 / c.rate_hz)
