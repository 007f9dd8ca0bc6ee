"""Engine models: mean map, harmonic (Taylor) model, calibration, spectrum, config errors."""
import copy
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from dct_sim.physics import engine as E
from dct_sim.schema import ConfigError, build

CONFIG = Path(__file__).resolve().parent.parent / "config" / "engine.yaml"
OP_SPEED, OP_THROTTLE, OP_TORQUE = 182.0, 0.5, 326.0


@pytest.fixture(scope="module")
def raw():
    return yaml.safe_load(CONFIG.read_text())


@pytest.fixture(scope="module")
def params(raw):
    return build(E.EngineParams, raw, str(CONFIG))


@pytest.fixture(scope="module")
def harmonic(params):
    return E.HarmonicEngine(params)


# --------------------------------------------------------------- mean map

@pytest.mark.parametrize("speed, throttle, expected", [
    (182.0, 0.5, 326.0),                        # a node: the calibration point
    (196.0, 0.5, (326 + 325) / 2),              # halfway 182..210 rad/s at 50 %
    (171.0, 0.375, (164 + 194 + 276 + 326) / 4),  # cell centre: mean of the four corners
    # fs = 0.25 between 300 and 350, ft = 0.2 between 0.75 and 1.0:
    # 75 %: 372 + 0.25 (338 - 372) = 363.5; 100 %: 385 + 0.25 (350 - 385) = 376.25
    (312.5, 0.8, 363.5 + 0.2 * (376.25 - 363.5)),
])
def test_mean_map_bilinear_hand_values(params, speed, throttle, expected):
    eng = E.MeanTorqueEngine(params)
    assert eng.map.torque(speed, throttle) == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize("speed, throttle, expected", [
    (50.0, 0.5, 121.0),       # below the speed grid: the 80 rad/s column
    (600.0, 1.0, 150.0),      # above: the 500 rad/s column
    (182.0, -0.2, -22.0),     # throttle below 0: the 0 % row
    (182.0, 1.3, 400.0),      # throttle above 1: the 100 % row
    (-10.0, 2.0, 150.0),      # both clamped
])
def test_mean_map_clamps_outside_grid(params, speed, throttle, expected):
    assert E.MeanMap(params.mean_map).torque(speed, throttle) == expected


def test_mean_engine_step(params):
    eng = E.make_engine(params, "mean")
    state = eng.initial()
    angle = 3 * E.FOUR_PI + 1.0
    new_state, out = eng.step(state, E.EngineInputs(OP_SPEED, angle, OP_THROTTLE), 1e-5)
    assert new_state == state == E.EngineState()
    assert out == E.EngineOutputs(OP_TORQUE, pytest.approx(1.0), OP_SPEED, OP_THROTTLE, E.MODEL_MEAN)
    assert dataclasses.is_dataclass(out)
    with pytest.raises(dataclasses.FrozenInstanceError):
        out.torque_nm = 0.0


def test_make_engine_rejects_unknown_model(params):
    with pytest.raises(ValueError, match="mean"):
        E.make_engine(params, "turbo")


# --------------------------------------------------------------- harmonic model

def test_both_models_calibrated_to_326_nm(params):
    assert E.MeanMap(params.mean_map).torque(OP_SPEED, OP_THROTTLE) == pytest.approx(OP_TORQUE)
    mean = E.cycle_mean_torque(params, OP_SPEED, OP_THROTTLE, "harmonic")
    assert abs(mean - OP_TORQUE) < 0.005 * OP_TORQUE
    assert E.cycle_mean_torque(params, OP_SPEED, OP_THROTTLE, "mean") == pytest.approx(OP_TORQUE)


@pytest.mark.parametrize("speed, throttle", [(100.0, 0.1), (250.0, 0.9), (450.0, 0.25)])
def test_harmonic_mean_follows_map_elsewhere(params, harmonic, speed, throttle):
    _, torque = E.harmonic_torque_cycle(params, speed, throttle, points=7200, engine=harmonic)
    # 7200 samples of the 2880-node piecewise-linear tables: equal up to sampling, ~1e-8
    assert np.mean(torque) == pytest.approx(harmonic.map.torque(speed, throttle), rel=1e-6)


def test_harmonic_is_periodic_over_4pi_and_wraps(harmonic):
    for theta in np.linspace(0.0, E.FOUR_PI, 37):
        t0 = harmonic.torque(OP_SPEED, theta, OP_THROTTLE)
        for k in (-2, -1, 1, 5, 1000):
            assert harmonic.torque(OP_SPEED, theta + k * E.FOUR_PI, OP_THROTTLE) == \
                pytest.approx(t0, abs=1e-6)
    # identical cylinders firing every 180 deg: the sum repeats every pi (order 2 and multiples)
    assert harmonic.torque(OP_SPEED, 0.3, OP_THROTTLE) == pytest.approx(
        harmonic.torque(OP_SPEED, 0.3 + math.pi, OP_THROTTLE), rel=1e-6)   # equal firing
    state = harmonic.initial()
    for angle in (-1e-17, -0.5, 4 * math.pi, 123.4):
        _, out = harmonic.step(state, E.EngineInputs(OP_SPEED, angle, OP_THROTTLE), 1e-5)
        assert 0.0 <= out.crank_angle_rad < E.FOUR_PI
        assert out.model == E.MODEL_HARMONIC


