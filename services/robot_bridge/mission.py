"""Missions of the robot bridge: what the robot is allowed to do and where it should go, with no
transport inside (the node feeds it requests and the robot's state, and publishes what it returns).

- Requests (`Mission` on mission/goal): 'path' or 'goal' starts a mission, replacing the current
  one (whose status turns `cancelled`, "replaced by ..."); 'cancel' ends the current one. A bad
  request (`check_mission`: non-finite numbers, fewer than two distinct waypoints, values out of
  range, a path leaving the geofence) is answered `refused` with the reason and changes nothing.
  A request whose id was seen before is answered again and changes nothing, so a client may
  repeat it until it hears the answer.
- The robot moves only while a mission is `active` (`MissionCore.active`): the bridge holds it at
  rest otherwise, whatever is commanded, and accepts only commands stamped at or after the
  mission's start (the bridge's clock when it accepted it).
- End 'stop' (the default of `gmpcc go`): the bridge caps the speed at sqrt(2 a d) with d the arc
  length left to the end point and a = `stop_decel_mps2` (`MissionCore.limit`), so the robot comes
  to rest at the end whatever the planner commands; the mission succeeds at rest within
  `goal_tolerance_m` of the end point. Why in the bridge and not in the planner's reference speed:
  the bridge is the gate already, the bound then holds for any planner, and the MPCC's speed
  tracking is a soft cost. End 'pass' (the benchmark's protocol): no cap, success once past the
  end (`Polyline.past_end`), then the robot is held.
- Aborted: at the time limit; after `no_progress_s` without `progress_min_m` of progress along the
  path; after `fault_s` of missing commands or commands of a `fault_statuses` status; at once on a
  non-finite robot state or a bridge fault the node reports; at rest past the end point outside
  the tolerance (it cannot reverse).
- Status: `MissionStatus` at every change and every `status_period_s`; the path (ReferencePath)
  at the mission's start and every `path_period_s` while it is active, never otherwise.
"""
from __future__ import annotations

import dataclasses
import math
from collections import OrderedDict

import numpy as np

from common.config import WorldConfig
from common.geometry import Polyline
from common.messages import (MISSION_ENDS, MISSION_KINDS, Mission, MissionStatus, ReferencePath,
                             RobotState, VelocityCommand)
from services.robot_bridge.config import RobotBridgeConfig

IDLE, ACTIVE, SUCCEEDED, ABORTED, CANCELLED, REFUSED = (
    "idle", "active", "succeeded", "aborted", "cancelled", "refused")
REST_SPEED_MPS = 0.02      # "at rest" at the end of a mission (a measured speed is never 0)
FENCE_STEP_M = 0.25        # the path is checked against the geofence at points this far apart
MAX_ID_CHARS = 128
_REMEMBERED = 64           # answers kept for requests that are repeated


