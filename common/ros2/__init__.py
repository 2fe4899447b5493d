"""ROS 2 through rclpy: the only folder that imports rclpy or ROS message packages (as zenoh is
only in common/runtime/). Everything here takes and returns plain numbers, so the robot bridge's
ros2 driver and the ROS 2 gateway service stay free of ROS types.

Needs the optional extra: `pip install -e '.[ros2]'` (ROS 2 wheels, no ROS installation). DDS
discovery follows the usual environment: ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE
(LOCALHOST keeps it on loopback), RMW_IMPLEMENTATION (default rmw_fastrtps_cpp).
"""
from __future__ import annotations

MISSING = ("ROS 2 support needs the optional extra 'ros2': pip install -e '.[ros2]' "
           "(rclpy and the message wheels: ros-rclpy, ros-rmw-fastrtps-cpp, ros-geometry-msgs, "
           "ros-nav-msgs, ros-visualization-msgs, ros-diagnostic-msgs, ros-std-msgs)")


class Ros2Unavailable(RuntimeError):
    """rclpy or a message package is not installed (the 'ros2' extra)."""


def require() -> None:
    """Import rclpy and the message packages, or raise Ros2Unavailable naming the extra."""
    try:
        import rclpy  # noqa: F401
        import geometry_msgs.msg  # noqa: F401
        import nav_msgs.msg  # noqa: F401
        import visualization_msgs.msg  # noqa: F401
        import diagnostic_msgs.msg  # noqa: F401
        import std_msgs.msg  # noqa: F401
    except ImportError as exc:
        raise Ros2Unavailable(f"{MISSING} ({exc})") from None
