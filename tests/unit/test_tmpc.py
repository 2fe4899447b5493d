"""T-MPC++ (method `tmpc`): selection with the consistency factor on constructed costs, the
assignment of the K best guidance trajectories, braking when no plan is feasible, the guidance's
consistency fed by the selected plan, and lockstep runs on real solves (in worker processes)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from common.config import ConfigError, WorldConfig
from common.messages import MpccPlan, PedestrianPredictions, ReferencePath, RobotState
from common import keys
from common.runtime.node import Bus, BusContext
from services.mpcc.config import load_config
from services.mpcc.selection import (UNGUIDED_CLASS, Candidate, assign_trajectories, choice_decides,
                                     common_objective, select_choice_first, select_clear_first,
                                     select_guided_first, select_plan)
from services.mpcc.tmpc import PlannerOutcome, Tmpc
from sim.lockstep import run_once
from sim.metrics import SUCCESS
from sim.scenarios import load_scenario

ROAD = ReferencePath(stamp_s=0.0, road_width_m=6.0, v_ref_mps=2.0,
                     waypoints_m=np.array([[0.0, 0.0], [40.0, 0.0]]))


def _cands(*specs):
    return [Candidate(i, cls, feasible, obj) for i, (cls, obj, feasible) in enumerate(specs)]


def test_lowest_feasible_objective_wins():
    c = _cands((3, 10.0, True), (5, 8.0, True), (UNGUIDED_CLASS, 6.0, False))
    assert select_plan(c, None, 0.75).cls == 5          # 6.0 is infeasible
    assert select_plan(c, 7, 0.75).cls == 5             # a class no longer present: no discount


def test_consistency_factor_keeps_the_previous_class():
    c = _cands((3, 10.0, True), (5, 8.0, True))
    assert select_plan(c, 3, 0.75).cls == 3             # 10 * 0.75 = 7.5 < 8
    assert select_plan(c, 3, 0.85).cls == 5             # 8.5 > 8
    assert select_plan(c, 3, 1.0).cls == 5              # factor 1: plain lowest objective
    assert select_plan(c, 5, 0.75).cls == 5
    # the unguided planner is a class too
    u = _cands((UNGUIDED_CLASS, 10.0, True), (4, 7.6, True))
    assert select_plan(u, UNGUIDED_CLASS, 0.75).cls == UNGUIDED_CLASS   # 7.5 < 7.6


def test_none_feasible_or_non_finite_selects_nothing():
    assert select_plan(_cands((3, 1.0, False), (5, 2.0, False)), 3, 0.75) is None
    assert select_plan(_cands((3, math.nan, True), (5, math.inf, True)), None, 0.75) is None
    assert select_plan([], None, 0.75) is None


def test_guidance_objective_prefers_a_feasible_guided_plan_over_a_cheaper_unguided_one():
    # objective 'guidance': guided plans carry J_select, the unguided one its common objective;
    # the unguided plan is cheaper (2.0) but is only the fallback
    c = _cands((3, 10.0, True), (5, 8.0, True), (UNGUIDED_CLASS, 2.0, True))
    assert select_guided_first(c, None, 0.75).cls == 5          # lowest J_select
    assert select_guided_first(c, UNGUIDED_CLASS, 0.75).cls == 5  # 2.0 * 0.75 does not count
    assert select_guided_first(c, 3, 0.75).cls == 3             # 10 * 0.75 = 7.5 < 8
    assert select_guided_first(c, 3, 0.85).cls == 5             # 8.5 > 8
    assert select_plan(c, None, 0.75).cls == UNGUIDED_CLASS      # plain lowest: the unguided one
    # the guidance's best class infeasible: the next-ranked feasible class, not the unguided one
    c = _cands((3, 10.0, True), (5, 8.0, False), (UNGUIDED_CLASS, 2.0, True))
    assert select_guided_first(c, 5, 0.75).cls == 3
    # no guided plan feasible (or a non-finite J_select): the unguided plan
    c = _cands((3, 10.0, False), (5, math.inf, True), (UNGUIDED_CLASS, 2.0, True))
    assert select_guided_first(c, 3, 0.75).cls == UNGUIDED_CLASS
    assert select_guided_first(_cands((3, 1.0, False), (UNGUIDED_CLASS, 2.0, False)), 3, 0.75) is None


def test_the_guidances_choice_wins_when_feasible_and_the_factor_decides_among_the_rest():
    """`follow_guidance_choice`: the guidance's J_select already favours the class selected
    last, so its choice (class 5 here) is not discounted against it a second time; when the
    choice's plan is not feasible the factor keeps the class selected last among the others."""
    c = _cands((3, 10.0, True), (5, 8.0, True), (7, 9.0, True), (UNGUIDED_CLASS, 2.0, True))
    assert select_guided_first(c, 3, 0.75).cls == 3               # 7.5 < 8: sticky twice
    assert select_choice_first(c, 3, 0.75, choice_cls=5).cls == 5  # the guidance's choice
    # the choice infeasible: among the others class 3 by the factor (7.5 < 9), not 7
    c[1].feasible = False
    assert select_choice_first(c, 3, 0.75, choice_cls=5).cls == 3
    assert select_choice_first(c, 7, 0.75, choice_cls=5).cls == 7
    assert select_choice_first(c, None, 1.0, choice_cls=5).cls == 7   # 9 < 10
    # no guided plan feasible: the unguided one; none at all: None
    for x in c[:3]:
        x.feasible = False
    assert select_choice_first(c, 3, 0.75, choice_cls=5).cls == UNGUIDED_CLASS
    c[3].feasible = False
    assert select_choice_first(c, 3, 0.75, choice_cls=5) is None
    # the choice's plan is not clear, another class's is: the clear one (clear-first)
    d = [Candidate(0, 5, True, 8.0, clear=False), Candidate(1, 3, True, 10.0, clear=True)]
    assert select_clear_first(d, 5, 0.75, lambda *a: select_choice_first(*a, choice_cls=5)).cls == 3
    assert load_config().tmpc.follow_guidance_choice is True


