"""The T-MPC controller's side of the Zenoh workers without transport (services/mpcc/
tmpc_remote.py): answers for another update, with a bad planner index or a non-finite feasible
plan are dropped and counted; a good one is used; a worker without an answer counts as late;
the worker's planners are checked at start (ConfigError naming the option)."""
from __future__ import annotations

import os
import subprocess
import sys
import threading

import numpy as np
import pytest

from common import codec
from common.config import ConfigError, WorldConfig
from common.messages import ReferencePath, RobotState, TmpcPlans
from services.mpcc.config import load_config
from services.mpcc.tmpc import PlannerOutcome, TickProblem
from services.mpcc.tmpc_remote import RemotePool, plans_message, problem_message
from services.mpcc_worker.node import build_node as build_worker, worker_planners
from tests.conftest import ROOT

N = 40
ROAD = ReferencePath(0.0, 4.0, 1.5, np.array([[0.0, 0.0], [30.0, 0.0]]))


def _outcome(planner: int, status: str = "ok", value: float = 1.0) -> PlannerOutcome:
    states = np.zeros((N + 1, 5))
    states[:, 0] = np.linspace(0.0, 3.0, N + 1)
    states[:, 3] = 1.5
    return PlannerOutcome(planner, 7, "guidance", status, states, np.zeros((N, 2)), value, value,
                          3.0, 2.0)


class _Asking:
    def __init__(self, answers):
        self.answers = answers

    def wait(self, _timeout_s):
        return [(a, 0.0, f"gmpcc/tmpc/solve/{a.worker}") for a in self.answers]


def test_answers_checked_and_only_this_updates_used():
    config = load_config(planner="tmpc", tmpc={"remote_workers": ["w1", "w2"],
                                               "local_planners": [4]})
    pool = RemotePool(config, WorldConfig(), 5, 4)
    state = RobotState(0.0, 0.0, 0.0, 0.0, 1.5)
    pb = TickProblem(state, None, ROAD, None, {}, 0.0)
    sent = []

    def ask(msg, timeout_s):
        sent.append((codec.decode(codec.encode(msg)), timeout_s))   # through the wire form
        p = sent[-1][0]
        good = plans_message([_outcome(1)], p, "w1", N)
        stale = plans_message([_outcome(2)], p, "w1", N)
        stale = codec.decode(codec.encode(stale))
        stale = TmpcPlans(**{**{f: getattr(stale, f) for f in stale.__dataclass_fields__},
                             "tick": p.tick - 1})
        bad_index = plans_message([_outcome(9)], p, "w2", N)
        nan = _outcome(3)
        nan.states[5, 0] = np.nan
        non_finite = plans_message([nan], p, "w2", N)
        return _Asking([stale, bad_index, non_finite, good])

    pool.attach(ask)
    out = pool.solve(pb)
    assert len(sent) == 1 and sent[0][1] == config.tmpc.remote_deadline_s
    assert sent[0][0].controller == pool.controller and sent[0][0].tick == pool.tick == 1
    assert [o.planner for o in out] == [1, 4]        # the good answer and the own unguided one
    d = pool.diagnostics()
    assert d["answers_stale"] == 1 and d["answers_malformed"] == 3   # the stale one counted too
    assert d["worker_answered"] == {"w1": 1, "w2": 0}
    assert d["worker_late"] == {"w1": 0, "w2": 1} and d["worker_dropped"]["w2"] == 2
    assert pool.lost == 1


class _OpenAsking(_Asking):
    """A query whose end the test sets (`done`), as Zenoh's at the last answer or deadline."""

    def __init__(self, answers):
        super().__init__(answers)
        self.done = threading.Event()


