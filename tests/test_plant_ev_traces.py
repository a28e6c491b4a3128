"""EV battery power truth against the paper's lap-1 battery traces (issue 10, item 4;
tools/calibrate_fuel_truth.py --ev, docs/fidelity.md): the plant driven along the PV's modified
cycle, compared with the mean of the four controllers' traces over 500-2800 m."""

import pytest
from tool_modules import load_tool

from vilrt.plant.vehicle import EvConfig


@pytest.fixture(scope="module")
def fits():
    tool = load_tool("calibrate_fuel_truth")
    return {f.cycle: f for f in tool.ev_fits(EvConfig())}


def test_ev_plant_states_its_real_accuracy_against_the_paper_battery_traces(fits):
    """Measured (docs/fidelity.md): net power -32 % (US06) / -28 % (UDDS), the same deficit as the
    result tables' EV energy; regen +44 / +54 % (the PV brakes harder than the egos did)."""
    for f in fits.values():
        net = (f.out_plant_kw + f.in_plant_kw) / (f.out_paper_kw + f.in_paper_kw) - 1.0
        assert -0.40 < net < -0.20, (f.cycle, net)
        assert 0.3 < f.in_plant_kw / f.in_paper_kw - 1.0 < 0.7, f
        assert f.rmse_kw < 8.0                                   # 50 m bins: 6.2 / 7.6 kW

