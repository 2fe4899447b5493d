"""The ROS 2 gateway service: ROS 2 <-> Zenoh for what is not the robot base (the base is the
robot bridge's `driver: ros2`). ROS 2 is behind common/ros2/gateway.py (rclpy only there).

Each tick at `rate_hz` (default 50 Hz):
- pedestrians that arrived on ROS 2 since the last tick (PoseArray on `pedestrians_topic`,
  ids -1: the predictor associates them; the PoseStamped of each of `tracked_topics`, id = its
  index) go out as one PedestrianDetections on peds/detections, moved by the fixed transform
  `peds_transform` [dx, dy, dyaw] into the odometry frame, stamped with the newest header stamp
  (the arrival time when that is unset or more than 1 s away from the clock);
- a 2D Goal Pose (goal_pose) or a Path (goal_path_topic) becomes a Mission on mission/goal
  ('goal' or 'path', end `mission_end`), and every MissionStatus goes back out on ROS 2;
- the newest MPCC plan and selected guidance trajectory go out as nav_msgs/Path, the
  pedestrians with their predictions and the guidance candidates as a MarkerArray every
  `markers_period_s`, and every `diagnostics_period_s` a DiagnosticArray with one status per
  service in `services`, named after it, from its diag/<service> message (alive, rate, target
  rate, compute p50/p95/max, overruns, rejected).
"""
from __future__ import annotations

import math
import uuid

import numpy as np

from common import keys
from common.config import WorldConfig
from common.messages import (GuidanceTrajectories, Mission, MissionStatus, MpccPlan,
                             PedestrianDetections, PedestrianPredictions, ServiceDiagnostics)
from common.runtime.node import LATEST, QUEUE, Input, Node, Output, TickContext
from services.ros2_gateway.config import Ros2GatewayConfig, load_config


