"""Degradation with real processes: each test runs headon-2 on the robot/laptop split (two
network namespaces, tests/system/netns_run.py), injects one fault mid-run, and measures from the
recorded message streams how long the system took to notice it and to reach its safe state.
docs/faults.md holds the figures; reproduce them with

    GMPCC_FAULTS_REPORT=/tmp/faults.jsonl python -m pytest -s tests/system/test_faults.py

(each test prints a FAULT line and, with GMPCC_FAULTS_REPORT set, appends it as JSON).

Times are wall-clock stamps of one machine: the fault's instant as this process sent the signal
(or cut the link), the stamps of robot/state (the bridge's clock), of mpcc/plan (the MPCC's) and
the mission's receive times of liveliness changes.
"""
from __future__ import annotations

import re
import signal
import time

import pytest

from common.config import WorldConfig
from services.mpcc.config import load_config as load_mpcc_config
from services.robot_bridge.config import load_config as load_bridge_config
from tests.system.netns_run import SplitRun, have_netns, report

pytestmark = pytest.mark.skipif(not have_netns(), reason="needs root and ip netns")

SEED = 1                 # as tests/system/test_two_hosts.py
UP_TIMEOUT_S = 60.0      # four fresh interpreters on a loaded 2-core machine
RESTART_TIMEOUT_S = 30.0
RUN_TIMEOUT_S = 60.0
# where faults strike: "approach" while the robot drives at the pedestrians (they meet near
# x = 8 m), "past" once it has passed them (a robot stopped or slowed on purpose in front of
# pedestrians who never react would be walked into, which says nothing about the fault)
X_APPROACH_M = 3.0
X_PAST_M = 11.0
SLACK_S = 0.1            # scheduling slack of a loaded machine on top of a designed bound


def _report(fault: str, **figures) -> None:
    report("FAULT", fault=fault, **figures)


@pytest.fixture
def split_run(tmp_path):
    runs = []

    def make(**options) -> SplitRun:
        run = SplitRun(tmp_path, "headon-2", SEED, options=options or None)
        runs.append(run)
        return run

    yield make
    for run in runs:
        run.close()     # every process by PID (SIGCONT first), then the namespaces


def _mpcc_config(run: SplitRun):
    return load_mpcc_config(None, **run.robot.services["mpcc"].options)


def _reach(run: SplitRun, x_m: float, method: str | None = "guidance") -> dict:
    """Wait until the robot is past x_m (and the MPCC follows `method`); its last state."""
    def cond():
        s = run.last_state()
        plans = run.log["plan"]
        return (s is not None and s["x"] >= x_m
                and (method is None or (plans and plans[-1]["m"] == method)) and s)
    return run.wait(cond, RUN_TIMEOUT_S, f"robot past x = {x_m} m following {method}")


def _gone(run: SplitRun, svc: str, after_s: float) -> dict:
    return run.wait(lambda: run.first("alive", after_s, lambda e: e["svc"] == svc and not e["alive"],
                                      key="rx"), 10.0, f"{svc}'s liveliness token gone")


def _others_untouched(run: SplitRun, pids: dict, but: str) -> None:
    for name, pid in pids.items():
        if name != but:
            assert run.procs[name].pid == pid and run.procs[name].poll() is None, name


def test_guidance_killed_mpcc_falls_back_to_lmpcc_and_guidance_restarts(split_run):
    run = split_run()
    run.start(UP_TIMEOUT_S)
    age_limit_s = _mpcc_config(run).guidance_max_age_s
    _reach(run, X_APPROACH_M)
    pids = {n: p.pid for n, p in run.procs.items()}
    t_kill = run.kill("guidance")

    lmpcc = run.wait(lambda: run.first("plan", t_kill, lambda p: p["m"] == "lmpcc"), 5.0,
                     "an LMPCC plan")
    last_guid = max(g["t"] for g in run.log["guid"] if g["t"] <= t_kill)   # as in the SIGSTOP test
    gone = _gone(run, "guidance", t_kill)
    detect_s = lmpcc["t"] - t_kill
    # every plan from then on is LMPCC on the reference path, until guidance is back
    t_restart = time.time()
    run.start_service("guidance")
    back = run.wait(lambda: run.first("plan", t_restart, lambda p: p["m"] == "guidance"),
                    RESTART_TIMEOUT_S, "guidance followed again after the restart")
    between = [p for p in run.log["plan"] if lmpcc["t"] <= p["t"] < t_restart]
    assert all(p["m"] == "lmpcc" for p in between)
    _others_untouched(run, pids, "guidance")
    run.wait(lambda: run.observer().done, RUN_TIMEOUT_S, "the end of the run")
    obs = run.observer()
    _report("guidance killed", x_m=run.log.after("state", t_kill - 0.05)[0]["x"],
            liveliness_gone_s=gone["rx"] - t_kill, lmpcc_after_kill_s=detect_s,
            lmpcc_after_last_guidance_s=lmpcc["t"] - last_guid, guidance_age_limit_s=age_limit_s,
            guidance_back_after_restart_s=back["t"] - t_restart, outcome=obs.outcome,
            duration_s=obs.duration_s, min_clearance_m=float(obs.min_clearance_m))
    assert detect_s <= 0.5, f"LMPCC only {detect_s:.3f} s after the kill"
    assert obs.outcome == "success", run.summary()


