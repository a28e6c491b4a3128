"""ICEV powertrain like the paper's Mazda CX-7 (2.3 L DISI turbo, 6-speed automatic).

Signals the ECU exposes over OBD-II (paper section "OBD-II energy measurement methods"): engine
speed, ECU-estimated MAF, commanded lambda, STFT and LTFT; the plant also knows the true fuel flow.

Model (choices documented here because the paper gives none of them):
- Pedal map: torque demand d = pedal**pedal_exponent of the full-load curve at the current rpm,
  with a first-order turbo/torque lag. At zero pedal: engine braking (motoring friction through the
  gear, faded out below creep speed) and deceleration fuel cut-off (DFCO).
- Idle creep: a converter creep force that fades linearly to zero at ``creep_speed_mps``
  (paper Fig. SSLongiCtrl region 3, "below idling").
- Gearbox: rpm-threshold shifting that rises with pedal, with hysteresis; a slipping converter
  raises rpm towards ``stall_rpm`` at low speed and high pedal.
- Fuel: efficiency map over speed and torque (``engine_map``): true air mass = AFR_s * fuel power /
  LHV, fuel power = (brake + friction + pumping + accessory torque) * omega / eta_ig(rpm, bmep);
  friction from Heywood's fmep correlation, a pumping torque that falls linearly with pedal demand
  (throttling). Motoring (engine braking) uses the same friction and pumping torques. Calibrated
  on the paper's lap-3 fuel-rate traces (``tools/calibrate_fuel_truth.py``, docs/fidelity.md).
- Torque converter: below ``converter_slip_speed_mps`` the engine runs above the locked speed at
  the same torque, so the slip power (T (omega_engine - omega_turbine)) is fuel without drive;
  gearbox and final drive: ``driveline_efficiency`` on the drive torque.
- Commanded lambda: 1 (closed loop) until the load (torque / full-load torque at the current rpm)
  exceeds ``enrich_load_fraction``, then linearly rich down to ``lambda_min`` (0.70) at full load
  (open loop, STFT = 0, trims frozen): component-protection enrichment of a downsized boosted
  engine, which goes rich under boost at any speed, not only near rated power (paper: richest
  lambda 0.90 IDM, 0.88 MPC-C and MPC-U, 0.70 WIE in the microsimulation; see the parameter).
- ECU MAF estimate = true air / E_A_true(MAF), E_A_true this unit's curve: the paper's Fig. mafcorr
  curve with per-unit scatter on another grid (``IcevParams.maf_error_factor``), so the estimator's
  curve is close to the truth, not equal to it.
- Injector (fuel-system) error e_F_true: delivered fuel = commanded / (1 + e_F_true).
- Closed-loop trims deliver lambda 1 on average (trims add, as in eq. mafcorrdef): STFT = needed
  trim - LTFT + AR(1) scatter + a transient term proportional to d ln(MAF)/dt (gas-exchange/delay
  effect); LTFT per MAF cell slowly learns the needed trim, needed = 100 (E_A_true (1+e_F) - 1).
- True fuel = MAF/(AFR_s lambda_c) (1 + (STFT+LTFT)/100) / (1 + e_F_true) (zero in DFCO).
- The ECU starts adapted: each LTFT cell holds the needed trim at its middle MAF.
"""

from __future__ import annotations

import math
import random
from bisect import bisect_right
from dataclasses import dataclass

from vilrt.plant.engine_map import EngineMap, EngineMapParams
from vilrt.plant.table import Table1D

RPM_PER_RADPS = 60.0 / math.tau
LAMBDA_REPORTED_IN_DFCO = 1.99997  # largest value PID 0x44 can carry


