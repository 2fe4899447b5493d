"""A velocity-controlled ROS 2 base: velocity set-points out on cmd_vel (TwistStamped, or Twist),
odometry in on odom (nav_msgs/Odometry), as plain numbers. Used by the robot bridge's ros2
driver (services/robot_bridge/ros2_driver.py)."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

from common.ros2.base import RosNode, stamp_msg, stamp_s, yaw_of

from geometry_msgs.msg import Twist, TwistStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402


@dataclass(frozen=True)
class Odom:
    """One odometry message in the odometry frame: pose, body velocities, stamps."""

    x_m: float
    y_m: float
    heading_rad: float
    v_mps: float
    omega_radps: float
    stamp_s: float          # the message's header stamp
    received_s: float       # wall clock at arrival
    frame_id: str = ""      # the message's header.frame_id


class RosBase:
    """Publishes (v, omega) on cmd_vel and keeps the newest finite odometry."""

    def __init__(self, namespace: str = "", cmd_vel_topic: str = "cmd_vel",
                 odom_topic: str = "odom", cmd_vel_stamped: bool = True,
                 frame_id: str = "base_link", node_name: str = "gmpcc_robot_bridge"):
        self.ros = RosNode(node_name, namespace)
        self.stamped = cmd_vel_stamped
        self.frame_id = frame_id
        self.cmd_type = TwistStamped if cmd_vel_stamped else Twist
        self.cmd_topic, self.odom_topic = cmd_vel_topic, odom_topic
        self._pub = self.ros.publisher(self.cmd_type, cmd_vel_topic)
        self.odom: Odom | None = None
        self.odom_received = 0
        self.odom_rejected = 0          # non-finite odometry, dropped
        self.cmd_sent = 0
        self._sub = self.ros.subscribe(Odometry, odom_topic, self._on_odom, depth=5)

    def _on_odom(self, msg) -> None:
        p, tw = msg.pose.pose, msg.twist.twist
        values = (p.position.x, p.position.y, p.orientation.x, p.orientation.y,
                  p.orientation.z, p.orientation.w, tw.linear.x, tw.angular.z)
        with self.ros.lock:
            self.odom_received += 1
            if not all(math.isfinite(v) for v in values):
                self.odom_rejected += 1
                return
            self.odom = Odom(p.position.x, p.position.y, yaw_of(p.orientation), tw.linear.x,
                             tw.angular.z, stamp_s(msg.header.stamp), time.time(),
                             msg.header.frame_id)

    def latest(self) -> Odom | None:
        with self.ros.lock:
            return self.odom

    def send(self, v_mps: float, omega_radps: float) -> None:
        """Publish one set-point; anything non-finite goes out as zero."""
        if not (math.isfinite(v_mps) and math.isfinite(omega_radps)):
            v_mps, omega_radps = 0.0, 0.0
        msg = self.cmd_type()
        twist = msg.twist if self.stamped else msg
        if self.stamped:
            stamp_msg(msg.header.stamp, time.time())
            msg.header.frame_id = self.frame_id
        twist.linear.x, twist.angular.z = float(v_mps), float(omega_radps)
        self._pub.publish(msg)
        self.cmd_sent += 1

    def type_errors(self) -> list[str]:
        """What is wrong with the topics' types on the graph (empty: nothing seen wrong)."""
        out = []
        for topic, cls in ((self.cmd_topic, self.cmd_type), (self.odom_topic, Odometry)):
            other = self.ros.other_types(topic, cls)
            if other:
                out.append(f"{self.ros.topic(topic)} carries {', '.join(other)}, expected "
                           f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}")
        return out

    def close(self) -> None:
        try:
            self.send(0.0, 0.0)
        finally:
            self.ros.close()