class Ros2GatewayNode(Node):
    name = "ros2_gateway"
    outputs = (Output("detections", keys.PEDS_DETECTIONS, PedestrianDetections),
               Output("mission", keys.MISSION_GOAL, Mission))

    def __init__(self, config: Ros2GatewayConfig, world: WorldConfig, ros=None):
        self.config, self.world = config, world
        self.rate_hz = config.rate_hz
        self.inputs = (Input("predictions", keys.PEDS_PREDICTIONS, PedestrianPredictions, LATEST),
                       Input("guidance", keys.GUIDANCE_TRAJECTORIES, GuidanceTrajectories, LATEST),
                       Input("plan", keys.MPCC_PLAN, MpccPlan, LATEST),
                       Input("mission_status", keys.MISSION_STATUS, MissionStatus, QUEUE),
                       *(Input(f"diag_{s}", f"{keys.DIAG_PREFIX}/{s}", ServiceDiagnostics, LATEST)
                         for s in config.services))
        if ros is None:
            from common.ros2.gateway import RosGateway, Topics   # Ros2Unavailable names the extra
            c = config
            ros = RosGateway(Topics(namespace=c.namespace, frame_id=c.frame_id,
                                    pedestrians=c.pedestrians_topic, tracked=c.tracked_topics,
                                    goal_pose=c.goal_pose_topic, goal_path=c.goal_path_topic,
                                    plan=c.plan_topic, guidance=c.guidance_topic,
                                    markers=c.markers_topic, diagnostics=c.diagnostics_topic,
                                    mission_status=c.mission_status_topic))
        self.ros = ros
        dx, dy, dyaw = config.peds_transform
        self._rot = np.array([[math.cos(dyaw), -math.sin(dyaw)], [math.sin(dyaw), math.cos(dyaw)]])
        self._shift = np.array([dx, dy])
        self._seen: dict[str, object] = {}
        self._next_markers_s = 0.0
        self._next_diag_s = 0.0
        self.detections_sent = 0
        self.missions_sent = 0

    def _new(self, ctx: TickContext, name: str):
        msg = ctx.latest(name)
        if msg is None or msg is self._seen.get(name):
            return None
        self._seen[name] = msg
        return msg

    def tick(self, ctx: TickContext) -> None:
        now_s = ctx.now_s
        det = self.ros.take_detections()
        if det is not None:
            stamp = det.stamp_s if abs(det.stamp_s - now_s) < 1.0 else det.received_s
            pos = det.positions_m @ self._rot.T + self._shift
            ctx.publish("detections", PedestrianDetections(stamp_s=stamp, ids=det.ids,
                                                           positions_m=pos, frame=self.config.frame_id))
            self.detections_sent += 1
        for kind, xy in self.ros.take_requests():
            mission = Mission(stamp_s=now_s, id=f"ros2-{uuid.uuid4().hex[:8]}", kind=kind,
                              end=self.config.mission_end,
                              **({"goal_m": xy} if kind == "goal" else {"waypoints_m": xy}))
            ctx.publish("mission", mission)
            self.missions_sent += 1
        for st in ctx.drain("mission_status"):
            self.ros.publish_status({"id": st.id, "state": st.state, "reason": st.reason,
                                     "progress_m": st.progress_m, "remaining_m": st.remaining_m,
                                     "request_id": st.request_id, "stamp_s": st.stamp_s})
        plan = self._new(ctx, "plan")
        if plan is not None and len(plan.states):
            self.ros.publish_path("plan", plan.states[:, :2], plan.stamp_s, plan.dt_s)
        guidance = self._new(ctx, "guidance")
        if guidance is not None and 0 <= guidance.selected < guidance.count:
            self.ros.publish_path("guidance", guidance.positions_m[guidance.selected],
                                  guidance.stamp_s, guidance.dt_s)
        if now_s >= self._next_markers_s:
            self._next_markers_s = now_s + self.config.markers_period_s
            self._markers(ctx, now_s)
        if now_s >= self._next_diag_s:
            self._next_diag_s = now_s + self.config.diagnostics_period_s
            self.ros.publish_diagnostics(now_s, [self._status(ctx, s, now_s)
                                                 for s in self.config.services])

    def _markers(self, ctx: TickContext, now_s: float) -> None:
        preds = ctx.latest("predictions")
        guidance = ctx.latest("guidance")
        peds = ([] if preds is None else
                [(int(i), preds.positions_m[n], float(preds.radius_m))
                 for n, i in enumerate(preds.ids) if preds.positions_m.shape[1]])
        cands = ([] if guidance is None else
                 [(int(i), guidance.positions_m[n], n == guidance.selected)
                  for n, i in enumerate(guidance.ids)])
        self.ros.publish_markers(now_s, peds, cands)

    def _status(self, ctx: TickContext, service: str, now_s: float) -> dict:
        d = ctx.latest(f"diag_{service}")
        received = ctx.received_s(f"diag_{service}")
        alive = d is not None and received is not None and now_s - received <= self.config.stale_after_s
        if d is None:
            return {"name": service, "level": "stale", "message": "no diagnostics yet",
                    "values": {"alive": False}}
        values = {"alive": alive, "rate_hz": round(d.rate_hz, 2), "target_hz": d.target_hz,
                  "compute_ms_p50": round(d.compute_ms_p50, 3),
                  "compute_ms_p95": round(d.compute_ms_p95, 3),
                  "compute_ms_max": round(d.compute_ms_max, 3), "overruns": d.overruns,
                  "rejected": d.rejected, "host": d.host, "pid": d.pid}
        reason = d.extra.get("driver_stop_reason") or d.extra.get("driver_error") or ""
        if not alive:
            level, message = "stale", f"no diagnostics for {now_s - received:.1f} s"
        elif reason:
            level, message = "error", str(reason)
        elif d.target_hz > 0 and d.rate_hz < 0.8 * d.target_hz:
            level, message = "warn", f"rate {d.rate_hz:.1f} Hz of {d.target_hz:g} Hz"
        else:
            level, message = "ok", "alive"
        return {"name": service, "level": level, "message": message, "hardware_id": d.host,
                "values": values}

    def diagnostics_extra(self) -> dict:
        return {"detections_sent": self.detections_sent, "missions_sent": self.missions_sent,
                "ros2_received": self.ros.received, "ros2_rejected": self.ros.rejected}

    def close(self) -> None:
        self.ros.close()


def build_node(config_path: str | None = None, world: WorldConfig | None = None,
               **overrides) -> Ros2GatewayNode:
    """The gateway from its config file (default: the package's config.yaml) with `overrides`."""
    return Ros2GatewayNode(load_config(config_path, **overrides), world or WorldConfig())