def test_second_order_dominates_spectrum(params, harmonic):
    orders, amp = E.order_spectrum(params, OP_SPEED, OP_THROTTLE, engine=harmonic)
    assert E.dominant_order(params, OP_SPEED, OP_THROTTLE, engine=harmonic) == 2.0
    assert E.firing_order_number(params) == 2.0
    i2 = list(orders).index(2.0)
    others = np.delete(amp[1:], i2 - 1)
    assert amp[i2] > 1.5 * others.max()
    # an even-firing in-line four only has multiples of order 2
    not_even = [a for o, a in zip(orders[1:], amp[1:]) if o % 2.0]
    assert max(not_even) < 1e-6 * amp[i2]
    assert E.order_frequency_hz(2.0, OP_SPEED) == pytest.approx(57.93, abs=0.005)


def test_torque_matches_independent_taylor_evaluation(params, harmonic):
    """Recompute the torque from the cylinder pressure with finite-difference kinematics."""
    hp = params.harmonic
    r, l = hp.stroke_m / 2, hp.conrod_length_m
    area = math.pi * hp.bore_m ** 2 / 4

    def s(th):       # piston distance from TDC
        return r * (1 - np.cos(th)) + l - np.sqrt(l ** 2 - (r * np.sin(th)) ** 2)

    d = 1e-4
    theta = harmonic.theta
    p1 = harmonic.cylinder_pressure_pa(OP_SPEED, OP_THROTTLE)     # cylinder 1, at theta
    total = np.zeros_like(theta)
    shift = len(theta) // 4
    for k in range(4):                        # cylinder firing k-th: pressure delayed k*180 deg
        th = theta - k * np.pi
        p = np.roll(p1, k * shift)
        ds = (s(th + d) - s(th - d)) / (2 * d)
        d2s = (s(th + d) - 2 * s(th) + s(th - d)) / d ** 2
        total += ((p - hp.crankcase_pressure_pa) * area
                  - hp.reciprocating_mass_kg * d2s * OP_SPEED ** 2) * ds
    total -= harmonic.friction_torque_nm(OP_SPEED)
    ours = harmonic.torque_array(OP_SPEED, theta, OP_THROTTLE)
    assert np.max(np.abs(ours - total)) < 1e-3 * np.ptp(ours)


def test_motored_compression_is_polytropic(params, harmonic):
    hp = params.harmonic
    tdc = harmonic.unit_pressure_motored[0]                 # firing TDC, per Pa at IVC
    assert tdc == pytest.approx(hp.compression_ratio ** hp.polytropic_exponent, rel=1e-6)
    # open strokes: exhaust at the back pressure, intake at the intake pressure
    deg = np.degrees(harmonic.theta)
    assert np.all(harmonic.unit_pressure_motored[(deg > 180) & (deg <= 360)]
                  == hp.exhaust_to_intake_pressure_ratio)
    assert np.all(harmonic.unit_pressure_heat[(deg > 180) & (deg < 540)] == 0.0)


def test_inertia_torque_zero_mean_speed_squared_and_order_two(params, harmonic):
    """Reciprocating inertia: -m s'' s' omega^2 summed over the cylinders. For an in-line four
    the second-order terms add to an amplitude of 2 m r^2 omega^2 (Taylor), the rest is small."""
    hp = params.harmonic
    no_mass = E.HarmonicEngine(dataclasses.replace(
        params, harmonic=dataclasses.replace(hp, reciprocating_mass_kg=0.0)))
    th = harmonic.theta
    inertia = {w: harmonic.torque_array(w, th, 0.5) - no_mass.torque_array(w, th, 0.5)
               for w in (150.0, 300.0)}
    assert np.allclose(inertia[300.0], 4.0 * inertia[150.0], atol=1e-9)
    assert abs(np.mean(inertia[150.0])) < 1e-9 * np.ptp(inertia[150.0])
    amp = np.abs(np.fft.rfft(inertia[150.0])) * 2 / len(th)
    r = hp.stroke_m / 2
    assert amp[4] == pytest.approx(2 * hp.reciprocating_mass_kg * r ** 2 * 150.0 ** 2, rel=0.02)
    assert int(np.argmax(amp)) == 4                    # order 2 = bin 4 of the 720 deg cycle


def test_table_resolution_is_converged(params, harmonic):
    fine = dataclasses.replace(params, harmonic=dataclasses.replace(params.harmonic,
                                                                    table_step_deg=0.05))
    fine_eng = E.HarmonicEngine(fine)
    theta = np.linspace(0, E.FOUR_PI, 5000, endpoint=False)
    coarse = harmonic.torque_array(OP_SPEED, theta, OP_THROTTLE)
    ref = fine_eng.torque_array(OP_SPEED, theta, OP_THROTTLE)
    assert np.max(np.abs(coarse - ref)) < 2e-3 * np.ptp(ref)


