"""Robot bridge: the simulated robot (closed-form checks) and the node's watchdog, clipping and
command checks, in simulated time on the in-process bus (with a mission: without one the bridge
holds the robot whatever is commanded, tests/unit/test_mission.py)."""
from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest

from common import codec, keys
from common.config import ConfigError, RobotConfig, WorldConfig
from common.messages import Mission, ReferencePath, RobotState, VelocityCommand
from common.runtime.node import Bus, BusContext, InputState
from services.robot_bridge.node import RobotBridgeNode, build_node
from services.robot_bridge.sim_robot import SimulatedRobot

ROBOT = RobotConfig()


# -- SimulatedRobot -----------------------------------------------------------------------------
def test_clipping_a5_omega3_is_applied_as_2_1():
    robot = SimulatedRobot(ROBOT)
    assert robot.apply(5.0, 3.0) == (2.0, 1.0)
    assert robot.apply(-5.0, -3.0) == (-2.0, -1.0)
    # emergency braking may use a = -3, never more
    assert robot.apply(-5.0, 0.0, emergency=True) == (-3.0, 0.0)


def test_straight_line_constant_acceleration_matches_closed_form():
    # omega = 0: x(t) = v0 t + a t^2 / 2, v(t) = v0 + a t (below v_max)
    robot = SimulatedRobot(ROBOT, v_mps=0.5)
    robot.apply(1.0, 0.0)
    robot.step(1.0)
    assert robot.x_m == pytest.approx(0.5 + 0.5, abs=1e-12)
    assert robot.v_mps == pytest.approx(1.5, abs=1e-12)
    assert robot.y_m == pytest.approx(0.0, abs=1e-12)


def test_constant_speed_turn_matches_circle():
    # a = 0, v = 1, omega = 0.5: a circle of radius v / omega = 2 m;
    # x(t) = R sin(omega t), y(t) = R (1 - cos(omega t))
    robot = SimulatedRobot(ROBOT, v_mps=1.0)
    robot.apply(0.0, 0.5)
    for _ in range(40):          # 40 uneven calls summing to 2 s
        robot.step(0.03)
    robot.step(0.8)
    t = 2.0
    assert robot.x_m == pytest.approx(2.0 * math.sin(0.5 * t), abs=1e-9)
    assert robot.y_m == pytest.approx(2.0 * (1 - math.cos(0.5 * t)), abs=1e-9)
    assert robot.heading_rad == pytest.approx(1.0, abs=1e-12)


def test_speed_saturates_at_v_max_and_braking_ends_at_rest():
    robot = SimulatedRobot(ROBOT, v_mps=2.9)
    robot.apply(2.0, 0.0)
    robot.step(0.5)              # reaches 3 m/s after 0.05 s, then cruises
    assert robot.v_mps == 3.0
    assert robot.x_m == pytest.approx(2.9 * 0.05 + 0.5 * 2.0 * 0.05 ** 2 + 3.0 * 0.45, abs=1e-12)
    robot.brake()
    robot.step(2.0)              # rest after 1 s at -3 m/s^2, then stays: no reversing
    assert robot.v_mps == 0.0
    x_rest = robot.x_m
    robot.step(1.0)
    assert robot.x_m == x_rest


def test_state_reports_applied_input():
    robot = SimulatedRobot(ROBOT)
    robot.apply(5.0, 3.0)
    s = robot.state(1.5)
    assert (s.stamp_s, s.applied_accel_mps2, s.applied_omega_radps, s.omega_radps) == (1.5, 2.0, 1.0, 1.0)


# -- node on the in-process bus -----------------------------------------------------------------
# a mission far longer than any test drives, ended 'pass': it never caps the commands
LONG_ROAD = Mission(stamp_s=0.0, id="long-road", kind="path",
                    waypoints_m=np.array([[0.0, 0.0], [1000.0, 0.0]]), end="pass")


class Rig:
    """A bridge node on a Bus with a recorder of what it publishes, given `mission` (taken at
    the first tick, t = 0)."""

    def __init__(self, through_codec=True, mission: Mission | None = LONG_ROAD, **overrides):
        self.bus = Bus(through_codec=through_codec)
        self.node = build_node(**overrides)
        self.ctx = BusContext(self.node, self.bus)
        self.states: list[RobotState] = []
        self.paths: list[ReferencePath] = []
        self.bus.subscribe(keys.ROBOT_STATE, self.states.append)
        self.bus.subscribe(keys.PATH_REFERENCE, self.paths.append)
        if mission is not None:
            self.bus.publish(keys.MISSION_GOAL, mission)
        self.period_s = 1.0 / self.node.rate_hz
        self.k = 0

    def tick(self) -> RobotState:
        self.ctx.tick(self.k * self.period_s)
        self.k += 1
        return self.states[-1]

    @property
    def now_s(self) -> float:
        return self.ctx.now_s

    def send(self, **kw) -> None:
        fields = dict(stamp_s=self.ctx.now_s, v_mps=0.0, omega_radps=0.0, accel_mps2=0.0)
        fields.update(kw)
        self.bus.publish(keys.ROBOT_CMD, VelocityCommand(**fields))


