"""The guidance planner end to end: head-on topologies, propagation (no flip-flopping),
determinism, the node on the in-process bus."""
import numpy as np
import pytest

from common.config import WorldConfig
from common.messages import (GuidanceTrajectories, PedestrianPredictions, ReferencePath,
                             RobotState)
from common.runtime.node import Bus, BusContext
from sim.scenarios import load_scenario
from services.guidance.config import load_config
from services.guidance.core import GuidancePlanner
from services.guidance.node import build_node

PATH = ReferencePath(0.0, 6.0, 2.0, np.array([[0.0, 0.0], [25.0, 0.0]]))
# headon-2 as EXPERIMENTS.md describes it, without the per-run jitter (which can open a gap
# between the two pedestrians wide enough for a third way through the middle)
P0 = np.array([[15.0, 0.6], [15.0, -0.6]])
V = np.array([[-1.5, 0.0], [-1.5, 0.0]])


def headon_predictions(t_s: float, stamp_offset_s: float = 0.0) -> PedestrianPredictions:
    stamp = t_s - stamp_offset_s
    k = np.arange(121) * 0.05
    pos = (P0 + V * stamp)[:, None] + V[:, None] * k[None, :, None]
    return PedestrianPredictions(stamp, 0.05, 0.3, np.arange(2), pos, V, np.zeros((2, 121, 2, 2)))


def passing_side(traj: GuidanceTrajectories, i: int, t_s: float) -> int:
    """+1 if trajectory i passes left of the pedestrian pair, -1 if right (at closest approach)."""
    k = np.arange(traj.positions_m.shape[1]) * traj.dt_s
    mid = (P0 + V * t_s).mean(axis=0) + V[0] * k[:, None]
    j = int(np.argmin(np.linalg.norm(traj.positions_m[i] - mid, axis=1)))
    return int(np.sign(traj.positions_m[i, j, 1] - mid[j, 1]))


def test_headon_finds_left_and_right():
    """At the start of headon-2 the planner finds a distinct trajectory on either side (within
    the first iterations: the reintroduced graph accumulates samples)."""
    for seed in range(3):
        planner = GuidancePlanner(load_config(seed=seed), WorldConfig())
        sides = set()
        for k in range(4):
            res = planner.step(RobotState(k * 0.05, 0.0, 0.0, 0.0, 0.0), headon_predictions(k * 0.05),
                               PATH, k * 0.05)
            tr = res.trajectories
            sides = {passing_side(tr, i, k * 0.05) for i in range(tr.count)}
            if sides == {-1, 1}:
                break
        assert sides == {-1, 1}, f"seed {seed}: sides {sides}"
        assert len(set(tr.ids.tolist())) == tr.count
        assert tr.positions_m.shape == (tr.count, 121, 2)
        assert np.allclose(tr.positions_m[:, 0], [0.0, 0.0])


def test_headon_finds_both_sides_in_one_iteration_often():
    found = 0
    for seed in range(10):
        planner = GuidancePlanner(load_config(seed=seed), WorldConfig())
        tr = planner.step(RobotState(0.0, 0.0, 0.0, 0.0, 0.0), headon_predictions(0.0), PATH, 0.0).trajectories
        found += {passing_side(tr, i, 0.0) for i in range(tr.count)} == {-1, 1}
    print(f"both sides in the first iteration: {found}/10 planner seeds")
    assert found >= 4


class NoReintroduction(GuidancePlanner):
    """Propagation of trajectory IDs without the previous graph: every segment is new each
    iteration, so only the re-identification by topology can keep an ID."""

    def _reintroduce(self, elapsed_s, horizon_s):
        return []


def simulate_encounter(propagation: bool, seed: int, steps: int = 100, planner_class=GuidancePlanner,
                       from_step: int = 0, **overrides):
    """Kinematic follow: the robot moves to the selected trajectory's next sample each step.
    Returns (ID switches, side switches) counted while the pedestrians are ahead of the robot by
    more than the combined radius (until robot and pedestrians are abreast), from iteration
    `from_step` on."""
    planner = planner_class(load_config(propagation=propagation, seed=seed, **overrides), WorldConfig())
    x, v = np.zeros(2), np.zeros(2)
    ids, sides = [], []
    for k in range(steps):
        t = k * 0.05
        speed = float(np.linalg.norm(v))
        heading = float(np.arctan2(v[1], v[0])) if speed > 1e-6 else 0.0
        tr = planner.step(RobotState(t, x[0], x[1], heading, speed), headon_predictions(t), PATH, t).trajectories
        if tr.selected < 0:
            x = x + v * 0.05
            continue
        if k >= from_step and x[0] < P0[0, 0] + V[0, 0] * t - (0.325 + 0.3):
            ids.append(int(tr.ids[tr.selected]))
            sides.append(passing_side(tr, tr.selected, t))
        x = tr.positions_m[tr.selected, 1].copy()
        v = tr.velocities_mps[tr.selected, 1].copy()

    def switches(a):
        return sum(1 for p, q in zip(a, a[1:]) if p != q)
    return switches(ids), switches(sides)


