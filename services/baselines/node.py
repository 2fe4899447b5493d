"""The baseline controllers as service nodes for the lockstep simulation: method `orca` (ORCA,
`services.baselines.orca`) and method `straight` (pure pursuit blind to pedestrians, tests only).
Both read robot/state and path/reference (ORCA also peds/predictions) and publish robot/cmd."""
from __future__ import annotations

from dataclasses import replace

from common import keys
from common.config import RobotConfig, WorldConfig
from common.geometry import Polyline
from common.messages import PedestrianPredictions, ReferencePath, RobotState, VelocityCommand
from common.runtime.node import Input, Node, Output
from services.baselines.orca import Orca, OrcaConfig
from services.baselines.pursuit import PursuitConfig, carrot_velocity, unicycle_command


class _ControllerNode(Node):
    """A controller that, once it has the robot's state and the path, publishes one command a
    tick, numbered in `seq`; subclasses give `command`."""

    _seq = 0

    def command(self, ctx, state: RobotState, path_msg: ReferencePath) -> VelocityCommand:
        raise NotImplementedError

    def tick(self, ctx) -> None:
        state, path_msg = ctx.latest("state"), ctx.latest("path")
        if state is None or path_msg is None:
            return
        cmd = self.command(ctx, state, path_msg)
        self._seq += 1
        ctx.publish("cmd", replace(cmd, seq=self._seq))


class OrcaNode(_ControllerNode):
    """Method `orca`: inputs robot/state, peds/predictions, path/reference; output robot/cmd."""

    name = "orca"

    def __init__(self, world: WorldConfig, config: OrcaConfig | None = None):
        self.core = Orca(world, config)
        self.rate_hz = self.core.config.rate_hz
        self.inputs = (Input("state", keys.ROBOT_STATE, RobotState),
                       Input("predictions", keys.PEDS_PREDICTIONS, PedestrianPredictions),
                       Input("path", keys.PATH_REFERENCE, ReferencePath))
        self.outputs = (Output("cmd", keys.ROBOT_CMD, VelocityCommand),)
        self._seq = 0

    def reset(self, seed: int | None = None) -> None:
        self.core.reset(seed)
        self._seq = 0

    def command(self, ctx, state: RobotState, path_msg: ReferencePath) -> VelocityCommand:
        return self.core.step(state, ctx.latest("predictions"), path_msg, ctx.now_s)


class PursuitNode(_ControllerNode):
    """Method `straight` (tests only): pure pursuit at the preferred speed, blind to pedestrians."""

    name = "straight"

    def __init__(self, robot: RobotConfig, config: PursuitConfig | None = None):
        self.config = config or PursuitConfig()
        self.robot = robot
        self.rate_hz = self.config.rate_hz
        self.inputs = (Input("state", keys.ROBOT_STATE, RobotState),
                       Input("path", keys.PATH_REFERENCE, ReferencePath))
        self.outputs = (Output("cmd", keys.ROBOT_CMD, VelocityCommand),)
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        self._path_msg: ReferencePath | None = None
        self._path: Polyline | None = None
        self._seq = 0

    def command(self, ctx, state: RobotState, path_msg: ReferencePath) -> VelocityCommand:
        if path_msg is not self._path_msg:
            self._path_msg, self._path = path_msg, Polyline(path_msg.waypoints_m)
        vel = carrot_velocity(state, self._path, self.config.lookahead_m, path_msg.v_ref_mps)
        return unicycle_command(state, vel, self.robot, self.config.heading_gain_per_s,
                                self.config.speed_gain_per_s, ctx.now_s, 5.0 / self.rate_hz)
