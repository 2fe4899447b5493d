"""Scenarios of EXPERIMENTS.md (built-in names and YAML scenario files) and pedestrian motion.

A `Scenario` is the validated file contents; `Scenario.instantiate(seed)` draws one run's
pedestrians (`PedestrianSet`) and the run's detection-noise generator. Run i of a bench with
base seed S uses seed S + i, so every method sees the same pedestrians in run i.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common.config import DEFAULT_ROAD_M, ConfigError, bounded, load, load_yaml
from common.geometry import Polyline
from common.messages import Mission
from common.world import Obstacle, parse_obstacles, to_wire

# The benchmark's protocol (EXPERIMENTS.md) for the robot bridge: a run ends past the end of the
# path or at the time limit, so the bridge aborts for neither a stall nor missing commands
# (a fault test cuts the commands and expects the run to go on)
BENCHMARK_BRIDGE_OPTIONS = {"no_progress_s": 0.0, "fault_s": 0.0}


@dataclass(frozen=True)
class FixedPedestrian:
    start: tuple[float, float]
    goal: tuple[float, float]
    speed_mps: float = bounded(1.0, 0.0, 10.0)


@dataclass(frozen=True)
class Region:
    x: tuple[float, float]
    y: tuple[float, float]

    def validate(self, prefix: str) -> None:
        for name, (lo, hi) in (("x", self.x), ("y", self.y)):
            if lo > hi:
                raise ConfigError(f"{prefix}.{name}" if prefix else name, f"[{lo}, {hi}] is empty")


@dataclass(frozen=True)
class RandomPedestrians:
    count: int = bounded(0, 0, 256)
    start_region: Region = field(default_factory=lambda: Region((2.0, 20.0), (-3.0, 3.0)))
    goal_region: Region = field(default_factory=lambda: Region((2.0, 20.0), (-3.0, 3.0)))
    speed_mps: float | tuple[float, float] = 0.7


@dataclass(frozen=True)
class Scenario:
    """A scenario file's contents (EXPERIMENTS.md, 'Scenario files')."""

    name: str
    reference_path: list[tuple[float, float]] = field(default_factory=lambda: list(DEFAULT_ROAD_M))
    road_width_m: float = bounded(6.0, 0.1, 100.0)
    time_limit_s: float = bounded(30.0, 0.1, 3600.0)
    pedestrians: list[FixedPedestrian] = field(default_factory=list)
    random: RandomPedestrians | None = None
    start_jitter_m: tuple[float, float] = (0.0, 0.0)
    detection_noise_std_m: float = bounded(0.05, 0.0, 10.0)
    obstacles: list[dict] = field(default_factory=list)

    def validate(self, prefix: str) -> None:
        parse_obstacles(self.obstacles)
        if len(self.reference_path) < 2:
            raise ConfigError("reference_path", "needs at least two waypoints")
        if any(j < 0 for j in self.start_jitter_m):
            raise ConfigError("start_jitter_m", "must not be negative")
        if self.random is not None and not isinstance(self.random.speed_mps, float):
            lo, hi = self.random.speed_mps
            if not 0 <= lo <= hi:
                raise ConfigError("random.speed_mps", f"[{lo}, {hi}] is not a range of speeds")

    @property
    def static_obstacles(self) -> tuple[Obstacle, ...]:
        """The static obstacles (common.world), vertical prisms in state-time."""
        return parse_obstacles(self.obstacles)

    @property
    def waypoints_m(self) -> np.ndarray:
        return np.asarray(self.reference_path, dtype=float)

    def start_pose(self) -> tuple[float, float, float]:
        """Where the robot starts a run (x_m, y_m, heading_rad): at the path's start, heading
        along it (EXPERIMENTS.md: (0, 0), heading 0), at rest."""
        path = Polyline(self.waypoints_m)
        tangent = path.tangent(0.0)
        return (float(path.points_m[0][0]), float(path.points_m[0][1]),
                float(np.arctan2(tangent[1], tangent[0])))

    def mission(self, v_ref_mps: float, stamp_s: float = 0.0,
                mission_id: str = "") -> Mission:
        """The run as a mission for the robot bridge: the reference path at `v_ref_mps` [m/s]
        within the time limit, end 'pass' (success once past the end, the benchmark's
        protocol), id `mission_id` (default: the scenario's name), with the static obstacles."""
        return Mission(stamp_s=float(stamp_s), id=mission_id or self.name, kind="path",
                       waypoints_m=self.waypoints_m, road_width_m=float(self.road_width_m),
                       v_ref_mps=float(v_ref_mps), time_limit_s=float(self.time_limit_s),
                       end="pass", obstacles=to_wire(self.static_obstacles))

    def instantiate(self, seed: int) -> "PedestrianSet":
        """Draw run `seed`'s pedestrians: jittered fixed ones, then the random ones."""
        rng = np.random.default_rng(seed)
        starts, vels = [], []
        jitter = np.asarray(self.start_jitter_m, dtype=float)
        for p in self.pedestrians:
            start = np.asarray(p.start, float) + rng.uniform(-jitter, jitter)
            goal = np.asarray(p.goal, float)
            starts.append(start)
            vels.append(_velocity_towards(start, goal, p.speed_mps))
        if self.random is not None and self.random.count > 0:
            r = self.random
            for _ in range(r.count):
                start = np.array([rng.uniform(*r.start_region.x), rng.uniform(*r.start_region.y)])
                goal = np.array([rng.uniform(*r.goal_region.x), rng.uniform(*r.goal_region.y)])
                speed = r.speed_mps if isinstance(r.speed_mps, float) else rng.uniform(*r.speed_mps)
                starts.append(start)
                vels.append(_velocity_towards(start, goal, speed))
        noise_rng = np.random.default_rng([seed, 7919])  # independent stream for sensor noise
        return PedestrianSet(np.reshape(starts, (-1, 2)), np.reshape(vels, (-1, 2)),
                             self.detection_noise_std_m, noise_rng)