def test_propagation_keeps_the_selected_trajectory_through_headon():
    """Goal row on: its trajectories change their last connector (another goal of the row)
    between iterations; re-identification by topology and the relative consistency penalty keep
    the choice: 0 ID and 0 side switches on 10 planner seeds with a constant R (the figure of
    README.md and services/guidance/README.md), fewer side switches than without propagation
    (4 seeds). With the defaults' R growing with time (clearance_growth_mps) the two ways past
    change shape more between the first iterations: planner seed 6 takes the other way at the
    first re-plan from rest (t = 0.05 s; the other way's cost fell below 0.7 times the first
    one's, the relative penalty's threshold); none switches after that."""
    bare = [simulate_encounter(True, s, clearance_growth_mps=0.0) for s in range(10)]
    on = [simulate_encounter(True, s) for s in range(10)]
    under_way = [simulate_encounter(True, s, from_step=1) for s in range(10)]
    off = [simulate_encounter(False, s) for s in range(4)]
    print("propagation on, constant R (id switches, side switches):", bare)
    print("propagation on, defaults:", on, "after the first re-plan:", under_way)
    print("propagation off (id switches, side switches):", off)
    assert all(ids == 0 and sides == 0 for ids, sides in bare)
    assert all(ids == 0 and sides == 0 for ids, sides in under_way)
    assert sum(ids for ids, _ in on) <= 1 and sum(sides for _, sides in on) <= 1
    assert sum(s for _, s in off) > sum(s for _, s in bare)
    assert sum(s for _, s in off) >= 3


def test_propagation_keeps_the_selected_trajectory_with_one_goal_and_no_margin():
    """The paper's single goal and bare R = r + r_obs (the defaults add a goal row, a
    clearance margin and its growth with time), re-identification and the relative consistency penalty as configured:
    the choice is kept through the encounter as well."""
    on = [simulate_encounter(True, s, multi_goal=False, clearance_margin_m=0.0, clearance_growth_mps=0.0)
          for s in range(4)]
    print("single goal, no margin, propagation on (id switches, side switches):", on)
    assert all(ids == 0 and sides == 0 for ids, sides in on)


def test_reidentification_by_topology_keeps_ids_without_the_previous_graph():
    with_reid = [simulate_encounter(True, s, planner_class=NoReintroduction) for s in range(3)]
    without = [simulate_encounter(True, s, planner_class=NoReintroduction, reidentify_by_topology=False)
               for s in range(3)]
    print("fresh segments each iteration, re-identification on:", with_reid, "off:", without)
    # with it, the ID changes only where the selection changes the way past (side), and rarely
    assert all(ids == sides for ids, sides in with_reid)
    assert sum(i for i, _ in with_reid) <= 8
    # without it, nearly every iteration gives the same way past a new ID
    assert all(ids - sides >= 20 for ids, sides in without)


def test_predictions_resampled_by_their_stamp():
    """Predictions stamped 0.2 s before now are shifted to the planner's times."""
    late = headon_predictions(1.0, stamp_offset_s=0.2)
    fresh = headon_predictions(1.0)
    a = GuidancePlanner(load_config(), WorldConfig()).step(RobotState(1.0, 0, 0, 0, 0), late, PATH, 1.0, debug=True)
    b = GuidancePlanner(load_config(), WorldConfig()).step(RobotState(1.0, 0, 0, 0, 0), fresh, PATH, 1.0, debug=True)
    assert np.allclose(a.debug["obstacle_positions"], b.debug["obstacle_positions"])
    assert np.allclose(a.trajectories.positions_m, b.trajectories.positions_m)
    assert a.trajectories.predictions_stamp_s == pytest.approx(0.8)   # it names what it used
    assert b.trajectories.predictions_stamp_s == pytest.approx(1.0)


