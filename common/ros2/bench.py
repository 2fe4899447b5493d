"""The ROS 2 end of `gmpcc bench latency --ros2`: a velocity-controlled simulated base on
cmd_vel / odom (integrates the set-points with 2 / 3 m/s^2 limits, stops after 0.5 s without
one, odometry at 50 Hz in a thread of its own), the scenario's pedestrians out as a PoseArray,
markers as PoseStamped on their own tracked topics, and the arrival time of every cmd_vel."""
from __future__ import annotations

import math
import threading
import time

import numpy as np

from common.ros2.base import RosNode, stamp_msg

from geometry_msgs.msg import Pose, PoseArray, PoseStamped, TwistStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402

ACCEL_MPS2, DECEL_MPS2, ALPHA_RADPS2 = 2.0, 3.0, 4.0
CMD_TIMEOUT_S, ODOM_HZ = 0.5, 50.0


class BenchRos:
    def __init__(self, marker_topics: list[str], x0: float = 0.0, y0: float = 0.0,
                 heading0: float = 0.0, pedestrians_topic: str = "pedestrians"):
        self.ros = RosNode("gmpcc_bench")
        self.state = [x0, y0, heading0, 0.0, 0.0]
        self._cmd = (0.0, 0.0, -math.inf)
        self.cmd_times: list[float] = []
        self._odom = self.ros.publisher(Odometry, "odom")
        self._peds = self.ros.publisher(PoseArray, pedestrians_topic)
        self._markers = [self.ros.publisher(PoseStamped, t) for t in marker_topics]
        self.ros.subscribe(TwistStamped, "cmd_vel", self._on_cmd, depth=10)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bench-base", daemon=True)
        self._thread.start()

    def _on_cmd(self, msg) -> None:
        t = time.time()
        with self.ros.lock:
            self._cmd = (msg.twist.linear.x, msg.twist.angular.z, t)
            self.cmd_times.append(t)

    def _run(self) -> None:
        period, last = 1.0 / ODOM_HZ, time.time()
        t_next = time.monotonic()
        while not self._stop.is_set():
            now = time.time()
            dt, last = now - last, now
            with self.ros.lock:
                v_sp, w_sp, t_cmd = self._cmd
            if now - t_cmd > CMD_TIMEOUT_S or not (math.isfinite(v_sp) and math.isfinite(w_sp)):
                v_sp, w_sp = 0.0, 0.0
            x, y, th, v, w = self.state
            v += max(-DECEL_MPS2 * dt, min(ACCEL_MPS2 * dt, v_sp - v))
            w += max(-ALPHA_RADPS2 * dt, min(ALPHA_RADPS2 * dt, w_sp - w))
            x, y, th = x + v * math.cos(th) * dt, y + v * math.sin(th) * dt, th + w * dt
            self.state = [x, y, th, v, w]
            msg = Odometry()
            stamp_msg(msg.header.stamp, now)
            msg.header.frame_id, msg.child_frame_id = "odom", "base_link"
            msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
            msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(th / 2), math.cos(th / 2)
            msg.twist.twist.linear.x, msg.twist.twist.angular.z = v, w
            self._odom.publish(msg)
            t_next += period
            time.sleep(max(0.0, t_next - time.monotonic()))

    def publish_detections(self, stamp_s: float, ids: np.ndarray, positions_m: np.ndarray) -> None:
        """Untracked positions (id < 0) as one PoseArray; id i >= 0 as a PoseStamped on marker
        topic i, each stamped stamp_s."""
        arr = PoseArray()
        stamp_msg(arr.header.stamp, stamp_s)
        arr.header.frame_id = "odom"
        for i, (x, y) in zip(ids, positions_m):
            if i < 0:
                pose = Pose()
                pose.position.x, pose.position.y, pose.orientation.w = float(x), float(y), 1.0
                arr.poses.append(pose)
            else:
                ps = PoseStamped()
                stamp_msg(ps.header.stamp, stamp_s)
                ps.header.frame_id = "odom"
                ps.pose.position.x, ps.pose.position.y, ps.pose.orientation.w = float(x), float(y), 1.0
                self._markers[int(i)].publish(ps)
        self._peds.publish(arr)

    def first_cmd_after(self, t_s: float) -> float | None:
        with self.ros.lock:
            return next((t for t in self.cmd_times if t >= t_s), None)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.ros.close()
