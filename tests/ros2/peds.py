"""A ROS 2 pedestrian publisher in a process of its own: a scenario's pedestrians (default
headon-2, seed 0) as geometry_msgs/PoseArray on `pedestrians` at 20 Hz, scenario time t = now -
t0 (t0: --t0 or the start). Each publication is logged to --log as {"t": wall s, "n": count}.

    python -m tests.ros2.peds [--scenario headon-2] [--t0 UNIX_S] [--log FILE]
"""
from __future__ import annotations

import argparse
import json
import signal
import threading
import time

import rclpy
from geometry_msgs.msg import Pose, PoseArray

from sim.scenarios import load_scenario


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--scenario", default="headon-2")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--t0", type=float, default=None)
    p.add_argument("--rate", type=float, default=20.0)
    p.add_argument("--topic", default="pedestrians")
    p.add_argument("--log", default=None)
    p.add_argument("--empty", action="store_true", help="an empty road: PoseArrays of nobody")
    args = p.parse_args()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    peds = load_scenario(args.scenario).instantiate(args.seed)
    rclpy.init()
    node = rclpy.create_node("test_pedestrians")
    pub = node.create_publisher(PoseArray, args.topic, 10)
    log = open(args.log, "w", buffering=1) if args.log else None
    t0 = time.time() if args.t0 is None else args.t0
    t_next = time.monotonic()
    while not stop.is_set():
        now = time.time()
        msg = PoseArray()
        msg.header.frame_id = "odom"
        sec = int(now)
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, int((now - sec) * 1e9)
        for xy in ([] if args.empty else peds.detect(now - t0)):
            pose = Pose()
            pose.position.x, pose.position.y = float(xy[0]), float(xy[1])
            pose.orientation.w = 1.0
            msg.poses.append(pose)
        pub.publish(msg)
        if log:
            log.write(json.dumps({"t": now, "n": len(msg.poses)}) + "\n")
        t_next += 1.0 / args.rate
        time.sleep(max(0.0, t_next - time.monotonic()))
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
