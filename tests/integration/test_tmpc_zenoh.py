"""T-MPC's planners on Zenoh workers (`gmpcc service mpcc_worker` processes, real Zenoh on
loopback, real CasADi solves): the selecting controller is the lockstep simulation's MPCC node
(its pipeline: bridge, predictor, guidance), whose problems go to the worker processes through
the test's own session (common/runtime/queries.py), so the controller's every tick is seen.

- a worker that misses every deadline is dropped in each update without blocking the
  controller: a command for every tick, no tick waits for its answer, its late answers are
  never used (its planner never among the outcomes);
- a killed worker does not stop the controller: commands keep coming, the other worker's
  planners still decide;
- with every answer in time the motion is the lockstep simulation's (subprocess pool) exactly.
"""
from __future__ import annotations

import json
import signal
import subprocess
import time

import numpy as np
import pytest

from common.runtime.client import Client
from common.runtime.node import BusContext
from orchestration.processes import ServiceGroup, fresh_namespace, loopback_mesh
from sim.lockstep import LockstepSim, run_once
from sim.scenarios import load_scenario
from tests.conftest import ROOT, gmpcc_cmd, wait_until

SLOW = "tests.integration.nodes:slow_mpcc_worker"


def _workers(tmp_path, workers: dict, controller_port_ep: str):
    """Worker processes {name: (planners, factory or None, extra options)}."""
    names = list(workers)
    specs = loopback_mesh(names, options={n: {"planners": p, **o} for n, (p, _f, o) in workers.items()},
                          factories={n: "mpcc_worker" if f is None else f
                                     for n, (_p, f, _o) in workers.items()},
                          extra_connect=(controller_port_ep,))
    return ServiceGroup(specs, fresh_namespace("tmpcw"), tmp_path / "logs")


def _controller_sim(names, deadline_s: float, scenario: str = "headon-2", tmpc=None) -> LockstepSim:
    overrides = {"mpcc": {"planner": "tmpc", "tmpc": {
        "remote_workers": list(names), "remote_deadline_s": deadline_s, **(tmpc or {})}}}
    return LockstepSim(load_scenario(scenario), "tmpc", overrides=overrides)


class _Run:
    """The lockstep simulation with the MPCC node's asks on the client's session, every tick
    of the MPCC node timed and its pool's outcomes kept."""

    def __init__(self, sim: LockstepSim, client: Client, monkeypatch, on_tick=None):
        self.sim = sim
        self.node = sim.nodes["mpcc"]
        queries = client.queries(self.node, "mpcc")
        monkeypatch.setattr(BusContext, "ask", lambda _ctx, name, msg, t: queries.ask(name, msg, t),
                            raising=False)
        self.tick_s: list[float] = []
        self.finish_s: list[float] = []     # of each tick, the work after its command
        self.outcomes: list[set] = []
        tick, pool = self.node.tick, self.node.core.pool
        solve, finish = pool.solve, pool.finish

        def timed_tick(ctx):
            if on_tick is not None:
                on_tick(len(self.tick_s))
            t0 = time.perf_counter()
            tick(ctx)
            self.tick_s.append(time.perf_counter() - t0)

        def kept_solve(pb, decided=None):
            out = solve(pb, decided)
            self.outcomes.append({o.planner for o in out})
            self.finish_s.append(0.0)
            return out

        def timed_finish():
            t0 = time.perf_counter()
            finish()
            if self.finish_s:
                self.finish_s[-1] += time.perf_counter() - t0

        self.node.tick = timed_tick
        pool.solve = kept_solve
        pool.finish = timed_finish

    def command_s(self) -> np.ndarray:
        """Of each tick, the time until its command was out (the tick less the work after it)."""
        return np.array(self.tick_s) - np.array(self.finish_s)

    def commands_every_tick(self) -> None:
        c = self.node.counts
        assert c["planned"] > 0
        assert c["planned"] == c["ticks"] - c["no_state"] - c["no_path"], c


def _wait_alive(client: Client, names, timeout_s: float = 180.0) -> None:
    watch = client.liveliness()
    alive: set = set()

    def up():
        for key, is_alive, _t in watch.changes():
            name = key.rsplit("/", 1)[-1]
            (alive.add if is_alive else alive.discard)(name)
        return set(names) <= alive

    wait_until(up, timeout_s, 0.1, f"workers {names} not alive")


