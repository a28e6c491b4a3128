"""Simulated chassis-dynamometer runs: the plant driven open loop by a pedal schedule, OBD signals
sampled at the paper's rates with the SAE / Leaf encodings (what the ECU / BMS would report)."""

import random

from vilrt.drivers.evcan import LeafCodec
from vilrt.drivers.obd_pids import decode_pid, encode_pid
from vilrt.energy.fuel import FuelRow
from vilrt.plant.ecu import obd_sources
from vilrt.plant.vehicle import EvConfig, IcevConfig, PlantCommand, VehiclePlant


def pedal_schedule(seed: int, duration_s: float) -> list[tuple[float, float]]:
    """(end time, pedal) segments: accelerate, cruise, coast, brake, stand - random lengths/levels."""
    rng = random.Random(seed)
    t, out = 0.0, []
    while t < duration_s:
        for pedal, length in (
            (rng.uniform(0.15, 0.95), rng.uniform(3, 9)),
            (rng.uniform(0.06, 0.2), rng.uniform(5, 20)),
            (0.0, rng.uniform(2, 6)),
            (-rng.uniform(0.15, 0.4), rng.uniform(3, 8)),
            (-0.2, rng.uniform(2, 6)),
        ):
            t += length
            out.append((t, pedal))
    return out


def _drive(plant, seed, duration_s, sample_hz, sample):
    schedule = pedal_schedule(seed, duration_s)
    cmd = PlantCommand()
    dt, every = 0.01, round(1.0 / (sample_hz * 0.01))
    seg = 0
    for k in range(round(duration_s / dt)):
        t = k * dt
        while schedule[seg][0] < t:
            seg += 1
        cmd.pedal_setpoint = schedule[seg][1]
        plant.step(dt, cmd)
        if k % every == 0:
            sample(t + dt)


def icev_run(seed: int, duration_s: float = 600.0, rate_hz: float = 8.0):
    """Returns (OBD rows at rate_hz, true fuel volume [L])."""
    plant = VehiclePlant.from_config(IcevConfig(), seed=seed)
    src = obd_sources(plant)
    rows = []

    def sample(t):
        v = {pid: decode_pid(pid, encode_pid(pid, f())) for pid, f in src.items()}
        rows.append(FuelRow(t, v[0x10], v[0x44], v[0x06], v[0x07]))

    _drive(plant, seed, duration_s, rate_hz, sample)
    return rows, plant.powertrain.fuel_volume_l


def ev_run(seed: int, duration_s: float = 600.0, rate_hz: float = 4.0):
    """Returns (t, V_T, I samples decoded from 0x1DB at rate_hz, true net/discharge/regen energy [kWh])."""
    plant = VehiclePlant.from_config(EvConfig(), seed=seed)
    pt, codec = plant.powertrain, LeafCodec()
    t_s, v, i, soc = [], [], [], []

    def sample(t):
        b = codec.decode_battery(codec.encode_battery(pt.current_a, pt.terminal_v, 0).data)
        t_s.append(t)
        v.append(b.voltage_v)
        i.append(b.current_a)
        soc.append(codec.decode_soc(codec.encode_soc(100 * pt.soc, 0).data))

    _drive(plant, seed, duration_s, rate_hz, sample)
    truth = (pt.energy_net_j / 3.6e6, pt.energy_discharge_j / 3.6e6, pt.energy_regen_j / 3.6e6)
    return (t_s, v, i, soc), truth
