"""The interface between the robot bridge and a robot, and the simulated robot as one driver.

A driver for a real robot implements `Driver` around the robot's SDK: `send` forwards an input
and returns what the robot actually applies after its own limits (the lerobot habit, so the
bridge reports the truth in `RobotState.applied_*`), `update(now_s)` brings the measured state up
to the bridge's clock (poll odometry), `read(stamp_s)` returns it. The bridge's watchdog and
command checks stay in the node, so every driver gets them.
"""
from __future__ import annotations

from abc import ABC, abstractmethod

from common.messages import RobotState
from services.robot_bridge.sim_robot import SimulatedRobot


class Driver(ABC):
    """A robot the bridge drives (simulated or real)."""

    @abstractmethod
    def send(self, accel_mps2: float, omega_radps: float, v_mps: float, *,
             emergency: bool = False) -> tuple[float, float]:
        """Apply an input until the next `send`: acceleration [m/s^2] and yaw rate [rad/s] for a
        second-order (torque/acceleration) drive; `v_mps` [m/s] is the velocity the plan expects
        next, for drives that take velocity set-points. `emergency` allows the stronger braking
        deceleration. Returns (applied_accel_mps2, applied_omega_radps) after clipping."""

    @abstractmethod
    def update(self, now_s: float) -> None:
        """Bring the state up to time now_s [s] on the bridge's clock."""

    @abstractmethod
    def read(self, stamp_s: float) -> RobotState:
        """The robot's state, stamped stamp_s (the bridge fills in its own fields)."""

    @property
    @abstractmethod
    def v_mps(self) -> float:
        """Current forward speed [m/s] (the watchdog brakes until it is zero)."""

    def diagnostics(self) -> dict:
        """Driver figures for the bridge's diagnostics (numbers or short text)."""
        return {}

    def close(self) -> None:
        """Stop the robot and release the hardware."""


class SimDriver(Driver):
    """A `SimulatedRobot` as a driver: `update(now_s)` integrates the latched input from the
    previous update's time to now_s. The first update only sets the time base. Whoever made the
    simulated robot (the lockstep simulation, which judges its true state) keeps it."""

    def __init__(self, sim: SimulatedRobot):
        self.sim = sim
        self._last_s: float | None = None

    def send(self, accel_mps2, omega_radps, v_mps, *, emergency=False):
        return self.sim.apply(accel_mps2, omega_radps, emergency=emergency)

    def update(self, now_s: float) -> None:
        if self._last_s is not None and now_s > self._last_s:
            self.sim.step(now_s - self._last_s)
        # a clock that steps backwards (should not happen) only moves the time base
        self._last_s = now_s if self._last_s is None else max(self._last_s, now_s)

    def read(self, stamp_s: float) -> RobotState:
        return self.sim.state(stamp_s)

    @property
    def v_mps(self) -> float:
        return self.sim.v_mps

    def close(self) -> None:
        self.sim.apply(0.0, 0.0)
