"""Data-driven feedforward pedal maps (paper section "Data-driven feedforward control",
Fig. SSLongiCtrl).

Three maps from desired speed and acceleration ``(v_d, a_d)`` to a pedal position:
1. accelerator map (green region: above the coast line),
2. brake map (red region: below the coast line, ``v_d >= v_idle``),
3. low-speed map (blue region: below the coast line, ``v_d < v_idle``).
Each map is a polynomial surface ``P = sum_ij c_ij vn^i an^j`` with its own order in each
dimension ("the order of the polynomial in each dimension was selected such that the surface
fitting error is the minimum"); ``vn, an`` are the inputs normalised to [-1, 1] over the
calibration data's range, and inputs outside that range are clamped to it (a polynomial must
never extrapolate into a wild pedal command). Map outputs are clipped to [0, 1] pedal travel.

Pedal sign convention (shared with the actuator protocol): one signed position, ``> 0`` presses
the accelerator, ``< 0`` the brake; the other pedal is released by construction (the actuator's
release mechanism, paper Fig. MechStruct), so "one pedal at a time" holds for every output.

Region thresholds (chosen here where the paper only says "defined from coasting and idling data"):
- the *coast line* ``a_coast(v)``: acceleration with both pedals released, a 1-D polynomial
  fitted to coasting and idling samples (creep above zero below idle, drag/engine braking below
  zero above it);
- the idle speed ``v_idle``: steady creep speed with both pedals released.
Hysteresis (:class:`RegionSelector`): the current region is left only when ``a_d`` is more than
``hysteresis_a_mps2`` beyond the coast line, or ``v_d`` more than ``hysteresis_v_mps`` beyond
``v_idle``, so sensor noise on the boundary cannot toggle the pedals.

The default :class:`PedalMapParams` is an *uncalibrated* zero map (P_map = 0, coast line at 0,
v_idle = 0); real maps are produced by ``tools/calibrate_pedals.py`` into
``etc/pedal_maps/<vehicle>.toml`` (shipped: ``icev.toml``, ``ev.toml``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

ACCELERATOR, BRAKE, LOW_SPEED = 1, 2, 3  # paper Fig. SSLongiCtrl case numbers


@dataclass(frozen=True, slots=True)
class PolySurfaceParams:
    """A fitted polynomial surface over (v, a); ``coefficients[i * (order_a + 1) + j]`` multiplies
    ``vn**i * an**j``. ``fit_rmse`` / ``n_samples`` record the calibration's fit quality."""

    order_v: int = 0
    order_a: int = 0
    v_min_mps: float = 0.0
    v_max_mps: float = 1.0
    a_min_mps2: float = -1.0
    a_max_mps2: float = 1.0
    coefficients: tuple[float, ...] = (0.0,)
    fit_rmse: float = 0.0
    n_samples: int = 0


@dataclass(frozen=True, slots=True)
class PedalMapParams:
    """The three pedal maps, the coast line and the region thresholds of one vehicle."""

    vehicle: str = "uncalibrated"
    v_idle_mps: float = 0.0
    hysteresis_v_mps: float = 0.3
    hysteresis_a_mps2: float = 0.08
    coast: PolySurfaceParams = field(default_factory=PolySurfaceParams)
    accelerator: PolySurfaceParams = field(default_factory=PolySurfaceParams)
    brake: PolySurfaceParams = field(default_factory=PolySurfaceParams)
    low_speed: PolySurfaceParams = field(default_factory=PolySurfaceParams)


