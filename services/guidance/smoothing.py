"""Spline optimisation (Section III-D): step 1, the closed-form point optimisation; step 2, cubic
splines in x(t) and y(t) through the optimised points with the robot's velocity at t = 0.

Step 1 minimises, over control points Q_1..Q_{P-1} (Q_0 is held at the robot's position: the
trajectory starts where the robot is),

    J_points = w_geo  sum_i ||Q_i - Qbar_i||^2                               (eq. geometric_cost)
             + w_sm   sum_{i=1}^{P-2} ||Q_{i-1} - 2 Q_i + Q_{i+1}||^2        (J_smooth)
             + w_obs  sum_i sum_j (Q_i^T H_ij Q_i + f_ij^T Q_i)              (J_obst)
             + w_vel  sum_i ||Q_i - Q^v_i||^2                                (J_vel)

a quadratic, unconstrained problem solved as one linear system (2 P_q q = -g).

Obstacle cost, deviation from the paper (documented on purpose). The paper writes, with
A = Qbar_i - o (not normalised), H = A A^T / 2 and f = -(1 + r + r_obs) A - 2 H o. Expanding,
Q^T H Q + f^T Q = 1/2 (A.(Q - o))^2 - (1 + r + r_obs) A.(Q - o) + const, minimal where
A.(Q - o) = 1 + r + r_obs, i.e. at a distance (1 + r + r_obs) / |A| from o along A: for any point
farther than sqrt(1 + r + r_obs) ~ 1.27 m this *pulls the point towards the obstacle*, with a
stiffness |A|^2 / 2 that grows with distance. What the text describes is the second-order Taylor
expansion of an exponential penalty of the linear distance z = n.(Q - o), n = A / |A|:
exp(-(z - R)), R = r + r_obs. Expanded at the current distance z = dbar = |A| it is
w (1/2 z^2 - (1 + dbar) z) + const with w = exp(-(dbar - R)), i.e.

    H_ij = w n n^T / 2,   f_ij = -w (1 + dbar) n - 2 H_ij o,

the paper's form with A normalised, (r + r_obs) replaced by dbar, and the exponential weight w.
Its minimum is 1 m farther from the obstacle than Qbar_i (it always pushes away), and its weight
fades with the distance; obstacles beyond `obstacle_range_m` are left out.

Velocity cost: V_i = (Qbar_{i+1} - Qbar_i) / dt, Q^v_0 = the robot's position (the paper says
"equal to the current velocity of the robot"; a position must start at the robot, so the robot's
velocity enters through the spline's boundary condition instead), Q^v_{i+1} = Q^v_i +
v_ref V_i / ||V_i|| dt.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.interpolate import CubicSpline

from services.guidance.config import SmoothingConfig


def geometric_points(path_xyt: np.ndarray, times_s: np.ndarray) -> np.ndarray:
    """Qbar (P, 2): the geometric (piecewise-linear) trajectory sampled at times [s]."""
    t = np.clip(times_s, path_xyt[0, 2], path_xyt[-1, 2])
    return np.stack([np.interp(t, path_xyt[:, 2], path_xyt[:, 0]),
                     np.interp(t, path_xyt[:, 2], path_xyt[:, 1])], axis=1)


def velocity_points(qbar: np.ndarray, dt_s: float, v_ref_mps: float) -> np.ndarray:
    """Q^v (P, 2): the path driven at v_ref along the directions of the geometric trajectory
    (a standing step keeps the last direction; before any motion, +x)."""
    v = np.diff(qbar, axis=0) / dt_s
    speed = np.linalg.norm(v, axis=1)
    moving = speed > 1e-6
    # forward-fill the last moving step's direction (vectorised: index of the last moving step)
    last = np.maximum.accumulate(np.where(moving, np.arange(v.shape[0]), -1))
    unit = np.where(moving[:, None], v / np.maximum(speed, 1e-6)[:, None], 0.0)
    direction = np.where((last >= 0)[:, None], unit[np.maximum(last, 0)], np.array([1.0, 0.0]))
    qv = np.empty_like(qbar)
    qv[0] = qbar[0]
    qv[1:] = qbar[0] + np.cumsum(v_ref_mps * direction * dt_s, axis=0)
    return qv


@dataclass
class PointsProblem:
    """One instance of step 1: Qbar (P, 2), Q^v (P, 2), the obstacle centres (n, P, 2) at the
    control points' times, R = r + r_obs [m], and the weights."""

    qbar: np.ndarray
    qv: np.ndarray
    obstacles_m: np.ndarray
    radius_m: float
    weights: SmoothingConfig

    def obstacle_terms(self) -> tuple[np.ndarray, np.ndarray]:
        """Sum over obstacles of H_ij (P, 2, 2) and f_ij (P, 2) per control point (see module doc)."""
        h, f = obstacle_terms_batch(self.qbar[None], self.obstacles_m, self.radius_m, self.weights)
        return h[0], f[0]

    def cost(self, q_free: np.ndarray) -> float:
        """J_points for free points Q_1..Q_{P-1} (flattened (P-1)*2), written term by term."""
        q = np.vstack([self.qbar[:1], np.reshape(q_free, (-1, 2))])
        wt = self.weights
        h, f = self.obstacle_terms()
        j_geo = np.sum((q[1:] - self.qbar[1:]) ** 2)
        j_smooth = np.sum((q[:-2] - 2 * q[1:-1] + q[2:]) ** 2)
        j_obst = np.sum(np.einsum("pi,pij,pj->p", q[1:], h[1:], q[1:]) + np.sum(f[1:] * q[1:], axis=1))
        j_vel = np.sum((q[1:] - self.qv[1:]) ** 2)
        return float(wt.geometric_weight * j_geo + wt.smoothness_weight * j_smooth
                     + wt.obstacle_weight * j_obst + wt.velocity_weight * j_vel)


