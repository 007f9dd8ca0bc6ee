"""Vehicle resistance torque (paper eq. 9) and its config validation."""
import copy
import math
from pathlib import Path

import pytest
import yaml

from dct_sim.physics.vehicle import VehicleParams, resistance_torque_nm, vehicle_speed_m_s
from dct_sim.schema import ConfigError, build

CONFIG = Path(__file__).resolve().parent.parent / "config" / "vehicle.yaml"


@pytest.fixture(scope="module")
def raw():
    return yaml.safe_load(CONFIG.read_text())


@pytest.fixture(scope="module")
def params(raw):
    return build(VehicleParams, raw, str(CONFIG))


def test_mass_from_table_1_inertia(params):
    # 2 J_T at the vehicle DOF is the vehicle mass at the wheel radius: M_v = 2 J_T / R_W^2
    assert params.mass_kg == pytest.approx(2 * 67.5585 / 0.3 ** 2, abs=0.05)


def test_eq9_hand_worked_at_initial_wheel_speed(params):
    # 40 rad/s (Section 5.1) x 0.3 m = 12 m/s
    # drag    0.5 x 1.225 x 2.2 x 0.30 x 12^2 = 58.212 N
    # rolling 1501.3 x 9.81 x 0.012           = 176.733 N
    # T_V = (58.212 + 176.733) x 0.3          = 70.4835 Nm
    assert vehicle_speed_m_s(params, 40.0) == pytest.approx(12.0)
    assert resistance_torque_nm(params, 40.0) == pytest.approx(70.4835, abs=1e-3)


def test_sign_opposes_motion_and_zero_at_standstill(params):
    assert resistance_torque_nm(params, 0.0) == 0.0
    assert resistance_torque_nm(params, -40.0) == pytest.approx(-resistance_torque_nm(params, 40.0))
    assert resistance_torque_nm(params, 1e-9) > 0 > resistance_torque_nm(params, -1e-9)


def test_drag_is_quadratic_in_speed(params):
    rolling = params.mass_kg * params.gravity_m_s2 * params.rolling_resistance_coefficient * 0.3
    d1 = resistance_torque_nm(params, 20.0) - rolling
    d2 = resistance_torque_nm(params, 40.0) - rolling
    assert d2 == pytest.approx(4 * d1)


def test_grade_adds_gravity_load(params):
    import dataclasses
    hill = dataclasses.replace(params, road_grade_rad=0.05)
    weight = params.mass_kg * params.gravity_m_s2
    assert resistance_torque_nm(hill, 0.0) == pytest.approx(weight * math.sin(0.05) * 0.3)
    expected = (0.5 * 1.225 * 2.2 * 0.30 * 144 + weight * 0.012 * math.cos(0.05)
                + weight * math.sin(0.05)) * 0.3
    assert resistance_torque_nm(hill, 40.0) == pytest.approx(expected)


def test_returns_python_float(params):
    assert type(resistance_torque_nm(params, 40.0)) is float


_DELETE = object()


@pytest.mark.parametrize("key, value", [
    ("mass_kg", _DELETE),                       # missing
    ("wheel_radius_m", _DELETE),
    ("mass", 1500.0),                           # unknown
    ("drag_coefficient", "0.3"),                # wrong type
    ("road_grade_rad", None),
    ("frontal_area_m2", [2.2]),
    ("air_density_kg_m3", float("nan")),        # NaN
    ("gravity_m_s2", float("inf")),
    ("mass_kg", 0.0),                           # non-positive
    ("wheel_radius_m", -0.3),
    ("rolling_resistance_coefficient", -0.01),
    ("road_grade_rad", 1.2),                    # out of range
])
def test_config_errors_name_the_key(raw, key, value):
    bad = copy.deepcopy(raw)
    if value is _DELETE:
        del bad[key]
    else:
        bad[key] = value
    with pytest.raises(ConfigError) as info:
        build(VehicleParams, bad, "vehicle.yaml")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"vehicle.yaml: {key} = ")


def test_every_config_value_has_a_reason_comment():
    for line in CONFIG.read_text().splitlines():
        stripped = line.strip()
        if stripped and not stripped.startswith("#"):
            assert "#" in stripped, f"no reason comment: {line!r}"
