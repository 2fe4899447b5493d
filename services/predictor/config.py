"""Configuration of the pedestrian predictor (defaults in `config.yaml` next to this file)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from common.config import bounded, choice, load_layered

DEFAULT_CONFIG_PATH = Path(__file__).with_name("config.yaml")


@dataclass(frozen=True)
class PredictorConfig:
    """Kalman tracks of pedestrians and their constant-velocity predictions.

    Motion model per track, state [x, y, vx, vy]: constant velocity driven by continuous white
    acceleration noise of power spectral density `accel_psd_m2ps3` (q) per axis. Measurement: the
    position with Gaussian noise of std `measurement_std_m` per axis.
    """

    rate_hz: float = bounded(20.0, 0.1, 1000.0)             # peds/predictions publication
    # a tick starts as detections arrive (the runner's tick_on), or only on the schedule
    tick_on: str = choice("detections", ("detections", "schedule"))
    # predictions are published only while the detector feed is live: at least one detections
    # message processed, the newest received less than this long ago. A dead detector must not
    # read as "no pedestrians": without predictions the planners see them age and treat the
    # pedestrians as unknown. 0.5 s: ten missed periods of the 20 Hz detector, as the MPCC's
    # predictions_max_age_s
    detections_timeout_s: float = bounded(0.5, 0.01, 60.0)
    horizon_steps: int = bounded(120, 0, 2000)              # N_PRM (Table I): 120 steps ...
    dt_s: float = bounded(0.05, 0.001, 1.0)                 # ... of h = 0.05 s: 6 s
    radius_m: float | None = bounded(None, 0.0, 5.0)        # null: the world's pedestrian radius
    measurement_std_m: float = bounded(0.05, 1e-4, 10.0)    # EXPERIMENTS.md sensor noise
    # q of the CV model: 0.02 m^2/s^3 keeps the velocity error near 0.065 m/s RMS at 20 Hz and
    # 0.05 m noise (smaller q: smoother but slower to follow a pedestrian who turns); position
    # std from q alone after 6 s: sqrt(q 6^3 / 3) = 1.2 m
    accel_psd_m2ps3: float = bounded(0.02, 0.0, 100.0)
    initial_velocity_std_mps: float = bounded(2.0, 0.01, 20.0)  # velocity prior of a new track
    track_timeout_s: float = bounded(1.0, 0.01, 60.0)       # delete a track undetected this long
    # association of detections without ids (-1): gated nearest neighbour on the innovation
    # d^T S^-1 d is chi^2(2): P(> g) = exp(-g / 2). 30 misses 3e-7 of true pairs (16 missed
    # 3e-4: spurious tracks in a crowd at 20 Hz) and still refuses a pedestrian 1 m away from a
    # settled track (S^1/2 ~ 0.06 m: d^T S^-1 d ~ 280)
    gate_mahalanobis2: float = bounded(30.0, 0.1, 1e4)
    gate_max_m: float = bounded(2.0, 0.01, 100.0)           # and never farther than this
    # a detection with a known id this far from its track's prediction restarts the track
    id_jump_m: float = bounded(2.0, 0.01, 1000.0)
    anonymous_id_base: int = bounded(1_000_000, 0, 2 ** 62)  # ids of tracks of id-less detections
    max_tracks: int = bounded(256, 1, 256)


def load_config(config_path: str | Path | None = None, **overrides) -> PredictorConfig:
    """The package's config.yaml (or `config_path`) with `overrides` (top-level fields) on top."""
    path = DEFAULT_CONFIG_PATH if config_path is None else config_path
    return load_layered(PredictorConfig, path, overrides)
