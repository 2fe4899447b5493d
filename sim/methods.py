"""The methods a lockstep run can drive the robot with, and the service nodes each one needs.

- `lmpcc`: predictor + MPCC without guidance (the paper's LMPCC baseline);
- `guidance`: predictor + guidance planner + MPCC following the selected guidance (the paper's
  Guidance-MPCC);
- `tmpc`: predictor + guidance planner + T-MPC++ (services/mpcc/tmpc.py: K guided MPCCs and an
  unguided one, the best feasible plan selected; the guidance's consistency follows it);
- `orca`: predictor + ORCA from the optional `pyrvo` package (a standard crowd-navigation baseline);
- `straight`: a pure-pursuit follower blind to pedestrians, for testing the framework only.

The services of each method are `common.registry.METHOD_SERVICES`, the table the service
processes are started from too. Every method has the robot bridge (the simulated robot) and,
unless predictions come from the oracle, the predictor; the lockstep simulation builds those for
every run. The expensive nodes (MPCC, guidance) are built once per worker (`Planners`) and reset
between runs.
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass, field

from common.config import WorldConfig
from common.registry import METHOD_OVERRIDES, METHOD_SERVICES, factory
from common.runtime.node import Node

METHODS = tuple(METHOD_SERVICES)
BENCH_METHODS = ("lmpcc", "guidance", "tmpc", "orca")   # `straight` is a test controller, not a method
# services the lockstep simulation builds afresh for every run (cheap); the others of a method
# are its planners
PER_RUN_SERVICES = ("robot_bridge", "predictor")


def build_service_node(service: str, config_path: str | None, world: WorldConfig, **overrides) -> Node:
    """`build_node(config_path, world=world, **overrides)` of a registered service
    (common.registry: `services.<service>.node`)."""
    return factory(service)(config_path, world=world, **overrides)


# Attributes under which a service node keeps its algorithm core (services/*/node.py).
_CORE_ATTRIBUTES = ("core", "planner")


def reset_node(node: Node, seed: int) -> bool:
    """Reset a node between runs: `node.reset(seed=...)` or `node.reset()`; failing that, the
    reset of its algorithm core (`node.core` / `node.planner`, whose state is the run's state:
    warm starts, tracks, graphs, random streams; the node itself keeps only diagnostics).
    False if there is neither: the caller rebuilds the node."""
    for target in (node, *(getattr(node, a, None) for a in _CORE_ATTRIBUTES)):
        reset = getattr(target, "reset", None)
        if target is None or reset is None:
            continue
        try:
            params = inspect.signature(reset).parameters
        except (TypeError, ValueError):
            params = {}
        if "seed" in params:
            reset(seed=seed)
        else:
            reset()
        return True
    return False


@dataclass
class Planners:
    """The method's planner nodes (the robot bridge and the predictor are cheap and built afresh
    for every run by the simulation), built once per worker: guidance before MPCC.

    `reset(seed)` prepares them for a new run; a node without a `reset` is rebuilt instead, so
    that no state (warm starts, trajectory IDs, random streams) leaks from one run into the next.
    """

    method: str
    world: WorldConfig
    config_paths: dict = field(default_factory=dict)   # service name -> its config file
    overrides: dict = field(default_factory=dict)      # service name -> {field: value}
    nodes: list = field(default_factory=list)

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r} (one of {', '.join(METHODS)})")
        self._builders = self._make_builders()
        self.nodes = [build() for build in self._builders]
        self._used = [False] * len(self.nodes)   # a node fresh from its builder needs no reset

    def _make_builders(self) -> list:
        """The method's planner services (common.registry.METHOD_SERVICES; the MPCC follows
        guidance when it gets some: without a guidance node it is LMPCC), then its controller."""
        m, w, paths = self.method, self.world, self.config_paths

        def service(name):
            options = {**METHOD_OVERRIDES.get(m, {}).get(name, {}), **self.overrides.get(name, {})}
            return lambda: build_service_node(name, paths.get(name), w, **options)
        builders = [service(n) for n in METHOD_SERVICES[m] if n not in PER_RUN_SERVICES]
        if m == "straight":
            from services.baselines.node import PursuitNode
            builders.append(lambda: PursuitNode(w.robot))
        elif m == "orca":
            from services.baselines.node import OrcaNode
            builders.append(lambda: OrcaNode(w))
        return builders

    def reset(self, seed: int) -> None:
        """Prepare every node for a run with `seed` (and mark them used by it)."""
        for i, node in enumerate(self.nodes):
            if not reset_node(node, seed) and self._used[i]:
                # no reset: a fresh node is the only way to be sure nothing carries over
                node.close()
                self.nodes[i] = self._builders[i]()
            self._used[i] = True

    def close(self) -> None:
        for n in self.nodes:
            n.close()
