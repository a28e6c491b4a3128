"""CAN test fixtures: fresh python-can ``virtual`` buses (in-process, real python-can).

Test modules load them with ``pytest_plugins = ("can_fixtures",)``; kept out of
conftest.py so this branch does not collide with the project's shared conftest.
"""

import itertools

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