class PolySurface:
    """Fast scalar evaluation of a :class:`PolySurfaceParams` (nested Horner, plain floats)."""

    __slots__ = ("_rows", "_v_mid", "_v_half", "_a_mid", "_a_half")

    def __init__(self, p: PolySurfaceParams) -> None:
        n_a = p.order_a + 1
        if p.order_v < 0 or p.order_a < 0 or len(p.coefficients) != (p.order_v + 1) * n_a:
            raise ValueError(f"surface needs {(p.order_v + 1) * n_a} coefficients, "
                             f"got {len(p.coefficients)}")
        if p.v_max_mps <= p.v_min_mps or p.a_max_mps2 <= p.a_min_mps2:
            raise ValueError("surface ranges must have max > min")
        coeffs = [float(c) for c in p.coefficients]
        # Rows for vn^i, each row's coefficients in descending powers of an (for Horner).
        self._rows = [coeffs[i * n_a:(i + 1) * n_a][::-1] for i in range(p.order_v, -1, -1)]
        self._v_mid = 0.5 * (p.v_max_mps + p.v_min_mps)
        self._v_half = 0.5 * (p.v_max_mps - p.v_min_mps)
        self._a_mid = 0.5 * (p.a_max_mps2 + p.a_min_mps2)
        self._a_half = 0.5 * (p.a_max_mps2 - p.a_min_mps2)

    def __call__(self, v_mps: float, a_mps2: float = 0.0) -> float:
        vn = min(max((v_mps - self._v_mid) / self._v_half, -1.0), 1.0)
        an = min(max((a_mps2 - self._a_mid) / self._a_half, -1.0), 1.0)
        total = 0.0
        for row in self._rows:
            r = 0.0
            for c in row:
                r = r * an + c
            total = total * vn + r
        return total


class RegionSelector:
    """Region of Fig. SSLongiCtrl with hysteresis bands (see module docstring)."""

    __slots__ = ("_coast", "_v_idle", "_h_v", "_h_a", "region", "switches")

    def __init__(self, params: PedalMapParams) -> None:
        if params.hysteresis_v_mps < 0 or params.hysteresis_a_mps2 < 0:
            raise ValueError("hysteresis bands must be >= 0")
        self._coast = PolySurface(params.coast)
        self._v_idle = params.v_idle_mps
        self._h_v = params.hysteresis_v_mps
        self._h_a = params.hysteresis_a_mps2
        self.region = 0  # unknown until the first update
        self.switches = 0

    def coast_accel(self, v_mps: float) -> float:
        """Acceleration with both pedals released at speed ``v_mps`` (the coast line)."""
        return self._coast(v_mps)

    def raw_region(self, v_d: float, a_d: float) -> int:
        """Region without hysteresis."""
        if a_d >= self._coast(v_d):
            return ACCELERATOR
        return BRAKE if v_d >= self._v_idle else LOW_SPEED

    def update(self, v_d: float, a_d: float) -> int:
        r = self.region
        a_rel = a_d - self._coast(v_d)
        if r == ACCELERATOR:
            if a_rel < -self._h_a:
                r = BRAKE if v_d >= self._v_idle else LOW_SPEED
        elif r == BRAKE:
            if a_rel > self._h_a:
                r = ACCELERATOR
            elif v_d < self._v_idle - self._h_v:
                r = LOW_SPEED
        elif r == LOW_SPEED:
            if a_rel > self._h_a:
                r = ACCELERATOR
            elif v_d > self._v_idle + self._h_v:
                r = BRAKE
        else:
            r = self.raw_region(v_d, a_d)
        if r != self.region and self.region != 0:
            self.switches += 1
        self.region = r
        return r

    def reset(self) -> None:
        self.region = 0


class PedalMap:
    """Feedforward pedal position P_map(v_d, a_d) with region selection (signed pedal)."""

    __slots__ = ("params", "selector", "_maps")

    def __init__(self, params: PedalMapParams) -> None:
        self.params = params
        self.selector = RegionSelector(params)
        self._maps = {ACCELERATOR: PolySurface(params.accelerator),
                      BRAKE: PolySurface(params.brake),
                      LOW_SPEED: PolySurface(params.low_speed)}

    def evaluate(self, region: int, v_d: float, a_d: float) -> float:
        """Signed pedal of ``region``'s map: accelerator >= 0, brake and low speed <= 0."""
        travel = min(max(self._maps[region](v_d, a_d), 0.0), 1.0)
        return travel if region == ACCELERATOR else -travel

    def command(self, v_d: float, a_d: float) -> tuple[float, int]:
        """Update the region (with hysteresis) and return ``(P_map, region)``."""
        region = self.selector.update(v_d, a_d)
        return self.evaluate(region, v_d, a_d), region