def _drive_to(rig, v_mps: float) -> None:
    """Accelerate with fresh commands every tick to v_mps, then cruise (a = 0) for 0.2 s."""
    while rig.states[-1].v_mps < v_mps:
        rig.send(accel_mps2=2.0, v_mps=v_mps)
        assert not rig.tick().watchdog_braking
    for _ in range(10):
        rig.send(accel_mps2=0.0, v_mps=v_mps)
        assert not rig.tick().watchdog_braking


@pytest.mark.parametrize("last_accel_mps2", [0.0, 2.0])
def test_watchdog_brakes_to_rest_within_timeout_plus_v_over_brake(last_accel_mps2):
    rig = Rig()
    rig.tick()
    assert rig.states[-1].watchdog_braking          # held before any command
    _drive_to(rig, 2.0)
    rig.send(accel_mps2=last_accel_mps2, v_mps=2.0)  # the last command
    rig.tick()
    last_cmd_rx_s = rig.now_s - rig.period_s          # the bus stamps arrival at the previous tick
    timeout_s = rig.node.config.cmd_timeout_s
    # the last command holds for the timeout (zero-order hold), so the speed the watchdog brakes
    # from is v + a * timeout (just v after a cruise command)
    v_brake_mps = rig.states[-1].v_mps + last_accel_mps2 * timeout_s
    bound_s = timeout_s + v_brake_mps / abs(ROBOT.brake_accel_mps2) + rig.period_s
    while rig.states[-1].v_mps > 0.0:
        s = rig.tick()
        assert rig.now_s - last_cmd_rx_s <= bound_s + 1e-9, "not at rest in time"
    assert s.watchdog_braking
    assert s.applied_omega_radps == 0.0
    # it does not brake before the timeout
    first_braking = next(st for st in rig.states[1:] if st.watchdog_braking)
    assert first_braking.stamp_s - last_cmd_rx_s >= timeout_s - 1e-9
    assert first_braking.applied_accel_mps2 == ROBOT.brake_accel_mps2
    x_rest = s.x_m
    for _ in range(20):
        s = rig.tick()
    assert s.x_m == x_rest and s.v_mps == 0.0
    assert rig.node.watchdog_activations == 1


def test_command_expires_after_its_own_valid_for():
    rig = Rig()
    rig.tick()
    rig.send(accel_mps2=1.0, valid_for_s=0.1)
    s = rig.tick()
    assert not s.watchdog_braking and s.applied_accel_mps2 == 1.0
    t_cmd_rx = 0.0
    while rig.now_s < 0.3:
        s = rig.tick()
        assert s.watchdog_braking == (rig.now_s > t_cmd_rx + 0.1 + 1e-9)


def test_clipping_reported_in_state():
    rig = Rig()
    rig.tick()
    rig.send(accel_mps2=5.0, omega_radps=3.0, v_mps=1.0)
    s = rig.tick()
    assert (s.applied_accel_mps2, s.applied_omega_radps) == (2.0, 1.0)
    rig.send(accel_mps2=-5.0, status="braking")       # a braking command may use -3
    assert rig.tick().applied_accel_mps2 == -3.0
    rig.send(accel_mps2=-5.0, status="braking:infeasible")   # the MPCC's, with its reason
    assert rig.tick().applied_accel_mps2 == -3.0
    rig.send(accel_mps2=-5.0, status="brakingx")      # only the kind before ":" counts
    assert rig.tick().applied_accel_mps2 == -2.0
    rig.send(accel_mps2=-5.0, status="ok")
    assert rig.tick().applied_accel_mps2 == -2.0


def test_invalid_and_stale_commands_are_counted_and_never_move_the_robot():
    rig = Rig()
    for _ in range(10):
        rig.tick()
    rig.send(accel_mps2=2.0, valid_for_s=0.0)                       # never valid
    rig.tick()
    rig.send(accel_mps2=2.0, stamp_s=rig.now_s - 5.0)               # expired by its stamp
    for _ in range(10):
        s = rig.tick()
    assert s.v_mps == 0.0 and s.x_m == 0.0 and s.watchdog_braking
    assert s.cmd_rejected == 2
    assert rig.node.diagnostics_extra()["cmd_invalid"] == 1
    assert rig.node.diagnostics_extra()["cmd_expired"] == 1


