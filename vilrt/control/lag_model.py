"""The MPC's longitudinal model: double integrator with first-order acceleration lag.

Paper eq. (linmodel): d/dt [s, v, a] = [[0,1,0],[0,0,1],[0,0,-1/tau]] [s, v, a] + [0, 0, 1/tau] u.
:func:`discretize` gives its exact zero-order-hold discretisation (closed form of the matrix
exponential, no scipy), :func:`prediction_matrices` the condensed N-step prediction
X(i) = Phi_i x0 + Gamma_i U used to build the QP once.
"""

from __future__ import annotations

import math

import numpy as np


def discretize(tau_s: float, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(A_d, B_d) with x(k+1) = A_d x(k) + B_d u(k), exact for u held over dt (paper eq. linmodel)."""
    if tau_s <= 0.0 or dt_s <= 0.0:
        raise ValueError(f"tau_s and dt_s must be > 0, got {tau_s}, {dt_s}")
    e = math.exp(-dt_s / tau_s)
    g = tau_s * (1.0 - e)                          # int_0^dt e^{-t/tau} dt
    a_d = np.array([[1.0, dt_s, tau_s * (dt_s - g)],
                    [0.0, 1.0, g],
                    [0.0, 0.0, e]])
    b_d = np.array([dt_s * dt_s / 2.0 - tau_s * dt_s + tau_s * g,
                    dt_s - g,
                    1.0 - e])
    return a_d, b_d


def prediction_matrices(a_d: np.ndarray, b_d: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Gamma) of shapes (n+1, 3, 3) and (n+1, 3, n): X(i) = Phi[i] x0 + Gamma[i] U."""
    phi = np.empty((n + 1, 3, 3))
    gamma = np.zeros((n + 1, 3, n))
    phi[0] = np.eye(3)
    for i in range(1, n + 1):
        phi[i] = a_d @ phi[i - 1]
        gamma[i] = a_d @ gamma[i - 1]
        gamma[i, :, i - 1] = b_d
    return phi, gamma


class LagPlant:
    """A point vehicle obeying eq. (linmodel) exactly, for closed-loop tests and the sim server.

    ``step(u, dt)`` holds u over dt; speed is kept >= 0 (a stopped car does not roll back).
    """

    def __init__(self, tau_s: float, s_m: float = 0.0, v_mps: float = 0.0, a_mps2: float = 0.0):
        self.tau_s = tau_s
        self.s_m, self.v_mps, self.a_mps2 = s_m, v_mps, a_mps2
        self._cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def step(self, u_mps2: float, dt_s: float) -> None:
        if dt_s not in self._cache:
            self._cache[dt_s] = discretize(self.tau_s, dt_s)
        a_d, b_d = self._cache[dt_s]
        x = a_d @ np.array([self.s_m, self.v_mps, self.a_mps2]) + b_d * u_mps2
        self.s_m, self.v_mps, self.a_mps2 = float(x[0]), float(x[1]), float(x[2])
        if self.v_mps < 0.0:
            self.v_mps = 0.0
            self.a_mps2 = max(self.a_mps2, 0.0)
