"""T-MPC planners on Zenoh workers (`gmpcc service mpcc_worker`, services/mpcc_worker/node.py).

`RemotePool` has the interface of `tmpc.PlannerPool`: per update it sends the problem once
(a `TmpcProblem`, through the `ask` the MPCC node attaches: a Zenoh query to every worker,
common/runtime/queries.py), solves the controller's own planners (`tmpc.local_planners`)
meanwhile, then takes the workers' answers (`TmpcPlans`) that came by `tmpc.remote_deadline_s`
after sending. With `tmpc.command_when_decided` the controller's planner 0 solves first, and
when its plan decides the selection the update returns at once: the problem goes to the workers
and the other own planners solve after the command (`finish`), docs/tmpc.md. A worker answers
on its own key; an answer is used only for the update it was computed for (its `controller`
and `tick` are the update's) and when its `worker` is its key's name; a late one is dropped by
the transport, a malformed one (bad planner index, a feasible plan that is not finite, lists
that disagree) is dropped, counted and logged once. A worker that does not answer in time has its planners count as not solved in that
update (the others decide) and is asked again in the next one; with every worker lost the
controller's own planners decide alone (Guidance-MPCC with planner 0, LMPCC with the unguided
one). No transport here: the node hands in `ask(msg, timeout_s) -> Asking`.
"""
from __future__ import annotations

import logging
import math
import time
import uuid
from collections import deque

import numpy as np

from common.messages import TmpcPlans, TmpcProblem
from common.stats import summary
from services.mpcc.tmpc import FEASIBLE, PlannerBank, PlannerOutcome, TickProblem

log = logging.getLogger("gmpcc.mpcc")


def problem_message(pb: TickProblem, controller: str, tick: int, deadline_s: float,
                    planners: int) -> TmpcProblem:
    """The wire form of an update's problem; `assignment[i]` for guided planner i < planners."""
    assignment = np.array([pb.assignment.get(i, -1) for i in range(planners)], dtype=np.int64)
    return TmpcProblem(stamp_s=float(pb.now_s), controller=controller, tick=int(tick),
                       deadline_s=float(deadline_s), state=pb.state, path=pb.path,
                       predictions=pb.predictions, guidance=pb.guidance, assignment=assignment)


def tick_problem(msg: TmpcProblem) -> TickProblem:
    assignment = {i: int(j) for i, j in enumerate(msg.assignment)}
    return TickProblem(msg.state, msg.predictions, msg.path, msg.guidance, assignment,
                       float(msg.stamp_s))


def plans_message(outcomes: list[PlannerOutcome], pb: TmpcProblem, worker: str,
                  horizon_steps: int) -> TmpcPlans:
    """A worker's answer: its planners' outcomes for problem `pb`."""
    n = len(outcomes)
    states = np.zeros((n, horizon_steps + 1, 5))
    inputs = np.zeros((n, horizon_steps, 2))
    for i, o in enumerate(outcomes):
        states[i], inputs[i] = o.states, o.inputs
    arr = lambda f, dt=float: np.array([f(o) for o in outcomes], dtype=dt)  # noqa: E731
    return TmpcPlans(
        stamp_s=time.time(), controller=pb.controller, tick=pb.tick, worker=worker,
        planners=arr(lambda o: o.planner, np.int64), classes=arr(lambda o: o.cls, np.int64),
        states=states, inputs=inputs, objective_own=arr(lambda o: o.objective_own),
        objective_common=arr(lambda o: o.objective_common), step_ms=arr(lambda o: o.step_ms),
        solve_ms=arr(lambda o: o.solve_ms), statuses=[o.status for o in outcomes],
        methods=[o.method for o in outcomes])


def outcomes_from_plans(msg: TmpcPlans, planners: int, horizon_steps: int) -> list[PlannerOutcome]:
    """The outcomes of an answer; ValueError on anything the controller cannot use."""
    n = msg.planners.shape[0]
    if len(msg.statuses) != n or len(msg.methods) != n:
        raise ValueError("statuses/methods do not match the planners")
    if n and (msg.states.shape[1:] != (horizon_steps + 1, 5) or msg.inputs.shape[1:] != (horizon_steps, 2)):
        raise ValueError(f"plans of shape {msg.states.shape[1:]}, expected ({horizon_steps + 1}, 5)")
    out = []
    for i in range(n):
        p = int(msg.planners[i])
        if not 0 <= p < planners:
            raise ValueError(f"planner index {p} out of 0..{planners - 1}")
        status = msg.statuses[i]
        if status in FEASIBLE and not (np.all(np.isfinite(msg.states[i])) and np.all(np.isfinite(msg.inputs[i]))
                                       and not math.isnan(msg.objective_common[i])
                                       and not math.isnan(msg.objective_own[i])):
            raise ValueError(f"planner {p}: a feasible plan that is not finite")
        out.append(PlannerOutcome(p, int(msg.classes[i]), msg.methods[i], status,
                                  np.array(msg.states[i]), np.array(msg.inputs[i]),
                                  float(msg.objective_own[i]), float(msg.objective_common[i]),
                                  float(msg.step_ms[i]), float(msg.solve_ms[i])))
    return out


