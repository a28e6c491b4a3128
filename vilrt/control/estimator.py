"""Longitudinal Kalman filter fusing INS acceleration, INS speed and RTK position (paper section
"Structure of low-level controller", Fig. LLArchitecture: "A Kalman Filter (KF) fuses the speed,
acceleration, and location information to obtain ... v_hat and a_hat").

State ``x = [s, v, a]`` (path position m, speed m/s, acceleration m/s^2) with a constant-
acceleration model driven by white jerk of spectral density ``jerk_psd`` (m^2/s^5):

    F(dt) = [[1, dt, dt^2/2], [0, 1, dt], [0, 0, 1]]
    Q(dt) = q [[dt^5/20, dt^4/8, dt^3/6], [dt^4/8, dt^3/3, dt^2/2], [dt^3/6, dt^2/2, dt]]

Each sensor arrives at its own rate and is fused by its own sequential update (filterpy
``KalmanFilter.predict`` to the sample time with the variable ``dt``, then ``update`` with that
sensor's ``H`` row and ``R``, in the scalar form of filterpy's ``update_sequential``; both steps
are written out here operation for operation, and held to filterpy bit for bit by the tests).
filterpy is that reference, not imported at run time: the filter's ``x`` and ``P`` live in a
`FilterState` with the names filterpy's ``KalmanFilter`` gives them. Importing filterpy pulls in
scipy.stats, ~0.6 s of CPU and ~65 MB in every start of the low level (on the critical path of a
stack's start-up, and of the critical low level's restart). Choices where the paper is silent:
- Position is the 1-D path coordinate ``s`` of the RTK fix projected on the track map (the caller
  projects with :meth:`vilrt.track.Track.project`); it wraps at ``wrap_length_m`` (0 = no wrap), so
  the innovation is taken modulo the lap length while the state keeps counting distance.
- INS acceleration is the gravity-compensated longitudinal acceleration.
- A sample is rejected (counted per sensor and reason, the filter carries on) when it is NaN/inf,
  outside ``[min, max]`` for its kind, older than the filter time (out of order; an RTK fix at most
  ``position_max_lag_s`` older is instead carried forward along the estimated motion), or its
  normalised innovation squared exceeds ``gate_nis`` (a gross outlier). The gate is skipped for a
  sensor's first sample after it was stale (or never seen), so a filter that drifted during an
  outage cannot lock a returning sensor out.
- Reported standard deviations (GST / NAV-PVT / NAV-COV, the INS's speed accuracy) set the
  measurement noise of their sample, never below the configured ``std`` (a receiver's estimate
  is optimistic more often than not); NaN means "not reported" and uses the configured one.
- Positions are gated by fix type (``vilrt.drivers.gnss.epoch.FixType``): below
  ``position_min_fix`` they are rejected (reason "fix"); RTK float positions are accepted with
  their std times ``float_std_factor`` (counted in ``downweighted``).
- A sensor is *stale* when its last accepted sample is older than its ``max_age_s``; stale sensors
  only raise flags here - the pedal controller decides what to do (``EstimateOut.valid`` is False
  when both speed sources, INS speed and RTK position, are stale, or nothing was ever accepted).

API: ``est = SpeedEstimator(EstimatorParams())``; feed ``update_acceleration(t_s, a)``,
``update_speed(t_s, v)``, ``update_position(t_s, s)`` as samples arrive, and call
``estimate(t_s)`` once per control tick for the prediction to ``t_s`` (it does not modify the
filter).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vilrt.drivers.gnss.epoch import FixType

ACCEL, SPEED, POSITION = 0, 1, 2
SENSOR_NAMES = ("ins_accel", "ins_speed", "rtk_position")
REJECT_REASONS = ("nan", "range", "late", "gate", "fix")


@dataclass(frozen=True, slots=True)
class SensorParams:
    """Noise, plausibility range and staleness age of one sensor."""

    std: float
    min_value: float
    max_value: float
    max_age_s: float


@dataclass(frozen=True, slots=True)
class EstimatorParams:
    """Kalman-filter parameters (the paper gives none; values chosen for an INS/RTK set-up)."""

    jerk_psd: float = 2.0
    initial_std: tuple[float, float, float] = (5.0, 3.0, 2.0)
    gate_nis: float = 50.0
    wrap_length_m: float = 0.0
    position_min_fix: int = int(FixType.RTK_FLOAT)  # worse fixes are rejected (FixType: 5 RTK fixed ... 0 none)
    float_std_factor: float = 3.0  # an RTK float position's std is multiplied by this
    # an RTK fix older than the filter's state by up to this much (the GNSS and INS drivers publish
    # from separate processes) is carried forward along the estimated motion and fused; older: "late"
    position_max_lag_s: float = 0.1
    ins_accel: SensorParams = field(default_factory=lambda: SensorParams(0.15, -12.0, 12.0, 0.05))
    ins_speed: SensorParams = field(default_factory=lambda: SensorParams(0.05, -1.0, 70.0, 0.05))
    rtk_position: SensorParams = field(default_factory=lambda: SensorParams(0.03, -1e7, 1e7, 0.5))


@dataclass(slots=True)
class EstimateOut:
    """Filter output at a requested time."""

    t_s: float
    s_m: float
    v_mps: float
    a_mps2: float
    var_v: float
    var_a: float
    stale: tuple[bool, bool, bool]
    valid: bool


class FilterState:
    """The filter's estimate ``x`` (3 x 1: s, v, a) and its covariance ``P`` (3 x 3), as filterpy's
    ``KalmanFilter`` names them (`SpeedEstimator.reset` sets both)."""

    __slots__ = ("x", "P")

    def __init__(self) -> None:
        self.x = np.zeros((3, 1))
        self.P = np.eye(3)


class SpeedEstimator:
    """Constant-acceleration KF with sequential per-sensor updates (see module docstring)."""

    def __init__(self, params: EstimatorParams) -> None:
        self.params = params
        self._sensors = (params.ins_accel, params.ins_speed, params.rtk_position)
        for sp in self._sensors:
            if sp.std <= 0 or sp.max_age_s <= 0 or sp.min_value >= sp.max_value:
                raise ValueError(f"bad sensor parameters {sp}")
        self._kf = FilterState()
        self._r = tuple(sp.std**2 for sp in self._sensors)  # configured measurement variances
        self._F = np.eye(3)
        self._Q = np.zeros((3, 3))
        self._I3, self._I_KH = np.eye(3), np.eye(3)
        self._K, self._KR = np.zeros((3, 1)), np.zeros((3, 1))
        self.rejected = {name: dict.fromkeys(REJECT_REASONS, 0) for name in SENSOR_NAMES}
        self.accepted = dict.fromkeys(SENSOR_NAMES, 0)
        self.downweighted = 0  # RTK float positions fused with an inflated std (accepted ones)
        self.carried_forward = 0  # RTK fixes fused after being carried forward to the filter's time
        self.reset()

    def reset(self) -> None:
        """Forget everything (the next accepted sample initialises the time base)."""
        kf = self._kf
        kf.x = np.zeros((3, 1))
        kf.P = np.diag(np.square(self.params.initial_std)).astype(float)
        self._t_s: float | None = None
        self._last_accept_s = [-math.inf, -math.inf, -math.inf]
        self._position_seen = False

    # -- model -----------------------------------------------------------------------------
    def _set_model(self, dt: float) -> None:
        F, Q, q = self._F, self._Q, self.params.jerk_psd
        F[0, 1] = F[1, 2] = dt
        F[0, 2] = 0.5 * dt * dt
        dt2 = dt * dt
        dt3 = dt2 * dt
        Q[0, 0] = q * dt3 * dt2 / 20.0
        Q[0, 1] = Q[1, 0] = q * dt2 * dt2 / 8.0
        Q[0, 2] = Q[2, 0] = q * dt3 / 6.0
        Q[1, 1] = q * dt3 / 3.0
        Q[1, 2] = Q[2, 1] = q * dt2 / 2.0
        Q[2, 2] = q * dt

    def _predict_to(self, t_s: float) -> None:
        if self._t_s is None:
            self._t_s = t_s
            return
        dt = t_s - self._t_s
        if dt > 0.0:
            self._set_model(dt)
            self._predict()
            self._t_s = t_s

    def _predict(self) -> None:
        """filterpy's ``KalmanFilter.predict(F, Q)`` without control input, operation for operation
        (the same numbers, bit for bit: ``tests/test_lowlevel_estimator.py`` holds it to filterpy)::

            x = F x,   P = F P F^T + Q

        without its argument checks, its fading-memory factor (1: a product by 1.0 is exact) and
        the copies of the prior it keeps (nothing here reads them)."""
        kf, F = self._kf, self._F
        kf.x = np.dot(F, kf.x)
        kf.P = np.dot(np.dot(F, kf.P), F.T) + self._Q

    # -- updates ---------------------------------------------------------------------------
    def _update(self, sensor: int, t_s: float, value: float, std: float = math.nan) -> bool:
        name = SENSOR_NAMES[sensor]
        sp = self._sensors[sensor]
        if not (math.isfinite(value) and math.isfinite(t_s)):
            self.rejected[name]["nan"] += 1
            return False
        if not (sp.min_value <= value <= sp.max_value):
            self.rejected[name]["range"] += 1
            return False
        if self._t_s is not None and t_s < self._t_s:
            lag = self._t_s - t_s
            if sensor != POSITION or lag > self.params.position_max_lag_s:
                self.rejected[name]["late"] += 1
                return False
            x = self._kf.x  # s(t) = s(t_s) + v lag + a lag^2 / 2 along the estimated motion
            value += float(x[1, 0]) * lag + 0.5 * float(x[2, 0]) * lag * lag
            t_s = self._t_s
            self.carried_forward += 1
        self._predict_to(t_s)
        kf = self._kf
        r = std * std if std > sp.std else self._r[sensor]  # a reported std above the floor (NaN compares False)
        state_index = (2, 1, 0)[sensor]  # H selects a, v or s
        predicted = float(kf.x[state_index, 0])
        innovation = value - predicted
        if sensor == POSITION:
            if not self._position_seen:  # first fix: adopt it as the odometer origin
                kf.x[0, 0] = predicted = value
                kf.P[0, 0] = r
                self._position_seen = True
                innovation = 0.0
            elif self.params.wrap_length_m > 0.0:
                lap = self.params.wrap_length_m
                innovation = (innovation + 0.5 * lap) % lap - 0.5 * lap
        s_var = float(kf.P[state_index, state_index]) + r
        was_stale = t_s - self._last_accept_s[sensor] > sp.max_age_s
        if not was_stale and innovation * innovation / s_var > self.params.gate_nis:
            self.rejected[name]["gate"] += 1
            return False
        # the wrapped residual, as filterpy's y = z - Hx would see it with z = prediction + innovation
        self._scalar_update(state_index, (predicted + innovation) - predicted, r)
        self._last_accept_s[sensor] = t_s
        self.accepted[name] += 1
        return True

    def _scalar_update(self, j: int, y: float, r: float) -> None:
        """Fuse residual ``y`` of a measurement of state ``j`` with variance ``r``: filterpy's
        ``KalmanFilter.update_sequential`` for a unit ``H`` row, operation for operation (the same
        numbers, bit for bit: ``tests/test_lowlevel_estimator.py`` holds it to filterpy), without
        its generic reshapes, bookkeeping copies and temporaries (a third of the 100 Hz tick)::

            K = P H^T / (H P H^T + r),   x += K y,   P = (I - K H) P (I - K H)^T + K r K^T
        """
        kf = self._kf
        P = kf.P
        K, I_KH, KR = self._K, self._I_KH, self._KR
        np.multiply(P[:, j:j + 1], 1.0 / (float(P[j, j]) + r), out=K)
        kf.x += K * y
        I_KH[:] = self._I3
        I_KH[:, j:j + 1] -= K
        np.multiply(K, r, out=KR)
        kf.P = np.dot(np.dot(I_KH, P), I_KH.T) + np.dot(KR, K.T)

    def update_acceleration(self, t_s: float, a_mps2: float) -> bool:
        """Fuse one INS longitudinal acceleration sample; returns whether it was accepted."""
        return self._update(ACCEL, t_s, a_mps2)

    def update_speed(self, t_s: float, v_mps: float, std: float = math.nan) -> bool:
        """Fuse one INS speed sample (with its reported std, NaN if none); whether it was accepted."""
        return self._update(SPEED, t_s, v_mps, std)

    def update_position(self, t_s: float, s_m: float, std: float = math.nan, fix: int = FixType.RTK_FIXED) -> bool:
        """Fuse one RTK fix given as path coordinate (m), with its reported std (NaN if none) and
        fix type; returns whether it was accepted."""
        if fix < self.params.position_min_fix:
            self.rejected["rtk_position"]["fix"] += 1
            return False
        if fix == FixType.RTK_FLOAT:
            std = max(std if math.isfinite(std) else 0.0, self.params.rtk_position.std) * self.params.float_std_factor
            accepted = self._update(POSITION, t_s, s_m, std)
            self.downweighted += accepted
            return accepted
        return self._update(POSITION, t_s, s_m, std)

    # -- output ----------------------------------------------------------------------------
    def stale(self, t_s: float) -> tuple[bool, bool, bool]:
        return tuple(t_s - last > sp.max_age_s for last, sp in zip(self._last_accept_s, self._sensors))

    def estimate(self, t_s: float) -> EstimateOut:
        """State predicted to ``t_s`` (no filter mutation), variances and staleness flags."""
        kf = self._kf
        x = kf.x
        P = kf.P
        stale = self.stale(t_s)
        dt = 0.0 if self._t_s is None else max(t_s - self._t_s, 0.0)
        s, v, a = float(x[0, 0]), float(x[1, 0]), float(x[2, 0])
        var_v, var_a = float(P[1, 1]), float(P[2, 2])
        if dt > 0.0:
            self._set_model(dt)
            xp = self._F @ x
            Pp = self._F @ P @ self._F.T + self._Q
            s, v, a = float(xp[0, 0]), float(xp[1, 0]), float(xp[2, 0])
            var_v, var_a = float(Pp[1, 1]), float(Pp[2, 2])
        if self.params.wrap_length_m > 0.0:
            s %= self.params.wrap_length_m
        valid = self._t_s is not None and not (stale[SPEED] and stale[POSITION])
        return EstimateOut(t_s, s, v, a, var_v, var_a, stale, valid)