def obstacle_terms_batch(qbar: np.ndarray, obstacles_m: np.ndarray, radius_m: float,
                         weights: SmoothingConfig) -> tuple[np.ndarray, np.ndarray]:
    """Sum over obstacles j of H_ij (M, P, 2, 2) and f_ij (M, P, 2) for control points Qbar
    (M, P, 2) of M trajectories against the same obstacle centres (n, P, 2):
    H = w n n^T / 2, f = -w (1 + dbar) n - 2 H o, n = (Qbar - o) / dbar, w = exp(-(dbar - R))."""
    m, p = qbar.shape[:2]
    if obstacles_m.shape[0] == 0 or weights.obstacle_weight == 0:
        return np.zeros((m, p, 2, 2)), np.zeros((m, p, 2))
    a = qbar[:, None] - obstacles_m[None]                             # (M, n, P, 2)
    d = np.sqrt(a[..., 0] ** 2 + a[..., 1] ** 2)
    active = (d > 1e-6) & (d < weights.obstacle_range_m)
    n = np.where(active[..., None], a / np.maximum(d, 1e-6)[..., None], 0.0)
    w = np.where(active, np.exp(-(d - radius_m)), 0.0)
    h = 0.5 * w[..., None, None] * n[..., :, None] * n[..., None, :]   # (M, n, P, 2, 2)
    # 2 H o = w n (n . o)
    f = -(w * (1.0 + d))[..., None] * n - (w * np.einsum("mnpi,npi->mnp", n, obstacles_m))[..., None] * n
    return h.sum(axis=1), f.sum(axis=1)


@lru_cache(maxsize=16)
def _smoothness_blocks(p: int) -> tuple[np.ndarray, np.ndarray]:
    """Second-difference matrix D ((P-2) x P) split into the column of Q_0 and the free columns."""
    d = np.zeros((p - 2, p))
    for i in range(p - 2):
        d[i, i:i + 3] = (1.0, -2.0, 1.0)
    return d[:, 0].copy(), d[:, 1:].copy()


