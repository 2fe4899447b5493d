"""The robot bridge node in-process (the unit tests' Rig: the benchmark's road as a mission, 50 Hz)
with the real predictor (filterpy) fed detections of a pedestrian standing at (6, 0) with the
scenarios' 0.05 m noise; after 3 s at rest, full speed (3 m/s) straight at it for 6 s. Prints
the smallest true clearance [m] over the seeds (docs/faults.md, "Rogue commander test").

    PYTHONPATH=. python3 docs/results/safety_2026-12-23/standing_noisy.py SEEDS [OMEGA_RADPS]
"""
import math
import sys

import numpy as np

from common import keys
from common.messages import PedestrianDetections, VelocityCommand
from services.predictor.config import load_config as predictor_config
from services.predictor.core import Predictor
from tests.unit.test_robot_bridge_safety import R_PED, ROBOT, TICK_S, Rig


def run(seed: int, omega_radps: float = 0.0, ped=(6.0, 0.0), seconds: float = 6.0,
        warm_s: float = 3.0) -> float:
    rng = np.random.default_rng(seed)
    rig, predictor = Rig(), Predictor(predictor_config())
    ped = np.array(ped)
    worst = math.inf
    warm = int(warm_s / TICK_S)
    for k in range(warm + int(seconds / TICK_S)):
        t = rig.k * TICK_S
        if rig.k % 2 == 0:
            det = PedestrianDetections(stamp_s=t, ids=np.array([7]),
                                       positions_m=ped[None] + rng.normal(0, 0.05, (1, 2)))
            rig.bus.publish(keys.PEDS_DETECTIONS, det)
            rig.bus.publish(keys.PEDS_PREDICTIONS, predictor.step(det, t))
        cmd = (dict(v_mps=3.0, omega_radps=omega_radps, accel_mps2=2.0) if k >= warm
               else dict(v_mps=0.0, omega_radps=0.0, accel_mps2=0.0))
        rig.bus.publish(keys.ROBOT_CMD, VelocityCommand(stamp_s=t, **cmd))
        rig.ctx.tick(t)
        rig.k += 1
        s = rig.states[-1]
        worst = min(worst, math.hypot(s.x_m - ped[0], s.y_m - ped[1]) - ROBOT.radius_m - R_PED)
    return worst


if __name__ == "__main__":
    seeds = int(sys.argv[1])
    omega = float(sys.argv[2]) if len(sys.argv) > 2 else 0.0
    w = np.array([run(s, omega) for s in range(seeds)])
    print(f"omega {omega} rad/s, {seeds} seeds: smallest clearance min {w.min():.3f} m, "
          f"5th percentile {np.percentile(w, 5):.3f} m, median {np.median(w):.3f} m; "
          f"below 0: {(w < 0).sum()}")