def test_deterministic_and_reset():
    peds = load_scenario("random-8").instantiate(4)

    def run(planner):
        out = []
        for k in range(5):
            t = k * 0.05
            fut = peds.futures(t, 0.05, 120)
            pred = PedestrianPredictions(t, 0.05, 0.3, np.arange(peds.count), fut, peds.velocities_mps,
                                         np.zeros((peds.count, 121, 2, 2)))
            out.append(planner.step(RobotState(t, 2 * t, 0, 0, 2.0), pred, PATH, t).trajectories)
        return out

    p1 = GuidancePlanner(load_config(seed=3), WorldConfig())
    first = run(p1)
    p1.reset()
    again = run(p1)
    other = run(GuidancePlanner(load_config(seed=3), WorldConfig()))
    for a, b, c in zip(first, again, other):
        assert a.ids.tolist() == b.ids.tolist() == c.ids.tolist()
        assert np.array_equal(a.positions_m, b.positions_m) and np.array_equal(a.positions_m, c.positions_m)


def test_no_predictions_gives_straight_trajectory_and_debug_only_on_request():
    planner = GuidancePlanner(load_config(), WorldConfig())
    res = planner.step(RobotState(0.0, 0.0, 0.0, 0.0, 2.0), None, PATH, 0.0)
    assert res.debug is None
    tr = res.trajectories
    assert tr.predictions_stamp_s == -1.0
    assert tr.count == 1 and tr.selected == 0
    assert np.max(np.abs(tr.positions_m[0, :, 1])) < 0.3     # through the shortest sampled connector
    assert tr.positions_m[0, -1, 0] == pytest.approx(12.0, abs=0.3)
    assert np.allclose(tr.velocities_mps[0, 0], [2.0, 0.0])
    res = planner.step(RobotState(0.05, 0.1, 0.0, 0.0, 2.0), None, PATH, 0.05, debug=True)
    assert {"nodes_xyt", "node_kind", "edges_xyt", "geometric_paths", "control_points",
            "spline_positions", "obstacle_positions"} <= set(res.debug)


def test_blocked_start_gives_empty_message():
    # pedestrians ringed tightly around the robot for the whole horizon: nothing is visible
    ang = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    ring = 0.7 * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    pos = np.repeat(ring[:, None], 121, axis=1)
    pred = PedestrianPredictions(0.0, 0.05, 0.3, np.arange(12), pos, np.zeros((12, 2)), np.zeros((12, 121, 2, 2)))
    res = GuidancePlanner(load_config(), WorldConfig()).step(RobotState(0.0, 0, 0, 0, 0), pred, PATH, 0.0)
    assert res.trajectories.count == 0 and res.trajectories.selected == -1
    assert res.trajectories.positions_m.shape == (0, 121, 2)


def test_node_on_bus_publishes_through_codec():
    bus = Bus(through_codec=True)
    node = build_node(max_samples=30)
    assert node.rate_hz == 20.0 and node.name == "guidance"
    ctx = BusContext(node, bus)
    got = []
    bus.subscribe("guidance/trajectories", got.append)
    ctx.tick(0.0)
    assert got == [] and node.diagnostics_extra() == {"waiting_for_inputs": 1}
    bus.publish("robot/state", RobotState(0.1, 0.0, 0.0, 0.0, 0.0))
    bus.publish("path/reference", PATH)
    bus.publish("peds/predictions", headon_predictions(0.1))
    ctx.tick(0.1)
    assert len(got) == 1 and got[0].stamp_s == 0.1 and got[0].count >= 1
    extra = node.diagnostics_extra()
    assert {"guards", "connectors", "trajectories", "ms_prm", "ms_total"} <= set(extra)


def test_state_is_moved_to_now_by_its_velocity():
    res = GuidancePlanner(load_config(), WorldConfig()).step(
        RobotState(0.9, 1.0, 0.0, 0.0, 2.0), None, PATH, 1.0)
    assert np.allclose(res.trajectories.positions_m[0, 0], [1.2, 0.0])


@pytest.mark.parametrize("overrides", [{"sampling": "box"}, {"segment_check": "piecewise"},
                                       {"multi_goal": False}, {"clearance_margin_m": 0.0}])
def test_options_find_both_sides(overrides):
    planner = GuidancePlanner(load_config(**overrides), WorldConfig())
    for k in range(6):
        res = planner.step(RobotState(k * 0.05, 0.0, 0.0, 0.0, 0.0), headon_predictions(k * 0.05),
                           PATH, k * 0.05, debug=True)
        sides = {passing_side(res.trajectories, i, k * 0.05) for i in range(res.trajectories.count)}
        if sides == {-1, 1}:
            break
    assert sides == {-1, 1}
    if planner.config.multi_goal:
        goals = res.debug["goals_xyt"]
        assert goals.shape[0] > 1 and np.allclose(goals[:, 2], 6.0)
        assert np.allclose(goals[0], [12.0, 0.0, 6.0])           # the preferred goal first