class _WorkerStats:
    """What the controller sees of one worker: answers used, late (no answer by the
    deadline), dropped (malformed or for another update), and the round trip [ms] from sending
    the problem to the answer's arrival (its solve and both transfers)."""

    def __init__(self):
        self.answered = 0
        self.late = 0
        self.dropped = 0
        self.wait_ms: deque = deque(maxlen=200)


class RemotePool:
    """The planners of `remote` workers plus this process's own `local` ones."""

    def __init__(self, config, world, n_planners: int, unguided: int | None):
        t = config.tmpc
        self.config = config
        self.n_planners = n_planners
        self.deadline_s = t.remote_deadline_s
        self.local = PlannerBank(config, world, t.local_indices(), unguided)
        self.workers = list(t.remote_workers)
        self.stats = {w: _WorkerStats() for w in self.workers}
        self.controller = uuid.uuid4().hex[:12]   # this run: a new one resets the workers
        self.tick = 0
        self.malformed = 0
        self.stale = 0
        self._logged: set = set()
        self._ask = None
        self.last_ms: dict[str, float] = {}
        self._lost_now = len(self.workers)
        self._rest: tuple | None = None   # (problem, planners) left to solve after an early return
        self._open: list = []             # (Asking, sent, tick) of early returns, until their end
        self.decided_early = 0

    def attach(self, ask) -> None:
        """`ask(msg, timeout_s) -> Asking` (common/runtime/queries.py), from the node's tick."""
        self._ask = ask

    def reset(self) -> None:
        self._rest = None
        self._open.clear()
        self.local.reset()
        self.controller = uuid.uuid4().hex[:12]

    def _drop(self, name: str, reason: str) -> None:
        self.malformed += 1
        if name in self.stats:
            self.stats[name].dropped += 1
        if reason not in self._logged and len(self._logged) < 64:
            self._logged.add(reason)
            log.warning("tmpc: dropped an answer of worker %s: %s", name, reason)

    def solve(self, pb: TickProblem, decided=None) -> list[PlannerOutcome]:
        """The outcomes of this update. Without `decided`, the problem goes to the workers, this
        process solves its own planners meanwhile, then takes the answers that came by the
        deadline. With `decided(outcomes) -> bool` (Tmpc: the plan of the guidance's choice is
        clear, so no other plan can be selected), this process's first planner (planner 0, the
        choice's) solves first, alone on the CPU: once it decides, the update returns at once
        and `finish()` (after the command is out) sends the problem to the workers and solves
        this process's other planners, so that every planner solves every update as in one that
        waited; the answers are counted when their query ends (`_settle`), not used. When it
        does not decide, the update goes on as without `decided`, the workers asked after it."""
        self.finish()
        self._settle()
        self.tick += 1
        t0 = time.perf_counter()
        out: list[PlannerOutcome] = []
        rest = list(self.local.indices)
        if decided is not None and rest:
            o = self.local.solve_one(pb, rest.pop(0))
            if o is not None:
                out.append(o)
            if decided(out):
                self._rest = (pb, rest)
                self.decided_early += 1
                self.last_ms = {"send": 0.0, "local": (time.perf_counter() - t0) * 1e3, "wait": 0.0}
                return out
        t1 = time.perf_counter()
        asking, sent_mono = self._send(pb)
        t2 = time.perf_counter()
        out.extend(o for o in (self.local.solve_one(pb, i) for i in rest) if o is not None)
        t3 = time.perf_counter()
        if asking is not None:
            left_s = self.deadline_s - (time.monotonic() - sent_mono)
            out.extend(self._account(asking.wait(left_s), sent_mono, self.tick,
                                     {o.planner for o in out}))
        else:
            self._lost_now = len(self.workers)
        t4 = time.perf_counter()
        self.last_ms = {"send": (t2 - t1) * 1e3, "local": (t1 - t0 + t3 - t2) * 1e3,
                        "wait": (t4 - t3) * 1e3}
        return sorted(out, key=lambda o: o.planner)

    def _send(self, pb: TickProblem) -> tuple:
        """The update's problem to every worker: (its `Asking`, the monotonic time it was sent),
        (None, that time) without workers or when asking failed. One problem
        in flight at a time: the query of an earlier update that returned early is let end
        first (at most until its deadline), so that a worker never finds a newer problem waiting
        behind the one it solves and skips it (a worker answers the newest): every worker solves
        every update, as when the controller waits. On the service's own schedule that query has
        ended by then (the ticks are further apart than the deadline); a lockstep run that steps
        faster than real time waits here."""
        if self._ask is None or not self.workers:
            return None, time.monotonic()
        for asking, sent_mono, _tick in self._open:
            asking.done.wait(max(0.0, self.deadline_s - (time.monotonic() - sent_mono)))
        self._settle(waited=True)
        msg = problem_message(pb, self.controller, self.tick, self.deadline_s,
                              self.config.tmpc.guided_planners)
        sent_mono = time.monotonic()   # after the wait: the deadline and round trip count from here
        try:
            return self._ask(msg, self.deadline_s), sent_mono
        except Exception as exc:  # noqa: BLE001 - the controller decides without workers
            self._drop("-", f"ask failed: {type(exc).__name__}: {exc}")
            return None, sent_mono

    def finish(self) -> None:
        """After an update that returned early (its command is out): its problem to the workers,
        and this process's other planners solve it, so that every planner's next solve starts
        where it would have. Nothing to do otherwise."""
        if self._rest is None:
            return
        pb, rest = self._rest
        self._rest = None
        asking, sent_mono = self._send(pb)
        if asking is not None:
            self._open.append((asking, sent_mono, self.tick))
        else:
            self._lost_now = len(self.workers)
        for i in rest:
            self.local.solve_one(pb, i)

    def _settle(self, waited: bool = False) -> None:
        """The workers' answers to the updates that returned early, once each query has ended
        (every worker answered, or its deadline passed): counted as in an update that waited.
        `waited`: every open query has been waited for up to its deadline, so each is counted as
        it stands (Zenoh ends a query at its deadline; one it never ended is not kept)."""
        while self._open and (waited or self._open[0][0].done.is_set()):
            asking, sent_mono, tick = self._open.pop(0)
            self._account(asking.wait(0.0), sent_mono, tick, None)

    def _account(self, answers: list, sent_mono: float, tick: int, have: set | None) -> list:
        """The usable outcomes of update `tick`'s answers (none kept with `have` None), each
        worker counted as answered, late or dropped."""
        out = []
        answered = set()
        for msg, arrived, key in answers:
            sender = key.rsplit("/", 1)[-1]
            if sender != msg.worker or msg.worker not in self.stats:
                # the key is the answering worker's own (under the access rules it can answer
                # only there): an answer in another's name, or from a worker not configured
                self._drop(sender, f"an answer naming worker {msg.worker!r} on {key!r}")
                continue
            if msg.controller != self.controller or msg.tick != tick:
                self.stale += 1     # never used for another update than its own
                self._drop(msg.worker, "an answer for another update")
                continue
            try:
                got = outcomes_from_plans(msg, self.n_planners, self.config.horizon_steps)
            except ValueError as exc:
                self._drop(msg.worker, str(exc))
                continue
            answered.add(msg.worker)
            st = self.stats[msg.worker]
            st.answered += 1
            st.wait_ms.append((arrived - sent_mono) * 1e3)   # its round trip
            if have is not None:
                for o in got:
                    if o.planner not in have:       # the first answer for a planner counts
                        have.add(o.planner)
                        out.append(o)
        for w in self.workers:
            if w not in answered:
                self.stats[w].late += 1
        self._lost_now = sum(w not in answered for w in self.workers)
        return out

    @property
    def lost(self) -> int:
        """Workers without a usable answer in the last update."""
        return self._lost_now

    def diagnostics(self) -> dict:
        """Per worker (by name): answers in time (used, or not needed in an update the
        guidance's choice decided first), late, dropped, and the round trip p50/max [ms] of its
        answers (the last 200); `decided_early`: the updates whose command went out before the
        workers were asked, and `queries_open` those of them whose query has not ended yet."""
        self._settle()
        out = {"worker_answered": {}, "worker_late": {}, "worker_dropped": {},
               "worker_wait_ms_p50": {}, "worker_wait_ms_max": {},
               "answers_malformed": self.malformed, "answers_stale": self.stale,
               "decided_early": self.decided_early, "queries_open": len(self._open)}
        for w, st in self.stats.items():
            out["worker_answered"][w] = st.answered
            out["worker_late"][w] = st.late
            out["worker_dropped"][w] = st.dropped
            s = summary(list(st.wait_ms)) if st.wait_ms else None
            out["worker_wait_ms_p50"][w] = None if s is None else s["p50"]
            out["worker_wait_ms_max"][w] = None if s is None else s["max"]
        return out

    def close(self) -> None:
        pass