def _velocity_towards(start: np.ndarray, goal: np.ndarray, speed_mps: float) -> np.ndarray:
    d = goal - start
    n = np.linalg.norm(d)
    return np.zeros(2) if n < 1e-9 else d / n * speed_mps


class PedestrianSet:
    """Constant-velocity pedestrians: true positions at time t and noisy detections of them.

    Pedestrians keep walking past their goal (EXPERIMENTS.md) and do not react to the robot.
    """

    def __init__(self, starts_m: np.ndarray, velocities_mps: np.ndarray, noise_std_m: float,
                 noise_rng: np.random.Generator):
        self.starts_m = np.asarray(starts_m, dtype=float)
        self.velocities_mps = np.asarray(velocities_mps, dtype=float)
        self.noise_std_m = float(noise_std_m)
        self._rng = noise_rng

    @property
    def count(self) -> int:
        return int(self.starts_m.shape[0])

    def positions(self, t_s: float) -> np.ndarray:
        """True positions (n, 2) at time t [s] since the start of the run."""
        return self.starts_m + self.velocities_mps * t_s

    def detect(self, t_s: float) -> np.ndarray:
        """Positions with Gaussian sensor noise of std `noise_std_m` per axis."""
        p = self.positions(t_s)
        if self.noise_std_m > 0:
            p = p + self._rng.normal(0.0, self.noise_std_m, size=p.shape)
        return p

    def futures(self, t_s: float, dt_s: float, steps: int) -> np.ndarray:
        """True constant-velocity futures (n, steps + 1, 2) from t: the oracle predictions."""
        k = np.arange(steps + 1) * dt_s
        return self.positions(t_s)[:, None, :] + self.velocities_mps[:, None, :] * k[None, :, None]


def _builtin(name: str) -> Scenario | None:
    if name == "headon-2":
        return Scenario(
            name=name,
            pedestrians=[FixedPedestrian((15.0, 0.6), (0.0, 0.6), 1.5),
                         FixedPedestrian((15.0, -0.6), (0.0, -0.6), 1.5)],
            start_jitter_m=(0.25, 0.1),
        )
    if name.startswith("random-"):
        try:
            count = int(name.split("-", 1)[1])
        except ValueError:
            return None
        if not 0 <= count <= 256:
            return None
        return Scenario(name=name, random=RandomPedestrians(count=count))
    return None


BUILTIN_SCENARIOS = ("headon-2", "random-4", "random-8", "random-16")


def load_scenario(name_or_file: str) -> Scenario:
    """A built-in scenario by name (headon-2, random-N) or a YAML scenario file.

    Raises ConfigError naming the field of a bad file, or the name if it is neither.
    """
    builtin = _builtin(name_or_file)
    if builtin is not None:
        return builtin
    path = Path(name_or_file)
    if not path.exists():
        raise ConfigError("scenario", f"{name_or_file!r} is neither a built-in scenario "
                                      f"({', '.join(BUILTIN_SCENARIOS)}, random-N) nor a file")
    scenario = load_yaml(Scenario, path)
    return scenario


def scenario_from_dict(data: dict) -> Scenario:
    return load(Scenario, data)
