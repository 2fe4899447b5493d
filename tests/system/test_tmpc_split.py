"""T-MPC++ over the robot/laptop split (deploy/tmpc-robot.yaml, deploy/tmpc-laptop.yaml) as
two hosts in two network namespaces (tests/system/netns_run.py): the MPCC on the robot selects
among its own planners and those of a worker on each side, the laptop's worker answering across
the link; the run has the outcome of the lockstep simulation's tmpc run (its planners in one
machine's pool), within the demo's 10 % of the task duration: head-on 2, and corridor-12 with
its reacting pedestrians.

Needs root (ip netns); skipped otherwise. Slow: real time."""
from __future__ import annotations

import numpy as np
import pytest

from common.placement import DEPLOY_DIR
from sim.lockstep import run_once
from sim.scenarios import load_scenario
from tests.system.netns_run import SplitRun, have_netns

pytestmark = pytest.mark.skipif(not have_netns(), reason="needs root and ip netns")
SEED = 1
WORKERS = ("mpcc_worker_robot", "mpcc_worker_laptop")


def test_tmpc_workers_on_both_hosts(tmp_path):
    run = SplitRun(tmp_path, "headon-2", SEED, robot_placement=DEPLOY_DIR / "tmpc-robot.yaml",
                   laptop_placement=DEPLOY_DIR / "tmpc-laptop.yaml")
    try:
        assert set(run.robot.services) == {"robot_bridge", "mpcc", "mpcc_worker_robot"}
        assert set(run.laptop.services) == {"predictor", "guidance", "mpcc_worker_laptop"}
        run.start(up_timeout_s=120.0)
        run.wait(lambda: run.observer().done, 60.0, "the end of the run")
        obs = run.observer()
        assert obs.outcome == "success", run.summary()
        assert obs.collision_checks == 0, run.summary()
        mpcc = [d["extra"] for d in run.log["diag"] if d["svc"] == "mpcc"
                and "worker_answered" in d["extra"]]
        last = mpcc[-1]
        planned = last["planned_count"]
        assert planned > 100 and last["ask_tmpc"]["sent"] == planned
        for w in WORKERS:   # both answered nearly always, the laptop's across the link
            assert last["worker_answered"][w] >= 0.8 * planned, last
        assert last["answers_malformed"] == 0 and last["answers_stale"] == 0
        duration_s = obs.duration_s
    finally:
        run.close()
    result, sim = run_once(load_scenario("headon-2"), "tmpc", SEED)
    sim.close()
    sim.planners.close()
    assert result.record.outcome == "success"
    lock_s = result.record.duration_s
    assert abs(duration_s - lock_s) <= 0.10 * lock_s, (duration_s, lock_s)
    print(f"\ntmpc split: success in {duration_s:.2f} s (lockstep {lock_s:.2f} s), workers "
          + ", ".join(f"{w} {last['worker_answered'][w]} answered, {last['worker_late'][w]} late, "
                      f"round trip p50 {last['worker_wait_ms_p50'][w]:.1f} ms" for w in WORKERS)
          + f" of {planned} updates")


def test_tmpc_split_in_the_corridor_with_reacting_pedestrians(tmp_path):
    """corridor-12 (social-force pedestrians and walls, success past x = 25 m) over the same
    split: the mission process steps the pedestrians with the robot's state as the lockstep
    simulation does, so the run has the lockstep run's outcome within 10 % of its duration; the
    pedestrians the judge saw walked and gave way to the robot (they differ from the same
    pedestrians stepped without a robot)."""
    scenario = load_scenario("corridor-12")
    run = SplitRun(tmp_path, "corridor-12", SEED, robot_placement=DEPLOY_DIR / "tmpc-robot.yaml",
                   laptop_placement=DEPLOY_DIR / "tmpc-laptop.yaml")
    try:
        run.start(up_timeout_s=120.0)
        run.wait(lambda: run.observer().done, 60.0, "the end of the run")
        obs = run.observer()
        assert obs.outcome == "success" and obs.collision_checks == 0, run.summary()
        duration_s = obs.duration_s
        recorded = run.log["peds"]
    finally:
        run.close()
    times_s = np.array([r["t"] for r in recorded])
    seen_m = np.array([r["xy"] for r in recorded])
    assert times_s[-1] >= duration_s - 0.2 and seen_m.shape[1] == 12
    walked_m = np.linalg.norm(seen_m[-1] - seen_m[0], axis=1)
    assert walked_m.min() > 10.0, walked_m          # about 1.3 m/s for the whole run
    unaware = scenario.instantiate(SEED)             # the same pedestrians, no robot among them
    gave_way_m = 0.0
    for t, xy in zip(times_s, seen_m):
        unaware.step(t)
        gave_way_m = max(gave_way_m, float(np.max(np.linalg.norm(xy - unaware.positions(t),
                                                                 axis=1))))
    assert gave_way_m > 0.3, gave_way_m
    result, sim = run_once(scenario, "tmpc", SEED)
    sim.close()
    sim.planners.close()
    assert result.record.outcome == "success" and not result.record.collided
    lock_s = result.record.duration_s
    assert abs(duration_s - lock_s) <= 0.10 * lock_s, (duration_s, lock_s)
    print(f"\ntmpc split, corridor-12: success in {duration_s:.2f} s (lockstep {lock_s:.2f} s), "
          f"pedestrians walked {walked_m.min():.1f}-{walked_m.max():.1f} m, gave way up to "
          f"{gave_way_m:.2f} m")


def test_tmpc_secure_split_workers_answer_across_the_tls_link(tmp_path):
    """deploy/secure/tmpc-robot.yaml + tmpc-laptop.yaml: the same split over mutual TLS, each
    worker proving its own identity; the access rules let each answer on its own key, so both
    workers answer, the laptop's across the TLS link."""
    from common.certs import make_certs
    from common.security import IDENTITIES

    certs = str(tmp_path / "certs")
    make_certs(certs, IDENTITIES, sans=("10.213.0.1", "10.213.0.2"))
    run = SplitRun(tmp_path, "headon-2", SEED,
                   robot_placement=DEPLOY_DIR / "secure" / "tmpc-robot.yaml",
                   laptop_placement=DEPLOY_DIR / "secure" / "tmpc-laptop.yaml", certs=certs)
    try:
        assert run.robot.is_secure() and run.laptop.is_secure()
        run.start(up_timeout_s=120.0)
        run.wait(lambda: run.observer().done, 60.0, "the end of the run")
        obs = run.observer()
        assert obs.outcome == "success" and obs.collision_checks == 0, run.summary()
        last = [d["extra"] for d in run.log["diag"] if d["svc"] == "mpcc"
                and "worker_answered" in d["extra"]][-1]
        for w in WORKERS:
            assert last["worker_answered"][w] >= 0.8 * last["planned_count"], last
        print(f"\ntmpc secure split: success in {obs.duration_s:.2f} s, "
              + ", ".join(f"{w} {last['worker_answered'][w]} answered, {last['worker_late'][w]} late"
                          for w in WORKERS) + f" of {last['planned_count']} updates")
    finally:
        run.close()