def inside_polygon(points_m: np.ndarray, polygon_m: np.ndarray) -> np.ndarray:
    """Whether each point (n, 2) lies inside the polygon (c, 2) (even-odd rule; points on an edge
    count as either)."""
    p = np.asarray(points_m, dtype=float).reshape(-1, 2)
    a = np.asarray(polygon_m, dtype=float)
    b = np.roll(a, -1, axis=0)
    x, y = p[:, :1], p[:, 1:]
    crosses = (a[None, :, 1] > y) != (b[None, :, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = a[None, :, 0] + (y - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / (
            b[None, :, 1] - a[None, :, 1])
    return np.count_nonzero(crosses & (x < x_cross), axis=1) % 2 == 1


def mission_waypoints(msg: Mission, robot_xy_m: np.ndarray) -> np.ndarray:
    """The path of a mission (w, 2): its waypoints, or the segment robot -> goal."""
    if msg.kind == "goal":
        return np.vstack([np.asarray(robot_xy_m, dtype=float), np.asarray(msg.goal_m, float)])
    return np.asarray(msg.waypoints_m, dtype=float).reshape(-1, 2)


def check_mission(msg: Mission, world: WorldConfig, robot_xy_m: np.ndarray | None = None,
                  geofence_m: np.ndarray | None = None) -> str:
    """Why a start request cannot be a mission ('' if it can). Without `robot_xy_m` (a client that
    does not know where the robot is) a goal is checked on its own."""
    if not msg.id or len(msg.id) > MAX_ID_CHARS:
        return f"the id must have 1 to {MAX_ID_CHARS} characters"
    if msg.kind not in MISSION_KINDS[:2]:
        return f"kind {msg.kind!r} is not one of {', '.join(MISSION_KINDS)}"
    if msg.end not in MISSION_ENDS:
        return f"end {msg.end!r} is not one of {', '.join(MISSION_ENDS)}"
    numbers = {"road_width_m": msg.road_width_m, "v_ref_mps": msg.v_ref_mps,
               "time_limit_s": msg.time_limit_s, "stamp_s": msg.stamp_s}
    for name, value in numbers.items():
        if not math.isfinite(value):
            return f"{name} is not a finite number"
    robot = world.robot
    if msg.road_width_m != 0.0 and not 2.0 * robot.radius_m < msg.road_width_m <= 100.0:
        return (f"road_width_m {msg.road_width_m:g} must exceed the robot's diameter "
                f"({2.0 * robot.radius_m:g} m) and be at most 100 m (0: the default)")
    if msg.v_ref_mps != 0.0 and not 0.0 < msg.v_ref_mps <= robot.v_max_mps:
        return f"v_ref_mps {msg.v_ref_mps:g} must be in (0, {robot.v_max_mps:g}] (0: the default)"
    if msg.time_limit_s < 0.0:
        return f"time_limit_s {msg.time_limit_s:g} is negative (0: the default)"
    if msg.kind == "goal":
        if not np.all(np.isfinite(msg.goal_m)):
            return "goal_m is not finite"
        if robot_xy_m is None:
            return _check_fence(np.asarray(msg.goal_m, float)[None, :], geofence_m, "the goal")
    elif not np.all(np.isfinite(msg.waypoints_m)):
        return "waypoints_m is not finite"
    if robot_xy_m is not None and not np.all(np.isfinite(robot_xy_m)):
        return "the robot's position is not finite"
    try:
        path = Polyline(mission_waypoints(msg, robot_xy_m if robot_xy_m is not None
                                          else np.zeros(2)))
    except ValueError:
        return ("the goal is where the robot is" if msg.kind == "goal"
                else "a path needs at least two distinct waypoints")
    if geofence_m is None:
        return ""
    n = max(2, int(math.ceil(path.length_m / FENCE_STEP_M)) + 1)
    return _check_fence(path.point(np.linspace(0.0, path.length_m, n)), geofence_m,
                        "the goal" if msg.kind == "goal" else "the path")


def _check_fence(points_m: np.ndarray, geofence_m: np.ndarray | None, what: str) -> str:
    if geofence_m is None:
        return ""
    outside = ~inside_polygon(points_m, geofence_m)
    if not np.any(outside):
        return ""
    x, y = points_m[int(np.argmax(outside))]
    return f"{what} leaves the geofence (at {x:.2f}, {y:.2f})"


class MissionCore:
    """The mission state machine of one bridge (see the module docstring).

    Each bridge tick: `tick(requests, state, now_s, command)` -> [(output name, message)] to
    publish ('mission_status', 'path'); then `active` and `accepts(stamp_s)` gate the commands and
    `limit(...)` caps the accepted one.
    """

    def __init__(self, config: RobotBridgeConfig, world: WorldConfig):
        self.config = config
        self.world = world
        self.robot = world.robot
        self.default_width_m = float(config.road_width_m if config.road_width_m is not None
                                     else world.road_width_m)
        self.default_v_ref_mps = float(config.v_ref_mps if config.v_ref_mps is not None
                                       else world.v_ref_mps)
        self.fence_m = (None if config.geofence_m is None
                        else np.asarray(config.geofence_m, dtype=float))
        self.dt_s = 1.0 / config.rate_hz
        self.state = IDLE
        self.id = ""
        self.reason = ""
        self.end = "stop"
        self.path: Polyline | None = None
        self.reference: ReferencePath | None = None
        self.start_s = math.inf          # the bridge's clock when the mission was accepted
        self.time_limit_s = math.inf
        self.progress_m = 0.0
        self.remaining_m = 0.0
        self._left_m = 0.0
        self._best_m = 0.0               # progress reached, and when (the no-progress timer)
        self._best_s = 0.0
        self._fault_since_s: float | None = None
        self._last_status_s = -math.inf
        self._last_path_s = -math.inf
        self._answers: OrderedDict[str, MissionStatus] = OrderedDict()
        self.counts = {"accepted": 0, "refused": 0, "cancelled": 0, "succeeded": 0,
                       "aborted": 0}

    # ------------------------------------------------------------------ the gate
    @property
    def active(self) -> bool:
        return self.state == ACTIVE

    def accepts(self, stamp_s: float) -> bool:
        """Whether a command stamped stamp_s may drive: a mission is active and the command was
        computed at or after its start."""
        return self.active and stamp_s >= self.start_s

    def limit(self, accel_mps2: float, v_mps: float, state: RobotState) -> tuple[float, float]:
        """The (acceleration [m/s^2], velocity set-point [m/s]) to apply instead of a command's:
        unchanged for 'pass'; for 'stop' at most what keeps the speed under v_cap = sqrt(2 a d)
        (d [m] left to the end point along the path, a = stop_decel_mps2), down to the braking
        limit. On the profile it is the constant deceleration v^2 / (2 d) that stops the robot at
        the end point however long it is applied (a late tick does not stop it short); below it,
        what reaches the profile by the next tick."""
        if self.end != "stop" or self.path is None:
            return accel_mps2, v_mps
        d_m, v_now = self._left_m, max(state.v_mps, 0.0)
        v_cap = math.sqrt(2.0 * self.config.stop_decel_mps2 * max(d_m, 0.0))
        if v_now <= 0.0 and d_m <= 0.0:
            a_cap = 0.0                                # at rest at (or past) the end: hold
        elif d_m <= 0.0:
            a_cap = self.robot.brake_accel_mps2
        elif v_now >= v_cap:
            a_cap = -v_now * v_now / (2.0 * d_m)
        else:
            a_cap = (v_cap - v_now) / self.dt_s
        a_cap = max(a_cap, self.robot.brake_accel_mps2)
        return min(accel_mps2, a_cap), min(v_mps, v_cap)

    # ------------------------------------------------------------------ one tick
    def tick(self, requests: list[Mission], state: RobotState, now_s: float,
             command: VelocityCommand | None, bridge_fault: str = "") -> list[tuple[str, object]]:
        """Handle the requests that arrived, follow the active mission with the robot's `state`
        at now_s, and return what to publish. `command` is the command driving the robot (None
        while the bridge brakes for want of one); `bridge_fault` a fault of the bridge itself."""
        out: list[tuple[str, object]] = []
        xy = np.array([state.x_m, state.y_m], dtype=float)
        for req in requests:
            out.extend(self._request(req, xy, now_s))
        ended = self.active and self._follow(state, xy, now_s, command, bridge_fault)
        if ended or now_s - self._last_status_s >= self.config.status_period_s - 1e-9:
            out.append(("mission_status", self.status(now_s)))
            self._last_status_s = now_s
        if self.active and now_s - self._last_path_s >= self.config.path_period_s - 1e-9:
            out.append(("path", dataclasses.replace(self.reference, stamp_s=float(now_s))))
            self._last_path_s = now_s
        return out

    def status(self, now_s: float, request_id: str = "") -> MissionStatus:
        return MissionStatus(stamp_s=float(now_s), id=self.id, state=self.state,
                             reason=self.reason, progress_m=float(self.progress_m),
                             remaining_m=float(self.remaining_m), request_id=request_id)

    def _remember(self, status: MissionStatus) -> None:
        self._answers[status.request_id] = status
        self._answers.move_to_end(status.request_id)
        while len(self._answers) > _REMEMBERED:
            self._answers.popitem(last=False)

    def _request(self, req: Mission, xy: np.ndarray, now_s: float) -> list[tuple[str, object]]:
        if req.id and req.id == self.id:                  # the current mission, repeated
            return [("mission_status", self.status(now_s, req.id))]
        if req.id in self._answers:                       # an earlier request, repeated
            return [("mission_status", self._answers[req.id])]
        if req.kind == "cancel":             # answered with the status it leaves
            if self.active:
                self._end(CANCELLED, f"by request {req.id}" if req.id else "by request", now_s)
            answer = self.status(now_s, req.id)
            if req.id:
                self._remember(answer)
            return [("mission_status", answer)]
        reason = check_mission(req, self.world, xy, self.fence_m)
        if reason:
            self.counts["refused"] += 1
            refusal = MissionStatus(stamp_s=float(now_s), id=req.id, state=REFUSED,
                                    reason=reason, request_id=req.id)
            if req.id:
                self._remember(refusal)
            # the current mission goes on: say so right after the refusal
            return [("mission_status", refusal), ("mission_status", self.status(now_s, req.id))]
        out = []
        if self.active:
            self._end(CANCELLED, f"replaced by {req.id}", now_s)
            out.append(("mission_status", self.status(now_s)))
        self._start(req, xy, now_s)
        return [*out, ("mission_status", self.status(now_s, req.id))]

    def _start(self, req: Mission, xy: np.ndarray, now_s: float) -> None:
        waypoints = mission_waypoints(req, xy)
        self.path = Polyline(waypoints)
        self.reference = ReferencePath(
            stamp_s=float(now_s),
            road_width_m=float(req.road_width_m or self.default_width_m),
            v_ref_mps=float(req.v_ref_mps or self.default_v_ref_mps), waypoints_m=waypoints,
            end=req.end, obstacles=list(req.obstacles))
        self.state, self.id, self.reason, self.end = ACTIVE, req.id, "", req.end
        self.start_s = float(now_s)
        self.time_limit_s = float(req.time_limit_s or self.config.mission_time_limit_s)
        self.progress_m, self.remaining_m = 0.0, self.path.length_m
        self._best_m, self._best_s = -math.inf, float(now_s)
        self._fault_since_s = None
        self._last_path_s = -math.inf
        self.counts["accepted"] += 1

    def _end(self, state: str, reason: str, now_s: float) -> None:
        self.state, self.reason = state, reason
        self.counts[state] += 1
        self._remember(self.status(now_s, self.id))

    def _follow(self, state: RobotState, xy: np.ndarray, now_s: float,
                command: VelocityCommand | None, bridge_fault: str) -> bool:
        """Progress and the end of the active mission; True if it ended now."""
        cfg = self.config
        if not (np.all(np.isfinite(xy)) and math.isfinite(state.v_mps)):
            bridge_fault = bridge_fault or "the robot's state is not finite"
        if bridge_fault:
            self._end(ABORTED, f"bridge fault: {bridge_fault}", now_s)
            return True
        s_m = self.path.project(xy)
        length = self.path.length_m
        self._left_m = length - s_m      # for `limit` in this tick (negative past the end)
        self.progress_m = min(max(s_m, 0.0), length)
        self.remaining_m = length - self.progress_m
        end_dist_m = float(np.linalg.norm(xy - self.path.points_m[-1]))
        at_rest = abs(state.v_mps) <= REST_SPEED_MPS
        if self.end == "pass" and self.path.past_end(xy):
            self._end(SUCCEEDED, "", now_s)
            return True
        if self.end == "stop" and at_rest and end_dist_m <= cfg.goal_tolerance_m:
            self._end(SUCCEEDED, "", now_s)
            return True
        if self.end == "stop" and at_rest and s_m >= length:
            self._end(ABORTED, f"came to rest {end_dist_m:.2f} m from the end point, past it",
                      now_s)
            return True
        if now_s - self.start_s >= self.time_limit_s:
            self._end(ABORTED, f"time limit of {self.time_limit_s:g} s", now_s)
            return True
        if s_m > self._best_m + cfg.progress_min_m:
            self._best_m, self._best_s = s_m, now_s
        if cfg.no_progress_s > 0 and now_s - self._best_s >= cfg.no_progress_s:
            self._end(ABORTED, f"no progress for {cfg.no_progress_s:g} s (at "
                               f"{self.progress_m:.1f} of {length:.1f} m)", now_s)
            return True
        fault = ("no valid command from the planner" if command is None
                 else f"the planner sends {command.status!r}"
                 if command.status in cfg.fault_statuses else "")
        if not fault:
            self._fault_since_s = None
        elif self._fault_since_s is None:
            self._fault_since_s = now_s
        if fault and cfg.fault_s > 0 and now_s - self._fault_since_s >= cfg.fault_s:
            self._end(ABORTED, f"{fault} for {cfg.fault_s:g} s", now_s)
            return True
        return False

    def diagnostics(self) -> dict:
        return {"mission_state": self.state, "mission_id": self.id,
                "mission_progress_m": round(self.progress_m, 2),
                "mission_remaining_m": round(self.remaining_m, 2),
                **{f"missions_{k}": v for k, v in self.counts.items()}}