@dataclass(frozen=True, slots=True)
class IcevParams:
    """Mazda CX-7 2.3 DISI turbo (MZR L3-VDT, 244 hp / 182 kW at 5000 rpm, 350 N m at 2500 rpm,
    Mazda spec sheets); gear ratios of a typical Aisin 6-speed automatic; engine efficiency and
    friction in ``engine`` (engine_map.py, sources there); pumping, accessory load, driveline
    efficiency and trim scatter are engineering estimates. E_A_true: the paper's Fig. mafcorr
    curve with this unit's scatter on its own grid (below)."""

    torque_curve_rpm: tuple[float, ...] = (750.0, 1500.0, 2500.0, 4500.0, 5000.0, 6500.0)
    torque_curve_nm: tuple[float, ...] = (160.0, 260.0, 350.0, 350.0, 347.0, 255.0)
    idle_rpm: float = 750.0
    max_rpm: float = 6500.0
    stall_rpm: float = 2400.0
    converter_slip_speed_mps: float = 6.0
    gear_ratios: tuple[float, ...] = (3.538, 2.060, 1.404, 1.000, 0.713, 0.582)
    final_drive: float = 4.11
    driveline_efficiency: float = 0.90
    upshift_rpm: tuple[float, ...] = (1700.0, 5500.0)  # at zero / full pedal
    downshift_rpm: tuple[float, ...] = (1100.0, 2800.0)  # at zero / full pedal
    pedal_exponent: float = 1.6
    torque_time_constant_s: float = 0.35
    rpm_time_constant_s: float = 0.15
    creep_force_n: float = 900.0
    creep_speed_mps: float = 2.0
    engine: EngineMapParams = EngineMapParams()
    pumping_torque_nm: float = 20.0  # throttling loss (pmep ~1.1 bar) at closed throttle, 0 at full load
    accessory_power_w: float = 800.0
    fuel_lhv_jpkg: float = 41.9e6  # E10
    fuel_density_kgpl: float = 0.745  # E10
    afr_stoich: float = 14.1  # paper: E10
    lambda_min: float = 0.70  # paper: WIE's richest commanded lambda (sec. energy results)
    # Enrichment threshold, load = torque / full-load torque. Calibrated on the paper's richest
    # commanded lambda per controller in the microsimulation (0.90 IDM, 0.88 MPC-C / MPC-U, 0.70
    # WIE; text of sec. energy results, not its tables): with lambda_min at full load, 0.40 gives
    # the bench's microsimulated runs 0.91 / 0.91 / 0.89 / 0.77 (tools/fidelity.py, docs/fidelity.md,
    # stop 24). With the former threshold, 0.55 of rated power, none of them ever went rich.
    enrich_load_fraction: float = 0.40
    dfco_min_rpm: float = 1200.0
    dfco_min_speed_mps: float = 4.0
    dfco_air_gps: float = 1.5
    # E_A_true of this unit: not the estimator's curve. The paper's Fig. mafcorr curve (the fleet
    # calibration the estimator ships, vilrt.energy.fuel.PAPER_EA_BAR, 10 g/s grid) resampled on
    # this unit's own grid and times a per-unit deviation (normal, sigma 1.5 %, drawn once with
    # numpy default_rng(11): +0.05 +2.04 +1.84 -0.77 -0.45 -0.79 +0.85 -0.08 +1.12 -2.77 %). The
    # sigma is an estimate of part-to-part MAF scatter of the size of the curve's own variation
    # (sigma 1.1 % over its bins); no published tolerance of the CX-7's sensor was found.
    maf_error_gps: tuple[float, ...] = (0.0, 6.0, 15.0, 27.0, 42.0, 60.0, 82.0, 108.0, 138.0, 172.0)
    maf_error_factor: tuple[float, ...] = (1.0370, 1.0522, 1.0457, 1.0194, 1.0334, 1.0254, 1.0146, 1.0178, 1.0282, 0.9881)
    injector_error: float = 0.02  # e_F_true
    ltft_cell_edges_gps: tuple[float, ...] = (12.0, 35.0, 80.0)
    ltft_time_constant_s: float = 40.0
    stft_noise_pct: float = 2.5
    stft_noise_time_constant_s: float = 0.4
    stft_transient_gain_pct_s: float = 4.0
    stft_limit_pct: float = 25.0  # ECU authority of the short-term trim (typical +-25 %)


