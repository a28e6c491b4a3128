"""Benchmark of the vehicle side (plant, CAN drivers, OBD) against baselines measured in the same run.

    python tools/bench_vehicle_side.py [--repeats 5]

Each row is the median over ``repeats`` batches of the per-call CPU time (time.process_time).
Baselines: a bare point-mass Euler step (the least a plant step can cost in Python), raw python-can
frame traffic on the same virtual bus, and plain cantools encoding. The 10 ms budget column is the
share of one 100 Hz period the call takes on this machine.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import can  # noqa: E402

from vilrt.drivers.actuator_protocol import SecuredMessage  # noqa: E402
from vilrt.drivers.actuators import ActuatorDriver  # noqa: E402
from vilrt.drivers.canbus import CanBusParams, drain, open_bus  # noqa: E402
from vilrt.drivers.dbc import load_dbc  # noqa: E402
from vilrt.drivers.obd_logger import ObdLogger, ObdLoggerParams  # noqa: E402
from vilrt.plant.bench import BenchPlant  # noqa: E402
from vilrt.plant.ecu import ObdEcuEmulator, obd_sources  # noqa: E402
from vilrt.plant.vehicle import EvConfig, IcevConfig, PlantCommand, VehiclePlant  # noqa: E402


def per_call_us(fn, n: int, repeats: int) -> float:
    samples = []
    for _ in range(repeats):
        t0 = time.process_time()
        for _ in range(n):
            fn()
        samples.append((time.process_time() - t0) / n * 1e6)
    return statistics.median(samples)


def bus_pair(name: str):
    return [open_bus(CanBusParams(interface="virtual", channel=f"bench-{name}")) for _ in range(2)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5, help="timed batches per row; the median is shown (default %(default)s)")
    r = parser.parse_args().repeats
    rows = []

    # baseline: bare point-mass step
    state = [0.0, 10.0]

    def point_mass():
        v = state[1]
        a = (800.0 - 0.5 * 1.2 * 0.9 * v * v - 190.0) / 1820.0
        state[1] = v + a * 0.01
        state[0] += v * 0.01

    base_step = per_call_us(point_mass, 20000, r)
    for name, config in (("ICEV", IcevConfig()), ("EV", EvConfig())):
        plant = VehiclePlant.from_config(config, v0_mps=15.0)
        cmd = PlantCommand(0.2, 0.1)
        rows.append(
            (
                f"VehiclePlant.step 10 ms ({name})",
                per_call_us(lambda p=plant, c=cmd: p.step(0.01, c), 5000, r),
                "point-mass Euler step",
                base_step,
            )
        )

    # baseline: raw frames over the virtual bus
    tx, rx = bus_pair("raw")
    raw_msgs = [can.Message(arbitration_id=0x100 + k, data=bytes(8), is_extended_id=False) for k in range(2)]

    def raw_two_frames():
        for m in raw_msgs:
            tx.send(m)
        drain(rx)

    base_io = per_call_us(raw_two_frames, 5000, r)
    vc_bus, md_bus = bus_pair("act")
    driver = ActuatorDriver(vc_bus)

    def actuator_cycle():
        driver.send(0.3, 0.1)
        drain(md_bus)
        driver.poll(0)

    rows.append(
        (
            "ActuatorDriver send+poll (2 cmd frames)",
            per_call_us(actuator_cycle, 3000, r),
            "raw send+drain of 2 frames",
            base_io,
        )
    )

    msg = load_dbc("actuators").get_message_by_name("PEDAL_CMD")
    secured = SecuredMessage("PEDAL_CMD")
    sig = {"PedalPosCmd": 0.3, "Enable": 1, "EstopRequest": 0}
    rows.append(
        (
            "SecuredMessage.encode (counter+CRC)",
            per_call_us(lambda: secured.encode(sig), 5000, r),
            "cantools Message.encode (strict)",
            per_call_us(lambda: msg.encode({**sig, "Counter": 0, "Checksum": 0}), 5000, r),
        )
    )

    vc_bus2, plant_bus = bus_pair("bench")
    bench = BenchPlant(IcevConfig(), plant_bus, plant_bus, v0_mps=10.0)
    vc = ActuatorDriver(vc_bus2)
    clock = [0]

    def bench_tick():
        vc.send(0.2, 0.0)
        bench.tick(clock[0], 0.01)
        vc.poll(clock[0])
        clock[0] += 10_000_000

    rows.append(
        (
            "BenchPlant.tick ICEV + actuator I/O",
            per_call_us(bench_tick, 2000, r),
            "VehiclePlant.step (ICEV)",
            rows[0][1],
        )
    )

    t_bus, e_bus = bus_pair("obd")
    plant = VehiclePlant.from_config(IcevConfig(), v0_mps=10.0)
    ecu = ObdEcuEmulator(e_bus, obd_sources(plant))
    logger = ObdLogger(t_bus, ObdLoggerParams(rate_hz=1e9))  # poll on every call
    oclock = [0]

    def obd_cycle():
        logger.step(oclock[0])
        ecu.step()
        oclock[0] += 1

    obd_us = per_call_us(obd_cycle, 300, r)
    rows.append(("OBD cycle: 6 PID requests + ECU replies", obd_us, "raw send+drain of 2 frames x 6", 6 * base_io))

    print(f"{'call':44} {'us/call':>9} {'baseline':34} {'us':>8} {'ratio':>7} {'of 10 ms':>9}")
    for name, us, bname, bus_ in rows:
        print(f"{name:44} {us:9.1f} {bname:34} {bus_:8.1f} {us / bus_:7.1f} {us / 1e4:9.2%}")
    for b in (tx, rx, vc_bus, md_bus, vc_bus2, plant_bus, t_bus, e_bus):
        b.shutdown()


if __name__ == "__main__":
    main()