def test_mpcc_killed_bridge_stops_robot_and_holds_until_commands_resume(split_run):
    run = split_run()
    run.start(UP_TIMEOUT_S)
    bridge = load_bridge_config()
    brake_mps2 = abs(WorldConfig().robot.brake_accel_mps2)
    s_kill = _reach(run, X_PAST_M)
    pids = {n: p.pid for n, p in run.procs.items()}
    t_kill = run.kill("mpcc")

    braking = run.wait(lambda: run.first("state", t_kill, lambda s: s["wd"]), 5.0,
                       "the watchdog braking")
    rest = run.wait(lambda: run.first("state", t_kill, lambda s: s["wd"] and s["v"] <= 1e-6),
                    5.0, "the robot at rest")
    stop_s = rest["t"] - t_kill
    bound_s = bridge.cmd_timeout_s + braking["v"] / brake_mps2
    # at rest and staying so: 1.5 s of states, all at v = 0 in the same place
    run.wait(lambda: run.last_state()["t"] >= rest["t"] + 1.5, 10.0, "1.5 s at rest")
    t_restart = time.time()
    run.start_service("mpcc")
    first_cmd = run.wait(lambda: run.first("cmd", t_restart, lambda c: True), RESTART_TIMEOUT_S,
                         "a command from the restarted MPCC")
    moving = run.wait(lambda: run.first("state", first_cmd["t"], lambda s: s["v"] >= 0.5),
                      10.0, "the robot moving again")
    held = [s for s in run.log["state"] if rest["t"] <= s["t"] < first_cmd["t"]]
    _others_untouched(run, pids, "mpcc")
    _report("mpcc killed", x_m=s_kill["x"], v_at_kill_mps=s_kill["v"],
            watchdog_after_kill_s=braking["t"] - t_kill, v_at_watchdog_mps=braking["v"],
            at_rest_after_kill_s=stop_s, bound_s=bound_s, held_at_rest_s=held[-1]["t"] - held[0]["t"],
            first_command_after_restart_s=first_cmd["t"] - t_restart,
            moving_after_first_command_s=moving["t"] - first_cmd["t"])
    assert stop_s <= bound_s + SLACK_S, f"at rest {stop_s:.3f} s after the kill, bound {bound_s:.3f} s"
    assert all(s["v"] <= 1e-6 for s in held)
    assert max(s["x"] for s in held) - min(s["x"] for s in held) < 1e-6
    assert held[-1]["t"] - held[0]["t"] >= 1.4


