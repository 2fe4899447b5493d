"""The robot bridge node in-process (the unit tests' Rig: the benchmark's road as a mission, 50 Hz)
with the real predictor (filterpy) fed detections of a pedestrian standing at (6, 0) with the
scenarios' 0.05 m noise; after 3 s at rest, full speed (3 m/s) straight at it for 6 s
(tests/unit/test_robot_bridge_safety.py, `at_a_standing_pedestrian`). Prints the smallest true
clearance [m] over the seeds (docs/faults.md, "Rogue commander test").

    PYTHONPATH=. python3 docs/results/safety_2026-12-23/standing_noisy.py SEEDS [OMEGA_RADPS]
"""
import sys

import numpy as np

from tests.unit.test_robot_bridge_safety import at_a_standing_pedestrian

if __name__ == "__main__":
    seeds = int(sys.argv[1])
    omega = float(sys.argv[2]) if len(sys.argv) > 2 else 0.0
    w = np.array([at_a_standing_pedestrian(s, rest_s=3.0, total_s=9.0, omega_radps=omega)[0]
                  for s in range(seeds)])
    print(f"omega {omega} rad/s, {seeds} seeds: smallest clearance min {w.min():.3f} m, "
          f"5th percentile {np.percentile(w, 5):.3f} m, median {np.median(w):.3f} m; "
          f"below 0: {(w < 0).sum()}")
