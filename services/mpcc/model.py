"""The MPCC's model: the second-order unicycle augmented with path progress, its discretisation,
and the contouring path as a parameterised cubic spline. No transport, no solver here.

State x = [p_x, p_y, psi, v, s] (m, m, rad, m/s, m), input u = [a, omega] (m/s^2, rad/s):

    p_x' = v cos psi,  p_y' = v sin psi,  psi' = omega,  v' = a,  s' = v

(EXPERIMENTS.md; progress s advances with the speed, as in Brito et al. 2019's LMPCC, so the lag
error measures how far the robot falls behind its own progress estimate). Discretised with one
RK4 step of h; the same function, compiled (`Rollout`), rolls plans out for checking.

The path is C1 piecewise-cubic Hermite in arc length s over a window of `segments` segments of
length L starting at s_start: knot positions P_j and unit tangents T_j (j = 0..M) are solver
parameters, so re-fitting the window each update needs no rebuild.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

NX = 5     # [p_x, p_y, psi, v, s]
NU_MODEL = 2  # [a, omega]


def unicycle_rhs(x, u, lib=ca):
    """Continuous-time right-hand side f(x, u) (works on CasADi SX/MX and numpy rows)."""
    if lib is ca:
        return ca.vertcat(x[3] * ca.cos(x[2]), x[3] * ca.sin(x[2]), u[1], u[0], x[3])
    return np.stack([x[..., 3] * np.cos(x[..., 2]), x[..., 3] * np.sin(x[..., 2]),
                     u[..., 1] * np.ones_like(x[..., 0]), u[..., 0] * np.ones_like(x[..., 0]),
                     x[..., 3]], axis=-1)


def rk4_step(x, u, h: float, lib=ca):
    """One RK4 step of length h [s] of the unicycle (inputs held constant over the step)."""
    k1 = unicycle_rhs(x, u, lib)
    k2 = unicycle_rhs(x + 0.5 * h * k1, u, lib)
    k3 = unicycle_rhs(x + 0.5 * h * k2, u, lib)
    k4 = unicycle_rhs(x + h * k3, u, lib)
    return x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


class Rollout:
    """States (K+1, 5) from x0 under inputs (K, 2) with the RK4 model over a fixed horizon of K
    steps of h [s]: one compiled CasADi function (mapaccum) called through a buffer, because
    Python's per-step overhead of a numpy loop would dominate every update's plan check."""

    def __init__(self, steps: int, h: float):
        x = ca.SX.sym("x", NX)
        u = ca.SX.sym("u", NU_MODEL)
        step = ca.Function("rk4", [x, u], [rk4_step(x, u, h)])
        acc = step.mapaccum("roll", steps)
        self._x0 = np.zeros(NX)
        self._u = np.zeros((steps, NU_MODEL))      # row-major (N, 2) == column-major (2, N)
        self._out = np.zeros((steps, NX))
        self._buf, self._eval = acc.buffer()
        self._buf.set_arg(0, memoryview(self._x0))
        self._buf.set_arg(1, memoryview(self._u.reshape(-1)))
        self._view = memoryview(self._out.reshape(-1))

    def __call__(self, x0: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        self._x0[:] = x0
        self._u[:] = inputs
        self._buf.set_res(0, self._view)
        self._eval()
        return np.vstack([self._x0[None, :], self._out])


# ---------------------------------------------------------------- the contouring spline
def hermite_eval(s, s_start, seg_len_m: float, knots_p, knots_t, segments: int):
    """Position r(s) and tangent r'(s) of the window spline, CasADi symbols.

    knots_p, knots_t: (M+1) x 2 symbols (positions [m], unit tangents). Segment j covers
    [s_start + j L, s_start + (j+1) L]; outside the window the end segments are extrapolated.
    The segment is chosen with floor() (zero derivative), so the spline is C1 in s.
    """
    u = (s - s_start) / seg_len_m
    j = ca.fmin(ca.fmax(ca.floor(u), 0), segments - 1)
    t = u - j
    p0 = ca.SX.zeros(2) if isinstance(s, ca.SX) else ca.MX.zeros(2)
    p1, t0, t1 = p0, p0, p0
    for i in range(segments):
        sel = (j == i)
        p0 = p0 + sel * knots_p[i, :].T
        p1 = p1 + sel * knots_p[i + 1, :].T
        t0 = t0 + sel * knots_t[i, :].T
        t1 = t1 + sel * knots_t[i + 1, :].T
    t2, t3 = t * t, t * t * t
    h00, h10, h01, h11 = 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, -2 * t3 + 3 * t2, t3 - t2
    d00, d10, d01, d11 = 6 * t2 - 6 * t, 3 * t2 - 4 * t + 1, -6 * t2 + 6 * t, 3 * t2 - 2 * t
    L = seg_len_m
    r = h00 * p0 + h10 * L * t0 + h01 * p1 + h11 * L * t1
    dr = (d00 * p0 + d10 * L * t0 + d01 * p1 + d11 * L * t1) / L
    return r, dr


class PathWindow:
    """The knots of the window spline fitted to a polyline path around arc length s_robot.

    Knot tangents are central differences of the polyline over one segment length, which rounds
    the corners of a sampled (guidance) trajectory instead of copying them.
    """

    def __init__(self, polyline, s_robot_m: float, segments: int, seg_len_m: float, back_m: float):
        self.s_start_m = float(s_robot_m - back_m)
        s = self.s_start_m + seg_len_m * np.arange(segments + 1)
        d = 0.5 * seg_len_m
        pts = polyline.point(np.concatenate([s, s + d, s - d]))   # one call: knots, ahead, behind
        m = segments + 1
        self.knots_p = pts[:m]
        tan = pts[m:2 * m] - pts[2 * m:]
        n = np.linalg.norm(tan, axis=1, keepdims=True)
        if np.all(n > 1e-9):
            self.knots_t = tan / n
        else:
            self.knots_t = np.where(n > 1e-9, tan / np.maximum(n, 1e-12), polyline.tangent(s))


def project_points(polyline, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised projection of points (n, 2) onto a polyline (end segments extended):
    returns arc lengths (n,), foot points (n, 2) and unit tangents (n, 2) there."""
    pts = polyline.points_m
    if pts.shape[0] == 2:   # one segment (the straight road): closed form, no search
        t0 = polyline.tangent(0.0)
        s = (points_m - pts[0]) @ t0
        return s, pts[0] + s[:, None] * t0, np.broadcast_to(t0, points_m.shape)
    seg = np.diff(pts, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    tang = seg / seg_len[:, None]
    rel = points_m[:, None, :] - pts[None, :-1, :]            # (n, w-1, 2)
    t = np.einsum("nwk,wk->nw", rel, tang)
    tc = t.copy()
    tc[:, 1:] = np.maximum(tc[:, 1:], 0.0)
    tc[:, :-1] = np.minimum(tc[:, :-1], seg_len[:-1])
    d = np.linalg.norm(rel - tang[None] * tc[..., None], axis=2)
    i = np.argmin(d, axis=1)
    ti = tc[np.arange(points_m.shape[0]), i]
    s = polyline.s_m[i] + ti
    foot = pts[i] + tang[i] * ti[:, None]
    return s, foot, tang[i]
