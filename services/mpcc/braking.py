"""The MPCC's braking plan: what is sent when no planned motion can be (a failed solve, a plan that
is non-finite or too close to a pedestrian, a bad state or path, an internal error).

`Braking(config, world, roll).plan(x0, now_s, last, peds) -> BrakingPlan` is the one entry point.

- With a finite state x0 = [p_x, p_y, psi, v, s]: decelerate at `robot.brake_accel_mps2` [m/s^2]
  down to rest, keeping the curvature kappa_j = omega_j / v_j of the last feasible plan
  (omega_k = kappa_j v_k, the plan's step j at the same time now + k h).
- Static obstacles (the path's, common.world): when braking along that curvature would bring
  the robot's disc onto one, the turn rate is offset by a constant (the smallest of
  `STEER_OFFSETS` times `robot.omega_max_radps` that keeps the disc off every obstacle, the
  least clearance over the plan the tie-break): it stops before the obstacle if any such
  braking motion can; if none can, the one that gets least deep.
- Once at rest, turn in place (at most `robot.omega_max_radps`) towards the heading that points
  away from the path of the pedestrian predicted to come closest to the stop position, when it
  comes within r + r_obs + `turn_in_place_range_m`: a disc turning in place covers no new ground,
  and a unicycle that already faces away can leave the pedestrian's path as soon as a plan allows
  it instead of having to turn first while the pedestrian closes in (docs/faults.md, link cut).
- Given a `heading_rad` (the MPCC refused a plan that drove back along the reference path), once
  at rest and with no pedestrian to turn away from, turn in place towards that heading (the
  path's direction): a unicycle facing back down the path only ever finds plans that go on
  backwards, since its model cannot reverse.
- Without a finite state (the fallback): a standing plan at the origin and a command of zero
  speed and turn rate with the braking deceleration, which the robot bridge applies to its own
  state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.config import WorldConfig
from common.world import Obstacle, clearance_m
from services.mpcc.config import MpccConfig
from services.mpcc.model import NX, Rollout


# turn-rate offsets tried while braking towards a static obstacle, in units of omega_max and in
# order of preference (least change first, right before left)
STEER_OFFSETS = (0.0, -0.25, 0.25, -0.5, 0.5, -0.75, 0.75, -1.0, 1.0, -1.5, 1.5, -2.0, 2.0)


@dataclass
class LastPlan:
    """The last plan that was sent (not a braking plan): its curvature is kept while braking."""

    stamp_s: float
    states: np.ndarray   # (N+1, 5)
    inputs: np.ndarray   # (N, 2) [a m/s^2, omega rad/s]


@dataclass
class BrakingPlan:
    """The braking motion: plan states (N+1, 5), inputs (N, 2) [m/s^2, rad/s] and the command's
    acceleration [m/s^2] (the plan's first one, or the braking deceleration without a state)."""

    states: np.ndarray
    inputs: np.ndarray
    accel_mps2: float


class Braking:
    """The braking plan of the MPCC's horizon (N steps of h = `config.dt_s` seconds)."""

    def __init__(self, config: MpccConfig, world: WorldConfig, roll: Rollout):
        self.config = config
        self.world = world
        self.robot = world.robot
        self.h = config.dt_s
        self.N = config.horizon_steps
        self._roll = roll

    def plan(self, x0: np.ndarray | None, now_s: float, last: LastPlan | None,
             peds: np.ndarray | None, static: tuple[Obstacle, ...] = (),
             heading_rad: float | None = None) -> BrakingPlan:
        """Brake from x0 (None or non-finite: the standing fallback) at now_s [s] along `last`,
        turning in place at rest away from the predicted pedestrians `peds` (n, N+1, 2) [m], or
        else towards `heading_rad` [rad] when given, steering off the static obstacles `static`
        if braking along `last` would touch one."""
        N, r = self.N, self.robot
        if x0 is None or not np.all(np.isfinite(x0)):
            return BrakingPlan(np.zeros((N + 1, NX)), np.zeros((N, 2)), float(r.brake_accel_mps2))
        if not static:
            return self._brake(x0, now_s, last, peds, 0.0, heading_rad)
        best, best_gap = None, -np.inf
        for offset in STEER_OFFSETS:
            b = self._brake(x0, now_s, last, peds, offset * r.omega_max_radps, heading_rad)
            # the stages from 1 on: where the robot is now is not the plan's to change
            gap = float(np.min(clearance_m(static, b.states[1:, :2], r.radius_m)))
            if gap >= 0.0:
                return b
            if gap > best_gap:
                best, best_gap = b, gap
        return best

    def _brake(self, x0: np.ndarray, now_s: float, last: LastPlan | None, peds,
               omega_offset_radps: float, heading_rad: float | None = None) -> BrakingPlan:
        """The braking motion from a finite x0 with the turn rate offset by `omega_offset_radps`
        while moving (the offset stops with the robot); at rest it turns towards the pedestrian
        escape heading, or else towards `heading_rad` when given."""
        N, h, r = self.N, self.h, self.robot
        v0 = max(float(x0[3]), 0.0)
        inputs = np.zeros((N, 2))
        v = v0
        psi = float(x0[2])
        escape = self.escape_heading(x0, v0, peds)
        if escape is None and heading_rad is not None and math.isfinite(heading_rad):
            escape = float(heading_rad)
        for k in range(N):
            a = max(r.brake_accel_mps2, -v / h)
            omega = 0.0
            if escape is not None and v <= 1e-9:
                err = math.remainder(escape - psi, 2.0 * math.pi)
                omega = float(np.clip(err / h, -r.omega_max_radps, r.omega_max_radps))
            elif last is not None:
                j = int(round((now_s + k * h - last.stamp_s) / h))
                if 0 <= j < last.inputs.shape[0]:
                    vj = max(float(last.states[j, 3]), 0.1)
                    kappa = float(last.inputs[j, 1]) / vj
                    omega = float(np.clip(kappa * v, -r.omega_max_radps, r.omega_max_radps))
            if omega_offset_radps and v > 1e-9:
                omega = float(np.clip(omega + omega_offset_radps, -r.omega_max_radps,
                                      r.omega_max_radps))
            inputs[k] = [a, omega]
            psi += omega * h
            v = max(v + a * h, 0.0)
        x_start = np.array([x0[0], x0[1], x0[2], v0, x0[4]])
        states = self._roll(x_start, inputs)
        states[:, 3] = np.maximum(states[:, 3], 0.0)
        return BrakingPlan(states, inputs, float(inputs[0, 0]))

    def escape_heading(self, x0: np.ndarray, v0: float, peds) -> float | None:
        """The heading [rad] that points away from the path of the pedestrian predicted to come
        closest to where braking stops the robot, or None when none comes within
        r + r_obs + `turn_in_place_range_m` (or that range is 0).

        The direction is from that pedestrian's closest predicted point to the stop position:
        perpendicular to its path for one walking past (the side to leave by); for one walking
        straight at the stop position, the perpendicular of its velocity nearer the heading."""
        if peds is None or peds.shape[0] == 0 or not self.config.turn_in_place_range_m > 0:
            return None
        r = self.robot
        d_stop = v0 * v0 / (2.0 * -r.brake_accel_mps2)
        p_stop = x0[:2] + d_stop * np.array([math.cos(x0[2]), math.sin(x0[2])])
        rel = p_stop[None, None, :] - peds                               # (n, N+1, 2)
        dist = np.linalg.norm(rel, axis=2)
        j, k = np.unravel_index(int(np.argmin(dist)), dist.shape)
        if dist[j, k] > r.radius_m + self.world.pedestrian_radius_m + self.config.turn_in_place_range_m:
            return None
        away = rel[j, k]
        if np.linalg.norm(away) < 1e-3:
            vel = peds[j, min(k + 1, peds.shape[1] - 1)] - peds[j, max(k - 1, 0)]
            away = np.array([-vel[1], vel[0]])
            if np.dot(away, [math.cos(x0[2]), math.sin(x0[2])]) < 0:
                away = -away
        return math.atan2(away[1], away[0])
