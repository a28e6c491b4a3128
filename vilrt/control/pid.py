"""PID feedback on the acceleration error (paper section "PID feedback control"):

    P_PID = K_p e + K_i int e dt + K_d de/dt,   e = a_d - a_hat        # paper eq. for P_PID

Choices where the paper is silent:
- Derivative filtering: ``de/dt`` goes through a first-order low-pass with time constant
  ``derivative_tau_s`` (backward Euler), because ``a_hat`` is a noisy 100 Hz estimate.
- Anti-windup: conditional integration - the caller passes the sign of the downstream
  saturation of the previous step (``+1`` upper limit, ``-1`` lower limit, ``0`` none) and the
  integrator does not move further into that limit; in addition the integral term is clamped to
  ``+-integrator_limit``.
- A non-finite error or a non-positive ``dt`` leaves the state untouched and returns the last
  output (the loop never raises on bad data).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class PIDParams:
    """PID gains in signed pedal fraction per m/s^2 (tuned here; the paper gives no values)."""

    kp: float = 0.1
    ki: float = 2.5
    kd: float = 0.002
    derivative_tau_s: float = 0.05
    integrator_limit: float = 0.4


class PID:
    """Discrete PID with derivative filter and conditional-integration anti-windup."""

    __slots__ = ("params", "integral", "_prev_error", "_d_filtered", "output")

    def __init__(self, params: PIDParams) -> None:
        if params.derivative_tau_s < 0 or params.integrator_limit < 0:
            raise ValueError("derivative_tau_s and integrator_limit must be >= 0")
        self.params = params
        self.reset()

    def reset(self, integral: float = 0.0) -> None:
        self.integral = integral  # the integral *term* K_i int e dt, in output units
        self._prev_error: float | None = None
        self._d_filtered = 0.0
        self.output = 0.0

    def step(self, error: float, dt_s: float, saturation: int = 0) -> float:
        """Advance by ``dt_s`` with error ``e`` and return P_PID."""
        if not (math.isfinite(error) and math.isfinite(dt_s)) or dt_s <= 0.0:
            return self.output
        p = self.params
        increment = p.ki * error * dt_s
        if not ((saturation > 0 and increment > 0.0) or (saturation < 0 and increment < 0.0)):
            self.integral = min(max(self.integral + increment, -p.integrator_limit),
                                p.integrator_limit)
        if self._prev_error is None:
            derivative = 0.0
        else:
            raw = (error - self._prev_error) / dt_s
            derivative = (p.derivative_tau_s * self._d_filtered + dt_s * raw) / (p.derivative_tau_s + dt_s)
        self._d_filtered = derivative
        self._prev_error = error
        self.output = p.kp * error + self.integral + p.kd * derivative
        return self.output
