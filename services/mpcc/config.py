"""Configuration of the MPCC (Table I of the paper as defaults; units in the field names).

Loaded with `common.config.load` / `load_yaml`, so a bad value is refused at start with a
`ConfigError` naming the field (`weights.contour`). The default file is `services/mpcc/mpcc.yaml`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from common.config import ConfigError, bounded, choice, load, load_yaml, read_yaml

DEFAULT_CONFIG_PATH = Path(__file__).with_name("mpcc.yaml")

SOLVERS = ("rti", "sqp", "ipopt")
COLLISION_MODES = ("linearised", "nonconvex")


@dataclass(frozen=True)
class MpccWeights:
    """Cost weights of J_local = sum_k w_c e_c^2 + w_l e_l^2 + w_v (v_k - vbar_k)^2 + w_a a_k^2 + w_w omega_k^2
    (paper Eq. in Sec. IV, Table I). Dimensionless relative weights on errors in m, m/s, m/s^2, rad/s."""

    contour: float = bounded(0.01, 0.0, 1e6)            # w_c for LMPCC (following the reference path) [1/m^2]
    contour_guidance: float = bounded(0.15, 0.0, 1e6)    # w_c when following a guidance trajectory [1/m^2]
    lag: float = bounded(0.01, 0.0, 1e6)                # w_l [1/m^2]
    velocity: float = bounded(0.3, 0.0, 1e6)            # w_v [s^2/m^2]
    acceleration: float = bounded(0.05, 0.0, 1e6)       # w_a [s^4/m^2]
    angular_velocity: float = bounded(0.05, 0.0, 1e6)   # w_omega [s^2/rad^2]


@dataclass(frozen=True)
class SlackConfig:
    """Exact (L1) penalties of the soft constraints: a slack costs `linear * s + quadratic * s^2`.
    The L1 term larger than any multiplier the cost can produce keeps the constraint exact
    whenever it can be met ("effectively hard")."""

    road_linear: float = bounded(100.0, 0.0, 1e8)          # per metre of road-bound violation
    road_quadratic: float = bounded(10.0, 1e-6, 1e8)       # per m^2
    collision_linear: float = bounded(1000.0, 0.0, 1e8)    # per metre of collision-constraint violation
    collision_quadratic: float = bounded(100.0, 1e-6, 1e8)  # per m^2


@dataclass(frozen=True)
class SplineConfig:
    """The contouring path as a C1 piecewise-cubic Hermite spline in arc length s over a window
    [s_robot - back_m, s_robot - back_m + segments * segment_length_m], re-fitted every update."""

    segments: int = bounded(8, 1, 64)
    segment_length_m: float = bounded(1.0, 0.05, 20.0)
    back_m: float = bounded(0.5, 0.0, 10.0)


@dataclass(frozen=True)
class TmpcConfig:
    """T-MPC++ (planner 'tmpc', services/mpcc/tmpc.py): `guided_planners` MPCCs each following
    one of the best distinct guidance trajectories plus (with `unguided`) one MPCC on the
    reference path, solved in `workers` spawned processes (0: in this process, one after the
    other); the plan of the guidance's own choice when it is feasible (`follow_guidance_choice`),
    else the lowest objective among the feasible plans, the planner that follows the previously
    selected class with its objective multiplied by `consistency_factor`."""

    guided_planners: int = bounded(4, 0, 16)
    unguided: bool = True
    consistency_factor: float = bounded(0.75, 0.0, 1.0)
    # objective compared (services/mpcc/selection.py): 'guidance' (the guided plans by the J_select
    # of the trajectory each follows, the unguided plan only when no guided one is feasible),
    # 'common' (every plan under one cost, the LMPCC's) or 'own' (each solve's own optimum)
    objective: str = choice("guidance", ("guidance", "common", "own"))
    # objective 'guidance': the plan of the guidance's own choice wins whenever it is feasible
    # (its J_select already has the guidance's consistency penalty), the consistency factor
    # deciding among the others; false: the factor on every plan (selection.py)
    follow_guidance_choice: bool = True
    # which guided planner follows which trajectory: 'rank' planner j the j-th best (planner 0
    # the guidance's choice, so the controller's own planner 0 is Guidance-MPCC's MPCC when its
    # workers are lost), 'keep_class' a planner keeps its class while that is among the best
    assignment: str = choice("rank", ("rank", "keep_class"))
    # no usable guidance: the planner of the last selected guided plan is solved too, without
    # guidance from its own warm start (as Guidance-MPCC's MPCC goes on as LMPCC)
    continue_without_guidance: bool = True
    workers: int = bounded(1, 0, 16)
    worker_timeout_s: float = bounded(5.0, 0.01, 600.0)   # an answer later than this: worker lost
    # Zenoh planner workers (`gmpcc service mpcc_worker`, services/mpcc/worker.py) by their
    # service names; non-empty: they replace the subprocess pool (`workers`), this process
    # keeps `local_planners` (default: planner 0 and the unguided one) so that it still
    # decides when every worker is lost
    remote_workers: list[str] = field(default_factory=list)
    local_planners: list[int] | None = None
    remote_deadline_s: float = bounded(0.04, 0.001, 10.0)   # an answer later than this: dropped
    # Zenoh workers, objective 'guidance' with follow_guidance_choice: the command goes out as
    # soon as the plan of the guidance's choice (the controller's own planner 0) is clear, since
    # no other plan can be selected then; the controller's other planners solve after it and the
    # workers' answers are counted when their query ends. false: each update waits for every
    # answer up to the deadline before its command
    command_when_decided: bool = True

    def planner_count(self) -> int:
        return self.guided_planners + (1 if self.unguided else 0)

    def unguided_index(self) -> int | None:
        return self.guided_planners if self.unguided else None

    def local_indices(self) -> list[int]:
        """The planners the controller holds itself beside its Zenoh workers."""
        if self.local_planners is not None:
            return list(self.local_planners)
        return sorted({0, self.unguided_index()} - {None} if self.guided_planners else
                      {self.unguided_index()} - {None})

    def validate(self, prefix: str) -> None:
        p = f"{prefix}." if prefix else ""
        names = self.remote_workers
        for i, name in enumerate(names):
            if not name or not all(c.isalnum() or c in "_-" for c in name):
                raise ConfigError(f"{p}remote_workers[{i}]", f"{name!r} is not a service name")
        if len(set(names)) != len(names):
            raise ConfigError(f"{p}remote_workers", "a worker named twice")
        if self.local_planners is not None:
            check_planners(self, self.local_planners, f"{p}local_planners", allow_empty=True)


def check_planners(t: "TmpcConfig", indices: list[int], name: str, allow_empty: bool = False) -> None:
    """Planner indices of a T-MPC config: 0 .. K-1 guided, K the unguided one (ConfigError
    naming `name` otherwise)."""
    n = t.planner_count()
    if not indices and not allow_empty:
        raise ConfigError(name, "no planner")
    for i, j in enumerate(indices):
        if isinstance(j, bool) or not isinstance(j, int) or not 0 <= j < n:
            raise ConfigError(f"{name}[{i}]", f"{j!r} is not a planner index 0..{n - 1} "
                                              f"({t.guided_planners} guided"
                                              + (f", {n - 1} the unguided one)" if t.unguided else ")"))
    if len(set(indices)) != len(indices):
        raise ConfigError(name, "a planner named twice")


@dataclass(frozen=True)
class MpccConfig:
    """The MPCC of Sec. IV: horizon, weights, constraints, solver and the safety behaviours."""

    horizon_steps: int = bounded(40, 2, 400)            # N_MPCC
    dt_s: float = bounded(0.05, 0.005, 1.0)             # h
    rate_hz: float = bounded(20.0, 0.1, 1000.0)         # node update rate
    # a tick starts as new predictions arrive and then waits for the guidance planned around
    # them while the guidance keeps pace (the runner's tick_on list, zenoh_runner.py), so that
    # the command follows the freshest guidance at one tick per cycle; 'predictions': on the
    # predictions alone (guidance used at the next tick); 'schedule': the fixed schedule only
    tick_on: str | tuple[str, ...] = field(default=("predictions", "guidance"), metadata={
        "choices": ("predictions", "guidance", "schedule")})
    max_pedestrians: int = bounded(16, 0, 64)           # nearest by predicted distance; the rest dropped
    collision: str = choice("linearised", COLLISION_MODES)  # paper's half-space, or ||p - o|| >= r + r_obs
    solver: str = choice("sqp", SOLVERS)                 # sqp: Gauss-Newton steps (hpipm) until the step is small
    sqp_max_iterations: int = bounded(3, 1, 200)        # for solver 'sqp' (rti: always 1)
    sqp_tolerance: float = bounded(0.05, 1e-12, 10.0)   # max |step| [m, rad, m/s] that ends the SQP
    max_extra_iterations: int = bounded(2, 0, 50)       # more Gauss-Newton steps for a plan the check refuses
    qp_max_iterations: int = bounded(50, 5, 1000)       # hpipm interior-point iterations
    qp_mode: str = choice("speed_abs", ("speed_abs", "speed", "balance", "robust"))  # hpipm's preset
    regularisation: float = bounded(1e-6, 0.0, 1.0)     # added to the Gauss-Newton Hessian diagonal
    weights: MpccWeights = field(default_factory=MpccWeights)
    slack: SlackConfig = field(default_factory=SlackConfig)
    spline: SplineConfig = field(default_factory=SplineConfig)
    guidance_max_age_s: float = bounded(0.3, 0.0, 60.0)       # older guidance -> LMPCC
    # the last metres of a path with end 'stop' are followed without guidance (LMPCC on the
    # path): the guidance trajectories come in beside the end point, where the robot bridge
    # stops the robot (0: guidance to the end)
    stop_approach_m: float = bounded(8.0, 0.0, 1000.0)
    predictions_max_age_s: float = bounded(0.5, 0.0, 60.0)    # older (or lost) -> pedestrians unknown
    predictions_forget_age_s: float = bounded(6.0, 0.0, 600.0)  # older predictions are not used at all
    unknown_speed_mps: float = bounded(0.25, 0.0, 20.0)        # speed cap while pedestrians are unknown
    # no predictions received yet -> pedestrians unknown (speed cap), not a clear road: a robot
    # whose predictor or detector is not up yet must not drive at full speed among people.
    # False: no predictions = no pedestrians (a planner used without any predictor)
    predictions_required: bool = True
    safety_margin_m: float = bounded(0.02, 0.0, 1.0)          # added to r + r_obs in the constraints only
    # static obstacles (the path's): half-space slots per stage for the nearest ones, and the
    # margin kept beyond the robot's radius
    static_obstacle_slots: int = bounded(2, 0, 16)
    static_margin_m: float = bounded(0.05, 0.0, 1.0)
    # prediction uncertainty: the constraints also keep this many standard deviations of each
    # predicted position (most uncertain axis, from the predictions' covariances), capped
    uncertainty_sigmas: float = bounded(1.0, 0.0, 10.0)
    uncertainty_margin_max_m: float = bounded(0.15, 0.0, 2.0)
    # reacting pedestrians: a margin growing linearly with the prediction's lead time t_k = k h,
    # min(margin_growth_mps * t_k, margin_growth_max_m), added to the one above (0: off)
    margin_growth_mps: float = bounded(0.0, 0.0, 10.0)
    margin_growth_max_m: float = bounded(0.3, 0.0, 2.0)
    collision_tolerance_m: float = bounded(0.0, 0.0, 1.0)     # check: refuse a plan closer than r + r_obs - this
    # braking plan at rest turns in place away from a pedestrian predicted within r + r_obs + this
    # of the stop position (0: never turns); see services/mpcc/braking.py
    turn_in_place_range_m: float = bounded(0.5, 0.0, 10.0)
    # a plan that ends more than this behind its start along the reference path is not sent: the
    # robot brakes and, at rest, turns to the path's direction (core.py, docs/faults.md)
    backward_limit_m: float = bounded(1.0, 0.0, 1000.0)
    # at rest and facing more than this away from the reference path's direction: turn in place
    # towards it instead of planning (core.py); pi or more: never
    turn_to_path_rad: float = bounded(1.5707963267948966, 0.0, 4.0)
    command_valid_for_s: float = bounded(0.25, 0.0, 10.0)     # VelocityCommand.valid_for_s
    init_from_guidance: bool = True                            # re-initialise on a new selected guidance ID
    planner: str = choice("mpcc", ("mpcc", "tmpc"))            # tmpc: parallel guided planners (`tmpc`)
    tmpc: TmpcConfig = field(default_factory=TmpcConfig)

    def validate(self, prefix: str) -> None:
        p = f"{prefix}." if prefix else ""
        if isinstance(self.tick_on, str):
            if self.tick_on not in ("predictions", "schedule"):
                raise ConfigError(f"{p}tick_on", f"{self.tick_on!r} alone: predictions, "
                                  "schedule or [predictions, guidance]")
        elif (not self.tick_on or self.tick_on[0] != "predictions"
              or len(set(self.tick_on)) != len(self.tick_on) or "schedule" in self.tick_on):
            raise ConfigError(f"{p}tick_on", f"{list(self.tick_on)!r}: a list starts with "
                              "predictions, then guidance (each once)")
        reach = self.spline.segments * self.spline.segment_length_m - self.spline.back_m
        if reach <= 0:
            raise ConfigError(f"{p}spline.segments", "the spline window must reach ahead of the robot")
        if self.predictions_forget_age_s < self.predictions_max_age_s:
            raise ConfigError(f"{p}predictions_forget_age_s", "must not be below predictions_max_age_s")
        if self.tmpc.guided_planners == 0 and not self.tmpc.unguided:
            raise ConfigError(f"{p}tmpc.guided_planners", "no planner at all (and tmpc.unguided false)")


def load_config(path: str | Path | None = None, **overrides) -> MpccConfig:
    """Load the MPCC config from `path` (default: services/mpcc/mpcc.yaml), top-level keys
    overridden by `overrides` (e.g. solver='ipopt'). Raises ConfigError naming a bad field."""
    path = Path(path) if path is not None else DEFAULT_CONFIG_PATH
    if not overrides:
        return load_yaml(MpccConfig, path)
    data = {**read_yaml(path), **overrides}
    return load(MpccConfig, data)
