"""Metrics of EXPERIMENTS.md: collisions, clearance, task duration and compute-time statistics.

Definitions (per scenario and method):
- `runs`: runs executed; `collision_runs`: runs with at least one collision; `timeouts`: runs that
  did not finish within the time limit;
- `task_duration_s`: mean and std over *finished* runs of the simulated time from start to success;
- `min_clearance_m`: smallest centre distance minus both radii [m] (negative = overlap), the
  smallest over every run here (each run record keeps its own);
- `safety_ticks` / `bridge_ticks`: robot bridge ticks on which its safety layer changed the
  command / all bridge ticks, summed over the runs; `safety_runs`: runs with any such tick;
- `compute_ms`: per component (`mpcc`, `guidance`, `predictor`, ...) mean, std, p50, p95, max of
  the wall time [ms] of one update, pooled over every update of every run.

Standard deviations are population standard deviations (ddof = 0) so that a single run gives 0.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from common.stats import summary

SUCCESS = "success"
TIMEOUT = "timeout"
ERROR = "error"      # the run raised (a bug): kept in the record, counted in `errors`
# Quantile levels [%] kept per component so that `gmpcc plot` can draw compute-time
# distributions without storing every sample in the JSON.
QUANTILE_LEVELS_PCT = tuple(range(0, 101, 2))


def clearances_m(robot_xy_m: np.ndarray, peds_xy_m: np.ndarray, robot_radius_m: float,
                 ped_radius_m: float) -> np.ndarray:
    """Centre distance minus both radii [m] from the robot at (2,) to each pedestrian (n, 2)."""
    peds = np.asarray(peds_xy_m, dtype=float).reshape(-1, 2)
    d = np.linalg.norm(peds - np.asarray(robot_xy_m, dtype=float)[None, :], axis=1)
    return d - (robot_radius_m + ped_radius_m)


def is_collision(clearance_m: np.ndarray) -> bool:
    """A collision: some centre distance < robot radius + pedestrian radius (clearance < 0)."""
    c = np.asarray(clearance_m, dtype=float)
    return bool(c.size and np.min(c) < 0.0)


def timing_stats(samples_ms) -> dict:
    """{mean, std, p50, p95, max, count} [ms] of wall-time samples; NaN-free zeros when there
    are none."""
    return summary(samples_ms, ("mean", "std", "p50", "p95", "max", "count"))


@dataclass
class RunRecord:
    """The compact record of one run (what the bench JSON keeps per run).

    `duration_s` is the simulated time [s] to success (None on timeout); `min_clearance_m` the
    smallest clearance [m] over the run; `first_collision_s` the time [s] of the first collision
    (None if none); `collision_steps` how many simulation steps were in collision; `safety_ticks` on how many of
    its `bridge_ticks` the robot bridge's safety layer changed the command.
    """

    seed: int
    outcome: str
    duration_s: float | None
    min_clearance_m: float
    collided: bool
    first_collision_s: float | None = None
    collision_steps: int = 0
    compute_ms_mean: dict = field(default_factory=dict)
    error: str = ""
    safety_ticks: int = 0     # robot bridge ticks on which its safety layer changed the command
    bridge_ticks: int = 0     # robot bridge ticks in the run

    def to_dict(self) -> dict:
        d = asdict(self)
        for k in ("duration_s", "min_clearance_m", "first_collision_s"):
            if d[k] is not None:
                d[k] = round(float(d[k]), 4)
        d["compute_ms_mean"] = {k: round(float(v), 3) for k, v in self.compute_ms_mean.items()}
        if not math.isfinite(self.min_clearance_m):
            d["min_clearance_m"] = None   # no pedestrian, or the run failed: JSON has no inf
        if not self.error:
            del d["error"]
        return d


def aggregate(records: list[RunRecord], compute_samples_ms: dict[str, list]) -> dict:
    """The metrics of EXPERIMENTS.md from run records and pooled compute samples per component.

    `compute_samples_ms` maps a component name to a list of arrays (or one array) of wall times [ms].
    """
    finished = [r.duration_s for r in records if r.outcome == SUCCESS and r.duration_s is not None]
    durations = np.asarray(finished, dtype=float)
    clear = [r.min_clearance_m for r in records if np.isfinite(r.min_clearance_m)]
    out = {
        "runs": len(records),
        "collision_runs": sum(1 for r in records if r.collided),
        "timeouts": sum(1 for r in records if r.outcome == TIMEOUT),
        "errors": sum(1 for r in records if r.outcome == ERROR),
        "finished": int(durations.size),
        "task_duration_s": summary(durations, ("mean", "std"), empty=None),
        "min_clearance_m": float(min(clear)) if clear else None,
        "min_clearance_m_mean": float(np.mean(clear)) if clear else None,
        "safety_ticks": sum(r.safety_ticks for r in records),
        "bridge_ticks": sum(r.bridge_ticks for r in records),
        "safety_runs": sum(1 for r in records if r.safety_ticks),
        "compute_ms": {},
        "compute_ms_quantiles": {},
    }
    for comp, parts in sorted(compute_samples_ms.items()):
        x = _concat(parts)
        out["compute_ms"][comp] = timing_stats(x)
        if x.size:
            out["compute_ms_quantiles"][comp] = [round(float(q), 4) for q in
                                                 np.percentile(x, QUANTILE_LEVELS_PCT)]
    return out


def _concat(parts) -> np.ndarray:
    if isinstance(parts, np.ndarray):
        return parts.astype(float).ravel()
    arrays = [np.asarray(p, dtype=float).ravel() for p in parts]
    return np.concatenate(arrays) if arrays else np.zeros(0)