def test_the_choice_decides_only_when_its_plan_is_clear_and_then_whatever_else_comes():
    """`choice_decides` on part of the candidates gives the plan the whole selection picks,
    whatever the others are; while the choice's plan is not clear (or not feasible) it gives
    None, since another class's clear plan would win."""
    choice = Candidate(0, 5, True, 8.0, clear=True)
    assert choice_decides([choice], 5) is choice
    choose = lambda cs: select_clear_first(cs, 3, 0.75,  # noqa: E731
                                           lambda *a: select_choice_first(*a, choice_cls=5))
    for rest in ([], [Candidate(1, 3, True, 1.0)], [Candidate(4, UNGUIDED_CLASS, True, 0.1)],
                 [Candidate(1, 3, True, 1.0), Candidate(2, 7, True, 0.5, clear=False)]):
        assert choose([choice, *rest]) is choice
    for cands in ([Candidate(0, 5, True, 8.0, clear=False)], [Candidate(0, 5, False, 8.0)],
                  [Candidate(0, 5, True, float("inf"))], [Candidate(4, UNGUIDED_CLASS, True, 1.0)],
                  [Candidate(0, 3, True, 8.0)]):
        assert choice_decides(cands, 5) is None
    # not clear: another class's clear plan wins, so it could not have been decided
    late = Candidate(1, 3, True, 10.0)
    assert choose([Candidate(0, 5, True, 8.0, clear=False), late]) is late
    assert choice_decides([choice], UNGUIDED_CLASS) is None and choice_decides([choice], None) is None


def test_a_clear_plan_beats_an_escape_of_a_better_ranked_class():
    """An 'escape' (feasible, but the robot already inside a pedestrian's margin) is sent only
    when no candidate's plan is clear, whatever its objective or the consistency factor."""
    def cands(*specs):   # (class, objective, clear)
        return [Candidate(i, cls, True, obj, clear=clear)
                for i, (cls, obj, clear) in enumerate(specs)]

    c = cands((3, 5.0, False), (5, 8.0, True), (UNGUIDED_CLASS, 2.0, True))
    assert select_guided_first(c, 3, 0.75).cls == 3                        # ranked together
    assert select_clear_first(c, 3, 0.75, select_guided_first).cls == 5    # 5 is clear
    # no guided plan clear: the clear unguided plan before the guided escape
    c = cands((3, 5.0, False), (5, 8.0, False), (UNGUIDED_CLASS, 2.0, True))
    assert select_clear_first(c, 3, 0.75, select_guided_first).cls == UNGUIDED_CLASS
    # none clear: the escapes ranked as before
    c = cands((3, 5.0, False), (5, 4.0, False))
    assert select_clear_first(c, 3, 0.75, select_guided_first).cls == 3    # 3.75 < 4
    assert select_clear_first(c, None, 0.75).cls == 5
    assert select_clear_first([], None, 0.75) is None