class IcevPowertrain:
    """State and truth of the engine + gearbox. Call :meth:`step` once per plant sub-step."""

    __slots__ = (
        "p",
        "_torque_max",
        "_engine",
        "_maf_error",
        "_rng",
        "gear",
        "engine_rpm",
        "torque_nm",
        "maf_gps",
        "lambda_cmd",
        "stft_pct",
        "ltft_pct_cells",
        "ltft_pct",
        "fuel_rate_gps",
        "fuel_mass_g",
        "closed_loop",
        "fuel_cut",
        "_noise_pct",
        "_ln_maf",
        "wheel_radius_m",
    )

    def __init__(self, params: IcevParams, wheel_radius_m: float, seed: int = 0) -> None:
        self.p = params
        self.wheel_radius_m = wheel_radius_m
        self._torque_max = Table1D(params.torque_curve_rpm, params.torque_curve_nm)
        self._engine = EngineMap(params.engine)
        self._maf_error = Table1D(params.maf_error_gps, params.maf_error_factor)
        self._rng = random.Random(seed)
        self.gear = 1
        self.engine_rpm = params.idle_rpm
        self.torque_nm = 0.0
        self.maf_gps = 0.0
        self.lambda_cmd = 1.0
        self.stft_pct = 0.0
        self.ltft_pct_cells = self._adapted_ltft_cells()
        self.ltft_pct = 0.0
        self.fuel_rate_gps = 0.0
        self.fuel_mass_g = 0.0
        self.closed_loop = True
        self.fuel_cut = False
        self._noise_pct = 0.0
        self._ln_maf: float | None = None

    def _adapted_ltft_cells(self) -> list[float]:
        """LTFT cells of an ECU that has already adapted: the needed trim at each cell's middle MAF."""
        p = self.p
        edges = (0.0, *p.ltft_cell_edges_gps, p.maf_error_gps[-1])
        return [
            100.0 * (self._maf_error(0.5 * (lo + hi)) * (1.0 + p.injector_error) - 1.0)
            for lo, hi in zip(edges, edges[1:])
        ]

    @property
    def fuel_volume_l(self) -> float:
        """True fuel used so far [L]."""
        return self.fuel_mass_g / 1000.0 / self.p.fuel_density_kgpl

    def _overall_ratio(self, gear: int) -> float:
        return self.p.gear_ratios[gear - 1] * self.p.final_drive

    def _locked_rpm(self, v_mps: float, gear: int) -> float:
        return v_mps / self.wheel_radius_m * self._overall_ratio(gear) * RPM_PER_RADPS

    def _shift(self, v_mps: float, demand: float) -> None:
        p = self.p
        up = p.upshift_rpm[0] + demand * (p.upshift_rpm[1] - p.upshift_rpm[0])
        down = p.downshift_rpm[0] + demand * (p.downshift_rpm[1] - p.downshift_rpm[0])
        rpm = self._locked_rpm(v_mps, self.gear)
        if rpm > up and self.gear < len(p.gear_ratios) and self._locked_rpm(v_mps, self.gear + 1) > down:
            self.gear += 1
        elif rpm < down and self.gear > 1:
            self.gear -= 1

    def step(self, dt_s: float, v_mps: float, accel_pedal: float) -> float:
        """Advance by dt at vehicle speed v; returns the drive force at the wheels [N]."""
        p = self.p
        demand = accel_pedal**p.pedal_exponent
        self._shift(v_mps, demand)
        ratio = self._overall_ratio(self.gear)
        locked = self._locked_rpm(v_mps, self.gear)
        slip = max(0.0, 1.0 - v_mps / p.converter_slip_speed_mps)
        rpm_target = min(p.max_rpm, max(locked, p.idle_rpm + (p.stall_rpm - p.idle_rpm) * demand * slip))
        self.engine_rpm += dt_s / (p.rpm_time_constant_s + dt_s) * (rpm_target - self.engine_rpm)
        omega = self.engine_rpm / RPM_PER_RADPS

        full_load_nm = self._torque_max(self.engine_rpm)
        torque_target = demand * full_load_nm
        self.torque_nm += dt_s / (p.torque_time_constant_s + dt_s) * (torque_target - self.torque_nm)
        friction_nm = self._engine.friction_torque_nm(self.engine_rpm) + p.pumping_torque_nm * (1.0 - demand)
        creep = p.creep_force_n * max(0.0, 1.0 - v_mps / p.creep_speed_mps)
        engine_brake_blend = min(1.0, max(0.0, (v_mps - p.creep_speed_mps) / 2.0))
        force = self.torque_nm * ratio * p.driveline_efficiency / self.wheel_radius_m + creep
        self.fuel_cut = demand <= 1e-4 and self.engine_rpm > p.dfco_min_rpm and v_mps > p.dfco_min_speed_mps
        if demand <= 1e-4:
            force -= engine_brake_blend * friction_nm * ratio / self.wheel_radius_m
        self._fuel(dt_s, omega, friction_nm, full_load_nm)
        return force

    def _fuel(self, dt_s: float, omega: float, friction_nm: float, full_load_nm: float) -> None:
        p = self.p
        if self.fuel_cut:
            true_air_gps = p.dfco_air_gps  # throttle closed: small motoring airflow
        else:
            loss_nm = friction_nm + p.accessory_power_w / omega
            fuel_w = self._engine.fuel_power_w(self.engine_rpm, self.torque_nm, loss_nm)
            true_air_gps = 1000.0 * p.afr_stoich * fuel_w / p.fuel_lhv_jpkg
        e_a_true = self._maf_error(true_air_gps)
        self.maf_gps = true_air_gps / e_a_true
        load = self.torque_nm / full_load_nm
        richness = min(1.0, max(0.0, (load - p.enrich_load_fraction) / (1.0 - p.enrich_load_fraction)))
        self.lambda_cmd = LAMBDA_REPORTED_IN_DFCO if self.fuel_cut else 1.0 - (1.0 - p.lambda_min) * richness
        self.closed_loop = not self.fuel_cut and richness == 0.0
        self._trims(dt_s, e_a_true)
        if self.fuel_cut:
            self.fuel_rate_gps = 0.0
        else:
            trim = 1.0 + (self.stft_pct + self.ltft_pct) / 100.0
            self.fuel_rate_gps = self.maf_gps / (p.afr_stoich * self.lambda_cmd) * trim / (1.0 + p.injector_error)
        self.fuel_mass_g += self.fuel_rate_gps * dt_s

    def _trims(self, dt_s: float, e_a_true: float) -> None:
        p = self.p
        cell = bisect_right(p.ltft_cell_edges_gps, self.maf_gps)
        self.ltft_pct = self.ltft_pct_cells[cell]
        ln_maf = math.log(max(self.maf_gps, 0.5))
        dln = 0.0 if self._ln_maf is None else (ln_maf - self._ln_maf) / dt_s
        self._ln_maf = ln_maf
        a = math.exp(-dt_s / p.stft_noise_time_constant_s)
        self._noise_pct = a * self._noise_pct + math.sqrt(1.0 - a * a) * p.stft_noise_pct * self._rng.gauss(0.0, 1.0)
        if not self.closed_loop:
            self.stft_pct = 0.0
            return
        needed_pct = 100.0 * (e_a_true * (1.0 + p.injector_error) - 1.0) - self.ltft_pct
        stft = needed_pct + self._noise_pct + p.stft_transient_gain_pct_s * dln
        self.stft_pct = min(p.stft_limit_pct, max(-p.stft_limit_pct, stft))  # a step in MAF (DFCO exit) saturates
        self.ltft_pct_cells[cell] += dt_s / p.ltft_time_constant_s * needed_pct
