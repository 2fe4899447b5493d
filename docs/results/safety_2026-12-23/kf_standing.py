"""What the predictor (filterpy, its default config) makes of a pedestrian standing at (6, 0)
from 20 Hz detections with the scenarios' 0.05 m noise: 40 tracks of 10 s, each judged after its
first 2 s. Prints the position error now (RMS per axis, and percentiles of its norm), the
reported position std, and the estimated speed's percentiles (docs/faults.md, "Rogue commander
test": the velocity the safety layer used to carry over its horizon).

    PYTHONPATH=. python3 docs/results/safety_2026-12-23/kf_standing.py
"""
import numpy as np

from common.messages import PedestrianDetections
from services.predictor.config import load_config
from services.predictor.core import Predictor

if __name__ == "__main__":
    rng = np.random.default_rng(0)
    truth = np.array([6.0, 0.0])
    errors, stds, speeds = [], [], []
    for _ in range(40):
        predictor = Predictor(load_config())
        for k in range(200):
            t = k * 0.05
            det = PedestrianDetections(stamp_s=t, ids=np.array([0]),
                                       positions_m=truth[None] + rng.normal(0, 0.05, (1, 2)))
            pred = predictor.step(det, t + 0.01)
            if k > 40:
                now = np.array([t + 0.01])
                errors.append(pred.positions_at(now)[0, 0] - truth)
                stds.append(pred.position_std_at(now)[0, 0])
                speeds.append(np.linalg.norm(pred.velocities_mps[0]))
    errors = np.array(errors)
    print("position error now: RMS per axis", np.round(np.sqrt((errors ** 2).mean(axis=0)), 4),
          "m; norm p50 / p95 / p99", np.round(np.percentile(np.linalg.norm(errors, axis=1),
                                                            [50, 95, 99]), 4), "m")
    print(f"reported position std, median: {np.median(stds):.4f} m")
    print("estimated speed p50 / p95 / p99:", np.round(np.percentile(speeds, [50, 95, 99]), 3),
          "m/s")
