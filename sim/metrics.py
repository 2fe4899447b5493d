"""Metrics of EXPERIMENTS.md: collisions, clearance, task duration and compute-time statistics.

Definitions (per scenario and method):
- `runs`: runs executed; `collision_runs`: runs with at least one collision; `timeouts`: runs that
  did not finish within the time limit;
- `task_duration_s`: mean, std and median over *finished* runs of the simulated time from start
  to success;
- `severe_collision_runs`: runs whose min clearance is below -`SEVERE_INTRUSION_M` (the robot
  more than 0.05 m into a pedestrian); `safe_runs`: runs that succeeded without a severe
  collision and without touching a static obstacle (T-MPC++'s "tasks completed safely");
- `personal_space_s`: mean over runs of the time per run [s] with a pedestrian's edge within
  `INTIMATE_ZONE_M` (`intimate`) and `PERSONAL_ZONE_M` (`personal`) of the robot's edge;
- `path_irregularity_rad`: mean over runs of the absolute heading change per metre travelled
  [rad/m] (a run's total |change of heading| over its path length);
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
SEVERE_INTRUSION_M = 0.05   # EXPERIMENTS.md, "Harder worlds": a severe collision
INTIMATE_ZONE_M = 0.45      # proxemics zones measured from the robot's edge
PERSONAL_ZONE_M = 1.2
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
    (None if none); `collision_steps` how many simulation steps were in collision;
    `obstacle_collision` whether the robot's disc overlapped a static obstacle at any step, and
    `min_obstacle_clearance_m` its smallest gap [m] to one (inf / JSON null without obstacles);
    `safety_ticks` on how many of its `bridge_ticks` the robot bridge's safety layer changed the
    command.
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
    obstacle_collision: bool = False
    min_obstacle_clearance_m: float = math.inf
    intimate_s: float = 0.0             # time [s] with a pedestrian within INTIMATE_ZONE_M
    personal_s: float = 0.0             # time [s] with a pedestrian within PERSONAL_ZONE_M
    path_length_m: float = 0.0          # distance travelled [m]
    heading_change_rad: float = 0.0     # total absolute change of heading [rad]

    @property
    def severe_collision(self) -> bool:
        return bool(math.isfinite(self.min_clearance_m)
                    and self.min_clearance_m < -SEVERE_INTRUSION_M)

    @property
    def path_irregularity_rad(self) -> float | None:
        """Absolute heading change per metre travelled [rad/m] (None without travel)."""
        return self.heading_change_rad / self.path_length_m if self.path_length_m > 1e-9 else None
    safety_ticks: int = 0     # robot bridge ticks on which its safety layer changed the command
    bridge_ticks: int = 0     # robot bridge ticks in the run

    def to_dict(self) -> dict:
        d = asdict(self)
        for k in ("duration_s", "min_clearance_m", "first_collision_s",
                  "min_obstacle_clearance_m", "intimate_s",
                  "personal_s", "path_length_m", "heading_change_rad"):
            if d[k] is not None:
                d[k] = round(float(d[k]), 4)
        d["compute_ms_mean"] = {k: round(float(v), 3) for k, v in self.compute_ms_mean.items()}
        if not math.isfinite(self.min_clearance_m):
            d["min_clearance_m"] = None   # no pedestrian, or the run failed: JSON has no inf
        if not math.isfinite(self.min_obstacle_clearance_m):
            d["min_obstacle_clearance_m"] = None   # no static obstacle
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
    irregular = [r.path_irregularity_rad for r in records
                 if r.outcome != ERROR and r.path_irregularity_rad is not None]
    judged = [r for r in records if r.outcome != ERROR]
    duration = summary(durations, ("mean", "std"), empty=None)
    duration["median"] = float(np.median(durations)) if durations.size else None
    out = {
        "runs": len(records),
        "collision_runs": sum(1 for r in records if r.collided),
        "obstacle_collision_runs": sum(1 for r in records if r.obstacle_collision),
        "timeouts": sum(1 for r in records if r.outcome == TIMEOUT),
        "errors": sum(1 for r in records if r.outcome == ERROR),
        "finished": int(durations.size),
        "severe_collision_runs": sum(1 for r in records if r.severe_collision),
        # a static obstacle touched is unsafe too
        "safe_runs": sum(1 for r in records if r.outcome == SUCCESS and not r.severe_collision
                         and not r.obstacle_collision),
        "task_duration_s": duration,
        "personal_space_s": {
            "intimate": float(np.mean([r.intimate_s for r in judged])) if judged else None,
            "personal": float(np.mean([r.personal_s for r in judged])) if judged else None},
        "path_irregularity_rad": float(np.mean(irregular)) if irregular else None,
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