def test_goal_projected_sideways_and_horizon_reduced():
    # a pedestrian standing on the preferred goal (12, 0): the goal moves to the nearest free point
    pos = np.tile([12.0, 0.0], (1, 121, 1))
    pred = PedestrianPredictions(0.0, 0.05, 0.3, np.arange(1), pos, np.zeros((1, 2)), np.zeros((1, 121, 2, 2)))
    planner = GuidancePlanner(load_config(), WorldConfig())
    res = planner.step(RobotState(0.0, 0, 0, 0, 0), pred, PATH, 0.0, debug=True)
    g = res.debug["goals_xyt"][0]
    # the first 0.1 m step at or beyond R(t) = r + r_obs + clearance margin + the growth at the
    # goal's time t = 6 s (0.725 + 0.15 m: 0.9 m)
    cfg = planner.config
    radius_at_goal_m = planner.radius_m + min(cfg.clearance_growth_mps * g[2], cfg.clearance_growth_max_m)
    first_free_m = np.ceil(radius_at_goal_m / 0.1 - 1e-9) * 0.1
    assert planner.radius_m == pytest.approx(0.325 + 0.3 + planner.config.clearance_margin_m)
    assert g[0] == pytest.approx(12.0) and abs(g[1]) == pytest.approx(first_free_m, abs=1e-9)
    # a wall of pedestrians across the whole road at x = 12 at t = 6: the horizon is reduced
    ys = np.linspace(-3.0, 3.0, 11)
    wall = np.repeat(np.column_stack([np.full(11, 12.0), ys])[:, None], 121, axis=1)
    pred = PedestrianPredictions(0.0, 0.05, 0.3, np.arange(11), wall, np.zeros((11, 2)), np.zeros((11, 121, 2, 2)))
    res = GuidancePlanner(load_config(), WorldConfig()).step(RobotState(0.0, 0, 0, 0, 0), pred, PATH, 0.0)
    assert res.stats["attempts"] >= 2 and res.stats["horizon_s"] < 6.0
    assert res.trajectories.count >= 1 and res.trajectories.positions_m.shape[1] == 121


def test_time_limit_stops_sampling():
    cfg = load_config(time_limit_ms=0.001, max_samples=200)
    res = GuidancePlanner(cfg, WorldConfig()).step(RobotState(0.0, 0, 0, 0, 0), headon_predictions(0.0),
                                                   PATH, 0.0)
    assert res.stats["samples"] < 200


def test_reintroduced_nodes_shift_in_time_and_keep_segment_ids():
    planner = GuidancePlanner(load_config(max_samples=40), WorldConfig())
    a = planner.step(RobotState(0.0, 0, 0, 0, 0), headon_predictions(0.0), PATH, 0.0, debug=True)
    b = planner.step(RobotState(0.1, 0, 0, 0, 0), headon_predictions(0.1), PATH, 0.1, debug=True)
    assert b.stats["reintroduced"] == len(a.debug["nodes_xyt"]) - 2
    seg_a = {int(s) for s, k in zip(a.debug["segment_ids"], a.debug["node_kind"]) if k == "connector"}
    seg_b = {int(s) for s, k in zip(b.debug["segment_ids"], b.debug["node_kind"]) if k == "connector"}
    assert seg_a <= seg_b                               # carried over (possibly onto shorter nodes)
    assert set(a.trajectories.ids.tolist()) <= set(b.trajectories.ids.tolist())
    assert b.selected_id == a.selected_id
    # a node kept in place is 0.1 s earlier in the new frame
    old = {tuple(np.round(n[:2], 9)): n[2] for n in a.debug["nodes_xyt"][2:]}
    moved = [(old[tuple(np.round(n[:2], 9))], n[2]) for n in b.debug["nodes_xyt"][2:]
             if tuple(np.round(n[:2], 9)) in old]
    assert moved and all(t_new == pytest.approx(t_old - 0.1) for t_old, t_new in moved)
    # without propagation nothing is carried over and IDs are fresh
    off = GuidancePlanner(load_config(propagation=False), WorldConfig())
    a = off.step(RobotState(0.0, 0, 0, 0, 0), headon_predictions(0.0), PATH, 0.0)
    b = off.step(RobotState(0.1, 0, 0, 0, 0), headon_predictions(0.1), PATH, 0.1)
    assert b.stats["reintroduced"] == 0
    assert not set(a.trajectories.ids.tolist()) & set(b.trajectories.ids.tolist())


