"""Stand-in service factories for the demo's system tests (started by `gmpcc service
tests.system.demo_nodes:FUNCTION`): a planner that is cheap and deterministic where the test is
about the orchestration, not the planner."""
from __future__ import annotations

from common.config import WorldConfig
from services.baselines.node import PursuitNode
from services.baselines.pursuit import PursuitConfig


def build_pursuit(config_path: str | None = None, world: WorldConfig | None = None,
                  rate_hz: float = 20.0, **_ignored) -> PursuitNode:
    """Pure pursuit at the preferred speed, blind to pedestrians (publishes robot/cmd)."""
    world = world or WorldConfig()
    return PursuitNode(world.robot, PursuitConfig(rate_hz=float(rate_hz)))