def test_guidance_objective_is_the_j_select_of_the_class_followed():
    from types import SimpleNamespace
    g = SimpleNamespace(ids=np.array([11, 12, 13]), costs=np.array([4.5, 1.25, 7.0]))
    n = 40

    def outcome(cls, common=3.0, own=9.0):
        return PlannerOutcome(0, cls, "guidance", "ok", np.zeros((n + 1, 5)), np.zeros((n, 2)),
                              own, common, 1.0, 1.0)
    assert Tmpc._objective(outcome(12), g, "guidance") == 1.25
    assert Tmpc._objective(outcome(13), g, "guidance") == 7.0
    assert Tmpc._objective(outcome(99), g, "guidance") == math.inf   # class not in the guidance
    assert Tmpc._objective(outcome(UNGUIDED_CLASS), g, "guidance") == 3.0   # its common objective
    assert Tmpc._objective(outcome(12), g, "common") == 3.0
    assert Tmpc._objective(outcome(12), g, "own") == 9.0


def test_objective_defaults_to_guidance_and_bad_ones_are_refused_naming_the_field():
    assert load_config().tmpc.objective == "guidance"
    assert load_config(tmpc={"objective": "common"}).tmpc.objective == "common"
    with pytest.raises(ConfigError, match="tmpc.objective"):
        load_config(tmpc={"objective": "cheapest"})


def test_assignment_takes_the_k_best_in_rank_order_planner_0_the_guidances_choice():
    ids = np.array([11, 12, 13, 14, 15, 16])
    costs = np.array([5.0, 1.0, 4.0, 2.0, 3.0, 9.0])
    # the 4 best by J_select in rank order (12, 14, 15, 13), whatever each planner followed
    assert assign_trajectories(ids, costs, [-1] * 4, 4) == [1, 3, 4, 2]
    assert assign_trajectories(ids, costs, [16, -1, 13, -1], 4) == [1, 3, 4, 2]
    # fewer trajectories than planners: the rest follow none
    assert assign_trajectories(ids[:2], costs[:2], [-1] * 4, 4) == [1, 0, -1, -1]
    assert load_config().tmpc.assignment == "rank"
    with pytest.raises(ConfigError, match="tmpc.assignment"):
        load_config(tmpc={"assignment": "random"})


def test_assignment_keep_class_keeps_each_planners_class():
    ids = np.array([11, 12, 13, 14, 15, 16])
    costs = np.array([5.0, 1.0, 4.0, 2.0, 3.0, 9.0])
    assert assign_trajectories(ids, costs, [-1] * 4, 4, keep_class=True) == [1, 3, 4, 2]
    # planner 2 followed 13 and planner 0 followed 16 (now 6th): 13 stays with planner 2
    assert assign_trajectories(ids, costs, [16, -1, 13, -1], 4, keep_class=True) == [1, 3, 2, 4]
    assert assign_trajectories(ids[:2], costs[:2], [-1] * 4, 4, keep_class=True) == [1, 0, -1, -1]


def test_common_objective_prefers_the_plan_at_speed_on_the_path():
    w = load_config().weights
    n = 41
    x = np.linspace(0.0, 8.0, n)
    on_path = np.column_stack([x, np.zeros(n), np.zeros(n), np.full(n, 2.0), x])
    aside = on_path.copy()
    aside[:, 1] = 1.0
    slow = on_path.copy()
    slow[:, 3] = 1.0
    u = np.zeros((n - 1, 2))
    from common.geometry import Polyline
    ref = Polyline(ROAD.waypoints_m)
    j = [common_objective(s, u, ref, 2.0, w) for s in (on_path, aside, slow)]
    assert j[0] == pytest.approx(0.0)
    assert j[1] == pytest.approx(w.contour * n)
    assert j[2] == pytest.approx(w.velocity * n)


def test_config_refuses_no_planner_at_all():
    with pytest.raises(ConfigError, match="tmpc.guided_planners"):
        load_config(tmpc={"guided_planners": 0, "unguided": False})


