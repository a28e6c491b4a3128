"""Shared fixtures: python-can ``virtual`` buses (in-process, real python-can) with unique channels."""

import itertools
from pathlib import Path

import pytest

from vilrt.drivers.canbus import CanBusParams, open_bus

_channel_ids = itertools.count()


def _endpoints(n):
    channel = f"vilrt-test-{next(_channel_ids)}"
    return [open_bus(CanBusParams(interface="virtual", channel=channel)) for _ in range(n)]


@pytest.fixture
def bus_pair():
    """Two endpoints of one fresh virtual bus: ``(vehicle_computer_side, plant_side)``."""
    buses = _endpoints(2)
    yield tuple(buses)
    for b in buses:
        b.shutdown()


@pytest.fixture
def bus_trio():
    """Three endpoints of one fresh virtual bus (e.g. actuator driver, OBD logger, plant)."""
    buses = _endpoints(3)
    yield tuple(buses)
    for b in buses:
        b.shutdown()


def shared_dir() -> Path:
    """The project's ``shared/`` reference folder, found by walking up from this file."""
    for parent in Path(__file__).resolve().parents:
        if (parent / "shared").is_dir():
            return parent / "shared"
    raise FileNotFoundError("shared/ reference folder not found above tests/")
