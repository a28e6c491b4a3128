"""The simulated vehicle behind its CAN interfaces, one :meth:`BenchPlant.tick` per plant period.

Per tick: the simulated motor driver reads actuator commands and applies its safety rules ->
``VehiclePlant.step`` -> encoder/status frames, OBD-II ECU replies, Leaf EV-CAN broadcasts (EV only)
-> INS/RTK samples returned to the caller (the lead's plant process publishes them as the real
sensors' topics). Buses come from :func:`vilrt.drivers.canbus.open_bus`; actuator and OBD traffic
may share one bus or use two (each adapter filters by id).
"""

from __future__ import annotations

import can

from vilrt.drivers.canbus import drain
from vilrt.plant.ecu import ObdEcuEmulator, obd_sources
from vilrt.plant.evcan_broadcaster import LeafBroadcaster
from vilrt.plant.motor_driver import SimulatedMotorDriver
from vilrt.plant.sensors import InsSample, RtkSample, SensorSuite
from vilrt.plant.vehicle import EvConfig, IcevConfig, PlantCommand, VehiclePlant


class BenchPlant:
    """:class:`VehiclePlant` + simulated motor driver + ECU emulator (+ Leaf EV-CAN for the EV)."""

    __slots__ = ("plant", "motor_driver", "ecu", "leaf", "sensors", "_command", "_buses")

    def __init__(
        self,
        config: IcevConfig | EvConfig,
        actuator_bus: can.BusABC,
        obd_bus: can.BusABC,
        seed: int = 0,
        **initial: float,
    ) -> None:
        self.plant = VehiclePlant.from_config(config, seed=seed, **initial)
        self.motor_driver = SimulatedMotorDriver(actuator_bus, config.motor_driver)
        self.ecu = ObdEcuEmulator(obd_bus, obd_sources(self.plant), config.ecu)
        self.leaf = LeafBroadcaster(obd_bus) if isinstance(config, EvConfig) else None
        self.sensors = SensorSuite(config.vehicle.sensors, seed=seed + 1)
        self._command = PlantCommand()
        self._buses = (actuator_bus,) if obd_bus is actuator_bus else (actuator_bus, obd_bus)

    def tick(self, now_ns: int, dt_s: float) -> tuple[InsSample | None, RtkSample | None]:
        frames = [msg for bus in self._buses for msg in drain(bus)]  # each bus read once, frames shared
        st = self.plant.state
        cmd = self._command
        cmd.pedal_setpoint, cmd.steer_setpoint_rad = self.motor_driver.step(
            now_ns, st.pedal_pos, st.steer_pos_rad, frames
        )
        st = self.plant.step(dt_s, cmd)
        self.ecu.step(frames)
        if self.leaf is not None:
            pt = self.plant.powertrain
            self.leaf.step(now_ns, pt.current_a, pt.terminal_v, pt.soc)
        return self.sensors.poll(now_ns, st.v_mps, st.a_mps2, st.heading_rad, st.x_m, st.y_m)
