"""The guidance service: a Node (common/runtime/node.py) around `GuidancePlanner`.

Inputs (latest value): robot/state, peds/predictions, path/reference. Output:
guidance/trajectories (every candidate, sampled at dt_s from ctx.now_s over the horizon) at
config.rate_hz. The node's only clock is ctx.now_s, so it runs unchanged in the lockstep
simulation and under the Zenoh runner.
"""
from __future__ import annotations

from common import keys
from common.config import WorldConfig
from common.messages import (GuidanceTrajectories, MpccPlan, PedestrianPredictions, ReferencePath,
                             RobotState)
from common.runtime.node import Input, Node, Output, TickContext
from services.guidance.config import GuidanceConfig, load_config
from services.guidance.core import GuidancePlanner, GuidanceResult


class GuidanceNode(Node):
    name = "guidance"
    inputs = (
        Input("state", keys.ROBOT_STATE, RobotState),
        Input("predictions", keys.PEDS_PREDICTIONS, PedestrianPredictions),
        Input("path", keys.PATH_REFERENCE, ReferencePath),
    )
    outputs = (Output("trajectories", keys.GUIDANCE_TRAJECTORIES, GuidanceTrajectories),)

    def __init__(self, config: GuidanceConfig, world: WorldConfig):
        self.config = config
        self.world = world
        self.rate_hz = config.rate_hz
        self.tick_on = None if config.tick_on == "schedule" else config.tick_on
        self.planner = GuidancePlanner(config, world)
        if config.consistency_from_plan:   # T-MPC: the selected plan's class (GuidancePlanner.follow_class)
            self.inputs = type(self).inputs + (Input("plan", keys.MPCC_PLAN, MpccPlan),)
        self.last_result: GuidanceResult | None = None
        self.ticks_without_inputs = 0

    def tick(self, ctx: TickContext) -> None:
        state = ctx.latest("state")
        path = ctx.latest("path")
        if state is None or path is None:      # nothing to plan from yet; predictions may be absent
            self.ticks_without_inputs += 1
            return
        if self.config.consistency_from_plan:
            plan = ctx.latest("plan")
            if plan is not None:
                self.planner.follow_class(int(plan.guidance_id))
        result = self.planner.step(state, ctx.latest("predictions"), path, ctx.now_s)
        self.last_result = result
        ctx.publish("trajectories", result.trajectories)

    def diagnostics_extra(self) -> dict:
        if self.last_result is None:
            return {"waiting_for_inputs": self.ticks_without_inputs}
        s = self.last_result.stats
        out = {k: s[k] for k in ("guards", "connectors", "trajectories", "samples", "attempts")}
        out["horizon_s"] = round(float(s["horizon_s"]), 3)
        out["selected_id"] = self.last_result.selected_id
        out.update({k: round(float(v), 3) for k, v in s.items() if k.startswith("ms_")})
        return out


def build_node(config_path: str | None = None, world: WorldConfig | None = None, **overrides) -> Node:
    """The guidance node from a YAML config (None: services/guidance/config.yaml) with top-level
    overrides (e.g. propagation=False), in `world` (default WorldConfig())."""
    return GuidanceNode(load_config(config_path, **overrides), world or WorldConfig())