def test_predictor_killed_robot_slows_down_and_recovers(split_run):
    run = split_run()
    run.start(UP_TIMEOUT_S)
    cfg = _mpcc_config(run)
    cap = cfg.unknown_speed_mps
    accel_min = abs(WorldConfig().robot.accel_min_mps2)
    s_kill = _reach(run, X_PAST_M)
    pids = {n: p.pid for n, p in run.procs.items()}
    last_pred = run.log["pred"][-1]["t"]
    t_kill = run.kill("predictor")

    unknown = run.wait(lambda: run.first("plan", t_kill, lambda p: p["vend"] <= cap + 1e-3),
                       5.0, "a plan capped at the unknown-pedestrians speed")
    slow = run.wait(lambda: run.first("state", t_kill, lambda s: s["v"] <= cap + 0.02), 10.0,
                    "the robot at the reduced speed")
    run.wait(lambda: run.last_state()["t"] >= slow["t"] + 1.0, 10.0, "1 s at reduced speed")
    t_restart = time.time()
    run.start_service("predictor")
    back = run.wait(lambda: run.first("pred", t_restart, lambda p: True), RESTART_TIMEOUT_S,
                    "predictions from the restarted predictor")
    # it publishes only once detections reach it, so its first message already has the tracks
    # (before, an empty first message lifted the cap for a tick: docs/faults.md)
    fresh = run.wait(lambda: run.first("pred", t_restart, lambda p: p["n"] > 0), 10.0,
                     "tracked pedestrians from the restarted predictor")
    assert back["n"] > 0, "the restarted predictor claimed an empty road"
    recovered = run.wait(lambda: run.first("plan", fresh["t"], lambda p: p["vend"] > cap + 0.5),
                         10.0, "plans at full speed again")
    faster = run.wait(lambda: run.first("state", fresh["t"], lambda s: s["v"] >= cap + 0.5), 10.0,
                      "the robot faster again")
    slow_phase = [s for s in run.log["state"] if slow["t"] <= s["t"] < back["t"]]
    # the fastest planned speed between the restart and the first tracks: the cap must hold
    before_tracks = [p["vend"] for p in run.log["plan"] if t_restart <= p["t"] < fresh["t"]]
    diag_unknown = any(d["svc"] == "mpcc" and d["extra"].get("peds_unknown")
                       for d in run.log["diag"] if d["t"] > t_kill)
    _others_untouched(run, pids, "predictor")
    _report("predictor killed", x_m=s_kill["x"], v_at_kill_mps=s_kill["v"],
            capped_plan_after_kill_s=unknown["t"] - t_kill,
            capped_plan_after_last_prediction_s=unknown["t"] - last_pred,
            predictions_age_limit_s=cfg.predictions_max_age_s, reduced_speed_mps=cap,
            reduced_after_kill_s=slow["t"] - t_kill,
            predictions_after_restart_s=back["t"] - t_restart,
            tracks_after_restart_s=fresh["t"] - t_restart,
            max_plan_speed_before_tracks_mps=max(before_tracks, default=float("nan")),
            max_state_speed_slow_phase_mps=max(s["v"] for s in slow_phase),
            full_speed_plan_after_predictions_s=recovered["t"] - fresh["t"],
            faster_after_predictions_s=faster["t"] - fresh["t"])
    assert unknown["t"] - last_pred <= cfg.predictions_max_age_s + 0.05 + SLACK_S
    assert slow["t"] - t_kill <= cfg.predictions_max_age_s + (s_kill["v"] - cap) / accel_min + 2 * SLACK_S + 0.3
    assert max(s["v"] for s in slow_phase) <= cap + 0.02
    assert all(v <= cap + 1e-3 for v in before_tracks)
    assert diag_unknown


def _connect_retry_max_s(run: SplitRun) -> float:
    """The longest connect retry period of the split's Zenoh config (period_max_ms)."""
    text = open(run.robot.resolve(run.robot.zenoh_config)).read()
    m = re.search(r"period_max_ms:\s*(\d+)", text)
    assert m, "no connect retry period_max_ms in the split's Zenoh config"
    return int(m.group(1)) / 1000.0


