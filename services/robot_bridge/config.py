"""Configuration of the robot bridge (defaults in `config.yaml` next to this file)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from common.config import ConfigError, bounded, choice, load_layered

DEFAULT_CONFIG_PATH = Path(__file__).with_name("config.yaml")


@dataclass(frozen=True)
class RobotBridgeConfig:
    """The bridge: rate, command watchdog, the robot's start, and its mission (reference path).

    The robot's limits come from `WorldConfig.robot` (EXPERIMENTS.md), not from here.
    `reference_path`, `road_width_m` and `v_ref_mps` left empty (null) come from the world (the
    straight road `DEFAULT_ROAD_M`, (0, 0) -> (25, 0), 6 m, 2 m/s).
    """

    rate_hz: float = bounded(50.0, 1.0, 1000.0)             # robot/state publication and control
    max_substep_s: float = bounded(0.005, 1e-4, 0.05)       # integration sub-step of the sim robot
    driver: str = choice("sim", ("sim",))                   # the robot driven (build_node picks it)
    # watchdog: brake when no valid command arrived for cmd_timeout_s, or the newest one's own
    # valid_for_s has run out (whichever is sooner)
    cmd_timeout_s: float = bounded(0.25, 0.01, 10.0)
    # also treat a command as expired at stamp_s + valid_for_s + stamp_tolerance_s: catches
    # delayed or replayed commands when the sender's clock agrees with ours (same host, NTP)
    check_stamps: bool = True
    stamp_tolerance_s: float = bounded(0.1, 0.0, 10.0)
    # statuses of commands allowed the emergency deceleration (RobotConfig.brake_accel_mps2);
    # a status "KIND:reason" (the MPCC's "braking:infeasible") counts by its KIND
    braking_statuses: tuple[str, ...] = ("braking", "emergency")
    # the robot's start (EXPERIMENTS.md: (0, 0), heading 0, at rest)
    start_x_m: float = 0.0
    start_y_m: float = 0.0
    start_heading_rad: float = bounded(0.0, -10.0, 10.0)
    start_v_mps: float = bounded(0.0, 0.0, 20.0)
    # the mission, published on path/reference every path_period_s
    path_period_s: float = bounded(1.0, 0.05, 60.0)
    # false: the bridge publishes no path; whoever starts the mission does (gmpcc demo publishes
    # it at the mission start t0, so the robot cannot drive before the pedestrians walk)
    publish_path: bool = True
    # true: hold the robot at rest, ignoring commands, until a path/reference arrives, and then
    # accept only commands stamped at or after that path's stamp: the mission starts when its
    # path is published (gmpcc demo), whatever a planner commanded before
    hold_until_path: bool = False
    reference_path: list[tuple[float, float]] | None = None
    road_width_m: float | None = bounded(None, 0.1, 100.0)
    v_ref_mps: float | None = bounded(None, 0.0, 20.0)

    def allows_emergency(self, status: str) -> bool:
        """Whether a command of this status may use the emergency deceleration: its kind (the
        part before ":", as in the MPCC's "braking:infeasible") is in `braking_statuses`."""
        return status.split(":", 1)[0] in self.braking_statuses

    def validate(self, prefix: str) -> None:
        if self.reference_path is not None and len(self.reference_path) < 2:
            raise ConfigError("reference_path", "needs at least two waypoints")


def load_config(config_path: str | Path | None = None, **overrides) -> RobotBridgeConfig:
    """The package's config.yaml (or `config_path`) with `overrides` (top-level fields) on top."""
    path = DEFAULT_CONFIG_PATH if config_path is None else config_path
    return load_layered(RobotBridgeConfig, path, overrides)
