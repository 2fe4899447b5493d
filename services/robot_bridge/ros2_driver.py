"""`driver: ros2`: a velocity-controlled ROS 2 base (Jackal, TurtleBot, most research bases).

Out: the plan's velocity set-point (v, omega) on cmd_vel (TwistStamped, or Twist with
`cmd_vel_stamped: false`) at every bridge tick. In: nav_msgs/Odometry on odom; the robot starts
where odometry says it is, and `RobotState` is the newest odometry, with the measured velocity
reported as what was applied (`applied_accel_mps2` from successive odometry speeds,
`applied_omega_radps` the measured yaw rate).

The bridge's watchdog, clipping and missions are unchanged (services/robot_bridge/node.py). A
velocity drive has no acceleration input, so the set-point follows the bridge's request through
a ramp: v_sp = clip(v_request, v_sp' + a_lo dt, v_sp' + a_hi dt), a_lo the braking deceleration
when the bridge allows it (-3 m/s^2) or the robot's a_min, a_hi its a_max; when the watchdog
brakes, the request is 0 and the base gets decreasing set-points down to zero. Odometry older
than `odom_max_age_s` (or none, or only non-finite messages, which are counted and dropped):
the base is sent zero and the diagnostics say why (`driver_stop_reason`). Nothing non-finite is
ever published. Odometry whose header.frame_id is not `odom_frame_id` (the frame missions and
pedestrians are in) is named in `driver_error`. ROS 2 itself is behind common/ros2/ (rclpy imported there only).
"""
from __future__ import annotations

import logging
import math
import time

from common.config import RobotConfig
from common.messages import RobotState
from services.robot_bridge.config import Ros2DriverConfig
from services.robot_bridge.driver import Driver

log = logging.getLogger("gmpcc.robot_bridge.ros2")


class Ros2Driver(Driver):
    def __init__(self, config: Ros2DriverConfig, robot: RobotConfig):
        from common.ros2.robot import RosBase   # raises Ros2Unavailable naming the extra
        self.config, self.robot = config, robot
        self.base = RosBase(config.namespace, config.cmd_vel_topic, config.odom_topic,
                            config.cmd_vel_stamped, config.cmd_vel_frame_id)
        self._sp_v = 0.0
        self._last_send_s: float | None = None
        self._prev = None               # previous distinct odometry (acceleration estimate)
        self._accel = 0.0
        self.stop_reason = ""
        self.stale_stops = 0
        self.type_errors: list[str] = []
        self._next_type_check_s = 0.0
        self.odom = self._wait_for_odometry()
        self._sp_v = self.odom.v_mps

    def _wait_for_odometry(self):
        deadline = time.monotonic() + self.config.odom_wait_s
        while time.monotonic() < deadline:
            odom = self.base.latest()
            if odom is not None:
                log.info("odometry on %s: robot at (%.2f, %.2f), heading %.2f rad",
                         self.base.ros.topic(self.config.odom_topic), odom.x_m, odom.y_m,
                         odom.heading_rad)
                return odom
            time.sleep(0.02)
        errors = self.base.type_errors()
        rejected = self.base.odom_rejected
        self.base.close()
        why = "; ".join(errors) or (f"{rejected} non-finite messages rejected" if rejected
                                    else "no publisher seen")
        raise RuntimeError(f"no odometry on {self.base.ros.topic(self.config.odom_topic)} "
                           f"within {self.config.odom_wait_s:g} s: {why}")

    # Driver ------------------------------------------------------------------------------
    def update(self, now_s: float) -> None:
        odom = self.base.latest()
        if odom is not self.odom:
            prev = self.odom
            dt = odom.stamp_s - prev.stamp_s
            if 1e-4 < dt < 1.0:
                self._accel = (odom.v_mps - prev.v_mps) / dt
            self.odom = odom
        age_s = now_s - self.odom.received_s
        if age_s > self.config.odom_max_age_s:
            if not self.stop_reason:
                self.stale_stops += 1
                log.warning("odometry %.2f s old (> %.2f s): stopping the base", age_s,
                            self.config.odom_max_age_s)
            self.stop_reason = (f"odometry {age_s:.2f} s old (max "
                                f"{self.config.odom_max_age_s:g} s): base stopped")
        elif self.stop_reason:
            log.info("odometry back: %s cleared", self.stop_reason)
            self.stop_reason = ""
        if now_s >= self._next_type_check_s:
            self._next_type_check_s = now_s + 1.0
            errors = self.base.type_errors()
            frame = self.odom.frame_id
            if frame and frame != self.config.odom_frame_id:
                errors.append(f"odometry in frame {frame!r}, expected "
                              f"{self.config.odom_frame_id!r} (odom_frame_id)")
            if errors and errors != self.type_errors:
                log.error("wrong message type: %s", "; ".join(errors))
            self.type_errors = errors

    def send(self, accel_mps2, omega_radps, v_mps, *, emergency=False):
        now_s = time.time()
        dt = 0.0 if self._last_send_s is None else min(max(now_s - self._last_send_s, 0.0), 0.1)
        self._last_send_s = now_s
        r = self.robot
        if self.stop_reason or not (math.isfinite(v_mps) and math.isfinite(omega_radps)):
            self._sp_v = 0.0
            self.base.send(0.0, 0.0)
            return 0.0, 0.0
        a_lo = r.brake_accel_mps2 if emergency else r.accel_min_mps2
        target = min(max(v_mps, r.v_min_mps), r.v_max_mps)
        sp = min(max(target, self._sp_v + a_lo * dt), self._sp_v + r.accel_max_mps2 * dt)
        self._sp_v = min(max(sp, r.v_min_mps), r.v_max_mps)
        omega = min(max(omega_radps, -r.omega_max_radps), r.omega_max_radps)
        self.base.send(self._sp_v, omega)
        return float(self._accel), float(self.odom.omega_radps)

    def read(self, stamp_s: float) -> RobotState:
        o = self.odom
        return RobotState(stamp_s=stamp_s, x_m=o.x_m, y_m=o.y_m, heading_rad=o.heading_rad,
                          v_mps=o.v_mps, omega_radps=o.omega_radps,
                          applied_accel_mps2=float(self._accel),
                          applied_omega_radps=float(o.omega_radps))

    @property
    def v_mps(self) -> float:
        return 0.0 if self.stop_reason else self.odom.v_mps

    def diagnostics(self) -> dict:
        return {"odom_age_s": round(time.time() - self.odom.received_s, 3),
                "odom_received": self.base.odom_received, "odom_rejected": self.base.odom_rejected,
                "odom_stale_stops": self.stale_stops, "cmd_vel_sent": self.base.cmd_sent,
                "cmd_vel_setpoint_mps": round(self._sp_v, 4),
                "driver_stop_reason": self.stop_reason,
                "driver_error": "; ".join(self.type_errors)}

    def close(self) -> None:
        self.base.close()
