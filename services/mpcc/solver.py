"""The MPCC optimal-control problem, built once in CasADi (SX, parameters for everything that
changes between updates), and the solvers that solve it.

Decision vector w = [x_0, u_0, x_1, u_1, ..., x_{N-1}, u_{N-1}, x_N], x = [p_x, p_y, psi, v, s],
u = [a, omega, sigma_road, sigma_coll] (the last two are slacks >= 0, one per stage each).

    min  sum_{k=0}^{N} w_c e_c(x_k)^2 + w_l e_l(x_k)^2 + w_v (v_k - vbar_k)^2
       + sum_{k=0}^{N-1} w_a a_k^2 + w_w omega_k^2 + rho_r sigma_r,k + q_r sigma_r,k^2 + rho_c sigma_c,k + q_c sigma_c,k^2
    s.t. x_{k+1} = F(x_k, u_k)                      (RK4 of the unicycle, model.py)
         lo_k - sigma_r,k <= n_k^T p_{k+1} <= hi_k + sigma_r,k         (road, linearised about the warm start)
         A_kj^T p_{k+1} <= b_kj + sigma_c,k,  j = 1..n_peds            (paper Eq. (4), linearised collision)
      or ||p_{k+1} - o_kj|| >= r + r_obs - sigma_c,k                   (nonconvex option)
         S_kl^T p_{k+1} <= c_kl + sigma_c,k,  l = 1..n_static          (static obstacles: nearest-point
                                                                         half-spaces, only in a problem
                                                                         built with n_static > 0)
         bounds on v, a, omega, sigma >= 0, x_0 = measured state

with e_c, e_l the contouring and lag errors to the window spline r(s):
e_l = t(s)^T (p - r(s)), e_c = t(s) x (p - r(s)), t = r'(s)/||r'(s)||.
The constraints of stage k are written on p_{k+1} = F(x_k, u_k)[0:2], so that they belong to the
hpipm stage (x_k, u_k) and the slack of stage k can relax them: this is how all stages 1..N get
a constraint while x_0 (fixed) gets none.

Solvers:
- 'rti': Gauss-Newton real-time iteration: one QP per update, linearised at the shifted previous
  solution, solved by hpipm through CasADi's conic interface with the stage structure given
  explicitly (nx, nu, ng per stage); arguments passed with Function.buffer() (no copies).
- 'sqp': the same Gauss-Newton step repeated up to `sqp_max_iterations` times (full steps).
- 'ipopt': nlpsol ipopt on the same SX problem (the converged reference).
- `OptiIpopt` (bench only): the plain CasADi Opti + ipopt formulation of the same problem.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from services.mpcc.config import MpccConfig
from services.mpcc.model import NX, hermite_eval, rk4_step

NU = 4  # a, omega, sigma_road, sigma_coll
BIG = 1e3  # what hpipm is given for "unbounded" (a step in w): CasADi's default 1e8 stalls its IPM (README.md)


class Layout:
    """Index bookkeeping of w and of the parameter vector p (numpy slices by name)."""

    def __init__(self, N: int, n_peds: int, segments: int, nonconvex: bool, n_static: int = 0):
        self.N, self.n_peds, self.segments, self.nonconvex = N, n_peds, segments, nonconvex
        self.n_static = n_static
        self.nw = (N + 1) * NX + N * NU
        self.stage = NX + NU
        self.ng_stage = 2 + n_peds + n_static
        self.ng = N * (NX + self.ng_stage)
        sizes = [
            ("weights", 5),                       # w_c, w_l, w_v, w_a, w_omega
            ("s_start", 1),
            ("knots_p", (segments + 1) * 2),
            ("knots_t", (segments + 1) * 2),
            ("v_ref", N + 1),
            ("road_n", N * 2),
            ("road_lo", N),
            ("road_hi", N),
            ("ped_a", N * n_peds * 2),           # linearised: A; nonconvex: obstacle position o
            ("ped_b", N * n_peds),               # linearised: b; nonconvex: r + r_obs
            ("static_a", N * n_static * 2),      # static obstacles: S (empty when n_static = 0)
            ("static_b", N * n_static),          # and c
        ]
        self.p_slices = {}
        off = 0
        for name, n in sizes:
            self.p_slices[name] = slice(off, off + n)
            off += n
        self.np = off

    def x_index(self, k: int) -> slice:
        return slice(k * self.stage, k * self.stage + NX)

    def u_index(self, k: int) -> slice:
        return slice(k * self.stage + NX, k * self.stage + NX + NU)

    def split(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(states (N+1, 5), inputs (N, 4)) of a decision vector."""
        st = w[: self.N * self.stage].reshape(self.N, self.stage)
        states = np.vstack([st[:, :NX], w[self.N * self.stage:][None, :]])
        return states, st[:, NX:].copy()

    def join(self, states: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """The decision vector of states (N+1, 5) and inputs (N, 4), or (N, 2) [a, omega] with
        the slacks zero."""
        w = np.empty(self.nw)
        st = w[: self.N * self.stage].reshape(self.N, self.stage)
        st[:, :NX] = states[:-1]
        st[:, NX:NX + inputs.shape[1]] = inputs
        st[:, NX + inputs.shape[1]:] = 0.0
        w[self.N * self.stage:] = states[-1]
        return w

    def pack(self, *, weights, s_start_m: float, knots_p_m: np.ndarray, knots_t: np.ndarray,
             v_ref_mps: np.ndarray, road_n: np.ndarray, road_lo_m: np.ndarray, road_hi_m: np.ndarray,
             ped_a: np.ndarray, ped_b: np.ndarray, static_a: np.ndarray | None = None,
             static_b: np.ndarray | None = None) -> np.ndarray:
        """The parameter vector p of one update (each part flattened row-major):

        - weights [w_c, w_l, w_v, w_a, w_omega] of the cost;
        - s_start_m [m], knots_p_m (M+1, 2) [m], knots_t (M+1, 2) unit tangents: the window spline
          (the problem reads the knots back with reshape(2, M+1).T);
        - v_ref_mps (N+1,): vbar_k, the speed tracked at stage k;
        - road_n (N, 2) unit normals and road_lo_m, road_hi_m (N,) [m]: lo_k <= n_k^T p_{k+1} <= hi_k;
        - ped_a (N, n_peds, 2), ped_b (N, n_peds): A_kj and b_kj of Eq. (4), or with the nonconvex
          option the obstacle position o_kj [m] and the distance to keep [m];
        - static_a (N, n_static, 2), static_b (N, n_static): S_kl and c_kl of the static obstacles'
          half-spaces S^T p <= c (only with n_static > 0).
        """
        parts = {"weights": weights, "s_start": s_start_m, "knots_p": knots_p_m, "knots_t": knots_t,
                 "v_ref": v_ref_mps, "road_n": road_n, "road_lo": road_lo_m, "road_hi": road_hi_m,
                 "ped_a": ped_a, "ped_b": ped_b,
                 "static_a": np.zeros(0) if static_a is None else static_a,
                 "static_b": np.zeros(0) if static_b is None else static_b}
        p = np.empty(self.np)
        for name, where in self.p_slices.items():   # the slices cover p: every entry is written
            p[where] = np.ravel(parts[name])
        return p


@dataclass
class SolveOutcome:
    w: np.ndarray
    ok: bool
    status: str           # 'ok' or a short reason ('qp-status-2', 'non-finite', 'ipopt:...')
    iterations: int
    solve_ms: float


class OcpProblem:
    """The symbolic problem (built once): residuals, constraints and their derivatives."""

    def __init__(self, config: MpccConfig, h_s: float, n_static: int = 0):
        """`n_static`: half-space slots per stage for static obstacles (0: none, the problem of
        a world without them)."""
        self.config = config
        c = config
        self.L = Layout(c.horizon_steps, c.max_pedestrians, c.spline.segments, c.collision == "nonconvex",
                        n_static)
        L = self.L
        N, M = L.N, L.segments
        w = ca.SX.sym("w", L.nw)
        p = ca.SX.sym("p", L.np)
        P = {k: p[s] for k, s in L.p_slices.items()}
        wc, wl, wv, wa, ww = (P["weights"][i] for i in range(5))
        knots_p = ca.reshape(P["knots_p"], 2, M + 1).T
        knots_t = ca.reshape(P["knots_t"], 2, M + 1).T
        X = [w[L.x_index(k)] for k in range(N + 1)]
        U = [w[L.u_index(k)] for k in range(N)]
        sl = c.slack
        res, lin, G, lbg, ubg = [], 0, [], [], []
        for k in range(N + 1):
            x = X[k]
            r, dr = hermite_eval(x[4], P["s_start"], c.spline.segment_length_m, knots_p, knots_t, M)
            t = dr / ca.sqrt(ca.sumsqr(dr) + 1e-9)
            e = x[0:2] - r
            e_l = t[0] * e[0] + t[1] * e[1]
            e_c = t[0] * e[1] - t[1] * e[0]
            res += [ca.sqrt(2 * wc) * e_c, ca.sqrt(2 * wl) * e_l, ca.sqrt(2 * wv) * (x[3] - P["v_ref"][k])]
            if k == N:
                break
            u = U[k]
            res += [ca.sqrt(2 * wa) * u[0], ca.sqrt(2 * ww) * u[1],
                    np.sqrt(2 * sl.road_quadratic) * u[2], np.sqrt(2 * sl.collision_quadratic) * u[3]]
            lin += sl.road_linear * u[2] + sl.collision_linear * u[3]
            xn = rk4_step(x, u[0:2], h_s)
            G.append(xn - X[k + 1])
            lbg += [0.0] * NX
            ubg += [0.0] * NX
            pn = xn[0:2]
            n = P["road_n"][2 * k: 2 * k + 2]
            lat = n[0] * pn[0] + n[1] * pn[1]
            G.append(lat - P["road_hi"][k] - u[2])
            G.append(lat - P["road_lo"][k] + u[2])
            lbg += [-np.inf, 0.0]
            ubg += [0.0, np.inf]
            for j in range(L.n_peds):
                i = (k * L.n_peds + j)
                a = P["ped_a"][2 * i: 2 * i + 2]
                b = P["ped_b"][i]
                if L.nonconvex:
                    # ||p - o|| >= r + r_obs - sigma (distance form: unit gradient, well scaled)
                    dist = ca.sqrt((pn[0] - a[0]) ** 2 + (pn[1] - a[1]) ** 2 + 1e-6)
                    G.append(dist - b + u[3])
                    lbg.append(0.0)
                    ubg.append(np.inf)
                else:
                    G.append(a[0] * pn[0] + a[1] * pn[1] - b - u[3])
                    lbg.append(-np.inf)
                    ubg.append(0.0)
            for j in range(L.n_static):
                i = (k * L.n_static + j)
                a = P["static_a"][2 * i: 2 * i + 2]
                G.append(a[0] * pn[0] + a[1] * pn[1] - P["static_b"][i] - u[3])
                lbg.append(-np.inf)
                ubg.append(0.0)
        r = ca.vertcat(*res)
        G = ca.vertcat(*G)
        self.lbg = np.array(lbg)
        self.ubg = np.array(ubg)
        self.w_sym, self.p_sym = w, p
        self.objective = 0.5 * ca.sumsqr(r) + lin
        self.constraints = G
        Jr = ca.jacobian(r, w)
        reg = c.regularisation
        H = ca.mtimes(Jr.T, Jr) + reg * ca.SX.eye(L.nw) if reg > 0 else ca.mtimes(Jr.T, Jr)
        H = ca.triu(H) + ca.triu(H, False).T  # keep exact symmetry in the stored pattern
        g = ca.mtimes(Jr.T, r) + ca.gradient(lin, w)
        A = ca.jacobian(G, w)
        self.H_sp, self.A_sp = H.sparsity(), A.sparsity()
        # qp_data(w, p) -> H, g, A, G (the QP in the step dw, linearised at w)
        self.qp_data = ca.Function("mpcc_qp_data", [w, p], [H, g, A, G], ["w", "p"], ["H", "g", "A", "G"])
        self.cost = ca.Function("mpcc_cost", [w, p], [self.objective])
        self.constraint_fn = ca.Function("mpcc_constraints", [w, p], [G])

    def bounds(self, x0: np.ndarray, v_lo: np.ndarray, v_hi: np.ndarray, robot) -> tuple[np.ndarray, np.ndarray]:
        """Box bounds on w: x_0 fixed, v_k in [v_lo_k, v_hi_k] (k = 1..N), input limits, slacks >= 0."""
        L = self.L
        lb = np.full(L.nw, -np.inf)
        ub = np.full(L.nw, np.inf)
        lb[L.x_index(0)] = x0
        ub[L.x_index(0)] = x0
        st_lb = lb[: L.N * L.stage].reshape(L.N, L.stage)
        st_ub = ub[: L.N * L.stage].reshape(L.N, L.stage)
        st_lb[1:, 3] = v_lo[1:L.N]
        st_ub[1:, 3] = v_hi[1:L.N]
        lb[L.N * L.stage + 3] = v_lo[L.N]
        ub[L.N * L.stage + 3] = v_hi[L.N]
        st_lb[:, NX + 0] = robot.accel_min_mps2
        st_ub[:, NX + 0] = robot.accel_max_mps2
        st_lb[:, NX + 1] = -robot.omega_max_radps
        st_ub[:, NX + 1] = robot.omega_max_radps
        st_lb[:, NX + 2:] = 0.0
        return lb, ub


class GaussNewtonHpipm:
    """RTI / SQP with Gauss-Newton Hessians, each QP by hpipm with the explicit stage structure."""

    def __init__(self, problem: OcpProblem, max_iterations: int, tolerance: float, qp_max_iterations: int,
                 qp_mode: str = "speed"):
        self.pb = problem
        L = problem.L
        self.max_iterations = max_iterations
        self.tolerance = tolerance
        opts = {
            "N": L.N, "nx": [NX] * (L.N + 1), "nu": [NU] * L.N + [0], "ng": [L.ng_stage] * L.N + [0],
            "error_on_fail": False, "inf": BIG,
            "hpipm": {"mode": qp_mode, "iter_max": qp_max_iterations},
        }
        self.qp = ca.conic("mpcc_qp", "hpipm", {"h": problem.H_sp, "a": problem.A_sp}, opts)
        # Buffers: qp_data writes straight into the arrays the QP solver reads.
        self._w = np.zeros(L.nw)
        self._p = np.zeros(L.np)
        self._H = np.zeros(problem.H_sp.nnz())
        self._g = np.zeros(L.nw)
        self._A = np.zeros(problem.A_sp.nnz())
        self._G = np.zeros(L.ng)
        self._lba = np.zeros(L.ng)
        self._uba = np.zeros(L.ng)
        self._lbx = np.zeros(L.nw)
        self._ubx = np.zeros(L.nw)
        self._dw = np.zeros(L.nw)
        self._data_buf, self._data_eval = problem.qp_data.buffer()
        for i, arr in enumerate((self._w, self._p)):
            self._data_buf.set_arg(i, memoryview(arr))
        for i, arr in enumerate((self._H, self._g, self._A, self._G)):
            self._data_buf.set_res(i, memoryview(arr))
        # The QP solver through a buffer too. CasADi 3.8.2 quirk (README.md): a conic's buffer
        # writes its results only on the first evaluation after set_res(), so the result views
        # are re-set before every evaluation (cheap); arguments are read in place.
        self._qp_buf, self._qp_eval = self.qp.buffer()
        arrays_in = {"h": self._H, "g": self._g, "a": self._A, "lba": self._lba, "uba": self._uba,
                     "lbx": self._lbx, "ubx": self._ubx}
        self._spare = []  # arrays the buffers point into must outlive them
        for i, name in enumerate(self.qp.name_in()):
            arr = arrays_in.get(name)
            if arr is None:  # x0, lam_x0, lam_a0 (zero: hpipm starts cold anyway), q, p (empty)
                arr = np.zeros(self.qp.nnz_in(i))
                self._spare.append(arr)
            self._qp_buf.set_arg(i, memoryview(arr))
        self._qp_res = []
        for i, name in enumerate(self.qp.name_out()):
            arr = self._dw if name == "x" else np.zeros(self.qp.nnz_out(i))
            self._qp_res.append(memoryview(arr))
            self._spare.append(arr)

    def solve(self, w0: np.ndarray, p: np.ndarray, lbw: np.ndarray, ubw: np.ndarray) -> SolveOutcome:
        t0 = time.perf_counter()
        pb = self.pb
        self._w[:] = w0
        self._p[:] = p
        status, ok, it = "ok", True, 0
        for it in range(1, self.max_iterations + 1):
            self._data_eval()
            np.subtract(pb.lbg, self._G, out=self._lba)
            np.subtract(pb.ubg, self._G, out=self._uba)
            np.subtract(lbw, self._w, out=self._lbx)
            np.subtract(ubw, self._w, out=self._ubx)
            for i, view in enumerate(self._qp_res):
                self._qp_buf.set_res(i, view)
            self._dw[:] = np.nan  # a QP that writes nothing must not look like a zero step
            self._qp_eval()
            qp_status = int(self._qp_buf.stats().get("return_status", -1))
            if not np.all(np.isfinite(self._dw)):
                status, ok = "non-finite", False
                break
            if qp_status != 0:
                # 1: max iterations (the iterate is usually usable: judged by the plan check),
                # 2: minimum step, 3: NaN -> failed
                if qp_status != 1:
                    status, ok = f"qp-status-{qp_status}", False
                    break
                status = "qp-max-iter"
            self._w += self._dw
            if float(np.max(np.abs(self._dw))) < self.tolerance:
                break
        return SolveOutcome(self._w.copy(), ok, status, it, (time.perf_counter() - t0) * 1e3)


class IpoptSolver:
    """nlpsol ipopt on the same SX problem: the converged reference ('ipopt')."""

    def __init__(self, problem: OcpProblem, max_iterations: int = 500, tol: float = 1e-8):
        self.pb = problem
        nlp = {"x": problem.w_sym, "p": problem.p_sym, "f": problem.objective, "g": problem.constraints}
        self.solver = ca.nlpsol("mpcc_ipopt", "ipopt", nlp, {
            "print_time": False, "error_on_fail": False,
            "ipopt": {"print_level": 0, "max_iter": max_iterations, "tol": tol, "sb": "yes",
                      "warm_start_init_point": "yes", "mu_init": 1e-3}})

    def solve(self, w0, p, lbw, ubw) -> SolveOutcome:
        t0 = time.perf_counter()
        r = self.solver(x0=w0, p=p, lbx=lbw, ubx=ubw, lbg=self.pb.lbg, ubg=self.pb.ubg)
        st = self.solver.stats()
        w = np.asarray(r["x"]).ravel()
        ok = bool(st.get("success", False)) and bool(np.all(np.isfinite(w)))
        status = "ok" if ok else f"ipopt:{st.get('return_status', 'unknown')}"
        return SolveOutcome(w, ok, status, int(st.get("iter_count", 0)), (time.perf_counter() - t0) * 1e3)


class OptiIpopt:
    """The plain CasADi Opti + ipopt formulation of the same problem (what most Python MPC code
    does): MX variables, the same cost and constraints written stage by stage. Bench reference."""

    def __init__(self, problem: OcpProblem, h_s: float):
        L = problem.L
        self.pb = problem
        opti = ca.Opti()
        self.opti = opti
        self.W = opti.variable(L.nw)
        self.P = opti.parameter(L.np)
        self.LB = opti.parameter(L.nw)
        self.UB = opti.parameter(L.nw)
        opti.minimize(problem.cost(self.W, self.P))
        G = problem.constraint_fn(self.W, self.P)
        fin_lo = np.isfinite(problem.lbg)
        fin_hi = np.isfinite(problem.ubg)
        eq = fin_lo & fin_hi
        idx_eq, idx_lo, idx_hi = np.where(eq)[0], np.where(fin_lo & ~eq)[0], np.where(fin_hi & ~eq)[0]
        opti.subject_to(G[idx_eq.tolist()] == 0)
        opti.subject_to(G[idx_lo.tolist()] >= 0)
        opti.subject_to(G[idx_hi.tolist()] <= 0)
        opti.subject_to(opti.bounded(self.LB, self.W, self.UB))
        opti.solver("ipopt", {"print_time": False, "error_on_fail": False},
                    {"print_level": 0, "sb": "yes", "max_iter": 500, "tol": 1e-8,
                     "warm_start_init_point": "yes", "mu_init": 1e-3})

    def solve(self, w0, p, lbw, ubw) -> SolveOutcome:
        t0 = time.perf_counter()
        o = self.opti
        big = 1e19  # Opti bounds: ipopt treats |bound| >= 1e19 as none
        o.set_value(self.P, p)
        o.set_value(self.LB, np.where(np.isfinite(lbw), lbw, -big))
        o.set_value(self.UB, np.where(np.isfinite(ubw), ubw, big))
        o.set_initial(self.W, w0)
        try:
            sol = o.solve()
            w = np.asarray(sol.value(self.W)).ravel()
            st = sol.stats()
        except RuntimeError:
            w = np.asarray(o.debug.value(self.W)).ravel()
            st = o.stats()
        ok = bool(st.get("success", False))
        return SolveOutcome(w, ok, "ok" if ok else f"ipopt:{st.get('return_status')}",
                            int(st.get("iter_count", 0)), (time.perf_counter() - t0) * 1e3)


def make_solver(problem: OcpProblem, config: MpccConfig):
    """The configured solver of `problem`: 'rti', 'sqp' or 'ipopt'."""
    if config.solver == "ipopt":
        return IpoptSolver(problem)
    iters = 1 if config.solver == "rti" else config.sqp_max_iterations
    return GaussNewtonHpipm(problem, iters, config.sqp_tolerance, config.qp_max_iterations, config.qp_mode)
