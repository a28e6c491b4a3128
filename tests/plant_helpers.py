"""Helpers for plant tests: run a plant open loop with a pedal schedule."""

from vilrt.plant.vehicle import PlantCommand, VehiclePlant


def run(plant: VehiclePlant, seconds: float, pedal: float, steer: float = 0.0, dt: float = 0.01):
    cmd = PlantCommand(pedal, steer)
    for _ in range(round(seconds / dt)):
        plant.step(dt, cmd)
    return plant.state
