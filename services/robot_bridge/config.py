"""Configuration of the robot bridge (defaults in `config.yaml` next to this file)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from common.config import ConfigError, bounded, choice, load_layered
from services.robot_bridge.safety import SafetyConfig

DEFAULT_CONFIG_PATH = Path(__file__).with_name("config.yaml")


@dataclass(frozen=True)
class Ros2DriverConfig:
    """`driver: ros2`: a velocity-controlled ROS 2 base (services/robot_bridge/ros2_driver.py).
    Topics are relative to `namespace` unless they start with '/'."""

    namespace: str = ""                  # e.g. "a200_0000" for a Clearpath robot on Jazzy
    cmd_vel_topic: str = "cmd_vel"       # velocity set-points (v, omega) out
    cmd_vel_stamped: bool = True         # geometry_msgs/TwistStamped; false: plain Twist
    cmd_vel_frame_id: str = "base_link"  # header.frame_id of the stamped set-points
    odom_topic: str = "odom"             # nav_msgs/Odometry in (platform/odom/filtered on Clearpath)
    odom_frame_id: str = "odom"          # the frame the robot and the pedestrians are in
    odom_max_age_s: float = bounded(0.2, 0.01, 10.0)   # older odometry: stop the base
    odom_wait_s: float = bounded(30.0, 0.1, 600.0)     # at start: wait this long for odometry


@dataclass(frozen=True)
class RobotBridgeConfig:
    """The bridge: rate, command watchdog, the robot's start, how it runs missions, and the
    safety layer (`safety`, a section of its own).

    The robot's limits come from `WorldConfig.robot` (EXPERIMENTS.md), not from here. Where the
    robot goes comes only from missions on mission/goal (services/robot_bridge/mission.py);
    `road_width_m` and `v_ref_mps` are the defaults of a mission that gives none (null: the
    world's, 6 m and 2 m/s).
    """

    rate_hz: float = bounded(50.0, 1.0, 1000.0)             # robot/state publication and control
    max_substep_s: float = bounded(0.005, 1e-4, 0.05)       # integration sub-step of the sim robot
    driver: str = choice("sim", ("sim", "ros2"))            # the robot driven (build_node picks it)
    ros2: Ros2DriverConfig = field(default_factory=Ros2DriverConfig)   # driver: ros2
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
    # the active mission's path, published on path/reference at its start and every period
    path_period_s: float = bounded(1.0, 0.05, 60.0)
    road_width_m: float | None = bounded(None, 0.1, 100.0)
    v_ref_mps: float | None = bounded(None, 0.0, 20.0)
    # missions (services/robot_bridge/mission.py): without an active one the robot is held at rest
    goal_tolerance_m: float = bounded(0.3, 0.01, 10.0)     # 'stop': at rest this close to the end
    stop_decel_mps2: float = bounded(1.0, 0.1, 3.0)        # 'stop': speed <= sqrt(2 a d) to the end
    mission_time_limit_s: float = bounded(600.0, 1.0, 86400.0)   # of a mission that gives none
    no_progress_s: float = bounded(10.0, 0.0, 3600.0)      # abort when stalled this long (0: never)
    progress_min_m: float = bounded(0.1, 0.0, 10.0)        # the progress that resets that timer
    # abort when the planner's commands are missing, or of a fault status, this long (0: never)
    fault_s: float = bounded(5.0, 0.0, 3600.0)
    fault_statuses: tuple[str, ...] = ("braking:internal-error", "braking:bad-state",
                                       "braking:bad-path")
    # polygon [[x_m, y_m], ...] every mission's path must stay inside (null: no fence)
    geofence_m: list[tuple[float, float]] | None = None
    status_period_s: float = bounded(1.0, 0.05, 60.0)        # mission/status besides every change
    # the last check before the motors (services/robot_bridge/safety.py)
    safety: SafetyConfig = field(default_factory=SafetyConfig)

    def allows_emergency(self, status: str) -> bool:
        """Whether a command of this status may use the emergency deceleration: its kind (the
        part before ":", as in the MPCC's "braking:infeasible") is in `braking_statuses`."""
        return status.split(":", 1)[0] in self.braking_statuses

    def validate(self, prefix: str) -> None:
        if self.geofence_m is not None and len(self.geofence_m) < 3:
            raise ConfigError("geofence_m", "a fence needs at least three corners")


def load_config(config_path: str | Path | None = None, **overrides) -> RobotBridgeConfig:
    """The package's config.yaml (or `config_path`) with `overrides` (top-level fields) on top."""
    path = DEFAULT_CONFIG_PATH if config_path is None else config_path
    return load_layered(RobotBridgeConfig, path, overrides)
