"""The T-MPC planner worker service (`gmpcc service mpcc_worker`): holds the MPCC instances of
some of T-MPC's planners (a `PlannerBank`, services/mpcc/tmpc.py) and answers the selecting
controller's problems (the MPCC service with `planner: tmpc` and `tmpc.remote_workers`, which
stays on the robot beside the bridge) on `<ns>/tmpc/solve/<service name>`: a `TmpcProblem` in,
a `TmpcPlans` (each of its planners' plan, objectives and time) out, in the runner's serve
thread (common/runtime/queries.py). Its ticks do nothing but carry its diagnostics: per-solve
time (`solve_ms_p50`, `solve_ms_max` over the window), answers, and how many it finished after
the controller's deadline (`late`: the controller has dropped those).

Which planners: `planners: [1, 3]` (indices: 0 .. K-1 guided, K the unguided one; see
docs/tmpc.md), or `worker_index` and `worker_count` (planner i to worker i mod count). The
MPCC config is the controller's own (the same mpcc.yaml): every planner is the same MPCC.
`nice: 10` (build_node) lowers its CPU priority below the services on the command's path.
"""
from __future__ import annotations

import os
import threading
import time

from common import keys
from common.config import ConfigError, WorldConfig
from common.messages import TmpcPlans, TmpcProblem
from common.runtime.node import Node, Serve
from common.stats import summary
from services.mpcc.config import MpccConfig, check_planners, load_config
from services.mpcc.tmpc import PlannerBank
from services.mpcc.tmpc_remote import plans_message, tick_problem


class MpccWorkerNode(Node):
    name = "mpcc_worker"
    rate_hz = 2.0        # the ticks only carry the diagnostics
    serves = (Serve("solve", keys.TMPC_SOLVE + "/{name}", TmpcProblem, TmpcPlans),)

    def __init__(self, config: MpccConfig, world: WorldConfig, planners: list[int]):
        self.config = config
        self.planners = list(planners)
        self.bank = PlannerBank(config, world, self.planners, config.tmpc.unguided_index())
        for p in self.bank.planners.values():
            p.prepare_static()      # at start, not in the first answer
        self.service_name = self.name   # the runner's name for it (set by common/runtime/queries)
        self._controller: str | None = None
        self._lock = threading.Lock()
        self._solve_ms: list[float] = []
        self.counts = {"answered": 0, "late": 0, "resets": 0}
        self._last_tick = -1

    def tick(self, ctx) -> None:
        pass

    def serve(self, name: str, request: TmpcProblem) -> TmpcPlans | None:
        t0 = time.perf_counter()
        if request.controller != self._controller:   # a new controller run: fresh planners
            self.bank.reset()
            self._controller = request.controller
            self.counts["resets"] += 1
        outcomes = self.bank.solve(tick_problem(request))
        ms = (time.perf_counter() - t0) * 1e3
        # the deadline counts from the controller's send (stamp_s on its clock, like ours
        # here when both are synchronised; the transfer is not measured here)
        if ms > request.deadline_s * 1e3:
            self.counts["late"] += 1
        with self._lock:
            self._solve_ms.append(ms)
            self.counts["answered"] += 1
            self._last_tick = request.tick
        return plans_message(outcomes, request, self.service_name, self.config.horizon_steps)

    def diagnostics_extra(self) -> dict:
        with self._lock:
            samples, self._solve_ms = self._solve_ms, []
        s = summary(samples, ("p50", "max", "count"), empty=None)
        return {"planners": self.planners, "solve_ms_p50": s["p50"], "solve_ms_max": s["max"],
                "solves": s["count"], **self.counts, "last_tick": self._last_tick}


def worker_planners(config: MpccConfig, planners, worker_index, worker_count) -> list[int]:
    """The planner indices of one worker (ConfigError naming the option when wrong)."""
    t = config.tmpc
    if planners is not None:
        if worker_index is not None or worker_count is not None:
            raise ConfigError("planners", "give planners or worker_index/worker_count, not both")
        if not isinstance(planners, (list, tuple)):
            raise ConfigError("planners", f"expected a list of planner indices, got {planners!r}")
        check_planners(t, list(planners), "planners")
        return list(planners)
    if worker_index is None or worker_count is None:
        raise ConfigError("planners", "no planners given (planners: [1, 3], or worker_index "
                                      "and worker_count)")
    for name, v in (("worker_count", worker_count), ("worker_index", worker_index)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ConfigError(name, f"expected a non-negative integer, got {v!r}")
    if not 0 <= worker_index < worker_count:
        raise ConfigError("worker_index", f"{worker_index} is not in 0..{worker_count - 1}")
    out = [i for i in range(t.planner_count()) if i % worker_count == worker_index]
    if not out:
        raise ConfigError("worker_index", "no planner falls to this worker")
    return out


def build_node(config_path: str | None = None, world: WorldConfig | None = None, *,
               planners=None, worker_index=None, worker_count=None, nice: int = 0,
               **overrides) -> MpccWorkerNode:
    """A planner worker from the MPCC config (default services/mpcc/mpcc.yaml, top-level
    `overrides` on it) and its planners; a bad value raises ConfigError naming the field.

    `nice` (0-19, os.nice) lowers this process's CPU priority before its threads start: on a
    computer it shares with the services on the command's path (the controller, the guidance
    planner, the bridge), a worker then takes only the CPU they leave. Its plans are needed
    only when the plan of the guidance's choice is not clear (tmpc.command_when_decided)."""
    if isinstance(nice, bool) or not isinstance(nice, int) or not 0 <= nice <= 19:
        raise ConfigError("nice", f"expected an integer 0..19, got {nice!r}")
    config = load_config(config_path, **overrides)
    node = MpccWorkerNode(config, world or WorldConfig(),
                          worker_planners(config, planners, worker_index, worker_count))
    if nice:
        os.nice(nice)   # this thread's; the serve and Zenoh threads started later inherit it
    return node
