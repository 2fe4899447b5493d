"""T-MPC++ (planner 'tmpc'): several MPCCs per update, one plan chosen.

`Tmpc(config, world).step(state, predictions, path, guidance, now_s) -> MpccResult`, the same
interface as `Mpcc`, so the MPCC node runs either.

- Planners: `tmpc.guided_planners` (K, default 4) MPCC instances, each following one of the K best
  distinct guidance trajectories as ranked by the guidance planner's own selection cost J_select
  (services/mpcc/selection.py; planner j the j-th best, `tmpc.assignment`), plus with
  `tmpc.unguided` one MPCC without guidance (LMPCC on the reference path). Each is an `Mpcc`
  built once and reused (its warm start, its guidance ID).
- Selection: among the feasible plans (status 'ok'; 'escape' only when no plan is 'ok') the
  plan of the guidance's own choice when it is one of them (`tmpc.follow_guidance_choice`);
  otherwise the lowest objective wins (`tmpc.objective`, default 'guidance': the guided plans
  by the guidance's J_select, the unguided one as their fallback, services/mpcc/selection.py),
  the planner that follows the previously selected class (guidance trajectory ID, or the
  unguided one) with its objective multiplied by `tmpc.consistency_factor` (default 0.75). The selected
  plan's `guidance_id` is what the guidance planner's consistency sees next
  (guidance config `consistency_from_plan`).
- None feasible: the braking plan (services/mpcc/braking.py) along the last plan sent.
- Zenoh workers instead (`tmpc.remote_workers`, a placement's choice): services/mpcc/tmpc_remote.py;
  there the command goes out once the plan of the guidance's choice is clear
  (`tmpc.command_when_decided`, `selection.choice_decides`) and `finish()` does the rest.
- Parallel: CasADi Function calls hold the GIL (docs/tmpc.md), so threads would solve one after
  the other; the planners are spread over `tmpc.workers` worker processes (services/mpcc/
  tmpc_worker.py, started with subprocess) plus this process, which solves its own share while
  the workers solve theirs. The problem data goes to each worker once per update. A worker
  whose answer does not come within `tmpc.worker_timeout_s` is dropped: its planners count as
  infeasible from then on, the others still decide.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import os
import pickle
import select
import struct
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common.config import WorldConfig
from common.geometry import Polyline
from common.messages import (GuidanceTrajectories, MpccPlan, PedestrianPredictions, ReferencePath,
                             RobotState, VelocityCommand)
from services.mpcc.braking import Braking, LastPlan
from services.mpcc.config import MpccConfig
from services.mpcc.core import Mpcc, MpccResult, path_heading_rad
from services.mpcc.model import Rollout
from services.mpcc.selection import (UNGUIDED_CLASS, Candidate, assign_trajectories,
                                     choice_decides, common_objective, select_choice_first,
                                     select_clear_first, select_guided_first, select_plan)

FEASIBLE = ("ok", "escape")
# a planner's statuses that turn the robot to the path's direction at rest (core.py)
TURN_STATUSES = ("braking:backwards", "braking:turning")
# an assignment value: the guided planner is solved without guidance (as LMPCC from its own warm
# start); given to the planner of the last selected guided plan while no guidance is usable
CONTINUE = -2


@dataclass
class TickProblem:
    """What every planner gets once per update; `assignment[i]` the guidance trajectory index
    planner i follows (-1: not solved this update; the unguided planner: ignored)."""

    state: RobotState
    predictions: PedestrianPredictions | None
    path: ReferencePath
    guidance: GuidanceTrajectories | None
    assignment: dict
    now_s: float


@dataclass
class PlannerOutcome:
    """One planner's update: plan states (N+1, 5), inputs (N, 2), status, its class, its
    objectives (own: the solve's optimum; common: services/mpcc/selection.common_objective) and
    its time [ms] (the whole Mpcc.step, solve included)."""

    planner: int
    cls: int
    method: str
    status: str
    states: np.ndarray
    inputs: np.ndarray
    objective_own: float
    objective_common: float
    step_ms: float
    solve_ms: float

    @property
    def feasible(self) -> bool:
        return self.status in FEASIBLE


class PlannerBank:
    """The MPCC instances of one process, by planner index; `unguided` the index of the one
    without guidance (None: all guided)."""

    def __init__(self, config: MpccConfig, world: WorldConfig, indices: list[int], unguided: int | None):
        self.config = config
        self.indices = list(indices)
        self.unguided = unguided
        self.planners = {i: Mpcc(config, world) for i in self.indices}
        self._ref: tuple | None = None

    def reset(self) -> None:
        for p in self.planners.values():
            p.reset()

    def _reference(self, path: ReferencePath) -> Polyline | None:
        key = np.ascontiguousarray(path.waypoints_m, dtype=float).tobytes()
        if self._ref is None or self._ref[0] != key:
            try:
                self._ref = (key, Polyline(path.waypoints_m))
            except ValueError:
                self._ref = (key, None)
        return self._ref[1]

    def solve(self, pb: TickProblem) -> list[PlannerOutcome]:
        """Every planner's outcome for `pb`, in index order (one not solved this update left out)."""
        return [o for o in (self.solve_one(pb, i) for i in self.indices) if o is not None]

    def solve_one(self, pb: TickProblem, i: int) -> PlannerOutcome | None:
        """Planner i's outcome for `pb`; None when it has nothing to follow this update."""
        planner = self.planners[i]
        if i == self.unguided:
            guidance, cls = None, UNGUIDED_CLASS
        else:
            j = pb.assignment.get(i, -1)
            if j == CONTINUE:
                guidance, cls = None, UNGUIDED_CLASS
            elif pb.guidance is None or j < 0:
                return None
            else:
                guidance = dataclasses.replace(pb.guidance, selected=j)
                cls = int(pb.guidance.ids[j])
        r = planner.step(pb.state, pb.predictions, pb.path, guidance, pb.now_s)
        common = math.inf
        ref = self._reference(pb.path)
        if r.status in FEASIBLE and ref is not None:
            common = common_objective(r.plan.states, r.plan.inputs, ref, float(pb.path.v_ref_mps),
                                      self.config.weights)
        if i != self.unguided and r.method != "guidance":
            cls = UNGUIDED_CLASS   # the guidance was not usable: it planned as LMPCC
        return PlannerOutcome(i, cls, r.method, r.status, r.plan.states, r.plan.inputs,
                              float(r.extra.get("objective", math.inf)), common,
                              float(r.compute_ms), float(r.extra.get("solve_ms", 0.0)))


# ---------------------------------------------------------------- worker processes (framing)
def write_frame(stream, obj) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(struct.pack("<I", len(data)) + data)
    stream.flush()


def read_frame(stream):
    head = _read_exact(stream, 4)
    if head is None:
        return None
    (n,) = struct.unpack("<I", head)
    data = _read_exact(stream, n)
    return None if data is None else pickle.loads(data)


def _read_exact(stream, n: int) -> bytes | None:
    buf = b""
    while len(buf) < n:
        chunk = stream.read(n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return buf


def _grow_pipe(stream, size: int = 1 << 20) -> None:
    """Linux: a pipe buffer of `size` bytes (F_SETPIPE_SZ), so that writing a crowd's problem
    (more than the default 64 KiB) does not wait for the worker to read it; else unchanged."""
    try:
        import fcntl
        fcntl.fcntl(stream.fileno(), getattr(fcntl, "F_SETPIPE_SZ", 1031), size)
    except (ImportError, OSError, ValueError):
        pass


class _Worker:
    """A spawned worker process holding a PlannerBank (services/mpcc/tmpc_worker.py), reached
    through its stdin/stdout with length-prefixed pickles (both ends are this code)."""

    def __init__(self, config: MpccConfig, world: WorldConfig, indices: list[int],
                 unguided: int | None, timeout_s: float):
        root = str(Path(__file__).resolve().parents[2])
        env = dict(os.environ)
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self.indices = list(indices)
        self.timeout_s = timeout_s
        self.proc = subprocess.Popen([sys.executable, "-m", "services.mpcc.tmpc_worker"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env, cwd=root)
        for stream in (self.proc.stdin, self.proc.stdout):
            _grow_pipe(stream)
        self.alive = True
        write_frame(self.proc.stdin, ("init", config, world, self.indices, unguided))
        self._pending = False

    def start_ready(self) -> None:
        # building the instances takes seconds: wait for it once, without a deadline per update
        if self._receive(max(self.timeout_s, 120.0)) is None:
            self.lose()

    def send(self, message) -> None:
        if not self.alive:
            return
        try:
            write_frame(self.proc.stdin, message)
            self._pending = True
        except (BrokenPipeError, OSError):
            self.lose()

    def receive(self):
        if not self.alive or not self._pending:
            return None
        self._pending = False
        answer = self._receive(self.timeout_s)
        if answer is None:
            self.lose()
        return answer

    def _receive(self, timeout_s: float):
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout_s)
        if not ready:
            return None
        try:
            return read_frame(self.proc.stdout)
        except (OSError, EOFError, pickle.UnpicklingError):
            return None

    def lose(self) -> None:
        """Dropped (late, dead or garbled): it is not asked again; its answers are not read."""
        self.alive = False
        self.close()

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                write_frame(self.proc.stdin, ("close",))
                self.proc.stdin.close()
                self.proc.wait(timeout=2.0)
            except (OSError, subprocess.TimeoutExpired, ValueError):
                self.proc.kill()
                self.proc.wait()
        for s in (self.proc.stdin, self.proc.stdout):
            try:
                s.close()
            except (OSError, ValueError):
                pass


class PlannerPool:
    """The planners spread over `workers` worker processes and this process (lane 0); `solve` sends the problem to the workers, solves this
    process's share meanwhile, then collects the workers' answers."""

    def __init__(self, config: MpccConfig, world: WorldConfig, n_planners: int, unguided: int | None):
        lanes = config.tmpc.workers + 1
        # dealt out by how often each one solves: the best-ranked guided planner and the
        # unguided one in every update, the lower-ranked guided ones only when the guidance found
        # that many trajectories; the first to a worker (this process also sends and selects)
        order = [i for i in range(n_planners) if i != unguided]
        if unguided is not None:
            order.insert(min(1, len(order)), unguided)
        by_lane = [[] for _ in range(lanes)]
        for pos, i in enumerate(order):
            by_lane[(pos + 1) % lanes].append(i)
        self.local = PlannerBank(config, world, by_lane[0], unguided)
        self.last_ms: dict[str, float] = {}
        self.workers = [_Worker(config, world, idx, unguided, config.tmpc.worker_timeout_s)
                        for idx in by_lane[1:] if idx]
        for w in self.workers:
            w.start_ready()

    def reset(self) -> None:
        self.local.reset()
        for w in self.workers:
            w.send(("reset",))
        for w in self.workers:
            w.receive()

    def solve(self, pb: TickProblem, decided=None) -> list[PlannerOutcome]:
        """Every planner's outcome; `last_ms` the update's parts [ms]: `send` (pickling and
        writing the problem to the workers), `local` (this process's share), `wait` (for the
        workers' answers after that, reading them included). `decided` is not used: here every
        update waits for every planner, so that the lockstep's step time is the whole step."""
        t0 = time.perf_counter()
        for w in self.workers:
            w.send(("solve", pb))
        t1 = time.perf_counter()
        out = self.local.solve(pb)
        t2 = time.perf_counter()
        for w in self.workers:
            answer = w.receive()
            if answer is not None:
                out.extend(answer)
        t3 = time.perf_counter()
        self.last_ms = {"send": (t1 - t0) * 1e3, "local": (t2 - t1) * 1e3, "wait": (t3 - t2) * 1e3}
        return sorted(out, key=lambda o: o.planner)

    @property
    def lost(self) -> int:
        return sum(not w.alive for w in self.workers)

    def close(self) -> None:
        for w in self.workers:
            w.close()


@dataclass
class _Selected:
    cls: int | None = None           # the class selected last (None: none yet)
    planner: int | None = None       # the planner whose plan was selected last
    last_plan: LastPlan | None = None
    followed: list = field(default_factory=list)   # trajectory ID each guided planner followed


def _path_heading(path: ReferencePath, state: RobotState) -> float | None:
    """The reference path's direction [rad] at the robot (None: no usable path or state)."""
    try:
        return path_heading_rad(Polyline(path.waypoints_m), np.array([state.x_m, state.y_m]))
    except ValueError:
        return None


class Tmpc:
    """T-MPC++ with the `Mpcc` interface; `close()` stops its worker processes."""

    def __init__(self, config: MpccConfig, world: WorldConfig, pool_class=None):
        self.config = config
        self.world = world
        self.robot = world.robot
        self.h = config.dt_s
        self.N = config.horizon_steps
        t = config.tmpc
        self.k = t.guided_planners
        self.unguided = self.k if t.unguided else None
        # pool_class: PlannerPool (worker processes on pipes) or tmpc_remote.RemotePool (Zenoh)
        self.pool = (pool_class or PlannerPool)(config, world, self.k + (1 if t.unguided else 0),
                                                self.unguided)
        self._braking = Braking(config, world, Rollout(self.N, self.h))
        self.timings_ms: dict[str, list] = {"mpcc_solve": []}
        self.reset()

    def reset(self) -> None:
        self.pool.reset()
        self._sel = _Selected(followed=[-1] * self.k)
        self._last_guidance: GuidanceTrajectories | None = None
        self._last_predictions: PedestrianPredictions | None = None
        self._seq = 0

    def close(self) -> None:
        self.pool.close()

    def finish(self) -> None:
        """After the command of `step` is out: the work of that update it did not wait for (the
        Zenoh pool's remaining planners, tmpc_remote.RemotePool.finish); nothing otherwise."""
        finish = getattr(self.pool, "finish", None)
        if finish is not None:
            finish()

    def attach(self, ask) -> None:
        """With Zenoh workers: the node's `ask(msg, timeout_s)` (tmpc_remote.RemotePool)."""
        attach = getattr(self.pool, "attach", None)
        if attach is not None:
            attach(ask)

    def diagnostics(self) -> dict:
        """Per-worker figures of the Zenoh workers (tmpc_remote.RemotePool.diagnostics)."""
        d = getattr(self.pool, "diagnostics", None)
        return d() if d is not None else {}

    # ------------------------------------------------------------------ the update
    def step(self, state: RobotState, predictions: PedestrianPredictions | None, path: ReferencePath,
             guidance: GuidanceTrajectories | None, now_s: float) -> MpccResult:
        """One update: every planner's solve, the selection, the command. Never raises: an
        unexpected error brakes with status braking:internal-error."""
        t0 = time.perf_counter()
        extra: dict = {}
        if predictions is not None:
            self._last_predictions = predictions
        try:
            motion = self._plan(state, predictions, path, guidance, now_s, extra)
        except Exception as exc:  # noqa: BLE001 - the control loop must always get a command
            extra = {"error": f"{type(exc).__name__}: {exc}"[:200]}
            motion = self._brake("internal-error", state, now_s)
        result = self._send(motion, now_s)
        result.compute_ms = (time.perf_counter() - t0) * 1e3
        if predictions is not None and math.isfinite(predictions.stamp_s):
            result.plan = dataclasses.replace(result.plan, predictions_stamp_s=float(predictions.stamp_s))
        if self._last_guidance is not None:
            result.plan = dataclasses.replace(result.plan,
                                              guidance_stamp_s=float(self._last_guidance.stamp_s))
        result.extra = {**extra, "method": result.method, "status": result.status,
                        "compute_ms": result.compute_ms}
        return result

    def _usable_guidance(self, guidance, now_s: float) -> GuidanceTrajectories | None:
        # as Mpcc: an iteration without trajectories does not end the guidance; its age does
        if guidance is not None and 0 <= guidance.selected < guidance.count:
            self._last_guidance = guidance
        g = self._last_guidance
        if g is None:
            return None
        age = now_s - g.stamp_s
        return g if -1.0 <= age <= self.config.guidance_max_age_s else None

    def _plan(self, state, predictions, path, guidance, now_s, extra) -> dict:
        t0 = time.perf_counter()
        m = self._plan_and_select(state, predictions, path, guidance, now_s, extra)
        # the step by how many planners solved in it: the step's time depends on that count
        # (a planner without a guidance trajectory of its own is not solved)
        self.timings_ms.setdefault(f"mpcc_step_{extra.get('planners', 0)}_solves", []).append(
            (time.perf_counter() - t0) * 1e3)
        return m

    def _plan_and_select(self, state, predictions, path, guidance, now_s, extra) -> dict:
        g = self._usable_guidance(guidance, now_s)
        assignment = {}
        if g is not None and self.k > 0:
            idx = assign_trajectories(g.ids, g.costs, self._sel.followed, self.k,
                                      keep_class=self.config.tmpc.assignment == "keep_class")
            assignment = {j: i for j, i in enumerate(idx)}
            self._sel.followed = [int(g.ids[i]) if i >= 0 else -1 for i in idx]
        elif (self.config.tmpc.continue_without_guidance and self._sel.planner is not None
              and self._sel.planner != self.unguided and self._sel.planner < self.k):
            # no usable guidance: the planner of the last selected plan goes on as LMPCC from its
            # own warm start (Guidance-MPCC's single MPCC does), beside the unguided planner,
            # whose warm start may lie in another way past the pedestrians
            assignment = {self._sel.planner: CONTINUE}
        mode = self.config.tmpc.objective
        candidates = lambda outs: [  # noqa: E731
            Candidate(o.planner, o.cls, o.feasible, self._objective(o, g, mode), o,
                      clear=o.status == "ok") for o in outs]
        select = select_guided_first if mode == "guidance" else select_plan
        decided = None
        if mode == "guidance" and g is not None and self.config.tmpc.follow_guidance_choice:
            choice_cls = int(g.ids[g.selected])
            select = functools.partial(select_choice_first, choice_cls=choice_cls)
            if self.config.tmpc.command_when_decided:
                # the command need not wait for the other planners once the choice's plan is clear
                decided = lambda outs: choice_decides(candidates(outs), choice_cls) is not None  # noqa: E731
        pb = TickProblem(state, predictions, path, g, assignment, now_s)
        outcomes = self.pool.solve(pb, decided)
        self.timings_ms["mpcc_solve"].extend(o.step_ms for o in outcomes)
        for part, ms in getattr(self.pool, "last_ms", {}).items():
            self.timings_ms.setdefault(f"mpcc_{part}", []).append(ms)
        cands = candidates(outcomes)
        best = select_clear_first(cands, self._sel.cls, self.config.tmpc.consistency_factor,
                                  select)
        extra["planners"] = len(outcomes)
        extra["feasible"] = sum(c.feasible for c in cands)
        extra["solve_ms"] = max((o.step_ms for o in outcomes), default=0.0)
        extra["workers_lost"] = self.pool.lost
        if best is None:
            # a planner that refused to drive back along the path, or turns to it at rest
            # (core.py): the robot turns to the path's direction at rest, as a single MPCC does,
            # instead of waiting turned away
            turn = [o.status for o in outcomes if o.status in TURN_STATUSES]
            if turn:
                return self._brake(min(turn).split(":", 1)[1], state, now_s,
                                   _path_heading(path, state))
            return self._brake("none-feasible", state, now_s)
        o: PlannerOutcome = best.payload
        self._sel.cls = o.cls
        self._sel.planner = o.planner
        self._sel.last_plan = LastPlan(now_s, o.states, o.inputs)
        extra["selected_planner"] = o.planner
        extra["selected_class"] = o.cls
        return {"status": o.status, "method": o.method, "guidance_id": o.cls if o.cls >= 0 else -1,
                "states": o.states, "inputs": o.inputs, "solve_ms": o.solve_ms}

    @staticmethod
    def _objective(o: PlannerOutcome, g: GuidanceTrajectories | None, mode: str) -> float:
        """The objective the selection compares (`tmpc.objective`): 'own' the solve's optimum,
        'common' services/mpcc/selection.common_objective, 'guidance' the J_select of the
        trajectory a guided plan follows (its common objective for an unguided plan)."""
        if mode == "own":
            return o.objective_own
        if mode == "guidance" and o.cls != UNGUIDED_CLASS:
            hit = np.flatnonzero(np.asarray(g.ids) == o.cls) if g is not None else []
            return float(np.asarray(g.costs, float)[hit[0]]) if len(hit) else math.inf
        return o.objective_common

    def _brake(self, reason: str, state: RobotState, now_s: float,
               heading_rad: float | None = None) -> dict:
        x0 = np.array([state.x_m, state.y_m, state.heading_rad, state.v_mps, 0.0], float)
        if not np.all(np.isfinite(x0)):
            x0 = None
        b = self._braking.plan(x0, now_s, self._sel.last_plan, self._pedestrians(now_s),
                               heading_rad=heading_rad)
        return {"status": f"braking:{reason}", "method": "lmpcc", "guidance_id": -1,
                "states": b.states, "inputs": b.inputs, "accel": b.accel_mps2, "solve_ms": 0.0}

    def _pedestrians(self, now_s: float) -> np.ndarray | None:
        """Predicted pedestrian positions (n, N+1, 2) at now + k h for the braking plan's turn."""
        pred = self._last_predictions
        if pred is None or pred.count == 0 or now_s - pred.stamp_s > self.config.predictions_forget_age_s:
            return None
        pos = pred.positions_at(now_s + self.h * np.arange(self.N + 1))
        return pos[np.all(np.isfinite(pos.reshape(pos.shape[0], -1)), axis=1)]

    def _send(self, m: dict, now_s: float) -> MpccResult:
        self._seq += 1
        accel = m.get("accel", float(m["inputs"][0, 0]))
        cmd = VelocityCommand(stamp_s=now_s, v_mps=float(m["states"][1, 3]),
                              omega_radps=float(m["inputs"][0, 1]), accel_mps2=float(accel),
                              valid_for_s=self.config.command_valid_for_s, seq=self._seq,
                              status=m["status"])
        plan = MpccPlan(stamp_s=now_s, dt_s=self.h, method=m["method"], status=m["status"],
                        states=m["states"], inputs=m["inputs"], guidance_id=int(m["guidance_id"]),
                        solve_ms=float(m["solve_ms"]))
        return MpccResult(cmd, plan, m["status"], m["method"], 0.0)

    def take_timings_ms(self) -> dict[str, list]:
        """The times [ms] since the last call: `mpcc_solve` each planner's update, `mpcc_send`,
        `mpcc_local`, `mpcc_wait` the parts of each update (PlannerPool.solve),
        `mpcc_step_<n>_solves` the whole planning step (the solves and the selection) of the
        updates in which n planners solved."""
        out, self.timings_ms = self.timings_ms, {"mpcc_solve": []}
        return out