def _empty(t_s):
    return PedestrianPredictions(stamp_s=t_s, dt_s=0.05, radius_m=0.3, ids=np.zeros(0, np.int64),
                                 positions_m=np.zeros((0, 41, 2)), velocities_mps=np.zeros((0, 2)),
                                 covariances_m2=np.zeros((0, 41, 2, 2)))


def test_none_feasible_brakes_along_the_last_selected_plan():
    world = WorldConfig()
    tm = Tmpc(load_config(planner="tmpc", tmpc={"guided_planners": 1, "workers": 0}), world)
    try:
        state = RobotState(stamp_s=0.0, x_m=0.0, y_m=0.0, heading_rad=0.0, v_mps=1.5)
        first = tm.step(state, _empty(0.0), ROAD, None, 0.0)
        assert first.status == "ok" and first.method == "lmpcc"   # no guidance: the unguided plan
        n = tm.N

        def infeasible(pb, decided=None):
            return [PlannerOutcome(i, UNGUIDED_CLASS, "lmpcc", "braking:infeasible",
                                   np.zeros((n + 1, 5)), np.zeros((n, 2)), 1.0, 1.0, 1.0, 1.0)
                    for i in range(2)]
        tm.pool.solve = infeasible
        state = RobotState(stamp_s=0.05, x_m=0.075, y_m=0.0, heading_rad=0.0, v_mps=1.5)
        r = tm.step(state, _empty(0.05), ROAD, None, 0.05)
        brake = world.robot.brake_accel_mps2
        assert r.status == "braking:none-feasible"
        assert r.command.accel_mps2 == pytest.approx(brake)
        assert r.command.v_mps == pytest.approx(1.5 + brake * tm.h)
        v = r.plan.states[:, 3]
        assert np.all(np.diff(v) <= 1e-9) and v[-1] == pytest.approx(max(1.5 + brake * n * tm.h, 0.0))
        assert np.all(np.isfinite(r.plan.states)) and r.plan.guidance_id == -1
    finally:
        tm.close()


def test_without_guidance_the_last_selected_guided_planner_goes_on_as_lmpcc():
    from services.mpcc.tmpc import CONTINUE
    for keep in (True, False):
        tm = Tmpc(load_config(planner="tmpc", tmpc={"guided_planners": 2, "workers": 0,
                                                     "continue_without_guidance": keep}),
                  WorldConfig())
        try:
            seen = []
            solve = tm.pool.solve
            tm.pool.solve = lambda pb, decided=None: (seen.append(dict(pb.assignment)), solve(pb))[1]
            tm._sel.planner, tm._sel.cls = 1, 7      # guided planner 1's plan (class 7) was sent
            state = RobotState(stamp_s=0.0, x_m=0.0, y_m=0.0, heading_rad=0.0, v_mps=1.5)
            r = tm.step(state, _empty(0.0), ROAD, None, 0.0)     # no guidance at all
            assert r.status == "ok" and r.method == "lmpcc" and r.plan.guidance_id == -1
            if keep:
                # real solves of planner 1 (without guidance) and of the unguided planner 2
                assert seen == [{1: CONTINUE}] and r.extra["planners"] == 2
                assert r.extra["feasible"] == 2 and r.extra["selected_planner"] in (1, 2)
            else:
                assert seen == [{}] and r.extra["planners"] == 1
                assert r.extra["selected_planner"] == 2
        finally:
            tm.close()


def test_guidance_consistency_sees_the_selected_plan():
    from services.guidance.node import build_node
    node = build_node(consistency_from_plan=True)
    seen = []
    node.planner.follow_class = seen.append
    bus = Bus()
    ctx = BusContext(node, bus)
    bus.publish(keys.MPCC_PLAN, MpccPlan(stamp_s=0.0, dt_s=0.05, method="guidance", status="ok",
                                      states=np.zeros((41, 5)), inputs=np.zeros((40, 2)), guidance_id=7))
    bus.publish(keys.ROBOT_STATE, RobotState(stamp_s=0.0, x_m=0.0, y_m=0.0, heading_rad=0.0, v_mps=1.0))
    bus.publish(keys.PATH_REFERENCE, ROAD)
    ctx.tick(0.0)
    assert seen == [7]
    assert node.last_result is not None and node.last_result.trajectories.count >= 1
    # the plain guidance node has no such input
    assert "plan" not in {i.name for i in build_node().inputs}


