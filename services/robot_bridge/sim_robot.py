"""A simulated robot: the second-order unicycle of EXPERIMENTS.md with its input limits.

Model (world frame, x forward, y left; SI units):

    x' = v cos(psi),   y' = v sin(psi),   psi' = omega,   v' = a

with the input held constant between calls of `apply` (zero-order hold), as a real drive does
between commands. Limits: a in [accel_min, accel_max] (normally [-2, 2] m/s^2, down to
`brake_accel_mps2` = -3 m/s^2 when braking in an emergency), omega in [-omega_max, omega_max]
(1 rad/s) and v in [v_min, v_max] ([0, 3] m/s): v saturates at its bounds (the effective
acceleration is then zero), so braking ends at rest and never reverses.

Integration (`step`): v and psi are integrated exactly (they are linear in t under a constant
input, with the saturation instant of v found in closed form); the position integral
int v(t) cos(psi(t)) dt has no elementary closed form when both a and omega are non-zero, so it is
evaluated with Simpson's rule on equal sub-steps of at most `max_substep_s` (default 5 ms),
each sub-step split at the instant v saturates so the integrand is smooth on every piece.
Simpson's error per piece is (h^5 / 2880) max|f''''|; with h = 5 ms, v <= 3 m/s and
|omega| <= 1 rad/s that is below 1e-12 m per sub-step. For omega = 0 the rule is exact.
"""
from __future__ import annotations

import math

from common.config import RobotConfig
from common.messages import RobotState


class SimulatedRobot:
    """The simulated second-order unicycle (state x_m, y_m, heading_rad, v_mps, omega_radps).

    `apply` clips and latches an input, `step(dt_s)` advances the state under it,
    `state(stamp_s)` reports it as a `RobotState`.
    """

    def __init__(self, robot: RobotConfig, x_m: float = 0.0, y_m: float = 0.0,
                 heading_rad: float = 0.0, v_mps: float = 0.0, *, max_substep_s: float = 0.005):
        if not max_substep_s > 0:
            raise ValueError("max_substep_s must be positive")
        self.robot = robot
        self.max_substep_s = float(max_substep_s)
        self.x_m = float(x_m)
        self.y_m = float(y_m)
        self.heading_rad = float(heading_rad)
        self.v_mps = min(max(float(v_mps), robot.v_min_mps), robot.v_max_mps)
        self.accel_mps2 = 0.0    # the input being applied (after clipping)
        self.omega_radps = 0.0

    # -- input ---------------------------------------------------------------------------------
    def clip(self, accel_mps2: float, omega_radps: float, *, emergency: bool = False
             ) -> tuple[float, float]:
        """The input the robot can apply: a clipped to [accel_min, accel_max] (the lower bound is
        `brake_accel_mps2` when `emergency`), omega to [-omega_max, omega_max].
        A non-finite value is a programming error here (the codec refuses them on the wire)."""
        if not (math.isfinite(accel_mps2) and math.isfinite(omega_radps)):
            raise ValueError("non-finite input")
        r = self.robot
        a_lo = min(r.brake_accel_mps2, r.accel_min_mps2) if emergency else r.accel_min_mps2
        a = min(max(float(accel_mps2), a_lo), r.accel_max_mps2)
        w = min(max(float(omega_radps), -r.omega_max_radps), r.omega_max_radps)
        return a, w

    def apply(self, accel_mps2: float, omega_radps: float, *, emergency: bool = False
              ) -> tuple[float, float]:
        """Latch an input (held until the next `apply`); return (applied_accel, applied_omega)
        after clipping, e.g. apply(5, 3) -> (2, 1) with the default limits."""
        self.accel_mps2, self.omega_radps = self.clip(accel_mps2, omega_radps, emergency=emergency)
        return self.accel_mps2, self.omega_radps

    def brake(self) -> tuple[float, float]:
        """Emergency stop input: a = brake_accel_mps2 (-3 m/s^2), omega = 0. Ends at rest."""
        return self.apply(self.robot.brake_accel_mps2, 0.0, emergency=True)

    # -- dynamics ------------------------------------------------------------------------------
    def step(self, dt_s: float) -> None:
        """Advance the state by dt_s [s] under the latched input (see the module docstring)."""
        if dt_s < 0 or not math.isfinite(dt_s):
            raise ValueError(f"dt_s must be finite and >= 0, got {dt_s}")
        if dt_s == 0:
            return
        n = max(1, math.ceil(dt_s / self.max_substep_s - 1e-9))
        h = dt_s / n
        for _ in range(n):
            self._substep(h)

    def _substep(self, h: float) -> None:
        a, w = self.accel_mps2, self.omega_radps
        v0 = self.v_mps
        lo, hi = self.robot.v_min_mps, self.robot.v_max_mps
        # time until v reaches the bound it is heading for (v' = a), inf if it never does here
        if a > 0 and v0 < hi:
            t_sat = (hi - v0) / a
        elif a < 0 and v0 > lo:
            t_sat = (lo - v0) / a
        else:
            t_sat = 0.0 if a != 0 else math.inf   # already at the bound: a has no effect
        if t_sat < h:
            self._piece(t_sat, a, w)
            self.v_mps = hi if a > 0 else lo       # exact, no round-off drift past the bound
            self._piece(h - t_sat, 0.0, w)
        else:
            self._piece(h, a, w)

    def _piece(self, h: float, a: float, w: float) -> None:
        """Constant a, omega over [0, h] without saturation: Simpson for the position,
        exact v(t) = v0 + a t and psi(t) = psi0 + omega t."""
        if h <= 0:
            return
        v0, p0 = self.v_mps, self.heading_rad
        vm, pm = v0 + a * h / 2, p0 + w * h / 2
        v1, p1 = v0 + a * h, p0 + w * h
        self.x_m += h / 6 * (v0 * math.cos(p0) + 4 * vm * math.cos(pm) + v1 * math.cos(p1))
        self.y_m += h / 6 * (v0 * math.sin(p0) + 4 * vm * math.sin(pm) + v1 * math.sin(p1))
        self.v_mps = min(max(v1, self.robot.v_min_mps), self.robot.v_max_mps)
        self.heading_rad = math.remainder(p1, math.tau)   # wrapped to [-pi, pi]

    # -- output --------------------------------------------------------------------------------
    def state(self, stamp_s: float, *, watchdog_braking: bool = False, cmd_rejected: int = 0
              ) -> RobotState:
        return RobotState(stamp_s=float(stamp_s), x_m=self.x_m, y_m=self.y_m,
                          heading_rad=self.heading_rad, v_mps=self.v_mps,
                          omega_radps=self.omega_radps, applied_accel_mps2=self.accel_mps2,
                          applied_omega_radps=self.omega_radps,
                          watchdog_braking=bool(watchdog_braking), cmd_rejected=int(cmd_rejected))
