"""Typed configuration of the guidance planner (Section III of de Groot et al., ICRA 2023; Table I).

Every tunable lives here, with its unit in its name and a declared range; the default file is
`services/guidance/config.yaml` (units in comments). `load_config(path, **overrides)` applies
overrides on top of the file through the same validation.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from common.config import bounded, choice, load_layered

DEFAULT_CONFIG_PATH = Path(__file__).with_name("config.yaml")


@dataclass(frozen=True)
class SmoothingConfig:
    """Step 1 of the spline optimisation: weights of J_points = J_geo + J_smooth + J_obst + J_vel
    (eq. `spline_cost`, Table I 'Points (w)') and the number of control points (Table I 'Splines')."""

    geometric_weight: float = bounded(25.0, 0.0, 1e6)
    smoothness_weight: float = bounded(10.0, 0.0, 1e6)
    obstacle_weight: float = bounded(0.5, 0.0, 1e6)
    velocity_weight: float = bounded(0.01, 0.0, 1e6)
    control_points: int = bounded(20, 4, 200)
    # Obstacles farther than this from a geometric control point add no obstacle cost (their
    # exponential weight is below exp(-range) anyway); keeps the cost local.
    obstacle_range_m: float = bounded(4.0, 0.0, 100.0)


@dataclass(frozen=True)
class SelectionConfig:
    """J_select (Section III 'Spline Selection', Table I 'Splines')."""

    length_weight: float = bounded(1.0, 0.0, 1e6)          # w_L [1/m]
    velocity_weight: float = bounded(100.0, 0.0, 1e6)      # w_V [s/m]
    acceleration_weight: float = bounded(100.0, 0.0, 1e6)  # w_a [s^2/m]
    consistency_weight: float = bounded(25.0, 0.0, 1e6)    # w_c (C = 1 if not the previous ID)
    # f: relative part of the consistency penalty, f * J of the previously selected (selection.py)
    consistency_fraction: float = bounded(0.3, 0.0, 10.0)
    acceleration_discount: float = bounded(0.95, 0.0, 1.0)  # alpha
    # Samples at constant time intervals over the horizon. The paper does not give the count; 20
    # is Table I's 'Points' of the same 'Splines' row (the control-point count), a decision.
    samples: int = bounded(20, 2, 1000)
    # Multi-goal extension: cost per metre of a goal's lateral distance from the preferred goal.
    goal_weight: float = bounded(25.0, 0.0, 1e6)


@dataclass(frozen=True)
class GuidanceConfig:
    """The guidance planner: Visibility-PRM in (x, y, t), topology, propagation, smoothing, selection."""

    rate_hz: float = bounded(20.0, 0.1, 1000.0)
    # a tick starts as predictions arrive (the runner's tick_on), or only on the schedule
    tick_on: str = choice("predictions", ("predictions", "schedule"))
    horizon_steps: int = bounded(120, 2, 2000)        # N_PRM (Table I)
    dt_s: float = bounded(0.05, 0.001, 1.0)           # h: spacing of the published samples
    seed: int = bounded(0, 0, 2**31 - 1)
    debug: bool = False                                # fill GuidanceResult.debug every step

    # Visibility-PRM (Algorithm 1)
    max_samples: int = bounded(40, 0, 10000)          # new samples per iteration (sample limit)
    time_limit_ms: float = bounded(0.0, 0.0, 10000.0)  # 0: off (a wall-clock limit is not deterministic)
    sampling: str = choice("arc", ("arc", "box"))      # P_PRM: forward-directed arc or road box
    arc_half_angle_rad: float = bounded(1.2, 0.05, 3.1416)
    sample_time_margin_s: float = bounded(0.2, 0.0, 10.0)  # samples in [margin, T - margin]
    oversampling: int = bounded(4, 1, 50)              # candidates drawn per kept sample (one batch)
    check_acceleration: bool = True                     # ConnectionInvalid also checks |a| <= limits
    segment_check: str = choice("cv", ("cv", "piecewise"))  # see obstacles.segment_min_distance
    topology: str = choice("uvd", ("uvd",))            # TopologyComparator implementation
    topology_check_dt_s: float = bounded(0.1, 0.005, 10.0)  # spacing of Definition 1's discrete s
    # Length(tau) when a connector replaces an equivalent one: 'state_time' measures segments in X
    # with time made a length by v_ref (sqrt(dx^2 + dy^2 + (v_ref dt)^2)), which prefers an even
    # pace; 'planar' is the path length in the plane.
    replace_length: str = choice("state_time", ("state_time", "planar"))
    max_trajectories: int = bounded(8, 1, 64)          # distinct geometric trajectories kept
    max_search_paths: int = bounded(64, 1, 100000)     # DFS stops after this many start-goal paths

    # Beyond the paper: the state-time obstacles are discs of R = r + r_obs + this [m]. Why: the
    # MPCC keeps r + r_obs + its safety margin + up to 0.15 m of prediction uncertainty, so a
    # guidance trajectory through a gap that is free only at R leads the MPCC into a gap it must
    # not take: it braked to a standstill there, or sent plans that overlap (README.md here).
    clearance_margin_m: float = bounded(0.1, 0.0, 1.0)
    # reacting pedestrians: R grows with the time t of the check, by min(clearance_growth_mps t,
    # clearance_growth_max_m), as the MPCC's margin_growth_mps does (0: off); services/guidance/obstacles.py
    clearance_growth_mps: float = bounded(0.1, 0.0, 10.0)
    clearance_growth_max_m: float = bounded(0.15, 0.0, 2.0)

    # Goal (Section IV 'Notes on Implementation')
    goal_lateral_step_m: float = bounded(0.1, 0.01, 10.0)  # projection search to a free goal
    horizon_reductions: int = bounded(2, 0, 20)        # retries with a shorter horizon
    horizon_reduction_factor: float = bounded(0.6, 0.1, 0.95)
    # beyond a shortened horizon: the spline's own straight continuation at its end velocity, or
    # on along the reference path (core.along_path_beyond; docs/worlds.md, "Known problem")
    beyond_horizon: str = choice("straight", ("straight", "along_path"))
    adaptive_horizon: bool = True                        # start one level above the last one used
    multi_goal: bool = True                             # goal row across the road (beyond the paper)
    goal_count: int = bounded(5, 1, 51)                 # goals in the row (multi_goal)

    # Propagation (Section III 'Propagating Guidance Trajectories'); off for the ablation
    propagation: bool = True
    resample_min_time_s: float = bounded(0.05, 0.0, 10.0)  # a node this close to now is resampled
    # Beyond the paper: a path with an unknown segment set takes the ID of a UVD-equivalent
    # previous trajectory (core.GuidancePlanner._reidentify), and the previously selected
    # trajectory's segment IDs survive a replacement (prm.build_graph)
    reidentify_by_topology: bool = True
    # T-MPC (method `tmpc`): the consistency term sees the class (trajectory ID) of the plan the
    # MPCC selected (mpcc/plan guidance_id) instead of this planner's own selection, since the
    # MPCC's choice among its guided planners is what the robot follows
    consistency_from_plan: bool = False

    smoothing: SmoothingConfig = field(default_factory=SmoothingConfig)
    selection: SelectionConfig = field(default_factory=SelectionConfig)

    @property
    def horizon_s(self) -> float:
        return self.horizon_steps * self.dt_s


def load_config(path: str | Path | None = None, **overrides) -> GuidanceConfig:
    """The guidance config from `path` (None: the default file) with top-level `overrides`."""
    return load_layered(GuidanceConfig, DEFAULT_CONFIG_PATH if path is None else path, overrides)