def test_follow_class_sets_the_previous_selection():
    from services.guidance.node import build_node
    planner = build_node().planner
    planner.follow_class(9)
    assert planner._previous_selected_id == 9
    planner.follow_class(-1)            # no guided plan selected: the own selection stays
    assert planner._previous_selected_id == 9


@pytest.fixture(scope="module")
def headon():
    return load_scenario("headon-2")


def test_lockstep_tmpc_headon_no_collision_in_worker_processes(headon):
    result, sim = run_once(headon, "tmpc", 0)
    try:
        rec = result.record
        assert rec.outcome == SUCCESS and not rec.collided and rec.collision_steps == 0
        assert rec.min_clearance_m > 0.0
        mpcc = sim.nodes["mpcc"].core
        assert isinstance(mpcc, Tmpc) and mpcc.pool.workers and mpcc.pool.lost == 0
        ticks = result.compute_ms["mpcc"].size
        # every tick solved the unguided planner and at least one guided one
        assert result.compute_ms["mpcc_solve"].size >= 2 * ticks
    finally:
        sim.close()
    # the same run with every planner in this process: the same motion (parallel changes nothing)
    seq, sim2 = run_once(headon, "tmpc", 0, overrides={"mpcc": {"tmpc": {"workers": 0}}})
    sim2.close()
    assert seq.record.duration_s == rec.duration_s
    assert seq.record.min_clearance_m == pytest.approx(rec.min_clearance_m, abs=1e-9)


def test_a_killed_worker_is_dropped_and_the_others_still_decide():
    tm = Tmpc(load_config(planner="tmpc", tmpc={"guided_planners": 1, "workers": 1}), WorldConfig())
    try:
        worker = tm.pool.workers[0]
        assert tm.pool.local.indices and worker.indices     # one planner here, one there
        state = RobotState(stamp_s=0.0, x_m=0.0, y_m=0.0, heading_rad=0.0, v_mps=1.5)
        assert tm.step(state, _empty(0.0), ROAD, None, 0.0).extra["workers_lost"] == 0
        worker.proc.kill()          # the worker process this test started (by its Popen)
        worker.proc.wait()
        for k in range(1, 4):
            t = 0.05 * k
            state = RobotState(stamp_s=t, x_m=1.5 * t, y_m=0.0, heading_rad=0.0, v_mps=1.5)
            r = tm.step(state, _empty(t), ROAD, None, t)
            assert r.extra["workers_lost"] == 1
            assert r.status == "ok" and np.all(np.isfinite(r.plan.states))
    finally:
        tm.close()


# corridor-12 seed 39 reaches the turned-back robot only with the settings it was found with:
# with the defaults since 2026-12-23 (contour_guidance 0.15, the guidance's discs growing) the run
# succeeds with or without the guard against driving back, so it is pinned to the former ones
FORMER_SETTINGS = {"mpcc": {"weights": {"contour_guidance": 0.5}},
                   "guidance": {"clearance_growth_mps": 0.0}}


# the selection of before 2026-12-24 (docs/tmpc.md, "The guidance's choice first"), under which
# random-8 seed 180 and random-16 seed 18 were found; each is run with it and with the default
STICKY = {"mpcc": {"tmpc": {"follow_guidance_choice": False, "assignment": "keep_class"}}}


@pytest.mark.parametrize("scenario, seed, overrides",
                         [("random-16", 18, None), ("random-16", 18, STICKY),
                          ("corridor-12", 39, {**FORMER_SETTINGS,
                                               "mpcc": {**FORMER_SETTINGS["mpcc"], **STICKY["mpcc"]}}),
                          ("random-8", 180, None), ("random-8", 180, STICKY)],
                         ids=["random16-seed18-common-objective", "random16-seed18-sticky",
                              "corridor12-seed39-drove-back", "random8-seed180-escape-over-clear",
                              "random8-seed180-sticky"])
def test_lockstep_tmpc_runs_that_failed_before_are_safe(scenario, seed, overrides):
    """random-16 seed 18: with objective 'common' the unguided plan won almost every update and
    the robot, driving as LMPCC, was hit (docs/tmpc.md); ranked by J_select, with the selected
    guided planner going on while the guidance is lost, it passes (Guidance-MPCC does).
    corridor-12 seed 39: stopped among pedestrians, the guided plan swerved the robot round until
    it faced back down the corridor, and from then on every plan drove back along the wall (each
    guidance trajectory leading forward) until the time limit (docs/faults.md).
    random-8 seed 180: the guidance's best class won with 'escape' plans through a pedestrian
    (-0.176 m) while other classes' plans were clear (docs/tmpc.md)."""
    result, sim = run_once(load_scenario(scenario), "tmpc", seed, overrides=overrides)
    sim.close()
    rec = result.record
    assert rec.outcome == SUCCESS and not rec.collided and rec.collision_steps == 0
    assert rec.min_clearance_m > 0.0


