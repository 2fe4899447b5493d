"""A ROS 2 test base in a process of its own: a velocity-controlled unicycle that integrates
cmd_vel (TwistStamped, or Twist with --twist) with acceleration limits, stops after 0.5 s
without commands (as diff_drive_controller's cmd_vel_timeout does), and publishes
nav_msgs/Odometry on odom at 50 Hz. Every command received is logged to --log as a JSON line
{"t": wall s, "v": m/s, "w": rad/s}.

Signals: SIGUSR1 stops the odometry (a dead odometry node); SIGUSR2 makes it non-finite.
--odom-type twist publishes geometry_msgs/Twist on odom (a wrong type).

    python -m tests.ros2.base --log cmds.jsonl [--twist] [--ns NS] [--x0 X]
"""
from __future__ import annotations

import argparse
import json
import math
import signal
import threading
import time

import rclpy
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry

ACCEL_MPS2, DECEL_MPS2, ALPHA_RADPS2 = 2.0, 3.0, 4.0
CMD_TIMEOUT_S, RATE_HZ = 0.5, 50.0


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--log", required=True)
    p.add_argument("--ns", default="")
    p.add_argument("--twist", action="store_true", help="subscribe plain Twist")
    p.add_argument("--odom-type", default="odometry", choices=("odometry", "twist"))
    p.add_argument("--x0", type=float, default=0.0)
    p.add_argument("--y0", type=float, default=0.0)
    args = p.parse_args()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    odom_on = [True]
    nan = [False]
    signal.signal(signal.SIGUSR1, lambda *_: odom_on.__setitem__(0, False))
    signal.signal(signal.SIGUSR2, lambda *_: nan.__setitem__(0, True))

    rclpy.init()
    node = rclpy.create_node("test_base", namespace=args.ns or None)
    lock = threading.Lock()
    cmd = {"v": 0.0, "w": 0.0, "t": -math.inf}
    log = open(args.log, "w", buffering=1)

    def on_cmd(msg):
        tw = msg if args.twist else msg.twist
        t = time.time()
        with lock:
            cmd.update(v=tw.linear.x, w=tw.angular.z, t=t)
        log.write(json.dumps({"t": t, "v": tw.linear.x, "w": tw.angular.z}) + "\n")

    node.create_subscription(Twist if args.twist else TwistStamped, "cmd_vel", on_cmd, 10)
    odom_cls = Odometry if args.odom_type == "odometry" else Twist
    pub = node.create_publisher(odom_cls, "odom", 10)
    spin = threading.Thread(target=rclpy.spin, args=(node,), daemon=True)
    spin.start()

    x, y, th, v, w = args.x0, args.y0, 0.0, 0.0, 0.0
    period = 1.0 / RATE_HZ
    t_next = time.monotonic()
    last = time.time()
    while not stop.is_set():
        now = time.time()
        dt, last = now - last, now
        with lock:
            fresh = now - cmd["t"] <= CMD_TIMEOUT_S
            v_sp, w_sp = (cmd["v"], cmd["w"]) if fresh else (0.0, 0.0)
        if math.isfinite(v_sp) and math.isfinite(w_sp):
            dv = v_sp - v
            v += max(-DECEL_MPS2 * dt, min(ACCEL_MPS2 * dt, dv))
            w += max(-ALPHA_RADPS2 * dt, min(ALPHA_RADPS2 * dt, w_sp - w))
        x += v * math.cos(th) * dt
        y += v * math.sin(th) * dt
        th += w * dt
        if odom_on[0]:
            msg = odom_cls()
            if odom_cls is Odometry:
                sec = math.floor(now)
                msg.header.stamp.sec, msg.header.stamp.nanosec = int(sec), int((now - sec) * 1e9)
                msg.header.frame_id, msg.child_frame_id = "odom", "base_link"
                bad = math.nan if nan[0] else 0.0
                msg.pose.pose.position.x, msg.pose.pose.position.y = x + bad, y
                msg.pose.pose.orientation.z = math.sin(th / 2)
                msg.pose.pose.orientation.w = math.cos(th / 2)
                msg.twist.twist.linear.x, msg.twist.twist.angular.z = v, w
            else:
                msg.linear.x = v
            pub.publish(msg)
        t_next += period
        time.sleep(max(0.0, t_next - time.monotonic()))
    node.destroy_node()
    rclpy.shutdown()
    log.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
