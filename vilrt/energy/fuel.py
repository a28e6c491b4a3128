"""ICEV fuel from OBD-II signals, paper eqs. (fuelest) and (mafcorrdef).

    m_f = m_a / (AFR_s lambda_c) * E_A_bar(m_a)                       # paper eq. (fuelest)
    E_A = 1 + (LTFT + STFT) / 100 - e_F                                # paper eq. (mafcorrdef)
    E_A_bar(m_a,j) = mean of E_A over the samples of MAF bin j         # paper, binned average

Representation: the config stores the binned mean *trim factor* ``1 + (LTFT+STFT)/100`` per MAF bin
and ``e_F`` separately, so ``E_A_bar = trim_factor - e_F`` and both calibration steps of the paper
stay visible: bins from logged closed-loop trims (:func:`fit_trim_bins`), then e_F from a test with a
known fuel volume (:func:`calibrate_e_f`, closed form because the volume is linear in e_F).
Defaults: AFR_s = 14.1 (E10), the paper's Fig. mafcorr curve as trim factor with e_F = 0.

Choices the paper leaves open:
- Between bin centres E_A_bar is interpolated linearly, clamped outside the calibrated range.
- Only closed-loop samples (lambda_c within 1e-3 of 1) enter the bins: in open loop (enrichment)
  the STFT is frozen at 0 and says nothing about the airflow error.
- Deceleration fuel cut-off: ECUs report a saturated commanded lambda (PID 0x44 near 2.0) while no
  fuel is injected; samples with lambda_c >= ``lambda_fuel_cut`` count as zero fuel.
- Cumulative volume: trapezoid on the fuel rate between samples; an interval longer than
  ``max_gap_s`` or touching a non-finite sample is skipped and counted (never guessed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

PAPER_MAF_GPS = (
    0.0,
    10.0,
    20.0,
    30.0,
    40.0,
    50.0,
    60.0,
    70.0,
    80.0,
    90.0,
    100.0,
    110.0,
    120.0,
    130.0,
    140.0,
    150.0,
    160.0,
)
PAPER_EA_BAR = (
    1.03647,
    1.02761,
    1.02599,
    1.02783,
    1.03650,
    1.04436,
    1.03361,
    1.02186,
    1.00744,
    1.00036,
    1.01518,
    1.01956,
    1.01256,
    1.01314,
    1.01768,
    1.02021,
    1.01628,
)


@dataclass(frozen=True, slots=True)
class FuelModelParams:
    """Paper eqs. (fuelest), (mafcorrdef); AFR_s = 14.1 for E10; E_A_bar default = Fig. mafcorr."""

    afr_stoich: float = 14.1
    fuel_density_kgpl: float = 0.745
    trim_factor_maf_gps: tuple[float, ...] = PAPER_MAF_GPS
    trim_factor: tuple[float, ...] = PAPER_EA_BAR
    e_f: float = 0.0
    lambda_fuel_cut: float = 1.5
    max_gap_s: float = 1.0


class FuelRow(NamedTuple):
    t_s: float
    maf_gps: float
    lambda_cmd: float
    stft_pct: float
    ltft_pct: float


class FuelRowAssembler:
    """Turns the OBD logger's per-PID samples into :class:`FuelRow` s (sample and hold): a row is
    emitted on every MAF sample, with the latest commanded lambda and trims (NaN until seen)."""

    __slots__ = ("_latest",)

    def __init__(self) -> None:
        self._latest = {"lambda_cmd": math.nan, "stft_pct": math.nan, "ltft_pct": math.nan}

    def add(self, t_s: float, name: str, value: float) -> FuelRow | None:
        if name == "maf_gps":
            latest = self._latest
            return FuelRow(t_s, value, latest["lambda_cmd"], latest["stft_pct"], latest["ltft_pct"])
        if name in self._latest:
            self._latest[name] = value
        return None


def airflow_correction_sample(ltft_pct: float, stft_pct: float, e_f: float) -> float:
    """E_A of one sample, paper eq. (mafcorrdef)."""
    return 1.0 + (ltft_pct + stft_pct) / 100.0 - e_f  # paper eq. (mafcorrdef)


def fuel_rate_gps(maf_gps: float, lambda_cmd: float, ea_bar: float, afr_stoich: float, lambda_fuel_cut: float) -> float:
    """Fuel mass flow [g/s], paper eq. (fuelest); zero in fuel cut-off."""
    if lambda_cmd >= lambda_fuel_cut:
        return 0.0
    return maf_gps / (afr_stoich * lambda_cmd) * ea_bar  # paper eq. (fuelest)


class FuelModel:
    """E_A_bar lookup + eq. (fuelest) for one calibrated parameter set."""

    __slots__ = ("params", "_maf", "_ea_bar")

    def __init__(self, params: FuelModelParams = FuelModelParams()) -> None:
        if len(params.trim_factor_maf_gps) != len(params.trim_factor) or not params.trim_factor:
            raise ValueError("trim_factor_maf_gps and trim_factor must be non-empty and of equal length")
        self.params = params
        self._maf = np.asarray(params.trim_factor_maf_gps, dtype=float)
        self._ea_bar = np.asarray(params.trim_factor, dtype=float) - params.e_f

    def ea_bar(self, maf_gps: float) -> float:
        return float(np.interp(maf_gps, self._maf, self._ea_bar))

    def rate_gps(self, maf_gps: float, lambda_cmd: float) -> float:
        p = self.params
        return fuel_rate_gps(maf_gps, lambda_cmd, self.ea_bar(maf_gps), p.afr_stoich, p.lambda_fuel_cut)


class FuelIntegrator:
    """Streaming cumulative fuel [L] from OBD rows (trapezoid on the eq. (fuelest) rate)."""

    __slots__ = ("model", "mass_g", "skipped_intervals", "bad_samples", "_last")

    def __init__(self, model: FuelModel) -> None:
        self.model = model
        self.mass_g = 0.0
        self.skipped_intervals = 0
        self.bad_samples = 0
        self._last: tuple[float, float] | None = None

    @property
    def volume_l(self) -> float:
        return self.mass_g / 1000.0 / self.model.params.fuel_density_kgpl

    def add(self, t_s: float, maf_gps: float, lambda_cmd: float) -> None:
        if not (math.isfinite(t_s) and math.isfinite(maf_gps) and math.isfinite(lambda_cmd)) or lambda_cmd <= 0.0:
            self.bad_samples += 1
            self._last = None
            return
        rate = self.model.rate_gps(maf_gps, lambda_cmd)
        if self._last is not None:
            dt = t_s - self._last[0]
            if 0.0 < dt <= self.model.params.max_gap_s:
                self.mass_g += 0.5 * (self._last[1] + rate) * dt
            else:
                self.skipped_intervals += 1
        self._last = (t_s, rate)


def estimate_fuel_volume_l(rows: list[FuelRow], params: FuelModelParams) -> float:
    """Cumulative fuel volume [L] of a log."""
    integ = FuelIntegrator(FuelModel(params))
    for r in rows:
        integ.add(r.t_s, r.maf_gps, r.lambda_cmd)
    return integ.volume_l


def fit_trim_bins(
    rows: list[FuelRow], bin_width_gps: float = 10.0, min_samples: int = 5
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Mean trim factor 1 + (LTFT+STFT)/100 of closed-loop samples per MAF bin (centres, means).

    Bins with fewer than ``min_samples`` samples are left out (interpolation bridges them).
    """
    arr = np.array([(r.maf_gps, r.lambda_cmd, r.stft_pct, r.ltft_pct) for r in rows], dtype=float).reshape(-1, 4)
    ok = np.isfinite(arr).all(axis=1) & (np.abs(arr[:, 1] - 1.0) < 1e-3)
    maf, trim = arr[ok, 0], airflow_correction_sample(arr[ok, 3], arr[ok, 2], e_f=0.0)  # E_A + e_F
    if maf.size == 0:
        raise ValueError("no closed-loop samples to calibrate the MAF correction")
    idx = np.floor(maf / bin_width_gps).astype(int)
    centres, means = [], []
    for j in np.unique(idx):
        sel = idx == j
        if sel.sum() >= min_samples:
            centres.append(float(maf[sel].mean()))
            means.append(float(trim[sel].mean()))  # paper: E_A_bar = bin mean (+ e_F)
    return tuple(centres), tuple(means)


def calibrate_e_f(rows: list[FuelRow], known_volume_l: float, params: FuelModelParams) -> float:
    """e_F such that the estimated volume of ``rows`` equals ``known_volume_l`` (paper: test 3).

    V(e_F) = V(0) - e_F * V_uncorrected, with V_uncorrected the volume for E_A_bar = 1.
    """
    v0 = estimate_fuel_volume_l(rows, replace(params, e_f=0.0))
    unit = replace(params, e_f=0.0, trim_factor_maf_gps=(0.0, 1.0), trim_factor=(1.0, 1.0))
    v1 = estimate_fuel_volume_l(rows, unit)
    if v1 <= 0.0:
        raise ValueError("log contains no fuel flow")
    return (v0 - known_volume_l) / v1
