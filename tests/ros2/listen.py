"""A ROS 2 listener in a process of its own: writes what the gateway publishes to --out as JSON
lines: {"topic": "/diagnostics", "t": wall s, "status": [{name, level, message, values}]} and
{"topic": ..., "t": ..., "n": poses or markers} for the plan, guidance and marker topics,
{"topic": "/gmpcc/mission_status", "t": ..., "status": {...}}. With --goal X,Y it also publishes
a 2D Goal Pose (PoseStamped on goal_pose) once the gateway subscribes, then every 5 s until a
mission status with state active arrives.
"""
from __future__ import annotations

import argparse
import json
import signal
import threading
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--out", required=True)
    p.add_argument("--goal", default=None)
    args = p.parse_args()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    rclpy.init()
    node = rclpy.create_node("test_listener")
    out = open(args.out, "w", buffering=1)
    lock = threading.Lock()
    active = threading.Event()

    def write(rec):
        with lock:
            out.write(json.dumps(rec) + "\n")

    def on_diag(msg):
        write({"topic": "/diagnostics", "t": time.time(),
               "status": [{"name": s.name, "level": int.from_bytes(s.level, "little"),
                           "message": s.message, "values": {kv.key: kv.value for kv in s.values}}
                          for s in msg.status]})

    def on_status(msg):
        st = json.loads(msg.data)
        if st.get("state") == "active" and st.get("id", "").startswith("ros2-"):
            active.set()
        write({"topic": "/gmpcc/mission_status", "t": time.time(), "status": st})

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    node.create_subscription(String, "/gmpcc/mission_status", on_status, 10)
    for topic in ("/gmpcc/plan", "/gmpcc/guidance"):
        node.create_subscription(Path, topic, lambda m, t=topic: write(
            {"topic": t, "t": time.time(), "n": len(m.poses)}), 10)
    node.create_subscription(MarkerArray, "/gmpcc/markers", lambda m: write(
        {"topic": "/gmpcc/markers", "t": time.time(), "n": len(m.markers),
         "ns": sorted({k.ns for k in m.markers})}), 10)
    goal_pub = node.create_publisher(PoseStamped, "goal_pose", 10)
    threading.Thread(target=rclpy.spin, args=(node,), daemon=True).start()
    next_goal = 0.0
    while not stop.wait(0.1):
        if args.goal and not active.is_set() and goal_pub.get_subscription_count() > 0 \
                and time.time() >= next_goal:
            x, y = map(float, args.goal.split(","))
            msg = PoseStamped()
            msg.header.frame_id = "odom"
            msg.pose.position.x, msg.pose.position.y = x, y
            msg.pose.orientation.w = 1.0
            goal_pub.publish(msg)
            write({"topic": "/goal_pose", "t": time.time(), "goal": [x, y]})
            next_goal = time.time() + 5.0
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
