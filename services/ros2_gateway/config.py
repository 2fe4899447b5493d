"""Configuration of the ROS 2 gateway (defaults in `config.yaml` next to this file)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from common.config import bounded, choice, load_layered

DEFAULT_CONFIG_PATH = Path(__file__).with_name("config.yaml")


@dataclass(frozen=True)
class Ros2GatewayConfig:
    rate_hz: float = bounded(50.0, 1.0, 1000.0)
    namespace: str = ""
    frame_id: str = "odom"
    pedestrians_topic: str = "pedestrians"
    tracked_topics: tuple[str, ...] = ()
    peds_transform: tuple[float, float, float] = (0.0, 0.0, 0.0)
    goal_pose_topic: str = "goal_pose"
    goal_path_topic: str = "gmpcc/goal_path"
    mission_end: str = choice("stop", ("stop", "pass"))
    mission_status_topic: str = "gmpcc/mission_status"
    plan_topic: str = "gmpcc/plan"
    guidance_topic: str = "gmpcc/guidance"
    markers_topic: str = "gmpcc/markers"
    markers_period_s: float = bounded(0.1, 0.01, 60.0)
    diagnostics_topic: str = "/diagnostics"
    diagnostics_period_s: float = bounded(1.0, 0.05, 60.0)
    services: tuple[str, ...] = ("robot_bridge", "predictor", "guidance", "mpcc")
    stale_after_s: float = bounded(3.0, 0.1, 600.0)


def load_config(config_path: str | Path | None = None, **overrides) -> Ros2GatewayConfig:
    path = DEFAULT_CONFIG_PATH if config_path is None else config_path
    return load_layered(Ros2GatewayConfig, path, overrides)
