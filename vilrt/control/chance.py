"""MPC-U chance constraint: the safety buffer s_r(i) - s_alpha(i) (paper sec. Unconnected case).

    Lambda(i)     = A^i diag(0, 0, sigma_A^2) (A^i)'          PV state covariance
    alpha(t)      = (alpha_min - alpha_max) t / t_f + alpha_max   (paper eq. alpha), clamped
    s_alpha(i)    = s_r(i) - F^-1(alpha(t_i)),  F = N(0, Lambda_11(i))

Choice (documented deliberately): A is the PV's *constant-acceleration* transition
[[1, dt, dt^2/2], [0, 1, dt], [0, 0, 1]] -- the model the PV prediction itself uses (constant a_r)
-- not the ego's lagged model (eq. linmodel), whose acceleration decays within tau_a = 0.275 s
and would give a buffer below 1 m. With it Lambda_11(i) = sigma_A^2 (t_i^2 / 2)^2, and the
buffer is sigma_A (t^2/2) Phi^-1(alpha(t)): with sigma_A = 1 m/s^2 it peaks at 9.44 m at
t = 6 s, the paper's "approximately 9.5 m when t = 6 s" (REFERENCE.md). So the default
sigma_A = 1.0 m/s^2 reproduces the paper. alpha is clamped to [alpha_min, alpha_max]; beyond t_f
alpha = 0.5 and the buffer is 0 (the constraint then tracks the nominal prediction).
The buffer depends only on parameters, so it is computed once per controller.
"""

from __future__ import annotations

from statistics import NormalDist

import numpy as np

from vilrt.control.following_params import ChanceParams

_STANDARD_NORMAL = NormalDist()


def alpha_schedule(p: ChanceParams, t_s: np.ndarray) -> np.ndarray:
    """alpha(t) of paper eq. (alpha), clamped to [alpha_min, alpha_max]."""
    alpha = (p.alpha_min - p.alpha_max) * np.asarray(t_s, dtype=float) / p.t_f_s + p.alpha_max
    return np.clip(alpha, min(p.alpha_min, p.alpha_max), max(p.alpha_min, p.alpha_max))


def pv_position_variance(sigma_a_mps2: float, dt_s: float, n: int) -> np.ndarray:
    """Lambda_11(i) for i = 0..n, propagated through the constant-acceleration PV model."""
    a = np.array([[1.0, dt_s, dt_s * dt_s / 2.0], [0.0, 1.0, dt_s], [0.0, 0.0, 1.0]])
    lam = np.diag([0.0, 0.0, sigma_a_mps2 ** 2])
    out = np.empty(n + 1)
    for i in range(n + 1):
        out[i] = lam[0, 0]
        lam = a @ lam @ a.T
    return out


def buffer_profile_m(p: ChanceParams, dt_s: float, n: int) -> np.ndarray:
    """s_r(i) - s_alpha(i) = F^-1(alpha(t_i)) for i = 0..n [m] (>= 0)."""
    t = dt_s * np.arange(n + 1)
    z = np.array([_STANDARD_NORMAL.inv_cdf(float(x)) for x in alpha_schedule(p, t)])
    return np.sqrt(pv_position_variance(p.sigma_a_mps2, dt_s, n)) * np.maximum(z, 0.0)