def test_plausible_diesel_numbers(params, harmonic):
    p = harmonic.cylinder_pressure_pa(OP_SPEED, OP_THROTTLE)
    assert 90e5 < p.max() < 200e5                              # peak cylinder pressure
    assert harmonic.displacement_m3 == pytest.approx(1.968e-3, rel=1e-3)
    _, torque = E.harmonic_torque_cycle(params, OP_SPEED, OP_THROTTLE, engine=harmonic)
    assert 500 < np.ptp(torque) < 3000
    assert 0 < harmonic.friction_torque_nm(OP_SPEED) < 60


def test_step_is_scalar_python(harmonic):
    _, out = harmonic.step(harmonic.initial(), E.EngineInputs(OP_SPEED, 0.1, OP_THROTTLE), 1e-5)
    assert type(out.torque_nm) is float and type(out.crank_angle_rad) is float


def test_report_runs(params):
    text = E.report(params)
    assert "dominant order: 2" in text and "326.000" in text


# --------------------------------------------------------------- config errors

def _set(tree, dotted, value):
    tree = copy.deepcopy(tree)
    node = tree
    *path, last = dotted.split(".")
    for key in path:
        node = node[key]
    if value is _DELETE:
        del node[last]
    else:
        node[last] = value
    return tree


_DELETE = object()


@pytest.mark.parametrize("dotted, value, key", [
    ("harmonic.bore_m", _DELETE, "harmonic.bore_m"),                     # missing
    ("calibration", _DELETE, "calibration"),
    ("harmonic.cylinders", 4, "harmonic.cylinders"),                     # unknown
    ("turbo", True, "turbo"),
    ("harmonic.stroke_m", "95.5 mm", "harmonic.stroke_m"),               # wrong type
    ("mean_map.throttle_grid", 0.5, "mean_map.throttle_grid"),
    ("harmonic.firing_order", [1, 3.0, 4, 2], "harmonic.firing_order[1]"),
    ("harmonic.compression_ratio", float("nan"), "harmonic.compression_ratio"),  # NaN
    ("harmonic.bore_m", 0.0, "harmonic.bore_m"),                         # non-positive
    ("harmonic.combustion_duration_deg", -10.0, "harmonic.combustion_duration_deg"),
    ("calibration.speed_rad_s", -182.0, "calibration.speed_rad_s"),
    ("harmonic.conrod_length_m", 0.04, "harmonic.conrod_length_m"),      # consistency
    ("harmonic.firing_order", [1, 3, 3, 2], "harmonic.firing_order"),
    ("harmonic.table_step_deg", 0.7, "harmonic.table_step_deg"),
    ("mean_map.speed_grid_rad_s", [80, 100, 100, 160, 182, 210, 250, 300, 350, 400, 450, 500],
     "mean_map.speed_grid_rad_s"),
    ("mean_map.throttle_grid", [0.1, 0.2, 0.3, 0.5, 0.75, 1.0], "mean_map.throttle_grid"),
    ("calibration.mean_torque_nm", 300.0, "mean_map.torque_nm"),
])
def test_config_errors_name_the_key(raw, dotted, value, key):
    with pytest.raises(ConfigError) as info:
        build(E.EngineParams, _set(raw, dotted, value), "engine.yaml")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"engine.yaml: {key} = ")
    assert info.value.key == key


def test_table_shape_errors(raw):
    bad = copy.deepcopy(raw)
    bad["mean_map"]["torque_nm"][2] = bad["mean_map"]["torque_nm"][2][:-1]
    with pytest.raises(ConfigError, match=r"mean_map\.torque_nm\[2\] = .*one value per speed"):
        build(E.EngineParams, bad, "engine.yaml")
    bad = copy.deepcopy(raw)
    bad["mean_map"]["torque_nm"] = bad["mean_map"]["torque_nm"][:-1]
    with pytest.raises(ConfigError, match=r"mean_map\.torque_nm = .*one row per throttle"):
        build(E.EngineParams, bad, "engine.yaml")
    bad = copy.deepcopy(raw)
    bad["mean_map"]["torque_nm"][5][0] = 100       # full load below 75 % at 80 rad/s
    with pytest.raises(ConfigError, match=r"mean_map\.torque_nm\[5\]\[0\] = 100"):
        build(E.EngineParams, bad, "engine.yaml")
    bad = copy.deepcopy(raw)
    bad["mean_map"]["torque_nm"][1][3] = float("inf")
    with pytest.raises(ConfigError, match=r"mean_map\.torque_nm\[1\]\[3\] = inf: expected a finite"):
        build(E.EngineParams, bad, "engine.yaml")


def test_every_config_value_has_a_reason_comment():
    for line in CONFIG.read_text().splitlines():
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        assert "#" in stripped, f"no reason comment: {line!r}"
