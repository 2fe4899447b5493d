"""A pure-pursuit path follower that ignores pedestrians: a test controller for the lockstep
framework (method `straight`), and the preferred velocity that the ORCA baseline starts from.

It is *not* a planner of the paper: it drives along the reference path at the preferred speed and
collides with whoever is in the way.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.config import RobotConfig, bounded
from common.geometry import Polyline
from common.messages import RobotState, VelocityCommand


@dataclass(frozen=True)
class PursuitConfig:
    """Pure pursuit on the reference path."""

    rate_hz: float = bounded(20.0, 1.0, 1000.0)
    lookahead_m: float = bounded(1.5, 0.05, 20.0)        # carrot distance ahead along the path
    heading_gain_per_s: float = bounded(2.0, 0.0, 100.0)  # omega = gain * heading error
    speed_gain_per_s: float = bounded(2.0, 0.0, 100.0)    # accel = gain * speed error


def wrap_angle_rad(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return float((a + np.pi) % (2.0 * np.pi) - np.pi)


def unicycle_command(state: RobotState, velocity_mps: np.ndarray, robot: RobotConfig,
                     heading_gain_per_s: float, speed_gain_per_s: float, stamp_s: float,
                     valid_for_s: float, status: str = "ok") -> VelocityCommand:
    """Turn a desired planar velocity (2,) [m/s] into a unicycle command.

    Heading control towards the velocity's direction (omega = gain * error, clipped to the
    robot's omega limit); the speed target is the velocity's magnitude projected on the heading
    (so the robot slows down while it turns away from the wanted direction, and never reverses),
    reached with a clipped acceleration.
    """
    vx, vy = float(velocity_mps[0]), float(velocity_mps[1])
    speed = float(np.hypot(vx, vy))
    if speed > 1e-6:
        err = wrap_angle_rad(np.arctan2(vy, vx) - state.heading_rad)
    else:
        err = 0.0
    omega = float(np.clip(heading_gain_per_s * err, -robot.omega_max_radps, robot.omega_max_radps))
    v_target = float(np.clip(speed * max(np.cos(err), 0.0), robot.v_min_mps, robot.v_max_mps))
    accel = float(np.clip(speed_gain_per_s * (v_target - state.v_mps),
                          robot.accel_min_mps2, robot.accel_max_mps2))
    return VelocityCommand(stamp_s=stamp_s, v_mps=v_target, omega_radps=omega, accel_mps2=accel,
                           valid_for_s=valid_for_s, status=status)


def carrot_velocity(state: RobotState, path: Polyline, lookahead_m: float, speed_mps: float) -> np.ndarray:
    """Velocity (2,) [m/s] of magnitude `speed_mps` towards the point `lookahead_m` ahead of the
    robot's projection on the path (the path extends beyond its end, so the robot drives through)."""
    p = np.array([state.x_m, state.y_m])
    s = path.project(p)
    target = path.point(s + lookahead_m)
    d = target - p
    n = float(np.linalg.norm(d))
    return np.zeros(2) if n < 1e-9 else d / n * speed_mps
