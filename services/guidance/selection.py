"""Spline selection (Section III-E): J_select and the choice of the lowest-cost trajectory.

    J_select = sum_i [ w_L ||p_i - p_{i-1}|| + w_V | ||v_i|| - v_ref | + w_a alpha^i ||a_i|| ] + w_c C

with samples i at constant time intervals along the spline, C = 1 when the trajectory's ID is not
the one selected in the previous iteration (a constant penalty, added once per trajectory).
Multi-goal extension: + w_goal * (goal's lateral distance from the preferred goal [m]).

Beyond the paper, the consistency penalty has a relative part: w_c C becomes
(w_c + f J_prev) C, with J_prev the cost (without penalty) of the previously selected trajectory
when it is still a candidate, so that another trajectory must be cheaper by the fraction f to
take over ("it should significantly outperform it", Section III-E). Why: the cost of one way
past the pedestrians jumps between iterations (its connectors are resampled and replaced, which
moves its accelerations) by far more than the constant w_c, so a constant penalty alone let the
selection flip between left and right in the head-on encounter (services/guidance/README.md).
"""
from __future__ import annotations

import numpy as np

from services.guidance.config import SelectionConfig


def selection_costs(pos: np.ndarray, vel: np.ndarray, acc: np.ndarray, v_ref_mps: float,
                    ids: np.ndarray, previous_id: int, cfg: SelectionConfig,
                    goal_costs_m: np.ndarray | None = None) -> np.ndarray:
    """J_select (M,) from samples pos, vel, acc (M, S, 2) [m, m/s, m/s^2]."""
    length = np.sum(np.linalg.norm(np.diff(pos, axis=1), axis=2), axis=1)
    speed_err = np.sum(np.abs(np.linalg.norm(vel, axis=2) - v_ref_mps), axis=1)
    discount = cfg.acceleration_discount ** np.arange(pos.shape[1])
    accel = np.sum(discount[None] * np.linalg.norm(acc, axis=2), axis=1)
    ids = np.asarray(ids)
    cost = (cfg.length_weight * length + cfg.velocity_weight * speed_err
            + cfg.acceleration_weight * accel)
    if goal_costs_m is not None:
        cost = cost + cfg.goal_weight * np.asarray(goal_costs_m, float)
    switch = ids != previous_id
    previous_cost = cost[~switch].min() if np.any(~switch) else 0.0
    return cost + switch * (cfg.consistency_weight + cfg.consistency_fraction * previous_cost)
