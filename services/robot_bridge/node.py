"""The robot bridge service: drives the robot with the newest valid command while a mission is
active, publishes its state, stops it on its own when commands stop, and runs the missions
(services/robot_bridge/mission.py: requests on mission/goal, mission/status, the path).

Each tick at `rate_hz` (default 50 Hz), at time t = ctx.now_s:
1. the driver integrates the input applied since the previous tick up to t (zero-order hold);
2. a new command on robot/cmd is checked: valid_for_s must be > 0 and, with `check_stamps`,
   stamp_s + valid_for_s + stamp_tolerance_s >= t (else it is counted as rejected / expired and
   ignored; commands the codec refused never get here and are counted by the runner);
3. the newest accepted command, received at t_rx, drives the robot while
   t <= t_rx + min(cmd_timeout_s, valid_for_s) (and its stamp has not expired): every tick, the
   safety layer (`safety`, services/robot_bridge/safety.py) first rolls it forward against the
   pedestrians the bridge knows and the geofence and lets it through unchanged, slower, or
   brakes; then its (a, omega) is clipped by the driver (a in [-2, 2] m/s^2, or down to
   brake_accel_mps2 for a command whose status, or its part before ":" as in the MPCC's
   "braking:infeasible", is in `braking_statuses`; omega in [-1, 1] rad/s);
4. otherwise the watchdog brakes: a = brake_accel_mps2 (-3 m/s^2) until v = 0, then holds
   (a = 0, omega = 0); braking is always allowed, only its yaw rate is the safety layer's
   (`SafetyLayer.brake`): 0, or +-omega_max where braking straight would take the robot's disc
   over the geofence or into a pedestrian (`safety_reason` "safety:stop:<what>"). From speed v
   the robot is at rest within cmd_timeout_s + v / |brake_accel_mps2| of the last command, plus
   at most one tick period;
5. robot/state is published with the applied input, the watchdog flag, the rejected count and
   the safety layer's reason and intervention count; mission/status at every change and every
   status_period_s; the active mission's path/reference at its start and every path_period_s.

The pedestrians the safety layer checks against: the predictor's predictions (peds/predictions)
while younger than `safety.predictions_max_age_s` (each disc grown by `predictions_sigmas`
standard deviations of its predicted position, at most `predictions_margin_max_m`), else the
raw detections (peds/detections, each track fitted over `detections_window_s`, discs grown by
`detections_margin_m`) while younger than `safety.detections_max_age_s`, else none (then only
the geofence and static obstacles count).

Before the first command the robot is held at rest and `watchdog_braking` is true: the bridge,
not a planner, is in charge. Without an active mission it stays so whatever is commanded (the
robot never moves before a mission), and it accepts only commands stamped at or after the
mission's start; a 'stop' mission caps the accepted command's speed to come to rest at the end.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections import deque

import numpy as np

from common import keys
from common.config import ConfigError, WorldConfig
from common.messages import (Mission, MissionStatus, PedestrianDetections, PedestrianPredictions,
                             ReferencePath, RobotState, VelocityCommand)
from common.runtime.node import LATEST, QUEUE, Input, Node, Output, TickContext
from common.world import DiscObstacle, PolygonObstacle, parse_obstacles
from services.robot_bridge.config import RobotBridgeConfig, load_config
from services.robot_bridge.driver import Driver, SimDriver
from services.robot_bridge.mission import MissionCore
from services.robot_bridge.safety import (Decision, DetectionTracker, Geofence, Obstacles,
                                          SafetyLayer)
from services.robot_bridge.sim_robot import SimulatedRobot

log = logging.getLogger("gmpcc.robot_bridge")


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
        if config.safety.enabled:    # the pedestrians the safety layer checks against
            self.inputs = type(self).inputs + (
                Input("predictions", keys.PEDS_PREDICTIONS, PedestrianPredictions, LATEST),
                Input("detections", keys.PEDS_DETECTIONS, PedestrianDetections, QUEUE,
                      queue_size=32))
        self.driver = driver if driver is not None else make_driver(config, world)
        self.mission = MissionCore(config, world)
        self.safety = (SafetyLayer(config.safety, world.robot, 1.0 / config.rate_hz,
                                   self._polygon_fence(config))
                       if config.safety.enabled else None)
        self.obstacles_invalid = 0       # obstacle lists that could not be read
        self._given_obstacles: tuple = ()      # set_obstacles'
        self._mission_obstacles: tuple = ()    # the active mission's
        self.tracker = DetectionTracker(config.safety.detections_window_s)
        self.safety_reason = ""
        self.safety_interventions = 0    # ticks on which the layer changed the command
        self.safety_stops = 0            # ... of which it braked
        self.safety_yields = 0           # ticks it let the command through as it kept clearer
        self.safety_source = "none"      # where the pedestrians came from on the last check
        self.safety_ms: deque = deque(maxlen=500)   # wall time of the recent checks [ms]
        self.safety_cpu_ms: deque = deque(maxlen=500)   # ... and this thread's CPU time [ms]
        self.ticks = 0
        self._last_tick_s: float | None = None
        self._tick_gaps_s: deque = deque(maxlen=50)   # the last second of tick intervals [s]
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

    @staticmethod
    def _polygon_fence(config: RobotBridgeConfig) -> Geofence | None:
        sc = config.safety
        if sc.geofence == "polygon":
            return Geofence.polygon(sc.geofence_polygon_m, sc.geofence_margin_m)
        return None

    def _mission_started(self, requests: list[Mission]) -> None:
        """The safety layer follows the new mission: the road geofence its path and road width,
        and the mission's static obstacles (`Mission.obstacles`) beside those of `set_obstacles`."""
        if self.safety is None:
            return
        ref = self.mission.reference
        if self.config.safety.geofence == "road":
            self.safety.geofence = Geofence.road(ref.waypoints_m, ref.road_width_m,
                                                 self.config.safety.geofence_margin_m)
        req = next((r for r in reversed(requests) if r.id == self.mission.id), None)
        if req is not None:
            self._mission_obstacles = self._parsed(req.obstacles)
            self.safety.set_obstacles(self._given_obstacles + self._mission_obstacles)

    def set_obstacles(self, obstacles) -> None:
        """Static obstacles the safety layer keeps the robot off whatever the mission (a map's:
        common/world.py's DiscObstacle / PolygonObstacle, or their wire form), replacing the
        ones set before; the active mission's own obstacles count beside them."""
        if self.safety is None:
            return
        self._given_obstacles = self._parsed(obstacles)
        self.safety.set_obstacles(self._given_obstacles + self._mission_obstacles)

    def _parsed(self, obstacles) -> tuple:
        """Obstacles as objects; a malformed list is left out, counted and logged once."""
        items = tuple(obstacles or ())
        if all(isinstance(o, (DiscObstacle, PolygonObstacle)) for o in items):
            return items
        try:
            return parse_obstacles(list(items), "obstacles")
        except ConfigError as e:
            self.obstacles_invalid += 1
            if self.obstacles_invalid == 1:
                log.warning("robot_bridge: obstacles left out: %s", e)
            return ()

    def _pedestrians(self, ctx: TickContext, now_s: float) -> Obstacles | None:
        """The pedestrians to check against now (module docstring), and say where from."""
        sc = self.config.safety
        for det in ctx.drain("detections"):
            self.tracker.add(float(det.stamp_s), det.ids, det.positions_m)
        pred = ctx.latest("predictions")
        if pred is not None and now_s - pred.stamp_s <= sc.predictions_max_age_s:
            self.safety_source = "predictions"
            radius = (pred.radius_m if math.isfinite(pred.radius_m)
                      else self.world.pedestrian_radius_m)
            now = np.array([now_s])
            margin = np.minimum(sc.predictions_sigmas * pred.position_std_at(now)[:, 0],
                                sc.predictions_margin_max_m)
            return Obstacles(now_s, pred.positions_at(now)[:, 0, :], pred.velocities_mps,
                             float(radius) + margin)
        seen_s = self.tracker.stamp_s
        if seen_s is not None and now_s - seen_s <= sc.detections_max_age_s:
            self.safety_source = "detections"
            return self.tracker.obstacles(self.world.pedestrian_radius_m + sc.detections_margin_m)
        self.safety_source = "none"
        return None

    def _checked(self, ctx: TickContext, accel_mps2: float, omega_radps: float, v_mps: float,
                 emergency: bool) -> tuple[float, float, float, bool]:
        """The input the safety layer lets the driver apply for this command this tick."""
        if self.safety is None:
            return accel_mps2, omega_radps, v_mps, emergency
        late_s = max(self._tick_gaps_s, default=0.0) - 1.0 / self.rate_hz
        d = self._decide(ctx, lambda s, obstacles, now_s: self.safety.check(
            s.x_m, s.y_m, s.heading_rad, s.v_mps, accel_mps2, omega_radps, v_mps,
            emergency=emergency, obstacles=obstacles, now_s=now_s, late_s=late_s))
        return d.accel_mps2, d.omega_radps, d.v_mps, d.emergency

    def _watchdog_omega(self, ctx: TickContext) -> float:
        """The yaw rate [rad/s] of the watchdog's braking this tick: the safety layer's
        (`SafetyLayer.brake`), 0 without the layer."""
        if self.safety is None:
            return 0.0
        return self._decide(ctx, lambda s, obstacles, now_s: self.safety.brake(
            s.x_m, s.y_m, s.heading_rad, s.v_mps, obstacles=obstacles,
            now_s=now_s)).omega_radps

    def _decide(self, ctx: TickContext, decide) -> Decision:
        """`decide(state, pedestrians, now_s)` on the robot's state now, counted (reason,
        interventions, yields) and timed (wall and CPU) for the diagnostics."""
        t0, cpu0 = time.perf_counter(), time.thread_time()
        now_s = ctx.now_s
        d = decide(self.driver.read(now_s), self._pedestrians(ctx, now_s), now_s)
        self.safety_reason = d.reason
        if d.intervened:
            self.safety_interventions += 1
            self.safety_stops += d.reason.startswith("safety:stop")
        elif d.unclear:
            self.safety_yields += 1
        self.safety_ms.append((time.perf_counter() - t0) * 1e3)
        self.safety_cpu_ms.append((time.thread_time() - cpu0) * 1e3)
        return d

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
        self.ticks += 1
        if self._last_tick_s is not None:   # a late tick lets an input act longer: the layer
            self._tick_gaps_s.append(now_s - self._last_tick_s)   # allows for that
        self._last_tick_s = now_s
        self.driver.update(now_s)

        # the runner counts payloads its decoder refused
        self.cmd_rejected_codec = int(ctx.rejected("cmd"))

        # missions first: a mission accepted now gates the commands of this tick
        measured = self.driver.read(now_s)
        requests = ctx.drain("mission")
        accepted = self.mission.counts["accepted"]
        for name, msg in self.mission.tick(requests, measured, now_s,
                                           None if self.braking else self._active):
            ctx.publish(name, msg)
        if self.mission.counts["accepted"] != accepted:   # a mission started now
            self._mission_started(requests)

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
        self.safety_reason = ""
        if active is not None:
            self.braking = False
            accel_mps2, v_mps = self.mission.limit(active.accel_mps2, active.v_mps, measured)
            emergency = cfg.allows_emergency(active.status) or accel_mps2 < active.accel_mps2
            a, w, v, emergency = self._checked(ctx, accel_mps2, active.omega_radps, v_mps,
                                               emergency)
            self.driver.send(a, w, v, emergency=emergency)
        else:
            if not self.braking and self.mission.active:   # not the end of a mission
                self.watchdog_activations += 1
            self.braking = True
            self._active = None
            if self.driver.v_mps > self.world.robot.v_min_mps:
                self.driver.send(self.world.robot.brake_accel_mps2, self._watchdog_omega(ctx),
                                 0.0, emergency=True)
            else:
                if self.safety is not None:   # keep the pedestrians' tracks up to date
                    self._pedestrians(ctx, now_s)
                self.driver.send(0.0, 0.0, 0.0)   # at rest: hold, do not push into the v bound

        state = self.driver.read(now_s)
        ctx.publish("state", dataclasses.replace(
            state, watchdog_braking=self.braking, cmd_rejected=self.cmd_rejected,
            safety_reason=self.safety_reason, safety_interventions=self.safety_interventions))

    def diagnostics_extra(self) -> dict:
        return {"cmd_received": self.cmd_received, "cmd_rejected": self.cmd_rejected,
                "cmd_rejected_codec": self.cmd_rejected_codec, "cmd_invalid": self.cmd_invalid,
                "cmd_expired": self.cmd_expired, "watchdog_braking": self.braking,
                "watchdog_activations": self.watchdog_activations, "cmd_held": self.cmd_held,
                "v_mps": round(float(self.driver.v_mps), 4), **self.mission.diagnostics(),
                **self.safety_diagnostics(), **self.driver.diagnostics()}

    def safety_diagnostics(self) -> dict:
        """The safety layer's figures: on, last reason, ticks intervened / braked / on which it
        let the command through because it kept clearer than any intervention, where the
        pedestrians came from, wall time [ms] p50 / max of its last 500 checks (10 s)."""
        ms = np.asarray(self.safety_ms, dtype=float)
        return {"safety_enabled": self.safety is not None, "safety_reason": self.safety_reason,
                "safety_interventions": self.safety_interventions,
                "safety_stops": self.safety_stops, "safety_yields": self.safety_yields,
                "safety_source": self.safety_source,
                "safety_ms_p50": round(float(np.median(ms)), 4) if ms.size else 0.0,
                "safety_ms_max": round(float(ms.max()), 4) if ms.size else 0.0}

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
