"""A rogue commander for the safety layer's system tests (started by `gmpcc service
tests.system.rogue_nodes:build_rogue`): whatever the robot, the road or the pedestrians do, it
publishes one fixed command on robot/cmd at its rate, as a buggy planner or an attacker would."""
from __future__ import annotations

from common import keys
from common.config import WorldConfig
from common.messages import VelocityCommand
from common.runtime.node import Node, Output, TickContext


class RogueCommander(Node):
    """Publishes VelocityCommand(v_mps, omega_radps, accel_mps2), freshly stamped, every tick."""

    name = "rogue"
    outputs = (Output("cmd", keys.ROBOT_CMD, VelocityCommand),)

    def __init__(self, v_mps: float, omega_radps: float, accel_mps2: float, rate_hz: float):
        self.command = dict(v_mps=float(v_mps), omega_radps=float(omega_radps),
                            accel_mps2=float(accel_mps2))
        self.rate_hz = float(rate_hz)
        self.seq = 0

    def tick(self, ctx: TickContext) -> None:
        self.seq += 1
        ctx.publish("cmd", VelocityCommand(stamp_s=ctx.now_s, seq=self.seq, status="ok",
                                           **self.command))

    def diagnostics_extra(self) -> dict:
        return {"sent": self.seq, **self.command}


def build_rogue(config_path: str | None = None, world: WorldConfig | None = None,
                v_mps: float | None = None, omega_radps: float = 0.0,
                accel_mps2: float | None = None, rate_hz: float = 50.0,
                **_ignored) -> RogueCommander:
    """Full speed (the robot's v_max and accel_max) unless told otherwise, at `omega_radps`."""
    robot = (world or WorldConfig()).robot
    return RogueCommander(robot.v_max_mps if v_mps is None else v_mps, omega_radps,
                          robot.accel_max_mps2 if accel_mps2 is None else accel_mps2, rate_hz)