def test_the_command_goes_out_before_the_workers_are_asked_when_planner_0_decides():
    """With `decided`, planner 0 solves first, alone: when it decides, `solve` returns its
    outcome and nothing else has run; `finish` (after the command) asks the workers and solves
    the unguided planner; the answers are counted once the query ends, never used. When it does
    not decide, the workers are asked after it and waited for as without `decided`."""
    config = load_config(planner="tmpc", tmpc={"remote_workers": ["w1"], "local_planners": [0, 4]})
    pool = RemotePool(config, WorldConfig(), 5, 4)
    pb = TickProblem(RobotState(0.0, 0.0, 0.0, 0.0, 1.5), None, ROAD, None, {0: 0}, 0.0)
    events, askings = [], []
    pool.local.solve_one = lambda _pb, i: (events.append(f"solve {i}"), _outcome(i))[1]

    def ask(msg, _timeout_s):
        events.append("ask")
        askings.append(_OpenAsking([plans_message([_outcome(1)], msg, "w1", N)]))
        return askings[-1]

    pool.attach(ask)
    out = pool.solve(pb, decided=lambda outs: [o.planner for o in outs] == [0])
    assert [o.planner for o in out] == [0] and events == ["solve 0"]
    pool.finish()
    assert events == ["solve 0", "ask", "solve 4"]
    d = pool.diagnostics()
    assert d["decided_early"] == 1 and d["queries_open"] == 1 and d["worker_answered"]["w1"] == 0
    askings[-1].done.set()                          # the worker answered: the query ends
    d = pool.diagnostics()
    assert d["queries_open"] == 0 and d["worker_answered"] == {"w1": 1}
    assert d["worker_late"] == {"w1": 0}
    # not decided by planner 0: the workers are asked then, their answer used
    events.clear()
    out = pool.solve(pb, decided=lambda outs: False)
    assert events == ["solve 0", "ask", "solve 4"]
    assert [o.planner for o in out] == [0, 1, 4]
    pool.finish()                                   # nothing left to do
    assert events == ["solve 0", "ask", "solve 4"] and pool.diagnostics()["decided_early"] == 1
    # without `decided` (no guidance, or command_when_decided false) the workers go first
    events.clear()
    assert [o.planner for o in pool.solve(pb)] == [0, 1, 4]
    assert events == ["ask", "solve 0", "solve 4"]
    # an update left unfinished is finished before the next one starts
    events.clear()
    pool.solve(pb, decided=lambda outs: True)
    pool.solve(pb)
    assert events == ["solve 0", "ask", "solve 4", "ask", "solve 0", "solve 4"]
    assert load_config().tmpc.command_when_decided is True


