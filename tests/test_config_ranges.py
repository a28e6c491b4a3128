"""Safety-relevant controller, pedal and motor-driver keys have ranges, checked by the pre-flight
(exit 2 before anything starts) and by the classes that take parameters built in code. Found in
review: `controllers.fallback_decel_mps2=2.0` made the "bounded braking" fallback accelerate,
`motor_driver.command_timeout_s=100` switched the actuator failsafe off, `mpc_u.q_a=-5` left PIQP
failing silently, and `mpc_u.horizon_steps=1` passed the pre-flight and failed the planner."""

import pytest

from vilrt.config import ETC_DIR_ENV, OVERRIDES_ENV, ConfigError, load_runtime
from vilrt.control.following_params import ControllersConfig, MpcParams
from vilrt.control.mpc import MpcController
from vilrt.control.pedal_controller import PedalController, PedalControllerParams
from vilrt.control.pedal_map import PedalMap, PedalMapParams
from vilrt.core.preflight import preflight
from vilrt.plant.motor_driver import MotorDriverParams, MotorDriverSafety


@pytest.fixture(autouse=True)
def _own_environment(monkeypatch):
    monkeypatch.setenv(ETC_DIR_ENV, "")  # recorded: the pre-flight's use_runtime is undone at teardown
    monkeypatch.setenv(OVERRIDES_ENV, "")


@pytest.mark.parametrize("override, file, key", [
    ("controllers.fallback_decel_mps2=2.0", "controllers.toml", "fallback_decel_mps2"),
    ("controllers.u_min_mps2=5", "controllers.toml", "u_min_mps2"),
    ("controllers.mpc_u.u_min_mps2=0", "controllers.toml", "mpc_u.u_min_mps2"),
    ("controllers.mpc_u.headway_s=-1", "controllers.toml", "mpc_u.headway_s"),
    ("controllers.mpc_u.q_a=-5", "controllers.toml", "mpc_u.q_a"),
    ("controllers.mpc_c.rho=[1e6, -1, 5e5, 1e6]", "controllers.toml", "mpc_c.rho[1]"),
    ("controllers.mpc_u.horizon_steps=1", "controllers.toml", "mpc_u.horizon_steps"),
    ("controllers.mpc_c.horizon_steps=18", "controllers.toml", "mpc_c.horizon_steps"),  # the plan record holds 18 samples
    ("controllers.mpc_u.tau_a_s=0", "controllers.toml", "mpc_u.tau_a_s"),
    ("controllers.speed_limit.a_c_mps2=2", "controllers.toml", "speed_limit.a_c_mps2"),
    ("controllers.idm.b0_mps2=-3", "controllers.toml", "idm.b0_mps2"),
    ("controllers.w99.comfort_decel_mps2=-3.5", "controllers.toml", "w99.comfort_decel_mps2"),
    ("lowlevel.pedal.fallback_decel_mps2=2", "lowlevel.toml", "pedal.fallback_decel_mps2"),
    ("lowlevel.pedal.pid.kp=-0.1", "lowlevel.toml", "pedal.pid.kp"),
    ("vehicles.icev.motor_driver.command_timeout_s=100", "vehicles/icev.toml", "motor_driver.command_timeout_s"),
    ("vehicles.icev.motor_driver.failsafe_brake=0", "vehicles/icev.toml", "motor_driver.failsafe_brake"),
])
def test_preflight_refuses_an_out_of_range_key(override, file, key):
    with pytest.raises(ConfigError) as err:
        preflight(load_runtime(None, (override,)))
    assert err.value.file.endswith(file) and err.value.key == key and "in [" in err.value.expected


def test_the_defaults_pass_the_preflight():
    preflight(load_runtime())


def test_parameters_built_in_code_are_range_checked():
    with pytest.raises(ValueError, match="horizon_steps"):
        MpcController(ControllersConfig(mpc_u=MpcParams(horizon_steps=1)), "u", dt_s=0.1)
    with pytest.raises(ValueError, match="fallback_decel_mps2"):
        PedalController(PedalControllerParams(fallback_decel_mps2=2.0), PedalMap(PedalMapParams()))
    with pytest.raises(ValueError, match="command_timeout_s"):
        MotorDriverSafety(MotorDriverParams(command_timeout_s=100.0))