def test_link_cut_for_3_s_robot_safe_and_run_resumes(split_run):
    """The design's bounds (docs/faults.md): LMPCC within the guidance age limit of the last
    trajectory and within 0.5 s of the cut; the reduced speed within the predictions' age limit
    plus the deceleration from the speed at the cut; the laptop's liveliness gone after its
    lease; after the restore, predictions, guidance and liveliness back within the longest
    connect retry period plus one period of each stage, nothing restarted; no collision."""
    run = split_run()
    run.start(UP_TIMEOUT_S)
    cfg = _mpcc_config(run)
    cap = cfg.unknown_speed_mps
    accel_min = abs(WorldConfig().robot.accel_min_mps2)
    lease_s = max(run.laptop.lease_for(s) for s in ("guidance", "predictor")) / 1000.0
    retry_s = _connect_retry_max_s(run)
    period_s = {n: 1.0 / p.services[n].rate_hz for p in (run.robot, run.laptop) for n in p.services}
    s_cut = _reach(run, X_APPROACH_M)
    pids = {n: p.pid for n, p in run.procs.items()}
    t_cut = run.net.cut()

    lmpcc = run.wait(lambda: run.first("plan", t_cut, lambda p: p["m"] == "lmpcc"), 5.0,
                     "an LMPCC plan")
    last_guid = max(g["t"] for g in run.log["guid"] if g["t"] <= t_cut)
    slow = run.wait(lambda: run.first("state", t_cut, lambda s: s["v"] <= cap + 0.02), 5.0,
                    "the robot at the reduced speed")
    gone = [_gone(run, svc, t_cut) for svc in ("guidance", "predictor")]
    run.wait(lambda: time.time() >= t_cut + 3.0, 10.0, "3 s of cut link")
    t_restore = run.net.restore()
    pred_back = run.wait(lambda: run.first("pred", t_restore, lambda p: True, key="rx"), 15.0,
                         "predictions across the link again")
    guid_back = run.wait(lambda: run.first("plan", t_restore, lambda p: p["m"] == "guidance"),
                         15.0, "guidance followed again")

    def alive_again():
        found = [run.first("alive", t_restore, lambda e, s=s: e["svc"] == s and e["alive"],
                           key="rx") for s in ("guidance", "predictor")]
        return found if all(found) else None
    alive_back = run.wait(alive_again, 15.0, "the laptop's services alive again")
    run.wait(lambda: run.observer().done, RUN_TIMEOUT_S, "the end of the run")
    obs = run.observer()
    _others_untouched(run, pids, "")
    figures = dict(
        lmpcc_after_cut_s=lmpcc["t"] - t_cut, lmpcc_after_last_guidance_s=lmpcc["t"] - last_guid,
        reduced_after_cut_s=slow["t"] - t_cut,
        liveliness_gone_after_cut_s=max(g["rx"] for g in gone) - t_cut,
        predictions_after_restore_s=pred_back["rx"] - t_restore,
        guidance_after_restore_s=guid_back["t"] - t_restore,
        alive_after_restore_s=max(a["rx"] for a in alive_back) - t_restore)
    _report("link cut 3 s", x_m=s_cut["x"], v_at_cut_mps=s_cut["v"], **figures,
            outcome=obs.outcome, duration_s=obs.duration_s,
            min_clearance_m=float(obs.min_clearance_m))
    bounds = dict(
        lmpcc_after_cut_s=0.5,
        lmpcc_after_last_guidance_s=cfg.guidance_max_age_s + 0.05 + SLACK_S,
        reduced_after_cut_s=(cfg.predictions_max_age_s + (s_cut["v"] - cap) / accel_min
                             + 2 * SLACK_S + 0.3),   # as the predictor-kill test
        liveliness_gone_after_cut_s=lease_s + 2 * SLACK_S,
        predictions_after_restore_s=retry_s + period_s["predictor"] + 2 * SLACK_S,
        guidance_after_restore_s=(retry_s + period_s["predictor"] + period_s["guidance"]
                                  + period_s["mpcc"] + 2 * SLACK_S),
        alive_after_restore_s=retry_s + 2 * SLACK_S)
    over = {k: (round(figures[k], 3), round(b, 3)) for k, b in bounds.items() if figures[k] > b}
    assert not over, f"over the design's bounds (measured, bound): {over}; {run.summary()}"
    assert obs.outcome == "success", run.summary()
    assert obs.collision_checks == 0, f"collision at t={obs.first_collision_s}: {run.summary()}"


def test_guidance_frozen_is_handled_like_a_dead_one(split_run):
    run = split_run()
    run.start(UP_TIMEOUT_S)
    age_limit_s = _mpcc_config(run).guidance_max_age_s
    s_stop = _reach(run, X_APPROACH_M)
    t_stop = run.signal("guidance", signal.SIGSTOP)

    lmpcc = run.wait(lambda: run.first("plan", t_stop, lambda p: p["m"] == "lmpcc"), 5.0,
                     "an LMPCC plan")
    # the last trajectories published before the stop, read only now: one published just before
    # it may still have been on its way when the signal was sent
    last_guid = max(g["t"] for g in run.log["guid"] if g["t"] <= t_stop)
    gone = _gone(run, "guidance", t_stop)      # only after its lease: it cannot say it is gone
    t_cont = run.signal("guidance", signal.SIGCONT)
    back = run.wait(lambda: run.first("plan", t_cont, lambda p: p["m"] == "guidance"), 10.0,
                    "guidance followed again after SIGCONT")
    codes = run.group.stop(["guidance"])       # and stopped properly: SIGTERM, a clean exit
    _report("guidance frozen (SIGSTOP)", x_m=s_stop["x"], lmpcc_after_stop_s=lmpcc["t"] - t_stop,
            lmpcc_after_last_guidance_s=lmpcc["t"] - last_guid, guidance_age_limit_s=age_limit_s,
            liveliness_gone_after_stop_s=gone["rx"] - t_stop,
            guidance_back_after_sigcont_s=back["t"] - t_cont, exit_code_after_sigterm=codes["guidance"])
    assert lmpcc["t"] - last_guid <= age_limit_s + 0.05 + SLACK_S
    assert lmpcc["t"] - t_stop <= 0.5
    assert codes["guidance"] == 0
