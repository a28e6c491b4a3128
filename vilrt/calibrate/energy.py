"""The OBD energy-model fits (paper section "OBD-II energy measurement methods"), generic over the
model parameters: each takes the current :class:`EnergyConfig` and returns it with the fitted
fields replaced, plus the report lines. Used by ``vilrt calibrate fuel|battery`` (recordings) and
``tools/calibrate_energy.py`` (CSV logs).

fuel:    bins the closed-loop trims by MAF (E_A_bar, eq. mafcorrdef), then solves e_F so that the
         estimated volume (eq. fuelest) equals the known volume of the test (paper: test 3).
battery: fits R_s with the paper's linear model V_T = a + b SOC - R_s I and reports eq. (ebattery).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from vilrt.energy.battery import battery_energy, fit_series_resistance
from vilrt.energy.energy_config import EnergyConfig
from vilrt.energy.fuel import FuelRow, calibrate_e_f, estimate_fuel_volume_l, fit_trim_bins

# |e_F| above this is refused: e_F is the share of the closed-loop fuel trims (LTFT + STFT) that the
# fuel system causes, constant over MAF (paper eq. mafcorrdef); an ECU's trims saturate at about
# +-25 %, so a larger e_F says the known volume and the logged MAF disagree (a wrong volume, or
# recordings of another drive), not that the fuel system is off by that much.
MAX_E_F = 0.25


def calibrate_fuel(rows: list[FuelRow], known_volume_l: float, config: EnergyConfig,
                   bin_width_gps: float = 10.0) -> tuple[EnergyConfig, list[str]]:
    """E_A_bar per MAF bin and e_F from a drive of known fuel volume; ValueError when
    |e_F| > MAX_E_F."""
    centres, trims = fit_trim_bins(rows, bin_width_gps=bin_width_gps)
    params = replace(config.fuel, trim_factor_maf_gps=centres, trim_factor=trims, e_f=0.0)
    e_f = calibrate_e_f(rows, known_volume_l, params)
    if not abs(e_f) <= MAX_E_F:
        raise ValueError(f"e_F = {e_f:.3f} is outside +-{MAX_E_F} (an ECU's fuel-trim range): the known volume "
                         f"{known_volume_l:.3f} L and the {estimate_fuel_volume_l(rows, params):.3f} L the OBD samples "
                         "give at e_F = 0 cannot both be right; nothing written")
    params = replace(params, e_f=e_f)
    lines = [f"{'MAF bin [g/s]':>14} {'E_A_bar':>9}"]
    lines += [f"{c:14.1f} {t - e_f:9.4f}" for c, t in zip(centres, trims)]
    lines.append(f"e_F = {e_f:.5f}; estimated volume {estimate_fuel_volume_l(rows, params):.3f} L "
                 f"(known {known_volume_l:.3f} L) from {len(rows)} samples")
    return replace(config, fuel=params), lines


def calibrate_battery(t_s, voltage_v, current_a, soc_pct, config: EnergyConfig) -> tuple[EnergyConfig, list[str]]:
    """R_s of the linear terminal-voltage model, with the fit residual and the drive's energy."""
    r_s, a, b = fit_series_resistance(soc_pct, voltage_v, current_a)
    params = replace(config.battery, series_resistance_ohm=r_s)
    e = battery_energy(list(t_s), list(voltage_v), list(current_a), params)
    residual = np.asarray(voltage_v, float) - (a + b * np.asarray(soc_pct, float) - r_s * np.asarray(current_a, float))
    lines = [f"R_s = {r_s:.4f} Ohm (V_OC = {a:.1f} V + {b:.3f} V/% SOC) from {len(residual)} samples, "
             f"voltage residual rms {float(np.sqrt(np.mean(residual**2))):.3f} V",
             f"E_battery net {e.net_kwh:.4f} kWh = discharge {e.discharge_kwh:.4f} + regen {e.regen_kwh:.4f} kWh"]
    return replace(config, battery=params), lines
