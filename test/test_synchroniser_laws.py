"""Eqs. 4-7 against hand-worked values."""
import math

import pytest

from dct_sim.physics import synchroniser as sy

CONE = sy.ConeParams(mean_radius_m=0.04, cone_angle_rad=math.radians(6.0), half_generatrix_m=0.005,
                     friction_dynamic=0.1, friction_static=0.12, oil_viscosity_pa_s=0.01,
                     oil_film_neutral_m=2e-4, oil_film_contact_m=5e-6)
CHAMFER = sy.ChamferParams(pitch_radius_m=0.05, chamfer_angle_rad=math.radians(60.0), friction=0.1,
                           ring_chamfer_depth_m=1e-3, hub_teeth=36, hub_gap_half_width_rad=0.01,
                           hub_initial_offset_rad=0.05)
SLEEVE = sy.SleeveParams(mass_kg=1.0, detent_preload_n=20.0, detent_peak_force_n=60.0,
                         detent_peak_position_m=0.5e-3, detent_travel_m=1e-3,
                         ring_contact_position_m=2e-3, hub_contact_position_m=5e-3,
                         engaged_position_m=8e-3, seal_drag_coulomb_n=10.0,
                         seal_drag_viscous_n_s_m=20.0, squeeze_film_n_s_m=100.0,
                         ring_slide_friction=0.1)


def test_viscous_cone_torque_eq4_part1():
    # 4*pi*mu*R^3*b/h = 4*pi*0.01*6.4e-5*0.005/1e-4 = 4.0212e-4 N m s/rad
    c = sy.viscous_cone_coefficient(CONE, 1e-4)
    assert c == pytest.approx(4 * math.pi * 0.01 * 0.04 ** 3 * 0.005 / 1e-4, rel=1e-12)
    assert c == pytest.approx(4.0212386e-4, rel=1e-6)


def test_oil_film_squeezed_linearly_to_contact():
    assert sy.oil_film_m(CONE, 0.0, 2e-3) == pytest.approx(2e-4)
    assert sy.oil_film_m(CONE, 1e-3, 2e-3) == pytest.approx((2e-4 + 5e-6) / 2)
    assert sy.oil_film_m(CONE, 3e-3, 2e-3) == pytest.approx(5e-6)


def test_coulomb_cone_torque_eq4_parts2_and_4():
    # f*F*R/sin(alpha) = 0.1*300*0.04/sin(6 deg) = 11.480 N m
    assert sy.cone_friction_torque_nm(CONE, 300.0) == pytest.approx(1.2 / math.sin(math.radians(6)))
    assert sy.cone_friction_torque_nm(CONE, 300.0) == pytest.approx(11.4801, rel=1e-4)
    assert sy.cone_friction_torque_nm(CONE, 300.0, static=True) == pytest.approx(13.7761, rel=1e-4)
    assert sy.cone_friction_torque_nm(CONE, -5.0) == 0.0


def test_chamfer_torque_eq5_forward_and_backward():
    t = math.tan(math.radians(60.0))
    forward = sy.chamfer_torque_nm(CHAMFER, 300.0)
    assert forward == pytest.approx(300 * 0.05 * (1 - 0.1 * t) / (0.1 + t))
    assert forward == pytest.approx(6.76942, rel=1e-5)   # 15 * 0.826795 / 1.832051
    backward = sy.chamfer_torque_nm(CHAMFER, 300.0, sleeve_forward=False)
    assert backward == pytest.approx(300 * 0.05 * (1 + 0.1 * t) / (t - 0.1))
    assert backward > forward            # friction now helps the chamfer push the sleeve back
    frictionless = sy.ChamferParams(**{**CHAMFER.__dict__, "friction": 0.0})
    assert sy.chamfer_torque_nm(frictionless, 300.0) == pytest.approx(300 * 0.05 / t)


def test_blocking_condition_holds_for_the_shipped_geometry():
    from dct_sim.config import load_config
    cfg = load_config().synchroniser
    F = 300.0
    assert sy.cone_friction_torque_nm(cfg.cone, F) > sy.chamfer_torque_nm(cfg.chamfer, F)


def test_chamfer_kinematics_and_hub_depth():
    per_rad = sy.chamfer_travel_per_rad_m(CHAMFER)
    assert per_rad == pytest.approx(0.05 / math.tan(math.radians(60)))
    assert sy.hub_chamfer_depth_m(CHAMFER) == pytest.approx((math.pi / 36 - 0.01) * per_rad)


def test_detent_profile():
    assert sy.detent_force_n(SLEEVE, -1e-4) == 0.0
    assert sy.detent_force_n(SLEEVE, 0.0) == pytest.approx(20.0)
    assert sy.detent_force_n(SLEEVE, 0.25e-3) == pytest.approx(40.0)
    assert sy.detent_force_n(SLEEVE, 0.5e-3) == pytest.approx(60.0)
    assert sy.detent_force_n(SLEEVE, 0.75e-3) == pytest.approx(30.0)
    assert sy.detent_force_n(SLEEVE, 1e-3) == 0.0


def test_seal_squeeze_and_ring_friction():
    assert sy.seal_drag_n(SLEEVE, 0.5) == pytest.approx(10.0 + 20.0 * 0.5)
    assert sy.seal_drag_n(SLEEVE, -0.5) == pytest.approx(-10.0 - 20.0 * 0.5)
    assert sy.seal_drag_n(SLEEVE, 0.0) == 0.0
    assert sy.squeeze_film_n(SLEEVE, 0.2) == pytest.approx(20.0)
    # f_R * T / R_I = 0.1 * 5 / 0.05 = 10 N
    assert sy.ring_slide_friction_n(SLEEVE, CHAMFER, -5.0) == pytest.approx(10.0)


def test_inconsistent_geometry_is_refused():
    from dct_sim.schema import ConfigError, build, to_dict
    data = to_dict(SLEEVE)
    data["hub_contact_position_m"] = 1.5e-3
    with pytest.raises(ConfigError, match="hub_contact_position_m"):
        build(sy.SleeveParams, data, "test.yaml")
    bad = to_dict(CONE)
    bad["friction_static"] = 0.05
    with pytest.raises(ConfigError, match="friction_static"):
        build(sy.ConeParams, bad, "test.yaml")
