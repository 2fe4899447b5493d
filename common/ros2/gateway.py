"""The ROS 2 side of the ros2_gateway service (services/ros2_gateway/node.py), in plain numbers:

in:  geometry_msgs/PoseArray of untracked pedestrians, one geometry_msgs/PoseStamped topic per
     tracked person, RViz's 2D Goal Pose (geometry_msgs/PoseStamped) and a nav_msgs/Path of
     waypoints as mission requests;
out: nav_msgs/Path (the MPCC plan, the selected guidance trajectory), visualization_msgs/
     MarkerArray (pedestrians and their predictions, guidance candidates),
     diagnostic_msgs/DiagnosticArray (one status per service), the mission status as
     std_msgs/String (JSON).

Callbacks only store under the lock; the service loop takes what arrived. A message with a
non-finite coordinate is dropped and counted (`rejected`).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass

import numpy as np

from common.ros2.base import RosNode, set_yaw, stamp_msg, stamp_s

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import Point, PoseArray, PoseStamped  # noqa: E402
from nav_msgs.msg import Path  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN,
          "error": DiagnosticStatus.ERROR, "stale": DiagnosticStatus.STALE}


@dataclass
class Detections:
    """What arrived since the last take: positions (n, 2) [m], ids (-1: untracked), the newest
    header stamp [s] (0 if none set) and arrival time [s]."""

    positions_m: np.ndarray
    ids: np.ndarray
    stamp_s: float
    received_s: float


@dataclass
class Topics:
    namespace: str = ""
    frame_id: str = "odom"
    pedestrians: str = "pedestrians"
    tracked: tuple[str, ...] = ()
    goal_pose: str = "goal_pose"
    goal_path: str = "gmpcc/goal_path"
    plan: str = "gmpcc/plan"
    guidance: str = "gmpcc/guidance"
    markers: str = "gmpcc/markers"
    diagnostics: str = "/diagnostics"
    mission_status: str = "gmpcc/mission_status"


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class RosGateway:
    def __init__(self, topics: Topics, node_name: str = "gmpcc_gateway"):
        self.t = topics
        self.ros = RosNode(node_name, topics.namespace)
        self.rejected = 0
        self.received = 0
        self._untracked: list[tuple[np.ndarray, float, float]] = []
        self._tracked: dict[int, tuple[np.ndarray, float, float]] = {}
        self._requests: list[tuple[str, np.ndarray]] = []
        r = self.ros
        r.subscribe(PoseArray, topics.pedestrians, self._on_array, depth=10)
        for i, topic in enumerate(topics.tracked):
            r.subscribe(PoseStamped, topic, lambda m, i=i: self._on_tracked(i, m), depth=10)
        r.subscribe(PoseStamped, topics.goal_pose, self._on_goal, depth=5)
        r.subscribe(Path, topics.goal_path, self._on_path, depth=5)
        self._pubs = {"plan": r.publisher(Path, topics.plan), "guidance": r.publisher(Path, topics.guidance),
                      "markers": r.publisher(MarkerArray, topics.markers),
                      "diagnostics": r.publisher(DiagnosticArray, topics.diagnostics),
                      "status": r.publisher(String, topics.mission_status)}

    # in ----------------------------------------------------------------------------------
    def _on_array(self, msg) -> None:
        pos = np.array([[p.position.x, p.position.y] for p in msg.poses], dtype=float).reshape(-1, 2)
        with self.ros.lock:
            self.received += 1
            if not np.isfinite(pos).all():
                self.rejected += 1
                return
            self._untracked.append((pos, stamp_s(msg.header.stamp), time.time()))

    def _xy(self, pose_stamped) -> np.ndarray | None:
        """The position of a PoseStamped, counted; None (and rejected) if not finite."""
        p = pose_stamped.pose.position
        with self.ros.lock:
            self.received += 1
            if _finite(p.x, p.y):
                return np.array([p.x, p.y])
            self.rejected += 1
            return None

    def _on_tracked(self, i: int, msg) -> None:
        xy = self._xy(msg)
        if xy is not None:
            with self.ros.lock:
                self._tracked[i] = (xy, stamp_s(msg.header.stamp), time.time())

    def _on_goal(self, msg) -> None:
        xy = self._xy(msg)
        if xy is not None:
            with self.ros.lock:
                self._requests.append(("goal", xy))

    def _on_path(self, msg) -> None:
        wp = np.array([[q.pose.position.x, q.pose.position.y] for q in msg.poses],
                      dtype=float).reshape(-1, 2)
        with self.ros.lock:
            self.received += 1
            if not np.isfinite(wp).all():
                self.rejected += 1
                return
            self._requests.append(("path", wp))

    def take_detections(self) -> Detections | None:
        """Everything that arrived since the last call (the newest PoseArray and every tracked
        person's newest pose), or None."""
        with self.ros.lock:
            untracked, self._untracked = self._untracked, []
            tracked, self._tracked = self._tracked, {}
        if not untracked and not tracked:
            return None
        parts, ids, stamps, rx = [], [], [], []
        if untracked:
            pos, st, r = untracked[-1]
            parts.append(pos)
            ids += [-1] * len(pos)
            stamps.append(st)
            rx.append(r)
        for i, (pos, st, r) in sorted(tracked.items()):
            parts.append(pos[None])
            ids.append(i)
            stamps.append(st)
            rx.append(r)
        return Detections(np.concatenate(parts).reshape(-1, 2), np.array(ids, dtype=np.int64),
                          max(stamps), max(rx))

    def take_requests(self) -> list[tuple[str, np.ndarray]]:
        """Mission requests since the last call: ('goal', (2,)) or ('path', (w, 2))."""
        with self.ros.lock:
            out, self._requests = self._requests, []
        return out

    # out ---------------------------------------------------------------------------------
    def _header(self, header, t_s: float) -> None:
        stamp_msg(header.stamp, t_s)
        header.frame_id = self.t.frame_id

    def publish_path(self, which: str, positions_m: np.ndarray, t0_s: float, dt_s: float) -> None:
        """A trajectory (k, 2) [m] at t0 + j dt as nav_msgs/Path on the plan or guidance topic,
        the heading of each pose along the next segment."""
        msg = Path()
        self._header(msg.header, t0_s)
        pos = np.asarray(positions_m, dtype=float)
        for j, (x, y) in enumerate(pos):
            ps = PoseStamped()
            self._header(ps.header, t0_s + j * dt_s)
            ps.pose.position.x, ps.pose.position.y = float(x), float(y)
            d = pos[j + 1] - pos[j] if j + 1 < len(pos) else pos[j] - pos[max(j - 1, 0)]
            set_yaw(ps.pose.orientation, math.atan2(d[1], d[0]) if np.any(d) else 0.0)
            msg.poses.append(ps)
        self._pubs[which].publish(msg)

    def publish_markers(self, t_s: float, peds: list[tuple[int, np.ndarray, float]],
                        candidates: list[tuple[int, np.ndarray, bool]]) -> None:
        """Pedestrians (id, predicted positions (k, 2), radius): a cylinder where each is and
        a line along its prediction; guidance candidates (id, positions (k, 2), selected): a
        line each, the selected one thick and green. Markers of the previous call are deleted."""
        msg = MarkerArray()
        clear = Marker()
        clear.action = Marker.DELETEALL
        msg.markers.append(clear)
        mid = 0

        def marker(ns: str, kind: int, rgba, scale) -> Marker:
            nonlocal mid
            m = Marker()
            self._header(m.header, t_s)
            m.ns, m.id, m.type, m.action = ns, mid, kind, Marker.ADD
            mid += 1
            m.pose.orientation.w = 1.0
            m.scale.x, m.scale.y, m.scale.z = scale
            m.color.r, m.color.g, m.color.b, m.color.a = rgba
            msg.markers.append(m)
            return m

        for pid, pred, radius in peds:
            c = marker("pedestrians", Marker.CYLINDER, (0.9, 0.2, 0.2, 0.8),
                       (2 * radius, 2 * radius, 1.7))
            c.pose.position.x, c.pose.position.y, c.pose.position.z = (float(pred[0, 0]),
                                                                       float(pred[0, 1]), 0.85)
            c.text = str(pid)
            line = marker("predictions", Marker.LINE_STRIP, (0.9, 0.5, 0.2, 0.8), (0.05, 0, 0))
            line.points = [Point(x=float(x), y=float(y), z=0.0) for x, y in pred]
        for gid, traj, selected in candidates:
            line = marker("guidance", Marker.LINE_STRIP,
                          (0.1, 0.8, 0.2, 1.0) if selected else (0.3, 0.3, 0.9, 0.6),
                          (0.12 if selected else 0.04, 0, 0))
            line.text = str(gid)
            line.points = [Point(x=float(x), y=float(y), z=0.0) for x, y in traj]
        self._pubs["markers"].publish(msg)

    def publish_diagnostics(self, t_s: float, statuses: list[dict]) -> None:
        """One DiagnosticStatus per dict {name, level ('ok'|'warn'|'error'|'stale'), message,
        hardware_id, values: {key: value}}."""
        msg = DiagnosticArray()
        stamp_msg(msg.header.stamp, t_s)
        for s in statuses:
            st = DiagnosticStatus()
            st.level = LEVELS[s["level"]]
            st.name, st.message = s["name"], s.get("message", "")
            st.hardware_id = s.get("hardware_id", "")
            st.values = [KeyValue(key=str(k), value=str(v)) for k, v in s["values"].items()]
            msg.status.append(st)
        self._pubs["diagnostics"].publish(msg)

    def publish_status(self, status: dict) -> None:
        self._pubs["status"].publish(String(data=json.dumps(status)))

    def close(self) -> None:
        self.ros.close()


__all__ = ["Detections", "RosGateway", "Topics"]
