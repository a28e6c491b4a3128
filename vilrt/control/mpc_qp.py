"""The car-following OCP of paper eq. (mini) as a condensed QP on PIQP, built once.

Decision vector z = [u(0..N-1), eps_1..eps_4]; states are eliminated with the exact prediction
X(i) = Phi_i x0 + Gamma_i U of eq. (linmodel) (lag_model.py), x0 = [0, v, a] in the ego frame.

Objective (eq. mini), i = 1..N (the i = 0 terms are constants):
    q_g sum (s(i) - s_t(i))^2 + q_a sum_{i<N} u(i)^2 + q_a sum a(i)^2 + sum_j rho_j eps_j,
    s_t(i) = s_r(i) - T v(i) - d_r.
Constraints (all i = 1..N for states, i = 0..N-1 for inputs):
    s(i) - eps_1 <= s_alpha(i) - d_min                               (eq. slim)
    v(i) - eps_2 <= v_bar(i),     -v(i) - eps_3 <= 0                 (eq. vlim)
    a(i) - m_k v(i) - eps_4 <= b_k,  k = 1, 2                        (eq. alim)
    u(i) - m_k v(i) <= b_k (hard),   u(i) >= u_min,  eps >= 0         (eq. ulim)
The paper's four slacks are scalars (one per constraint family, linear penalty): an exact
L-infinity penalty, kept as printed.

What changes per solve is only the linear cost c (x0, s_r) and the upper bounds h (x0, s_alpha,
v_bar): P, G and the variable bounds are constant, so PIQP is set up once and every step calls
``update(c=..., h_u=...)`` then ``solve()``; all per-step vectors are precomputed affine maps
filled into preallocated buffers. PIQP is an interior-point method and exposes no primal/dual
initial guess (0.7: setup/update/solve only), so it cannot be warm-started; re-use of the
previous plan happens in mpc.py as the fallback command instead.

Dense vs sparse: both backends are implemented on the identical condensed QP (N + 4 = 20/21
variables, 7N = 112/119 inequality rows). Measured with ``tools/bench_mpc.py`` (10,000 random
states, 2-core VM) the dense backend (``piqp.DenseSolver``) wins: update + solve p50 0.21 ms vs
0.36 ms sparse for MPC-U, 0.25 ms vs 0.43 ms for MPC-C, ~14 interior-point iterations (max 22).
So ``MpcParams.backend = "dense"`` is the default.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import piqp

from vilrt.config import check_ranges
from vilrt.control.following_params import MpcParams
from vilrt.control.lag_model import discretize, prediction_matrices


@dataclass(slots=True)
class QpSolution:
    """Result of one solve. Arrays are views into the solver's buffers: copy to keep them."""

    solved: bool
    status: str
    iterations: int
    solve_time_s: float
    u: np.ndarray          # (N,)   planned inputs u(0..N-1)
    states: np.ndarray     # (N+1, 3) planned [s, v, a], sample 0 = x0
    slack: np.ndarray      # (4,)   eps_1..eps_4


