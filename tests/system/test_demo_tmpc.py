"""`gmpcc demo --method tmpc`: T-MPC++ in real time with its planners on two Zenoh worker
processes (deploy/tmpc-local.yaml) beside the four services; the run matches the lockstep
simulation's (its planners in a subprocess pool) within the tolerance of the guidance demo
(tests/system/test_demo.py: 10 % of the task duration). Slow: real time."""
from __future__ import annotations

from sim.lockstep import run_once
from sim.scenarios import load_scenario
from tests.system.demo_helpers import read_json, run_gmpcc
from tests.system.test_demo import FOUR, _check_common

WORKERS = ("mpcc_worker_a", "mpcc_worker_b")


def test_demo_tmpc_on_zenoh_workers_matches_lockstep(tmp_path):
    code, out, err = run_gmpcc(tmp_path, "demo", "--method", "tmpc", "--scenario", "random-8",
                               "--seed", "1", "--json", str(tmp_path / "t.json"))
    doc = read_json(tmp_path / "t.json")
    _check_common(code, out, err, doc, services=FOUR + WORKERS)
    assert doc["method"] == "tmpc"
    mpcc = doc["services"]["mpcc"]["extra"]
    planned = mpcc["planned_count"]
    # the controller asked its workers in every update and both answered nearly always
    assert mpcc["ask_tmpc"]["sent"] == planned > 100
    for w in WORKERS:
        assert mpcc["worker_answered"][w] >= 0.8 * planned, mpcc
        # every update counted once its query ended: answered or late (the last ones'
        # queries, sent after their commands, may still be open at the last diagnostics)
        assert (mpcc["worker_answered"][w] + mpcc["worker_late"][w]
                == planned - mpcc["queries_open"]), mpcc
        assert doc["services"][w]["extra"]["answered"] > 0
    assert mpcc["answers_malformed"] == 0 and mpcc["answers_stale"] == 0
    # after the demo, so the lockstep's CPU does not disturb the real-time run
    result, sim = run_once(load_scenario("random-8"), "tmpc", 1)
    sim.close()
    sim.planners.close()
    assert result.record.outcome == "success"
    demo_s, lock_s = doc["task_duration_s"]["mean"], result.record.duration_s
    assert abs(demo_s - lock_s) <= 0.10 * lock_s, (demo_s, lock_s)


def test_demo_tmpc_secure_workers_answer_under_the_access_rules(tmp_path):
    """`gmpcc demo --method tmpc --secure`: TLS only, each worker proving its own identity; the
    access rules let each declare its queryable and answer on its own key (without that rule the
    MPCC got no answer at all: docs/tmpc.md)."""
    code, out, err = run_gmpcc(tmp_path, "demo", "--method", "tmpc", "--secure",
                               "--json", str(tmp_path / "s.json"))
    doc = read_json(tmp_path / "s.json")
    _check_common(code, out, err, doc, services=FOUR + WORKERS)
    mpcc = doc["services"]["mpcc"]["extra"]
    assert all(link.startswith("tls/") for link in mpcc["links"])
    for w in WORKERS:
        assert mpcc["worker_answered"][w] >= 0.8 * mpcc["planned_count"], mpcc
