"""The MPCC service: plans from the latest robot state, predictions, reference path and guidance;
publishes robot/cmd (the plan's first step) and mpcc/plan at `rate_hz` (default 20 Hz).

Clock: ctx.now_s only. Without robot state nothing is published (nothing to plan from). Without
guidance, or with guidance older than `guidance_max_age_s`, the core runs as LMPCC and says so in
the diagnostics (`method`). Predictions are re-sampled to the MPCC's own time by their stamps;
stale, lost or never received predictions (the predictor publishes only while its detector feed
is live) cap the speed (`unknown_speed_mps`; `predictions_required`). A failed solve publishes the
braking command along the last feasible plan, never silence. Without a reference path (no
mission yet: the robot bridge publishes one only while a mission is active) nothing is
published: the robot has nowhere to go.
"""
from __future__ import annotations

import numpy as np

from common import keys
from common.config import WorldConfig
from common.geometry import Polyline
from common.messages import (GuidanceTrajectories, MpccPlan, PedestrianPredictions, ReferencePath,
                             RobotState, TmpcPlans, TmpcProblem, VelocityCommand)
from common.runtime.node import Ask, Input, Node, Output, TickContext
from services.mpcc.config import MpccConfig, load_config
from services.mpcc.core import Mpcc
from services.mpcc.tmpc import Tmpc
from services.mpcc.tmpc_remote import RemotePool


class MpccNode(Node):
    name = "mpcc"
    inputs = (
        Input("state", keys.ROBOT_STATE, RobotState),
        Input("predictions", keys.PEDS_PREDICTIONS, PedestrianPredictions),
        Input("path", keys.PATH_REFERENCE, ReferencePath),
        Input("guidance", keys.GUIDANCE_TRAJECTORIES, GuidanceTrajectories),
    )
    outputs = (
        Output("cmd", keys.ROBOT_CMD, VelocityCommand),
        Output("plan", keys.MPCC_PLAN, MpccPlan),
    )

    def __init__(self, config: MpccConfig, world: WorldConfig):
        self.config = config
        self.world = world
        self.rate_hz = config.rate_hz
        self.tick_on = None if config.tick_on == "schedule" else config.tick_on
        # planner 'tmpc': several MPCCs and a selection (services/mpcc/tmpc.py), same interface
        remote = config.planner == "tmpc" and bool(config.tmpc.remote_workers)
        self.core = (Tmpc(config, world, RemotePool if remote else None) if config.planner == "tmpc"
                     else Mpcc(config, world))
        if remote:   # T-MPC's planners on Zenoh workers (services/mpcc/tmpc_remote.py)
            self.asks = (Ask("tmpc", keys.TMPC_SOLVE + "/*", TmpcProblem, TmpcPlans),)
        if isinstance(self.core, Mpcc):   # tmpc's planners build it on first use
            self.core.prepare_static()     # at start, not at the first path with obstacles
        self._extra: dict = {"method": "none", "status": "no-state"}
        self.counts = {"ticks": 0, "planned": 0, "braking": 0, "no_state": 0, "no_path": 0}
        self._approach: tuple = (None, None)   # (path, its Polyline) of _stop_approach

    def tick(self, ctx: TickContext) -> None:
        self.counts["ticks"] += 1
        state = ctx.latest("state")
        if state is None:
            self.counts["no_state"] += 1
            self._extra = {"method": "none", "status": "no-state"}
            return
        path = ctx.latest("path")
        if path is None:
            self.counts["no_path"] += 1
            self._extra = {"method": "none", "status": "no-path"}
            return
        guidance = None if self._stop_approach(state, path) else ctx.latest("guidance")
        if self.asks and hasattr(ctx, "ask"):   # the lockstep Bus has none: own planners only
            self.core.attach(lambda msg, timeout_s: ctx.ask("tmpc", msg, timeout_s))
        result = self.core.step(state, ctx.latest("predictions"), path, guidance, ctx.now_s)
        ctx.publish("cmd", result.command)
        ctx.publish("plan", result.plan)
        finish = getattr(self.core, "finish", None)
        if finish is not None:   # T-MPC: the update's work the command did not wait for
            finish()
        self.counts["planned"] += 1
        if result.status.startswith("braking"):
            self.counts["braking"] += 1
        self._extra = result.extra

    def _stop_approach(self, state: RobotState, path: ReferencePath) -> bool:
        """Within `stop_approach_m` of the end of a path that ends with a stop."""
        if path.end != "stop" or not self.config.stop_approach_m > 0:
            return False
        if path is not self._approach[0]:
            try:
                self._approach = (path, Polyline(path.waypoints_m))
            except ValueError:   # a bad path: the core brakes on it
                self._approach = (path, None)
        ref = self._approach[1]
        return ref is not None and (ref.length_m - ref.project(np.array([state.x_m, state.y_m]))
                                    <= self.config.stop_approach_m)

    def tick_timings_ms(self) -> dict:
        """Times [ms] inside the last ticks beyond the tick's own (T-MPC: `mpcc_solve`, each
        planner's update), for the lockstep simulation's compute components."""
        take = getattr(self.core, "take_timings_ms", None)
        return take() if take is not None else {}

    def close(self) -> None:
        close = getattr(self.core, "close", None)
        if close is not None:
            close()
        super().close()

    def diagnostics_extra(self) -> dict:
        keep = ("method", "status", "guidance_age_s", "predictions_age_s", "peds_unknown", "solve_ms",
                "compute_ms", "iterations", "solver_status", "n_peds", "init", "planners", "feasible",
                "selected_planner", "selected_class", "workers_lost")
        out = {k: v for k, v in self._extra.items() if k in keep}
        out.update({f"{k}_count": v for k, v in self.counts.items()})
        out.update(getattr(self.core, "diagnostics", dict)())   # T-MPC: per-worker figures
        out["solver"] = self.config.solver
        return out


def build_node(config_path: str | None = None, world: WorldConfig | None = None, **overrides) -> MpccNode:
    """The MPCC node from its config file (default services/mpcc/mpcc.yaml) with top-level
    `overrides` (e.g. solver='ipopt'); a bad value raises ConfigError naming the field."""
    return MpccNode(load_config(config_path, **overrides), world or WorldConfig())
