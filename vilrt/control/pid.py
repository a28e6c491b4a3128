"""PID feedback on the acceleration error (paper section "PID feedback control"):

    P_PID = K_p e + K_i int e dt + K_d de/dt,   e = a_d - a_hat        # paper eq. for P_PID

Choices where the paper is silent:
- Derivative filtering: ``de/dt`` goes through a first-order low-pass with time constant
  ``derivative_tau_s`` (backward Euler), because ``a_hat`` is a noisy 100 Hz estimate.
- Anti-windup: conditional integration - when the caller finds the downstream output saturated
  in the direction this step's integration moved it, it calls :meth:`PID.hold_integral`, which
  takes that step's integration back; in addition the integral term is clamped to
  ``+-integrator_limit``.
- A non-finite error or a non-positive ``dt`` leaves the state untouched and returns the last
  output (the loop never raises on bad data).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vilrt.config import between, check_ranges


@dataclass(frozen=True, slots=True)
class PIDParams:
    """PID gains in signed pedal fraction per m/s^2 (tuned here; the paper gives no values)."""

    kp: float = between(0.0, 100.0, 0.1)  # gains >= 0: a negative one is positive feedback
    ki: float = between(0.0, 100.0, 2.5)
    kd: float = between(0.0, 100.0, 0.002)
    derivative_tau_s: float = between(0.0, 10.0, 0.05)
    integrator_limit: float = between(0.0, 100.0, 1.0)


class PID:
    """Discrete PID with derivative filter and conditional-integration anti-windup."""

    __slots__ = ("params", "integral", "last_increment", "_prev_error", "_d_filtered", "output")

    def __init__(self, params: PIDParams) -> None:
        check_ranges(params)  # params built in code, not read by vilrt.config
        self.params = params
        self.reset()

    def reset(self, integral: float = 0.0) -> None:
        self.integral = integral  # the integral *term* K_i int e dt, in output units
        self.last_increment = 0.0
        self._prev_error: float | None = None
        self._d_filtered = 0.0
        self.output = 0.0

    def step(self, error: float, dt_s: float) -> float:
        """Advance by ``dt_s`` with error ``e`` and return P_PID."""
        if not (math.isfinite(error) and math.isfinite(dt_s)) or dt_s <= 0.0:
            self.last_increment = 0.0
            return self.output
        p = self.params
        previous = self.integral
        self.integral = min(max(previous + p.ki * error * dt_s, -p.integrator_limit),
                            p.integrator_limit)
        self.last_increment = self.integral - previous
        if self._prev_error is None:
            derivative = 0.0
        else:
            raw = (error - self._prev_error) / dt_s
            derivative = (p.derivative_tau_s * self._d_filtered + dt_s * raw) / (p.derivative_tau_s + dt_s)
        self._d_filtered = derivative
        self._prev_error = error
        self.output = p.kp * error + self.integral + p.kd * derivative
        return self.output

    def hold_integral(self) -> float:
        """Take back the last step's integration (output saturated that way); returns P_PID."""
        self.integral -= self.last_increment
        self.output -= self.last_increment
        self.last_increment = 0.0
        return self.output
