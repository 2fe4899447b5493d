"""The ROS 2 gateway node on the in-process bus with a stand-in for its ROS 2 side (the real
one is tested with rclpy processes in tests/system/test_ros2.py): pedestrians through the fixed
transform, goals and paths as missions, statuses back, one diagnostic status per service."""
from __future__ import annotations

import math

import numpy as np

from common import keys
from common.config import WorldConfig
from common.messages import Mission, MissionStatus, PedestrianDetections, ServiceDiagnostics
from common.runtime.node import Bus, BusContext
from services.ros2_gateway.config import load_config
from services.ros2_gateway.node import Ros2GatewayNode


class Det:
    def __init__(self, pos, ids, stamp_s, received_s):
        self.positions_m, self.ids = np.asarray(pos, float), np.asarray(ids)
        self.stamp_s, self.received_s = stamp_s, received_s


class FakeRos:
    received = rejected = 0

    def __init__(self):
        self.det, self.requests, self.out = None, [], []

    def take_detections(self):
        det, self.det = self.det, None
        return det

    def take_requests(self):
        out, self.requests = self.requests, []
        return out

    def publish_path(self, which, pos, t0, dt):
        self.out.append(("path", which, np.asarray(pos)))

    def publish_markers(self, t, peds, cands):
        self.out.append(("markers", peds, cands))

    def publish_diagnostics(self, t, statuses):
        self.out.append(("diagnostics", statuses))

    def publish_status(self, status):
        self.out.append(("status", status))

    def close(self):
        pass


def make(**overrides):
    bus = Bus(through_codec=True)
    ros = FakeRos()
    node = Ros2GatewayNode(load_config(None, **overrides), WorldConfig(), ros=ros)
    got = {k: [] for k in (keys.PEDS_DETECTIONS, keys.MISSION_GOAL)}
    for k in got:
        bus.subscribe(k, got[k].append)
    return node, ros, BusContext(node, bus), bus, got


def test_pedestrians_through_the_fixed_transform_with_the_header_stamp():
    node, ros, ctx, bus, got = make(peds_transform=[1.0, 2.0, math.pi / 2])
    ros.det = Det([[1.0, 0.0], [0.0, 1.0]], [-1, 3], 100.0, 100.01)
    ctx.tick(100.02)
    (d,) = got[keys.PEDS_DETECTIONS]
    assert isinstance(d, PedestrianDetections)
    np.testing.assert_allclose(d.positions_m, [[1.0, 3.0], [0.0, 2.0]], atol=1e-12)
    assert list(d.ids) == [-1, 3] and d.stamp_s == 100.0 and d.frame == "odom"
    ros.det = Det([[0.0, 0.0]], [-1], 0.0, 200.0)     # no header stamp: the arrival time
    ctx.tick(200.01)
    assert got[keys.PEDS_DETECTIONS][-1].stamp_s == 200.0
    ctx.tick(200.03)                                  # nothing new: nothing sent
    assert len(got[keys.PEDS_DETECTIONS]) == 2


def test_goal_and_path_become_missions_and_statuses_go_back():
    node, ros, ctx, bus, got = make()
    ros.requests = [("goal", np.array([5.0, 1.0])), ("path", np.array([[0, 0], [3, 0], [6, 2.0]]))]
    ctx.tick(10.0)
    goal, path = got[keys.MISSION_GOAL]
    assert isinstance(goal, Mission) and goal.kind == "goal" and goal.end == "stop"
    np.testing.assert_allclose(goal.goal_m, [5.0, 1.0])
    assert path.kind == "path" and path.waypoints_m.shape == (3, 2)
    assert goal.id.startswith("ros2-") and goal.id != path.id
    bus.publish(keys.MISSION_STATUS, MissionStatus(stamp_s=10.1, id=goal.id, state="active"))
    ctx.tick(10.2)
    assert ("status", ) == tuple(o[0] for o in ros.out if o[0] == "status")
    assert [o[1] for o in ros.out if o[0] == "status"][0]["id"] == goal.id


def diag(service, rate, target, **extra):
    return ServiceDiagnostics(stamp_s=0.0, service=service, host="h", pid=1, target_hz=target,
                              rate_hz=rate, ticks=10, overruns=2, compute_ms_mean=1.0,
                              compute_ms_p50=1.0, compute_ms_p95=2.0, compute_ms_max=3.0,
                              rejected=4, extra=extra)


def test_one_diagnostic_status_per_service_named_after_it():
    node, ros, ctx, bus, got = make()
    bus.publish("diag/robot_bridge", diag("robot_bridge", 50.0, 50.0,
                                          driver_stop_reason="odometry 0.5 s old"))
    bus.publish("diag/predictor", diag("predictor", 20.0, 20.0))
    bus.publish("diag/guidance", diag("guidance", 10.0, 20.0))
    ctx.tick(1.0)
    statuses = [o[1] for o in ros.out if o[0] == "diagnostics"][-1]
    by = {s["name"]: s for s in statuses}
    assert list(by) == ["robot_bridge", "predictor", "guidance", "mpcc"]
    assert by["robot_bridge"]["level"] == "error" and "odometry" in by["robot_bridge"]["message"]
    assert by["predictor"]["level"] == "ok"
    assert by["predictor"]["values"]["rate_hz"] == 20.0
    assert {"alive", "rate_hz", "target_hz", "compute_ms_p50", "compute_ms_p95", "compute_ms_max",
            "overruns", "rejected"} <= set(by["predictor"]["values"])
    assert by["guidance"]["level"] == "warn"
    assert by["mpcc"]["level"] == "stale" and by["mpcc"]["values"]["alive"] is False
    ctx.tick(5.0)   # 4 s later without new diagnostics: stale, not alive
    by = {s["name"]: s for s in [o[1] for o in ros.out if o[0] == "diagnostics"][-1]}
    assert by["predictor"]["level"] == "stale" and by["predictor"]["values"]["alive"] is False
