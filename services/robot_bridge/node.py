"""The robot bridge service: drives the robot with the newest valid command while a mission is
active, publishes its state, stops it on its own when commands stop, and runs the missions
(services/robot_bridge/mission.py: requests on mission/goal, mission/status, the path).

Each tick at `rate_hz` (default 50 Hz), at time t = ctx.now_s:
1. the driver integrates the input applied since the previous tick up to t (zero-order hold);
2. a new command on robot/cmd is checked: valid_for_s must be > 0 and, with `check_stamps`,
   stamp_s + valid_for_s + stamp_tolerance_s >= t (else it is counted as rejected / expired and
   ignored; commands the codec refused never get here and are counted by the runner);
3. the newest accepted command, received at t_rx, drives the robot while
   t <= t_rx + min(cmd_timeout_s, valid_for_s) (and its stamp has not expired); its (a, omega) is
   clipped by the driver (a in [-2, 2] m/s^2, or down to brake_accel_mps2 for a command whose
   status, or its part before ":" as in the MPCC's "braking:infeasible", is in
   `braking_statuses`; omega in [-1, 1] rad/s);
4. otherwise the watchdog brakes: a = brake_accel_mps2 (-3 m/s^2), omega = 0 until v = 0, then
   holds (a = 0, omega = 0). From speed v the robot is at rest within
   cmd_timeout_s + v / |brake_accel_mps2| of the last command, plus at most one tick period;
5. robot/state is published with the applied input, the watchdog flag and the rejected count;
   mission/status at every change and every status_period_s; the active mission's
   path/reference at its start and every path_period_s.

Before the first command the robot is held at rest and `watchdog_braking` is true: the bridge,
not a planner, is in charge. Without an active mission it stays so whatever is commanded (the
robot never moves before a mission), and it accepts only commands stamped at or after the
mission's start; a 'stop' mission caps the accepted command's speed to come to rest at the end.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from common import keys
from common.config import WorldConfig
from common.messages import Mission, MissionStatus, ReferencePath, RobotState, VelocityCommand
from common.runtime.node import LATEST, QUEUE, Input, Node, Output, TickContext
from services.robot_bridge.config import RobotBridgeConfig, load_config
from services.robot_bridge.driver import Driver, SimDriver
from services.robot_bridge.mission import MissionCore
from services.robot_bridge.sim_robot import SimulatedRobot


class RobotBridgeNode(Node):
    name = "robot_bridge"
    inputs = (Input("cmd", keys.ROBOT_CMD, VelocityCommand, LATEST),
              Input("mission", keys.MISSION_GOAL, Mission, QUEUE, queue_size=16))
    outputs = (Output("state", keys.ROBOT_STATE, RobotState),
               Output("path", keys.PATH_REFERENCE, ReferencePath),
               Output("mission_status", keys.MISSION_STATUS, MissionStatus))

    def __init__(self, config: RobotBridgeConfig, world: WorldConfig, driver: Driver | None = None):
        self.config = config
        self.world = world
        self.rate_hz = config.rate_hz
        self.driver = driver if driver is not None else make_driver(config, world)
        self.mission = MissionCore(config, world)
        self._seen_cmd: VelocityCommand | None = None   # newest command looked at (identity)
        self._active: VelocityCommand | None = None      # newest accepted command
        self._active_deadline_s = -np.inf
        self.braking = True
        # counters (diagnostics)
        self.cmd_received = 0
        self.cmd_invalid = 0        # refused by the node (valid_for_s <= 0)
        self.cmd_expired = 0        # already expired by its stamp on arrival
        self.cmd_rejected_codec = 0  # refused by the runner's decoder (bad payloads)
        self.watchdog_activations = 0
        self.cmd_held = 0            # commands ignored: no active mission, or from before it

    @property
    def path(self) -> ReferencePath | None:
        """The path of the current (or last) mission, None before the first."""
        return self.mission.reference

    @property
    def cmd_rejected(self) -> int:
        return self.cmd_invalid + self.cmd_expired + self.cmd_rejected_codec

    def _stamp_deadline_s(self, cmd: VelocityCommand) -> float:
        if not self.config.check_stamps:
            return np.inf
        return cmd.stamp_s + cmd.valid_for_s + self.config.stamp_tolerance_s

    def tick(self, ctx: TickContext) -> None:
        now_s = ctx.now_s
        cfg = self.config
        self.driver.update(now_s)

        # the runner counts payloads its decoder refused
        self.cmd_rejected_codec = int(ctx.rejected("cmd"))

        # missions first: a mission accepted now gates the commands of this tick
        measured = self.driver.read(now_s)
        for name, msg in self.mission.tick(ctx.drain("mission"), measured, now_s,
                                           None if self.braking else self._active):
            ctx.publish(name, msg)

        cmd = ctx.latest("cmd")
        if cmd is not None and cmd is not self._seen_cmd:
            self._seen_cmd = cmd
            self.cmd_received += 1
            received_s = ctx.received_s("cmd")
            received_s = now_s if received_s is None else min(received_s, now_s)
            if not cmd.valid_for_s > 0:
                self.cmd_invalid += 1
            elif self._stamp_deadline_s(cmd) < now_s:
                self.cmd_expired += 1
            elif not self.mission.accepts(cmd.stamp_s):
                self.cmd_held += 1   # no active mission, or computed before it started
            else:
                self._active = cmd
                self._active_deadline_s = min(received_s + min(cfg.cmd_timeout_s, cmd.valid_for_s),
                                              self._stamp_deadline_s(cmd))

        active = (self._active if now_s <= self._active_deadline_s and self.mission.active
                  else None)
        if active is not None:
            self.braking = False
            accel_mps2, v_mps = self.mission.limit(active.accel_mps2, active.v_mps, measured)
            self.driver.send(accel_mps2, active.omega_radps, v_mps,
                             emergency=cfg.allows_emergency(active.status)
                             or accel_mps2 < active.accel_mps2)
        else:
            if not self.braking and self.mission.active:   # not the end of a mission
                self.watchdog_activations += 1
            self.braking = True
            self._active = None
            if self.driver.v_mps > self.world.robot.v_min_mps:
                self.driver.send(self.world.robot.brake_accel_mps2, 0.0, 0.0, emergency=True)
            else:
                self.driver.send(0.0, 0.0, 0.0)   # at rest: hold, do not push into the v bound

        state = self.driver.read(now_s)
        ctx.publish("state", dataclasses.replace(state, watchdog_braking=self.braking,
                                                 cmd_rejected=self.cmd_rejected))

    def diagnostics_extra(self) -> dict:
        return {"cmd_received": self.cmd_received, "cmd_rejected": self.cmd_rejected,
                "cmd_rejected_codec": self.cmd_rejected_codec, "cmd_invalid": self.cmd_invalid,
                "cmd_expired": self.cmd_expired, "watchdog_braking": self.braking,
                "watchdog_activations": self.watchdog_activations, "cmd_held": self.cmd_held,
                "v_mps": round(float(self.driver.v_mps), 4), **self.mission.diagnostics(),
                **self.driver.diagnostics()}

    def close(self) -> None:
        self.driver.close()


def make_driver(config: RobotBridgeConfig, world: WorldConfig) -> Driver:
    """The driver `config.driver` names, the robot at the configured start."""
    if config.driver == "sim":
        return SimDriver(SimulatedRobot(world.robot, config.start_x_m, config.start_y_m,
                                        config.start_heading_rad, config.start_v_mps,
                                        max_substep_s=config.max_substep_s))
    if config.driver == "ros2":
        from services.robot_bridge.ros2_driver import Ros2Driver
        return Ros2Driver(config.ros2, world.robot)
    raise AssertionError(config.driver)   # the config's choice() admits no other


def build_node(config_path: str | None = None, world: WorldConfig | None = None,
               driver: Driver | None = None, **overrides) -> RobotBridgeNode:
    """The robot bridge from its config file (default: the package's config.yaml) with
    `overrides` of top-level fields (start_x_m=..., geofence_m=[[x, y], ...]), driving
    `driver` (default: the one the config names, built by `make_driver`; a name, as a
    placement's `options: {driver: ros2}` gives it, sets the config's field)."""
    world = world or WorldConfig()
    if isinstance(driver, str):   # `driver: ros2` among a placement's options: the config field
        overrides["driver"], driver = driver, None
    return RobotBridgeNode(load_config(config_path, **overrides), world, driver)
