"""Missions in the robot bridge (services/robot_bridge/mission.py) on the in-process bus, in
simulated time: the robot held without one, the stop at the end, pass, cancel, replace, refusals,
aborts, and the status stream; and the MPCC's side of a stop (the path itself at the end)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from common import keys
from common.config import ConfigError, RobotConfig, WorldConfig
from common.messages import (GuidanceTrajectories, Mission, MissionStatus, PedestrianPredictions,
                             ReferencePath, RobotState, VelocityCommand)
from common.runtime.node import Bus, BusContext
from services.mpcc.node import build_node as build_mpcc
from services.robot_bridge.mission import check_mission, inside_polygon
from services.robot_bridge.node import build_node

ROBOT = RobotConfig()
WORLD = WorldConfig()


def goal(x_m: float, y_m: float = 0.0, mission_id: str = "g", **fields) -> Mission:
    return Mission(stamp_s=0.0, id=mission_id, kind="goal", goal_m=np.array([x_m, y_m]), **fields)


def path(points, mission_id: str = "p", **fields) -> Mission:
    return Mission(stamp_s=0.0, id=mission_id, kind="path",
                   waypoints_m=np.asarray(points, dtype=float), **fields)


class Rig:
    """A bridge on a Bus (through the codec) and a stand-in planner: each tick it commands the
    acceleration that brings the speed to `v_want_mps` (omega 0), stamped now."""

    def __init__(self, through_codec=True, **overrides):
        self.bus = Bus(through_codec=through_codec)
        self.node = build_node(**overrides)
        self.ctx = BusContext(self.node, self.bus)
        self.states: list[RobotState] = []
        self.statuses: list[MissionStatus] = []
        self.paths: list[ReferencePath] = []
        self.bus.subscribe(keys.ROBOT_STATE, self.states.append)
        self.bus.subscribe(keys.MISSION_STATUS, self.statuses.append)
        self.bus.subscribe(keys.PATH_REFERENCE, self.paths.append)
        self.period_s = 1.0 / self.node.rate_hz
        self.k = 0
        self.v_want_mps: float | None = 2.0      # None: the planner sends nothing
        self.status = "ok"

    @property
    def now_s(self) -> float:
        return self.k * self.period_s

    def give(self, msg: Mission) -> None:
        self.bus.publish(keys.MISSION_GOAL, msg)

    def tick(self) -> RobotState:
        if self.v_want_mps is not None and self.states:
            v = self.states[-1].v_mps
            accel = float(np.clip((self.v_want_mps - v) / 0.1, -2.0, 2.0))
            self.bus.publish(keys.ROBOT_CMD, VelocityCommand(
                stamp_s=self.now_s, v_mps=self.v_want_mps, omega_radps=0.0, accel_mps2=accel,
                status=self.status))
        self.ctx.tick(self.now_s)
        self.k += 1
        return self.states[-1]

    def run(self, seconds: float) -> RobotState:
        for _ in range(int(round(seconds / self.period_s))):
            self.tick()
        return self.states[-1]

    def until(self, condition, timeout_s: float = 60.0) -> RobotState:
        end_k = self.k + int(timeout_s / self.period_s)
        while self.k < end_k:
            s = self.tick()
            if condition(s):
                return s
        raise AssertionError("condition not reached in simulated time")

    @property
    def last(self) -> MissionStatus:
        return self.statuses[-1]

    def answers(self, request_id: str) -> list[MissionStatus]:
        return [s for s in self.statuses if s.request_id == request_id]


def test_without_a_mission_nothing_moves_and_the_status_is_idle_every_second():
    rig = Rig()
    s = rig.run(3.0)
    assert all(st.x_m == 0.0 and st.v_mps == 0.0 and st.watchdog_braking for st in rig.states)
    assert rig.node.cmd_held > 100 and rig.node.watchdog_activations == 0
    assert rig.paths == []                                     # no mission: no path
    assert [st.stamp_s for st in rig.statuses] == pytest.approx([0.0, 1.0, 2.0])
    assert {(st.state, st.id) for st in rig.statuses} == {("idle", "")}
    assert s.x_m == 0.0


def test_goal_stop_comes_to_rest_at_the_goal_and_holds():
    rig = Rig()
    rig.give(goal(10.0, mission_id="ten"))
    rig.tick()
    assert rig.answers("ten")[0].state == "active"
    assert rig.paths[0].waypoints_m.tolist() == [[0.0, 0.0], [10.0, 0.0]]
    assert rig.paths[0].end == "stop"                         # the planners know it ends here
    rest = rig.until(lambda s: rig.last.state != "active", 30.0)
    assert rig.last.state == "succeeded" and rig.last.id == "ten"
    assert abs(rest.v_mps) <= 0.02 and abs(rest.x_m - 10.0) <= 0.3
    assert max(st.v_mps for st in rig.states) > 1.9            # it drove at the planner's speed
    # decelerating on the profile: never faster than sqrt(2 a d) at about the previous tick
    for st in rig.states:
        d_prev = max(10.0 - st.x_m + st.v_mps * rig.period_s, 0.0)
        assert st.v_mps <= math.sqrt(2.0 * 1.0 * d_prev) + 0.01
    held = rig.run(3.0)                                       # the planner still commands 2 m/s
    assert held.x_m == pytest.approx(rest.x_m, abs=0.01) and held.v_mps == 0.0
    assert rig.last.state == "succeeded" and rig.last.progress_m == pytest.approx(10.0, abs=0.3)
    print(f"stop: at rest {abs(rest.x_m - 10.0):.4f} m from the goal")


def test_pass_succeeds_past_the_end_at_speed_then_holds():
    rig = Rig()
    rig.give(path([[0, 0], [6, 0]], end="pass"))
    s = rig.until(lambda s: rig.last.state == "succeeded", 30.0)
    assert s.x_m > 6.0 and s.v_mps > 1.9                      # no slowing down
    assert rig.paths[0].end == "pass"
    rest = rig.until(lambda s: s.v_mps == 0.0, 5.0)
    assert rest.watchdog_braking and rig.last.state == "succeeded"


def test_the_missions_obstacles_go_into_every_reference_path_it_publishes():
    pillar = {"disc": [3.0, 0.0], "radius_m": 0.4}
    rig = Rig()                                               # through the codec
    rig.give(path([[0, 0], [30, 0]], end="pass", obstacles=[pillar]))
    rig.run(2.5)
    assert len(rig.paths) >= 2 and all(p.obstacles == [pillar] for p in rig.paths)
    rig.give(goal(10.0, mission_id="plain"))                  # replaced: no obstacles now
    rig.run(0.2)
    assert rig.paths[-1].obstacles == []


def test_cancel_brakes_to_rest_within_the_bound_and_a_new_goal_starts_from_there():
    rig = Rig()
    rig.give(goal(30.0, mission_id="far"))
    s = rig.until(lambda s: s.v_mps >= 1.95, 10.0)
    rig.give(Mission(stamp_s=0.0, id="c1", kind="cancel"))
    rig.tick()
    t_cancel, v0 = rig.states[-2].stamp_s, s.v_mps
    assert rig.answers("c1")[0].state == "cancelled" and rig.answers("c1")[0].id == "far"
    assert rig.answers("c1")[0].reason == "by request c1"
    rest = rig.until(lambda s: s.v_mps == 0.0, 5.0)
    assert rest.stamp_s - t_cancel <= v0 / abs(ROBOT.brake_accel_mps2) + 2 * rig.period_s
    assert rig.run(1.0).x_m == rest.x_m                        # held
    rig.give(goal(rest.x_m + 5.0, mission_id="again"))  # the stand-in does not steer
    rig.tick()
    assert rig.last.state == "active" and rig.last.id == "again"
    start = rig.paths[-1].waypoints_m[0]
    assert start.tolist() == pytest.approx([rest.x_m, rest.y_m])   # from where it stands
    rig.until(lambda s: rig.last.state == "succeeded", 30.0)
    # a cancel with nothing active changes nothing and says what there is
    rig.give(Mission(stamp_s=0.0, id="c2", kind="cancel"))
    rig.tick()
    assert rig.answers("c2")[0].state == "succeeded" and rig.answers("c2")[0].id == "again"


def test_a_new_mission_replaces_the_current_one_from_where_the_robot_is():
    rig = Rig()
    rig.give(goal(30.0, mission_id="first"))
    s = rig.until(lambda s: s.x_m >= 5.0, 10.0)
    rig.give(goal(12.0, 3.0, mission_id="second"))
    rig.tick()
    ended = [st for st in rig.statuses if st.id == "first" and st.state == "cancelled"]
    assert ended and "replaced by second" in ended[0].reason
    assert rig.last.id == "second" and rig.last.state == "active"
    assert rig.paths[-1].waypoints_m[0, 0] == pytest.approx(s.x_m, abs=0.1)
    assert rig.last.progress_m < 0.1
    assert not rig.states[-1].watchdog_braking                 # it drives on


@pytest.mark.parametrize("bad, reason", [
    (goal(float("nan"), mission_id="nan"), "not finite"),
    (path([[3, 0]], mission_id="one"), "two distinct waypoints"),
    (path([[3, 0], [3, 0]], mission_id="same"), "two distinct waypoints"),
    (goal(20.0, 50.0, mission_id="fence"), "geofence"),
    (path([[0, 0], [20, 0], [20, 80]], mission_id="fence2"), "geofence"),
    (goal(20.0, mission_id="end", end="halt"), "end"),
    (goal(20.0, mission_id="narrow", road_width_m=0.5), "road_width_m"),
    (goal(20.0, mission_id="fast", v_ref_mps=9.0), "v_ref_mps"),
    (goal(20.0, mission_id="", road_width_m=2.0), "id"),
])
def test_a_bad_mission_is_refused_with_the_reason_and_the_current_one_goes_on(bad, reason):
    fence = [[-5.0, -10.0], [100.0, -10.0], [100.0, 10.0], [-5.0, 10.0]]
    rig = Rig(through_codec=False, geofence_m=fence)   # in-process: NaN reaches the bridge
    rig.give(goal(40.0, mission_id="good"))
    rig.until(lambda s: s.v_mps >= 1.0, 10.0)
    rig.give(bad)
    n = len(rig.statuses)
    s0 = rig.tick()
    answer = rig.statuses[n]
    assert answer.state == "refused" and answer.id == bad.id and reason in answer.reason
    assert rig.statuses[n + 1].state == "active" and rig.statuses[n + 1].id == "good"
    assert rig.run(0.5).x_m > s0.x_m + 0.4 and rig.last.id == "good"


def test_a_repeated_request_is_answered_again_and_changes_nothing():
    rig = Rig()
    rig.give(goal(20.0, mission_id="once"))
    s = rig.until(lambda s: s.x_m >= 3.0, 10.0)
    paths_before = len(rig.paths)
    rig.give(goal(20.0, mission_id="once"))
    rig.tick()
    assert len(rig.answers("once")) == 2 and rig.last.progress_m >= 3.0
    assert len(rig.paths) == paths_before                     # not restarted
    assert rig.node.mission.counts["accepted"] == 1
    rig.give(path([[0, 0]], mission_id="bad"))
    rig.tick()
    rig.give(path([[0, 0]], mission_id="bad"))
    rig.tick()
    assert [a.state for a in rig.answers("bad")] == ["refused", "active", "refused"]
    assert rig.node.mission.counts["refused"] == 1 and rig.states[-1].x_m > s.x_m


def test_no_progress_aborts_and_the_robot_is_held():
    rig = Rig(no_progress_s=4.0)
    rig.give(goal(20.0, mission_id="stuck"))
    rig.until(lambda s: s.x_m >= 2.0, 10.0)
    rig.v_want_mps = 0.0                     # the planner stops in front of an obstacle
    t_stop = rig.now_s
    rig.until(lambda s: rig.last.state != "active", 10.0)
    assert rig.last.state == "aborted" and "no progress for 4 s" in rig.last.reason
    assert 4.0 <= rig.now_s - t_stop <= 5.5
    rig.v_want_mps = 2.0                     # later commands do not move it
    x = rig.states[-1].x_m
    assert rig.run(2.0).x_m == pytest.approx(x, abs=1e-3)


def test_time_limit_and_missing_commands_abort():
    rig = Rig()
    rig.give(goal(30.0, mission_id="short", time_limit_s=2.0))
    rig.until(lambda s: rig.last.state != "active", 5.0)
    assert rig.last.state == "aborted" and "time limit of 2 s" in rig.last.reason
    assert rig.now_s == pytest.approx(2.0 + rig.period_s, abs=2 * rig.period_s)
    rig = Rig(fault_s=1.0)
    rig.give(goal(30.0, mission_id="lost"))
    rig.until(lambda s: s.x_m >= 1.0, 5.0)
    rig.v_want_mps = None                    # the planner dies
    rig.until(lambda s: rig.last.state != "active", 5.0)
    assert rig.last.state == "aborted" and "no valid command" in rig.last.reason
    rig = Rig(fault_s=1.0)
    rig.give(goal(30.0, mission_id="faulty"))
    rig.until(lambda s: s.x_m >= 1.0, 5.0)
    rig.status = "braking:internal-error"
    rig.until(lambda s: rig.last.state != "active", 5.0)
    assert "braking:internal-error" in rig.last.reason


def test_status_on_every_change_and_every_second_with_progress():
    rig = Rig()
    rig.run(0.5)
    rig.give(goal(8.0, mission_id="st"))
    rig.until(lambda s: rig.last.state == "succeeded", 30.0)
    periodic = [s for s in rig.statuses if not s.request_id]
    gaps = np.diff([s.stamp_s for s in periodic])
    assert np.all(gaps <= 1.0 + 1e-9)
    active = [s for s in periodic if s.state == "active"]
    progress = [s.progress_m for s in active]
    assert progress == sorted(progress) and progress[-1] > 3.0
    assert all(s.progress_m + s.remaining_m == pytest.approx(8.0) for s in active)
    assert rig.statuses[-1].stamp_s == pytest.approx(rig.states[-1].stamp_s)   # at once


def test_check_mission_and_the_fence():
    square = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    assert inside_polygon(np.array([[5, 5], [11, 5], [-1, 5], [5, 10.5]]), square).tolist() == [
        True, False, False, False]
    assert check_mission(goal(5.0, 5.0), WORLD, None, square) == ""
    assert "geofence" in check_mission(goal(15.0, 5.0), WORLD, None, square)
    assert check_mission(path([[1, 1], [9, 9]]), WORLD) == ""
    assert "the goal is where the robot is" in check_mission(goal(1.0, 1.0), WORLD,
                                                             np.array([1.0, 1.0]))
    assert "kind" in check_mission(Mission(stamp_s=0.0, id="x", kind="fly"), WORLD)
    with pytest.raises(ConfigError, match="geofence_m"):
        build_node(geofence_m=[[0, 0], [1, 1]])


def _straight_guidance(t_s: float, x0_m: float) -> GuidanceTrajectories:
    """One selected guidance trajectory along y = 0.5 (beside the path) at 2 m/s."""
    k = np.arange(121)
    pos = np.stack([x0_m + 2.0 * 0.05 * k, np.full(121, 0.5)], axis=1)
    return GuidanceTrajectories(stamp_s=t_s, dt_s=0.05, selected=0, ids=np.array([3]),
                                costs=np.array([1.0]), positions_m=pos[None],
                                velocities_mps=np.gradient(pos, 0.05, axis=0)[None])


@pytest.mark.parametrize("end, x_m, method", [("stop", 20.0, "lmpcc"), ("stop", 10.0, "guidance"),
                                              ("pass", 20.0, "guidance")])
def test_the_mpcc_follows_the_path_itself_on_the_last_metres_of_a_stop(end, x_m, method):
    """Guidance comes in beside the end point; the bridge would stop the robot there."""
    mpcc = build_mpcc()
    bus = Bus(through_codec=True)
    ctx = BusContext(mpcc, bus)
    assert mpcc.config.stop_approach_m == 8.0
    bus.publish(keys.PATH_REFERENCE, ReferencePath(
        stamp_s=0.0, road_width_m=6.0, v_ref_mps=2.0, waypoints_m=np.array([[0.0, 0.0],
                                                                            [25.0, 0.0]]),
        end=end))
    bus.publish(keys.ROBOT_STATE, RobotState(0.0, x_m, 0.5, 0.0, 2.0))
    bus.publish(keys.PEDS_PREDICTIONS, PedestrianPredictions(
        stamp_s=0.0, dt_s=0.05, radius_m=0.3, ids=np.zeros(0, np.int64),
        positions_m=np.zeros((0, 121, 2)), velocities_mps=np.zeros((0, 2)),
        covariances_m2=np.zeros((0, 121, 2, 2))))
    bus.publish(keys.GUIDANCE_TRAJECTORIES, _straight_guidance(0.0, x_m))
    ctx.tick(0.0)
    assert mpcc.diagnostics_extra()["method"] == method