def test_a_workers_nice_lowers_its_threads_priority_and_bad_values_are_refused():
    """`nice` is applied by build_node, before the runner starts the serve and Zenoh threads,
    which inherit it (a thread's own priority on Linux, read by its id)."""
    code = ("import os, threading\n"
            "from services.mpcc_worker.node import build_node\n"
            "build_node(planners=[1], nice=7)\n"
            "seen = []\n"
            "t = threading.Thread(target=lambda: seen.append("
            "os.getpriority(os.PRIO_PROCESS, threading.get_native_id())))\n"
            "t.start(); t.join()\n"
            "print(os.getpriority(os.PRIO_PROCESS, 0), seen[0])\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    before = os.getpriority(os.PRIO_PROCESS, 0)
    assert out.stdout.split() == [str(before + 7)] * 2, out.stdout
    for bad in (-1, 20, 2.5, True, "10"):
        with pytest.raises(ConfigError, match="nice"):
            build_worker(planners=[1], nice=bad)


def test_an_answer_in_another_workers_name_or_from_an_unknown_worker_is_dropped():
    """A worker answers on its own key (common/runtime/queries.py; the access rules allow it
    nowhere else): an answer whose name is not its key's, or from a worker the controller was
    not given, is dropped and counted, never used."""
    config = load_config(planner="tmpc", tmpc={"remote_workers": ["w1", "w2"],
                                               "local_planners": [4]})
    pool = RemotePool(config, WorldConfig(), 5, 4)
    pb = TickProblem(RobotState(0.0, 0.0, 0.0, 0.0, 1.5), None, ROAD, None, {}, 0.0)

    def ask(msg, _timeout_s):
        p = codec.decode(codec.encode(msg))
        answers = _Asking([])
        answers.wait = lambda _t: [
            (plans_message([_outcome(1)], p, "w1", N), 0.0, "gmpcc/tmpc/solve/w2"),  # w2 as w1
            (plans_message([_outcome(2)], p, "w3", N), 0.0, "gmpcc/tmpc/solve/w3"),  # unknown
            (plans_message([_outcome(3)], p, "w1", N), 0.0, "gmpcc/tmpc/solve/w1")]  # good
        return answers

    pool.attach(ask)
    assert [o.planner for o in pool.solve(pb)] == [3, 4]
    d = pool.diagnostics()
    assert d["answers_malformed"] == 2 and d["worker_answered"] == {"w1": 1, "w2": 0}
    assert d["worker_dropped"] == {"w1": 0, "w2": 1}


def test_problem_message_carries_the_assignment():
    pb = TickProblem(RobotState(0.0, 0.0, 0.0, 0.0, 1.5), None, ROAD, None, {0: 2, 2: 0}, 3.5)
    msg = problem_message(pb, "c", 4, 0.04, 4)
    assert msg.assignment.tolist() == [2, -1, 0, -1] and msg.stamp_s == 3.5


def test_worker_planners_refused_naming_the_option():
    config = load_config(planner="tmpc")
    assert worker_planners(config, [1, 3], None, None) == [1, 3]
    assert worker_planners(config, None, 1, 2) == [1, 3]
    for args, field in (([7], None, None), "planners[0]"), (([1, 1], None, None), "planners"), \
            ((None, None, None), "planners"), ((None, 2, 2), "worker_index"), \
            (([1], 0, 2), "planners"):
        with pytest.raises(ConfigError) as exc:
            worker_planners(config, *args)
        assert exc.value.path == field, (args, exc.value)


def test_remote_workers_refused_naming_the_field():
    for bad, field in (({"remote_workers": ["a", "a"]}, "tmpc.remote_workers"),
                       ({"remote_workers": ["a/b"]}, "tmpc.remote_workers[0]"),
                       ({"local_planners": [5]}, "tmpc.local_planners[0]")):
        with pytest.raises(ConfigError) as exc:
            load_config(planner="tmpc", tmpc=bad)
        assert exc.value.path == field


def test_monitor_shows_each_workers_timing():
    """`gmpcc monitor` merges a worker's own diagnostics (its solve times) with its controller's
    view of it (answers in time, late, dropped, the wait) into one line per worker."""
    from cli.monitor import MonitorState, render_table
    from common.messages import ServiceDiagnostics

    def diag(service, extra):
        return ServiceDiagnostics(1.0, service, "h", 1, 2.0, 2.0, 10, 0, 1.0, 1.0, 1.0, 1.0, 0,
                                  extra=extra)

    state = MonitorState("ns")
    items = [("ns/diag/w1", codec.encode(diag("w1", {
                 "serve_solve": {"answered": 9, "rejected": 0, "last_error": ""},
                 "planners": [1], "solve_ms_p50": 4.5, "solve_ms_max": 12.25, "late": 2})), 0.0),
             ("ns/diag/mpcc", codec.encode(diag("mpcc", {
                 "worker_answered": {"w1": 7, "w2": 0}, "worker_late": {"w1": 3, "w2": 10},
                 "worker_dropped": {"w1": 1, "w2": 0}, "worker_wait_ms_p50": {"w1": 6.0, "w2": None},
                 "worker_wait_ms_max": {"w1": 30.0, "w2": None}})), 0.0)]
    state.update([("ns/alive/w1", True, 0.0), ("ns/alive/mpcc", True, 0.0)], items)
    snap = state.snapshot()
    w1, w2 = snap["tmpc_workers"]["w1"], snap["tmpc_workers"]["w2"]
    assert w1["alive"] and w1["planners"] == [1] and w1["solve_ms"] == {"p50": 4.5, "max": 12.25}
    assert (w1["answered"], w1["late"], w1["dropped"], w1["late_self"]) == (7, 3, 1, 2)
    assert w1["wait_ms"] == {"p50": 6.0, "max": 30.0} and w1["controller"] == "mpcc"
    assert not w2["alive"] and w2["late"] == 10
    table = render_table(snap)
    assert ("tmpc worker w1 alive planners [1]: solve 4.50/12.25 ms p50/max; at mpcc: 7 answered, "
            "3 late, 1 dropped, round trip 6.00/30.00 ms p50/max") in table
    assert "tmpc worker w2 GONE" in table


def test_split_placements_put_every_planner_somewhere_once():
    """deploy/tmpc-robot.yaml + tmpc-laptop.yaml: the MPCC on the robot names the two workers
    placed across the files, and the controller's and workers' planners are 0..4 once each;
    deploy/tmpc-local.yaml the same on one host."""
    from common.placement import DEPLOY_DIR, load_placement
    from services.mpcc.config import load_config as mpcc_config

    hosts = {}
    for files in (("tmpc-robot.yaml", "tmpc-laptop.yaml"), ("tmpc-local.yaml",)):
        places = [load_placement(DEPLOY_DIR / f) for f in files]
        services = {n: (p, s) for p in places for n, s in p.services.items()}
        place, mpcc = services["mpcc"]
        config = mpcc_config(place.resolve(mpcc.config), **{**mpcc.options})
        assert config.planner == "tmpc" and mpcc.host in ("robot", "local")
        workers = config.tmpc.remote_workers
        assert len(workers) == 2 and all(w in services for w in workers)
        owned = list(config.tmpc.local_indices())
        for w in workers:
            wp, ws = services[w]
            assert ws.module == "services.mpcc_worker.node:build_node"
            assert wp.resolve(ws.config) == place.resolve(mpcc.config)   # the same MPCC
            owned += worker_planners(config, ws.options["planners"], None, None)
        assert sorted(owned) == list(range(config.tmpc.planner_count())), files
        hosts[files[0]] = {services[w][1].host for w in workers}
    assert hosts == {"tmpc-robot.yaml": {"robot", "laptop"}, "tmpc-local.yaml": {"local"}}