def solve_points_batch(problems: list[PointsProblem]) -> np.ndarray:
    """Closed-form minimisers (M, P, 2) of J_points (Q_0 fixed), one batched linear solve.
    The problems share the control-point count and the weights; sharing the obstacle array too
    (one iteration's) lets the obstacle terms be computed in one batch.

    With q the free points interleaved [x1, y1, x2, y2, ...], J = q^T Pq q + g^T q + c, so the
    minimiser solves 2 Pq q = -g. Pq is the same for every trajectory except the 2x2 obstacle
    blocks on its diagonal."""
    if not problems:
        return np.zeros((0, 0, 2))
    p = problems[0].qbar.shape[0]
    wt = problems[0].weights
    d0, df = _smoothness_blocks(p)
    eye2 = np.eye(2)
    base = (wt.geometric_weight + wt.velocity_weight) * np.eye(2 * (p - 1)) \
        + wt.smoothness_weight * np.kron(df.T @ df, eye2)
    mats = np.repeat(base[None], len(problems), axis=0)
    qbar = np.stack([pr.qbar for pr in problems])                     # (M, P, 2)
    qv = np.stack([pr.qv for pr in problems])
    first = problems[0]
    if all(pr.obstacles_m is first.obstacles_m and pr.radius_m == first.radius_m for pr in problems):
        h, f = obstacle_terms_batch(qbar, first.obstacles_m, first.radius_m, wt)
    else:   # different obstacles per problem (not the planner's case): one at a time
        terms = [pr.obstacle_terms() for pr in problems]
        h, f = np.stack([t[0] for t in terms]), np.stack([t[1] for t in terms])
    idx = np.arange(p - 1)
    for r in range(2):
        for c in range(2):
            mats[:, 2 * idx + r, 2 * idx + c] += wt.obstacle_weight * h[:, 1:, r, c]
    q0 = qbar[:, 0]                                                   # (M, 2)
    g = (-2.0 * wt.geometric_weight * qbar[:, 1:] - 2.0 * wt.velocity_weight * qv[:, 1:]
         + wt.obstacle_weight * f[:, 1:]
         + 2.0 * wt.smoothness_weight * (df.T @ d0)[None, :, None] * q0[:, None, :])
    rhs = -g.reshape(len(problems), -1)
    q = np.linalg.solve(2.0 * mats, rhs[..., None])[..., 0]
    out = np.empty((len(problems), p, 2))
    out[:, 0] = [pr.qbar[0] for pr in problems]
    out[:, 1:] = q.reshape(len(problems), p - 1, 2)
    return out


class SplineSampler:
    """Step 2: cubic splines x(t), y(t) through control points at `knot_times_s`, with the first
    derivative at t = 0 equal to the robot's velocity and zero second derivative at the end
    (scipy CubicSpline, bc_type=((1, v0), (2, 0))), sampled at `sample_times_s`.

    For fixed knot times the spline is linear in (points, v0), so the sampling maps are built once
    from scipy's spline of unit data and applied to every trajectory as one matrix product.
    Beyond the last knot the trajectory continues with its end velocity (straight line).
    """

    def __init__(self, knot_times_s: np.ndarray, sample_times_s: np.ndarray):
        t = np.asarray(knot_times_s, float)
        s = np.asarray(sample_times_s, float)
        p = t.size
        self.knot_times_s = t
        self.sample_times_s = s
        eye = np.eye(p)
        sp_pts = CubicSpline(t, eye, axis=0, bc_type=((1, np.zeros(p)), (2, np.zeros(p))))
        sp_v0 = CubicSpline(t, np.zeros(p), bc_type=((1, 1.0), (2, 0.0)))
        inside = np.minimum(s, t[-1])
        beyond = np.maximum(s - t[-1], 0.0)
        end_d1_pts, end_d1_v0 = sp_pts(t[-1], 1), sp_v0(t[-1], 1)
        self.pos = (sp_pts(inside) + beyond[:, None] * end_d1_pts[None], sp_v0(inside) + beyond * end_d1_v0)
        self.vel = (sp_pts(inside, 1), sp_v0(inside, 1))
        self.acc = (np.where((s > t[-1])[:, None], 0.0, sp_pts(inside, 2)),
                    np.where(s > t[-1], 0.0, sp_v0(inside, 2)))

    @staticmethod
    def _apply(maps, points: np.ndarray, v0: np.ndarray) -> np.ndarray:
        mp, mv = maps
        return np.einsum("kp,mpi->mki", mp, points) + mv[None, :, None] * np.asarray(v0)[None, None, :]

    def sample(self, points: np.ndarray, v0_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities, accelerations (M, K, 2) of the splines through points (M, P, 2)."""
        return (self._apply(self.pos, points, v0_mps), self._apply(self.vel, points, v0_mps),
                self._apply(self.acc, points, v0_mps))


def fit_spline(knot_times_s: np.ndarray, points: np.ndarray, v0_mps: np.ndarray) -> CubicSpline:
    """The scipy spline of step 2 for one trajectory (for plots and tests)."""
    return CubicSpline(knot_times_s, points, axis=0, bc_type=((1, np.asarray(v0_mps, float)),
                                                              (2, np.zeros(2))))
