"""The robot bridge as a real process over Zenoh on loopback: watchdog stop, clipping (under a
mission: without one the bridge holds the robot whatever is commanded), and malformed commands
rejected, counted and never moving the robot.

Timing: the bridge integrates its robot on its own wall clock, so physical checks (the braking
deceleration, the lower bound "never brakes before the timeout") hold exactly whatever the load;
the upper bound on the time to rest gets an allowance for the bridge's tick being late on this
shared machine (SCHEDULING_SLACK_S).
"""
from __future__ import annotations

import time

import msgpack
import numpy as np
import pytest

from common import codec, keys
from common.config import RobotConfig
from common.messages import (Mission, MissionStatus, ReferencePath, RobotState,
                             ServiceDiagnostics, VelocityCommand)
from common.runtime.client import Client
from common.runtime.session import SessionOptions
from tests.conftest import endpoint, wait_until

CMD_TIMEOUT_S = 0.25                  # the bridge's default
SCHEDULING_SLACK_S = 0.5              # a late tick on a loaded 2-core machine
ROBOT = RobotConfig()


@pytest.fixture
def bridge(procs, ns):
    ep = endpoint()
    p = procs.start("service", "robot_bridge", "--listen", ep, "--ns", ns, name="bridge")
    with Client(SessionOptions(connect=(ep,)), ns) as client:
        states = client.subscribe(keys.ROBOT_STATE)
        seen: list[RobotState] = []

        def more(n=1) -> list[RobotState]:
            seen.extend(states.take(0.05))
            return seen if len(seen) >= n else []

        try:
            wait_until(lambda: more(3), 20.0, message="robot/state from the bridge")
        except AssertionError:
            raise AssertionError("bridge did not come up:\n" + procs.log(p))
        yield client, seen, more, p


def _cmd(**kw) -> VelocityCommand:
    fields = dict(stamp_s=time.time(), v_mps=0.0, omega_radps=0.0, accel_mps2=0.0)
    fields.update(kw)
    return VelocityCommand(**fields)


def _give_mission(client) -> None:
    """A long straight mission ('pass': no speed cap), repeated until the bridge answers."""
    mission = Mission(stamp_s=time.time(), id="long", kind="path", end="pass",
                      waypoints_m=np.array([[0.0, 0.0], [1000.0, 0.0]]))
    give = client.publisher(keys.MISSION_GOAL)
    statuses = client.subscribe(keys.MISSION_STATUS, MissionStatus)

    def answered():
        give(mission)
        return [s for s in statuses.take(0.1) if s.request_id == "long" and s.state == "active"]
    wait_until(answered, 10.0, 0.0, "the mission taken")


def test_bridge_stops_the_robot_on_its_own_when_commands_stop(bridge):
    client, seen, more, _ = bridge
    _give_mission(client)
    send = client.publisher(keys.ROBOT_CMD)
    # accelerate at the (clipped) limit with fresh commands until ~1.5 m/s
    deadline = time.monotonic() + 10.0
    while not seen or seen[-1].v_mps < 1.5:
        send(_cmd(accel_mps2=5.0, omega_radps=3.0, v_mps=1.5))
        more()
        assert time.monotonic() < deadline, "robot never accelerated"
    moving = [s for s in seen if s.v_mps > 0]
    assert moving and all(s.applied_accel_mps2 == 2.0 and s.applied_omega_radps == 1.0
                          for s in moving if not s.watchdog_braking)   # clipped 5, 3 -> 2, 1
    # cruise (a = 0), then stop sending
    t_end = time.monotonic() + 0.2
    while time.monotonic() < t_end:
        send(_cmd(accel_mps2=0.0, v_mps=1.5))
        more()
    last_cmd_s = time.time()
    send(_cmd(accel_mps2=0.0, v_mps=1.5))
    n_before = len(seen)
    wait_until(lambda: more() and seen[-1].v_mps == 0.0 and seen[-1].stamp_s > last_cmd_s,
               10.0, message="the robot at rest")
    after = [s for s in seen[n_before:] if s.stamp_s > last_cmd_s]
    braking = [s for s in after if s.watchdog_braking]
    first_brake = braking[0]
    v_brake = max(s.v_mps for s in after)
    rest = next(s for s in after if s.v_mps == 0.0)
    # never before the timeout; at rest within timeout + v / |a_brake| (+ a late tick)
    assert first_brake.stamp_s >= last_cmd_s + CMD_TIMEOUT_S
    bound_s = CMD_TIMEOUT_S + v_brake / abs(ROBOT.brake_accel_mps2)
    print(f"at rest {rest.stamp_s - last_cmd_s:.3f} s after the last command "
          f"(bound {bound_s:.3f} s + slack) from {v_brake:.2f} m/s")
    assert rest.stamp_s - last_cmd_s <= bound_s + SCHEDULING_SLACK_S
    # the deceleration is the braking one, exactly (wall-clock integration)
    moving_braking = [s for s in braking if s.v_mps > 0.05]
    if len(moving_braking) >= 2:
        a, b = moving_braking[0], moving_braking[-1]
        decel = (a.v_mps - b.v_mps) / (b.stamp_s - a.stamp_s)
        assert decel == pytest.approx(abs(ROBOT.brake_accel_mps2), rel=1e-4)
    assert all(s.applied_omega_radps == 0.0 for s in braking)
    # and it stays there
    x_rest = rest.x_m
    n = len(seen)
    wait_until(lambda: more(n + 10), 10.0)
    assert all(s.x_m == x_rest and s.v_mps == 0.0 and s.watchdog_braking for s in seen[n:])


def _frame_with(**changes) -> bytes:
    frame = msgpack.unpackb(codec.encode(_cmd(accel_mps2=2.0, v_mps=1.0)))
    for k, v in changes.items():
        if k in ("t", "v"):
            frame[k] = v
        else:
            frame["f"][k] = v
    return msgpack.packb(frame, use_bin_type=True)


def test_malformed_commands_are_rejected_counted_and_never_move_the_robot(bridge):
    client, seen, more, _ = bridge
    diags = client.subscribe(keys.DIAG_PREFIX + "/robot_bridge", ServiceDiagnostics)
    bad = [
        _frame_with(accel_mps2=float("nan")),                      # NaN
        _frame_with(omega_radps=float("inf")),                     # inf
        _frame_with(t="robot.teleport"),                           # unknown type
        codec.encode(ReferencePath(stamp_s=time.time(), road_width_m=6.0, v_ref_mps=2.0,
                                   waypoints_m=np.zeros((2, 2)))),  # another key's type
        b"\xc1\x00garbage\xff" * 3,                                # not msgpack
        b"",
    ]
    for payload in bad:
        client.put_raw(keys.ROBOT_CMD, payload)
    wait_until(lambda: more() and seen[-1].cmd_rejected >= len(bad), 10.0,
               message=f"cmd_rejected >= {len(bad)}")
    n = len(seen)
    wait_until(lambda: more(n + 10), 10.0)          # a while longer: nothing moves later either
    assert all(s.x_m == 0.0 and s.y_m == 0.0 and s.v_mps == 0.0 and s.heading_rad == 0.0
               for s in seen)
    assert all(s.watchdog_braking for s in seen)
    assert seen[-1].cmd_rejected == len(bad)
    got = wait_until(lambda: [d for d in diags.take(0.1)
                              if d.inputs["cmd"]["rejected"] >= len(bad)], 10.0,
                     message="diagnostics counting the rejections")
    d = got[-1]
    assert d.inputs["cmd"]["received"] == 0 and d.extra["cmd_rejected"] == len(bad)
