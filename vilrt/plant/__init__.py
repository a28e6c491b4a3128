"""Simulated vehicle for the bench: dynamics, powertrains (ICEV, BEV), sensors, ECU/EV-CAN emulation.

Entry points: :class:`vilrt.plant.vehicle.VehiclePlant` (library, ``step(dt, command)``) and
:class:`vilrt.plant.bench.BenchPlant` (the same plant behind its CAN interfaces).
"""