@pytest.fixture
def controller_ep():
    from tests.conftest import endpoint
    return endpoint()


def _client(group: ServiceGroup, ep: str) -> Client:
    return Client(group.client_options(listen=(ep,)), group.namespace)


@pytest.mark.parametrize("when_decided", [False, True], ids=["waiting", "command_when_decided"])
def test_a_late_worker_is_dropped_every_update_without_blocking_the_controller(
        tmp_path, monkeypatch, controller_ep, when_decided):
    """Waiting for the answers (command_when_decided false) an update ends at the deadline;
    by default, the guidance's choice being clear on this road, the command goes out before."""
    delay_s, deadline_s = 1.0, 0.15
    group = _workers(tmp_path, {"w_slow": ([1], SLOW, {"delay_s": delay_s}),
                                "w_fast": ([2, 3], None, {})}, controller_ep)
    with group, _client(group, controller_ep) as client:
        _wait_alive(client, ["w_slow", "w_fast"])
        sim = _controller_sim(["w_slow", "w_fast"], deadline_s,
                              tmpc={"command_when_decided": when_decided})
        # `gmpcc monitor` beside the run: each worker's own timing from its diagnostics
        eps = [a for ep in group.listen_endpoints() for a in ("-e", ep)]
        monitor = subprocess.Popen(gmpcc_cmd("monitor", "--json", "--period", "1", "--count", "8",
                                             "--ns", group.namespace, *eps),
                                   cwd=ROOT, stdout=subprocess.PIPE, text=True)
        try:
            run = _Run(sim, client, monkeypatch)
            result = sim.run(0, stop_at_s=4.0)
            # the updates sent before the answers count them when their query ends: wait for
            # the last one's deadline
            time.sleep(deadline_s + 0.2)
            diag = run.node.diagnostics_extra()
        finally:
            sim.close()
            sim.planners.close()
            try:
                snaps = [json.loads(line) for line in monitor.communicate(timeout=30)[0].splitlines()]
            finally:
                if monitor.poll() is None:
                    monitor.kill()
                    monitor.wait()
        group.check_running()
    seen = [s["tmpc_workers"] for s in snaps if "tmpc_workers" in s]
    for name, planners in (("w_slow", [1]), ("w_fast", [2, 3])):
        solves = [w[name]["solve_ms"]["p50"] for w in seen if name in w and w[name]["alive"]]
        assert any(p is not None and p > 0 for p in solves), (name, seen[-1:])
        assert all(w[name]["planners"] == planners for w in seen if name in w)
    # the slow worker skipped the problems that queued while it slept: it answers the newest
    assert max(w["w_slow"].get("superseded") or 0 for w in seen if "w_slow" in w) > 0
    run.commands_every_tick()
    n = run.node.counts["planned"]
    assert n >= 60 and result.record.collision_steps == 0
    # every update went on without the slow worker's answer (1 s after its solve): no tick
    # waited for it, its planner (the second-ranked guidance trajectory's) never decided
    assert max(run.tick_s) < delay_s, max(run.tick_s)
    assert diag["worker_late"]["w_slow"] == n and diag["worker_answered"]["w_slow"] == 0
    assert all(1 not in used for used in run.outcomes)
    assert diag["answers_stale"] == 0 and diag["answers_malformed"] == 0
    print(f"LATE-WORKER when_decided={when_decided}: {n} updates, {diag['decided_early']} "
          f"decided early, tick p50 {np.median(run.tick_s) * 1e3:.1f} ms, max "
          f"{max(run.tick_s) * 1e3:.1f} ms, command p50 {np.median(run.command_s()) * 1e3:.1f} "
          f"ms, max {max(run.command_s()) * 1e3:.1f} ms, w_fast answered "
          f"{diag['worker_answered']['w_fast']}")
    if not when_decided:
        # each update waited for the slow worker up to the deadline, then went on
        assert diag["decided_early"] == 0 and np.median(run.tick_s) >= deadline_s
        assert {0, 4} <= set.union(*run.outcomes)          # the controller's own planners
        assert diag["worker_answered"]["w_fast"] >= 0.8 * n, diag
    else:
        # the command of every update went out once planner 0's plan was clear: none waited
        # for the deadline (the work after it, the other planner and the next problem sent
        # once the last one's query has ended, did: this run steps faster than real time)
        assert diag["decided_early"] == n and max(run.command_s()) < 0.5 * deadline_s
        assert all(used == {0} for used in run.outcomes)
        assert diag["worker_answered"]["w_fast"] == n, diag


