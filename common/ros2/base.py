"""One rclpy node in its own context, spun by a background thread (callbacks only store data
under a lock; the service loop reads it), shut down by `close()`."""
from __future__ import annotations

import math
import threading
import time

from common.ros2 import require

require()

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy  # noqa: E402


def qos(depth: int = 10, best_effort: bool = False) -> QoSProfile:
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=(ReliabilityPolicy.BEST_EFFORT if best_effort
                                   else ReliabilityPolicy.RELIABLE))


def type_name(cls) -> str:
    """'nav_msgs/msg/Odometry' of a message class."""
    module = cls.__module__.split(".")
    return f"{module[0]}/msg/{cls.__name__}"


def yaw_of(q) -> float:
    """Yaw [rad] of a geometry_msgs Quaternion."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def set_yaw(q, yaw: float) -> None:
    q.x, q.y, q.z, q.w = 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def stamp_msg(msg_stamp, t_s: float) -> None:
    """Set a builtin_interfaces/Time from seconds."""
    sec = math.floor(t_s)
    msg_stamp.sec, msg_stamp.nanosec = int(sec), min(int((t_s - sec) * 1e9), 999_999_999)


def stamp_s(msg_stamp) -> float:
    return msg_stamp.sec + msg_stamp.nanosec * 1e-9


def resolve(namespace: str, topic: str) -> str:
    """The full name of `topic` under `namespace` (an absolute topic stays as it is)."""
    if topic.startswith("/"):
        return topic
    ns = namespace.strip("/")
    return f"/{ns}/{topic}" if ns else f"/{topic}"


class RosNode:
    """An rclpy node named `name` in a context of its own, spinning in a daemon thread."""

    def __init__(self, name: str, namespace: str = ""):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.namespace = namespace
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self._closed = False
        self._thread = threading.Thread(target=self._spin, name=f"rclpy-{name}", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._closed and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:   # shutdown races
                if self._closed:
                    return
                raise

    def topic(self, topic: str) -> str:
        return resolve(self.namespace, topic)

    def publisher(self, cls, topic: str, depth: int = 10):
        return self.node.create_publisher(cls, self.topic(topic), qos(depth))

    def subscribe(self, cls, topic: str, callback, depth: int = 10, best_effort: bool = False):
        return self.node.create_subscription(cls, self.topic(topic), callback,
                                             qos(depth, best_effort))

    def other_types(self, topic: str, cls) -> list[str]:
        """Types other than cls's that `topic` carries on the graph (a wrong type: DDS never
        matches it, so without this check nothing would say why no message arrives)."""
        full, want = self.topic(topic), type_name(cls)
        for name, types in self.node.get_topic_names_and_types():
            if name == full:
                return [t for t in types if t != want]
        return []

    def now_s(self) -> float:
        return time.time()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._thread.join(2.0)
        try:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
        finally:
            if self.context.ok():
                rclpy.shutdown(context=self.context)