def test_node_reaching_time_zero_is_resampled_halfway():
    planner = GuidancePlanner(load_config(), WorldConfig())
    a = planner.step(RobotState(0.0, 0, 0, 0, 0), headon_predictions(0.0), PATH, 0.0, debug=True)
    t_min = a.debug["nodes_xyt"][2:, 2].min()
    # jump past the earliest node's time: it comes back halfway along its trajectory
    re = planner._reintroduce(t_min + 0.01, 6.0)
    assert len(re) == len(a.debug["nodes_xyt"]) - 2
    assert all(xyt[2] >= planner.config.resample_min_time_s for xyt, _ in re)


def test_a_pillar_on_the_centre_line_gives_one_trajectory_on_each_side_and_none_through_it():
    from common.world import clearance_m, parse_obstacles
    pillar = [{"disc": [8.0, 0.0], "radius_m": 0.4}]
    path = ReferencePath(0.0, 6.0, 2.0, np.array([[0.0, 0.0], [25.0, 0.0]]), obstacles=pillar)
    static = parse_obstacles(pillar)
    for seed in range(3):
        planner = GuidancePlanner(load_config(seed=seed), WorldConfig())
        for k in range(3):
            tr = planner.step(RobotState(k * 0.05, 0.1 * k, 0.0, 0.0, 2.0), None, path,
                              k * 0.05).trajectories
        sides = []
        for i in range(tr.count):
            p = tr.positions_m[i]
            sides.append(int(np.sign(p[np.argmin(np.abs(p[:, 0] - 8.0)), 1])))
            assert clearance_m(static, p, 0.325).min() > 0.0, f"seed {seed}: through the pillar"
        assert sorted(sides) == [-1, 1], f"seed {seed}: sides {sides}"
    # without it: one straight trajectory along the centre line
    plain = GuidancePlanner(load_config(seed=0), WorldConfig()).step(
        RobotState(0.0, 0.0, 0.0, 0.0, 2.0), None, PATH, 0.0).trajectories
    assert plain.count == 1 and np.abs(plain.positions_m[0, :, 1]).max() < 0.3


def test_beyond_a_reduced_horizon_along_the_path_when_configured():
    """A wall of pedestrians across the road at x = 12 m at t = 6 s: the horizon is reduced.
    Within it both settings publish the same trajectories; beyond it, `straight` goes on at the
    spline's end velocity, `along_path` along the path (here the x axis) at the trajectory's
    speed, on the road."""
    ys = np.linspace(-3.0, 3.0, 11)
    wall = np.repeat(np.column_stack([np.full(11, 12.0), ys])[:, None], 121, axis=1)
    pred = PedestrianPredictions(0.0, 0.05, 0.3, np.arange(11), wall, np.zeros((11, 2)),
                                 np.zeros((11, 121, 2, 2)))
    start = RobotState(0.0, 0.0, 0.0, 0.3, 1.5)     # heading 0.3 rad off the path
    out = {}
    for beyond in ("straight", "along_path"):
        res = GuidancePlanner(load_config(seed=1, beyond_horizon=beyond), WorldConfig()).step(
            start, pred, PATH, 0.0)
        assert res.stats["horizon_s"] < 6.0 and res.trajectories.count >= 1
        out[beyond] = (res.trajectories, res.stats["horizon_s"])
    (straight, horizon_s), (along, _) = out["straight"], out["along_path"]
    k_end = int(np.floor(horizon_s / straight.dt_s + 1e-9))
    np.testing.assert_allclose(along.positions_m[:, :k_end + 1], straight.positions_m[:, :k_end + 1])
    lateral_max_m = 0.5 * PATH.road_width_m - WorldConfig().robot.radius_m
    assert np.all(np.abs(along.positions_m[:, k_end + 1:, 1]) <= lateral_max_m + 1e-9)
    assert np.allclose(along.velocities_mps[:, k_end + 1:, 1], 0.0)
    speed_end = np.linalg.norm(straight.velocities_mps[:, k_end], axis=1)
    np.testing.assert_allclose(along.velocities_mps[:, k_end + 1:, 0],
                               np.repeat(speed_end[:, None], 120 - k_end, axis=1), atol=1e-9)
    # straight on: constant end velocity, not along the path
    np.testing.assert_allclose(straight.velocities_mps[:, -1], straight.velocities_mps[:, k_end + 1],
                               atol=1e-9)