class CarFollowingQp:
    """Paper eq. (mini) for one parameter set; call :meth:`solve` once per planner step."""

    def __init__(self, p: MpcParams) -> None:
        check_ranges(p)  # MpcParams built in code, not read by vilrt.config
        n = p.horizon_steps
        if len(p.rho) != 4 or len(p.accel_slope) != 2 or len(p.accel_intercept) != 2:
            raise ValueError("rho needs 4 values, accel_slope and accel_intercept 2 each")
        self.n = n
        a_d, b_d = discretize(p.tau_a_s, p.dt_h_s)
        phi, gamma = prediction_matrices(a_d, b_d, n)
        self._phi, self._gamma = phi, gamma
        gs, gv, ga = gamma[1:, 0, :], gamma[1:, 1, :], gamma[1:, 2, :]
        ps, pv, pa = phi[1:, 0, :], phi[1:, 1, :], phi[1:, 2, :]
        nz = n + 4
        eye = np.eye(n)

        # objective: e = H U + (Phi_e x0 - s_r + d_r)
        h_mat = gs + p.headway_s * gv
        phi_e = ps + p.headway_s * pv
        p_uu = 2.0 * (p.q_g * h_mat.T @ h_mat + p.q_a * (eye + ga.T @ ga))
        self._P = np.zeros((nz, nz))
        self._P[:n, :n] = p_uu
        self._c_x = 2.0 * (p.q_g * h_mat.T @ phi_e + p.q_a * ga.T @ pa)   # (n, 3)
        self._c_sr = -2.0 * p.q_g * h_mat.T                               # (n, n) on s_r(1..N)
        self._c_fix = np.concatenate([2.0 * p.q_g * p.ref_gap_m * h_mat.sum(axis=0),
                                      np.asarray(p.rho, dtype=float)])

        # inequality rows G z <= h = h_fix + H_x x0 (+ s_alpha, v_bar in their blocks)
        m1, m2 = p.accel_slope
        b1, b2 = p.accel_intercept
        gv_in = gamma[:n, 1, :]        # v(0..N-1) as a function of U (row 0 = 0)
        pv_in = phi[:n, 1, :]
        blocks = [  # (G_U, slack index or None, H_x, h_fix)
            (gs, 0, -ps, np.full(n, -p.min_gap_m)),
            (gv, 1, -pv, np.zeros(n)),
            (-gv, 2, pv, np.zeros(n)),
            (ga - m1 * gv, 3, m1 * pv - pa, np.full(n, b1)),
            (ga - m2 * gv, 3, m2 * pv - pa, np.full(n, b2)),
            (eye - m1 * gv_in, None, m1 * pv_in, np.full(n, b1)),
            (eye - m2 * gv_in, None, m2 * pv_in, np.full(n, b2)),
        ]
        rows = n * len(blocks)
        self._G = np.zeros((rows, nz))
        self._h_x = np.zeros((rows, 3))
        self._h_fix = np.zeros(rows)
        for k, (g_u, slack, h_x, h_fix) in enumerate(blocks):
            r = slice(k * n, (k + 1) * n)
            self._G[r, :n] = g_u
            if slack is not None:
                self._G[r, n + slack] = -1.0
            self._h_x[r] = h_x
            self._h_fix[r] = h_fix
        self._rows_s = slice(0, n)
        self._rows_v = slice(n, 2 * n)
        x_l = np.concatenate([np.full(n, p.u_min_mps2), np.zeros(4)])
        x_u = np.full(nz, np.inf)
        self._x_l, self._x_u = x_l, x_u

        self._c = self._c_fix.copy()
        self._h = self._h_fix.copy()
        self._x0 = np.zeros(3)
        self._states = np.zeros((n + 1, 3))
        self.backend = p.backend
        self._solver = self._make_solver(p, x_l, x_u)

    def _make_solver(self, p: MpcParams, x_l: np.ndarray, x_u: np.ndarray):
        if p.backend == "dense":
            solver = piqp.DenseSolver()
            P, G = np.asfortranarray(self._P), np.asfortranarray(self._G)
        elif p.backend == "sparse":
            from scipy import sparse  # only needed for the sparse backend
            solver = piqp.SparseSolver()
            P, G = sparse.csc_matrix(np.triu(self._P)), sparse.csc_matrix(self._G)
        else:
            raise ValueError(f"backend must be 'dense' or 'sparse', got {p.backend!r}")
        s = solver.settings
        s.verbose = False
        s.compute_timings = False
        s.max_iter = p.max_iter
        s.preconditioner_reuse_on_update = True
        # PIQP's defaults (1e-8 / 1e-9) stall at standstill behind a stopped PV, where the exact
        # L-infinity slacks make the problem degenerate (max_iter reached); 1e-6 converges.
        s.eps_abs = s.eps_duality_gap_abs = p.eps_abs
        s.eps_rel = s.eps_duality_gap_rel = p.eps_rel
        solver.setup(P, self._c, None, None, G, None, self._h, x_l, x_u)
        return solver

    def problem(self) -> dict[str, np.ndarray]:
        """The QP of the last :meth:`fill_vectors`/:meth:`solve` as copies (for tools/ comparisons):
        min 1/2 z'Pz + c'z  s.t.  G z <= h,  x_l <= z <= x_u."""
        return {"P": self._P.copy(), "c": self._c.copy(), "G": self._G.copy(),
                "h": self._h.copy(), "x_l": self._x_l.copy(), "x_u": self._x_u.copy()}

    def fill_vectors(self, v_mps: float, a_mps2: float, s_r: np.ndarray, s_alpha: np.ndarray,
                     v_bar: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Write c and h for this step into the internal buffers and return them (N+1 inputs)."""
        x0 = self._x0
        x0[1], x0[2] = v_mps, a_mps2
        c, h = self._c, self._h
        n = self.n
        np.dot(self._c_sr, s_r[1:], out=c[:n])
        c[:n] += self._c_x @ x0
        c[:n] += self._c_fix[:n]
        np.dot(self._h_x, x0, out=h)
        h += self._h_fix
        h[self._rows_s] += s_alpha[1:]
        h[self._rows_v] += v_bar[1:]
        return c, h

    def solve(self, v_mps: float, a_mps2: float, s_r: np.ndarray, s_alpha: np.ndarray,
              v_bar: np.ndarray) -> QpSolution:
        """Update c, h and solve. s_r, s_alpha, v_bar have N+1 samples (index 0 = now)."""
        t0 = time.perf_counter()
        c, h = self.fill_vectors(v_mps, a_mps2, s_r, s_alpha, v_bar)
        solver = self._solver
        solver.update(c=c, h_u=h)
        status = solver.solve()
        elapsed = time.perf_counter() - t0
        z = solver.result.x
        n = self.n
        u = z[:n]
        np.dot(self._phi, self._x0, out=self._states)
        self._states += self._gamma @ u
        solved = status == piqp.PIQP_SOLVED and bool(np.all(np.isfinite(z)))
        return QpSolution(solved, status.name, int(solver.result.info.iter), elapsed,
                          u, self._states, z[n:])