def test_a_killed_worker_does_not_stop_the_controller(tmp_path, monkeypatch, controller_ep):
    group = _workers(tmp_path, {"w_a": ([1], None, {}), "w_b": ([2, 3], None, {})}, controller_ep)
    kill_at = 30
    killed = {}

    def on_tick(i):
        if i == kill_at:
            group.signal("w_a", signal.SIGKILL)     # the process this test started, by PID
            killed["tick"] = run.node.counts["planned"]

    with group, _client(group, controller_ep) as client:
        _wait_alive(client, ["w_a", "w_b"])
        sim = _controller_sim(["w_a", "w_b"], 1.0)
        try:
            run = _Run(sim, client, monkeypatch, on_tick)
            result = sim.run(0, stop_at_s=5.0)
            time.sleep(1.0 + 0.2)    # the last query's deadline (see above)
            diag = run.node.diagnostics_extra()
        finally:
            sim.close()
            sim.planners.close()
        assert group.poll()["w_a"] == -signal.SIGKILL
    run.commands_every_tick()
    n = run.node.counts["planned"]
    assert n >= 90 and result.record.collision_steps == 0
    # w_a answered until it was killed, w_b after it as before
    k = killed["tick"]
    assert 0 < diag["worker_answered"]["w_a"] <= k
    assert diag["worker_late"]["w_a"] >= n - k - 1
    assert diag["worker_answered"]["w_b"] >= 0.8 * n, diag
    assert all(1 not in used for used in run.outcomes[k + 1:])


@pytest.mark.parametrize("when_decided", [False, True], ids=["waiting", "command_when_decided"])
def test_answers_in_time_give_the_lockstep_motion(tmp_path, monkeypatch, controller_ep, when_decided):
    """The same planners split over two Zenoh workers and the controller, every answer in time
    (a deadline far beyond a solve): the same run as the lockstep simulation's own pool, whether
    each update waits for the answers or sends its command once the guidance's choice is clear."""
    group = _workers(tmp_path, {"w_a": ([1], None, {}), "w_b": ([2, 3], None, {})}, controller_ep)
    with group, _client(group, controller_ep) as client:
        _wait_alive(client, ["w_a", "w_b"])
        sim = _controller_sim(["w_a", "w_b"], 10.0, tmpc={"command_when_decided": when_decided})
        try:
            run = _Run(sim, client, monkeypatch)
            remote = sim.run(0)
            n = run.node.counts["planned"]
            # the answers to an update sent early are counted once its query ends
            wait_until(lambda: run.node.diagnostics_extra()["queries_open"] == 0, 10.0, 0.05,
                       "the end of the last queries")
            diag = run.node.diagnostics_extra()
        finally:
            sim.close()
            sim.planners.close()
    run.commands_every_tick()
    assert diag["worker_late"] == {"w_a": 0, "w_b": 0}, diag
    assert diag["worker_answered"] == {"w_a": n, "w_b": n}
    if when_decided:
        assert diag["decided_early"] >= 0.9 * n, diag
    else:
        assert diag["decided_early"] == 0
        assert sum(1 in used for used in run.outcomes) > 0.1 * n   # the remote planner solved
    lock, lsim = run_once(load_scenario("headon-2"), "tmpc", 0)
    lsim.close()
    lsim.planners.close()
    assert remote.record.outcome == lock.record.outcome == "success"
    assert remote.record.duration_s == pytest.approx(lock.record.duration_s, abs=1e-9)
    assert remote.record.min_clearance_m == pytest.approx(lock.record.min_clearance_m, abs=1e-9)
    assert remote.robot_states.shape == lock.robot_states.shape
    np.testing.assert_allclose(remote.robot_states, lock.robot_states, atol=1e-9)