def _choices_not_sent(monkeypatch, overrides) -> tuple[int, int]:
    """(updates in which the guidance's own choice had a clear feasible plan, those of them in
    which another plan was sent) over random-16 seed 4 up to 8 s, a lockstep run with real solves."""
    import services.mpcc.tmpc as tmpc_mod
    guidance_choice, counts = [None], [0, 0]
    usable, select_clear = Tmpc._usable_guidance, tmpc_mod.select_clear_first

    def usable_logged(self, guidance, now_s):
        g = usable(self, guidance, now_s)
        guidance_choice[0] = int(g.ids[g.selected]) if g is not None else None
        return g

    def select_logged(cands, previous_cls, factor, select):
        best = select_clear(cands, previous_cls, factor, select)
        if any(c.cls == guidance_choice[0] and c.feasible and c.clear for c in cands):
            counts[0] += 1
            counts[1] += best.cls != guidance_choice[0]
        return best
    monkeypatch.setattr(Tmpc, "_usable_guidance", usable_logged)
    monkeypatch.setattr(tmpc_mod, "select_clear_first", select_logged)
    _, sim = run_once(load_scenario("random-16"), "tmpc", 4, stop_at_s=8.0,
                      overrides={"mpcc": {"tmpc": {"workers": 0, **overrides}}})
    sim.close()
    return counts[0], counts[1]


def test_lockstep_tmpc_sends_the_guidances_choice_whenever_its_plan_is_clear(monkeypatch):
    """The default (`follow_guidance_choice`) sends the plan of the guidance's choice in every
    update where it is feasible and clear; the sticky selection of before sent another class's
    plan in some of them (its second consistency discount), so the count can fail."""
    usable, others = _choices_not_sent(monkeypatch, {})
    print(f"default: the choice clear in {usable} updates, another plan sent in {others}")
    assert usable > 50 and others == 0, (usable, others)
    usable, others = _choices_not_sent(monkeypatch, STICKY["mpcc"]["tmpc"])
    print(f"sticky: the choice clear in {usable} updates, another plan sent in {others}")
    assert usable > 50 and others > 0, (usable, others)


def test_planners_turning_to_the_path_turn_the_robot_at_rest():
    # every planner refuses to plan from rest facing back down the path (core.py): the braking
    # plan turns the robot in place towards the path's direction instead of holding it there
    world = WorldConfig()
    tm = Tmpc(load_config(planner="tmpc", tmpc={"guided_planners": 1, "workers": 0}), world)
    try:
        state = RobotState(stamp_s=0.0, x_m=10.0, y_m=-2.0, heading_rad=math.pi - 0.3, v_mps=0.0)
        r = tm.step(state, _empty(0.0), ROAD, None, 0.0)
        assert r.status == "braking:turning"
        assert r.command.v_mps == 0.0
        assert r.command.omega_radps == pytest.approx(-world.robot.omega_max_radps)   # the short way
        states = r.plan.states
        assert np.allclose(states[:, :2], [10.0, -2.0], atol=1e-9)    # no new ground covered
        assert math.cos(states[-1, 2]) > math.cos(states[0, 2])
        # an infeasible answer of every planner: braking without a turn (the old fallback)
        n = tm.N
        tm.pool.solve = lambda pb, decided=None: [PlannerOutcome(i, UNGUIDED_CLASS, "lmpcc", "braking:infeasible",
                                                   np.zeros((n + 1, 5)), np.zeros((n, 2)),
                                                   1.0, 1.0, 1.0, 1.0) for i in range(2)]
        r = tm.step(RobotState(stamp_s=0.05, x_m=10.0, y_m=-2.0, heading_rad=math.pi - 0.3,
                               v_mps=0.0), _empty(0.05), ROAD, None, 0.05)
        assert r.status == "braking:none-feasible" and r.command.omega_radps == 0.0
    finally:
        tm.close()