class DecodingContext:
    """A tick context that receives raw payloads like the Zenoh runner does (decoder, counts)."""

    def __init__(self, node):
        self.node = node
        self.now_s = 0.0
        self.inputs = {spec.name: InputState(spec) for spec in node.inputs}
        self.published: list = []

    def feed(self, name: str, payload: bytes) -> str | None:
        return self.inputs[name].accept_payload(payload, self.now_s)

    def latest(self, name):
        return self.inputs[name].latest

    def received_s(self, name):
        return self.inputs[name].received_s

    def drain(self, name):
        return self.inputs[name].drain()

    def rejected(self, name) -> int:
        return self.inputs[name].rejected

    def publish(self, name, msg):
        self.published.append((name, msg))


def _nan_command() -> bytes:
    good = codec.encode(VelocityCommand(stamp_s=0.0, v_mps=1.0, omega_radps=0.0, accel_mps2=2.0))
    frame = msgpack.unpackb(good)
    frame["f"]["accel_mps2"] = float("nan")
    return msgpack.packb(frame, use_bin_type=True)


def test_bad_payloads_are_rejected_counted_and_never_move_the_robot():
    node = build_node()
    ctx = DecodingContext(node)
    bad = [_nan_command(),
           codec.encode(ReferencePath(stamp_s=0.0, road_width_m=6.0, v_ref_mps=2.0,
                                      waypoints_m=np.zeros((2, 2)))),   # another message type
           b"\x00\xffgarbage\x13"]
    for k in range(30):
        ctx.now_s = k * 0.02
        if k < len(bad):
            assert ctx.feed("cmd", bad[k]) is not None
        node.tick(ctx)
    states = [m for name, m in ctx.published if name == "state"]
    assert all(s.v_mps == 0.0 and s.x_m == 0.0 and s.y_m == 0.0 for s in states)
    assert states[-1].cmd_rejected == 3
    assert node.diagnostics_extra()["cmd_rejected_codec"] == 3


def _bent(**fields) -> Mission:
    return Mission(stamp_s=0.0, id="bent", kind="path",
                   waypoints_m=np.array([[0.0, 0.0], [10.0, 2.0], [20.0, 0.0]]), **fields)


def test_reference_path_published_about_once_a_second_from_the_mission():
    rig = Rig(mission=_bent(road_width_m=4.0))
    for _ in range(int(3.0 * rig.node.rate_hz) + 1):   # 0 .. 3 s
        rig.tick()
    assert [p.stamp_s for p in rig.paths] == pytest.approx([0.0, 1.0, 2.0, 3.0])
    p = rig.paths[-1]
    assert p.waypoints_m.tolist() == [[0, 0], [10, 2], [20, 0]]
    assert (p.road_width_m, p.v_ref_mps) == (4.0, WorldConfig().v_ref_mps)


def test_reference_path_from_the_mission_and_config_defaults():
    """The mission reaches the bridge as data; it knows nothing of scenarios. A mission that
    gives no road width or speed gets the config's, or the world's."""
    rig = Rig(mission=_bent())
    assert rig.node.path is None                      # no mission taken yet
    rig.tick()
    assert rig.node.path.waypoints_m.tolist() == [[0, 0], [10, 2], [20, 0]]
    assert (rig.node.path.road_width_m, rig.node.path.v_ref_mps) == (6.0, 2.0)
    rig = Rig(mission=_bent(), road_width_m=3.0, v_ref_mps=1.5)
    rig.tick()
    assert (rig.node.path.road_width_m, rig.node.path.v_ref_mps) == (3.0, 1.5)
    with pytest.raises(ConfigError, match="scenario"):
        build_node(scenario="headon-2")


def test_bad_config_is_refused_naming_the_field(tmp_path):
    with pytest.raises(ConfigError, match="cmd_timeout_s"):
        build_node(cmd_timeout_s=-1.0)
    f = tmp_path / "bridge.yaml"
    f.write_text("rate_hz: 50\nreference_path: [[0, 0]]\n")
    with pytest.raises(ConfigError, match="reference_path"):
        build_node(str(f))
    f.write_text("rate_hz: 50\nwheel_base_m: 1\n")
    with pytest.raises(ConfigError, match="wheel_base_m"):
        build_node(str(f))


def test_node_is_a_plain_node():
    node = build_node()
    assert isinstance(node, RobotBridgeNode)
    assert node.name == "robot_bridge" and node.rate_hz == 50.0
    assert {i.key for i in node.inputs} == {keys.ROBOT_CMD, keys.MISSION_GOAL,
                                            keys.PEDS_PREDICTIONS, keys.PEDS_DETECTIONS}
    assert {o.key for o in node.outputs} == {keys.ROBOT_STATE, keys.PATH_REFERENCE,
                                             keys.MISSION_STATUS}
