"""Powertrain matrices, coordinates, lockup merge and energy (dct_sim/physics/powertrain.py)."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.linalg import expm

from dct_sim.physics import powertrain as pt
from dct_sim.schema import ConfigError, build

ROOT = Path(__file__).resolve().parent.parent
PT_YAML = ROOT / "config" / "powertrain.yaml"


@pytest.fixture(scope="module")
def params() -> pt.PowertrainParams:
    return build(pt.PowertrainParams, yaml.safe_load(PT_YAML.read_text()), str(PT_YAML))


def _gen_eigs(m: pt.Matrices) -> np.ndarray:
    from scipy.linalg import eigh
    return eigh(m.K, m.J, eigvals_only=True)


def test_dof_names_follow_plantstate_msg():
    msg = (ROOT / "dct_interfaces" / "msg" / "PlantState.msg").read_text()
    listed = ("0 engine, 1 flywheel, 2 clutch_drum, 3 gear1, 4 clutch2, 5 gear2, 6 sync2, "
              "7 final_drive")
    assert listed in msg
    assert pt.DOF_NAMES_OPEN == ("engine", "flywheel", "clutch_drum", "gear1", "clutch2", "gear2",
                                 "sync2", "final_drive", "shaft1", "shaft2", "shaft3", "shaft4",
                                 "differential", "hub", "vehicle")
    assert pt.DOF_NAMES_CLOSED[5] == "gear2_sync2" and len(pt.DOF_NAMES_CLOSED) == 14
    assert pt.DOF_NAMES_CLOSED[6:] == pt.DOF_NAMES_OPEN[7:]
    assert (pt.ENGINE, pt.CLUTCH_DRUM, pt.CLUTCH2, pt.GEAR2, pt.SYNC2, pt.VEHICLE) == (0, 2, 4, 5, 6, 14)
    assert pt.VEHICLE_CLOSED == 13 and pt.FINAL_DRIVE_CLOSED == 6
    assert pt.dof_index("vehicle", locked=True) == 13
    assert pt.dof_index("sync2", locked=True) == pt.dof_index("gear2", locked=True) == 5


@pytest.mark.parametrize("locked", [False, True])
def test_matrices_symmetric_definite(params, locked):
    m = pt.build_matrices(params, locked)
    n = 14 if locked else 15
    assert m.J.shape == m.C.shape == m.K.shape == (n, n)
    assert m.dof_names == (pt.DOF_NAMES_CLOSED if locked else pt.DOF_NAMES_OPEN)
    for M in (m.J, m.C, m.K):
        assert np.array_equal(M, M.T)
    assert np.all(np.linalg.eigvalsh(m.J) > 0)                     # J positive definite
    kscale = np.max(np.abs(m.K))
    assert np.min(np.linalg.eigvalsh(m.K)) > -1e-9 * kscale         # K PSD
    assert np.min(np.linalg.eigvalsh(m.C)) > -1e-12 * np.max(np.abs(m.C))   # C PSD
    w2 = _gen_eigs(m)
    null = int(np.sum(np.abs(w2) < 1e-10 * w2.max()))
    assert null == (1 if locked else 2)                              # rigid-body modes
    assert np.linalg.matrix_rank(m.K, tol=1e-9 * kscale) == n - null


def test_null_space_is_the_rigid_motions(params):
    m = pt.build_matrices(params, False)
    w = pt.rigid_speeds(params, 40.0)
    assert np.allclose(m.K @ w, 0.0, atol=1e-10 * np.max(np.abs(m.K)) * 200)
    assert np.allclose(m.C @ w, 0.0, atol=1e-9)          # rigid rotation: no relative damper moves
    pair = np.zeros(15)                                  # the freewheeling clutch2/gear2 pair
    pair[pt.CLUTCH2], pair[pt.GEAR2] = pt.gamma2(params), 1.0
    assert np.allclose(m.K @ pair, 0.0, atol=1e-6)
    mc = pt.build_matrices(params, True)
    wc = pt.rigid_speeds(params, 40.0, locked=True)
    assert np.allclose(mc.K @ wc, 0.0, atol=1e-6)


def test_rigid_speeds_in_third_gear(params):
    assert pt.overall_ratio_gear3(params) == pytest.approx(4.55, rel=1e-6)
    w = pt.rigid_speeds(params, 40.0)
    assert w[pt.ENGINE] == pytest.approx(182.0, rel=1e-6)
    assert w[pt.ENGINE] / w[pt.VEHICLE] == pytest.approx(4.55, rel=1e-6)
    for i in (pt.FLYWHEEL, pt.CLUTCH_DRUM, pt.GEAR1, pt.CLUTCH2):
        assert w[i] == pytest.approx(182.0, rel=1e-6)
    assert np.allclose(w[pt.FINAL_DRIVE:], 40.0)
    assert w[pt.GEAR2] == pytest.approx(w[pt.CLUTCH2] / params.ratio_gear4)
    assert w[pt.SYNC2] == pytest.approx(40.0 * params.ratio_final_drive2)
    assert w[pt.GEAR2] > w[pt.SYNC2]          # upshift: the dragged target gear runs faster
    wc = pt.rigid_speeds(params, 40.0, locked=True)
    assert wc.shape == (14,)
    assert wc[pt.GEAR2_SYNC2] == pytest.approx(40.0 * params.ratio_final_drive2)
    assert wc[pt.CLUTCH2] == pytest.approx(40.0 * pt.overall_ratio_gear4(params))
    assert wc[pt.ENGINE] == pytest.approx(182.0, rel=1e-6)


def test_physical_ratios(params):
    assert 1.2 <= params.ratio_gear3 <= 1.5
    assert 0.85 <= params.ratio_gear4 <= 1.15
    assert 0.7 <= params.ratio_gear4 / params.ratio_gear3 <= 0.8
    for fd in (params.ratio_final_drive1, params.ratio_final_drive2):
        assert 3.0 <= fd <= 4.5
    assert 1.15 <= pt.overall_ratio_gear3(params) / pt.overall_ratio_gear4(params) <= 1.5


def test_closed_is_projection_of_open(params):
    P = pt.lockup_map()
    mo, mc = pt.build_matrices(params, False), pt.build_matrices(params, True)
    for a, b in ((mo.J, mc.J), (mo.C, mc.C), (mo.K, mc.K)):
        assert np.allclose(P.T @ a @ P, b)
    assert mc.J[5, 5] == pytest.approx(mo.J[pt.GEAR2, pt.GEAR2] + mo.J[pt.SYNC2, pt.SYNC2])
    x = np.arange(15.0)
    x14 = pt.closed_from_open(x)
    assert x14[5] == x[pt.SYNC2] and len(x14) == 14
    assert np.array_equal(pt.open_from_closed(x14)[[pt.GEAR2, pt.SYNC2]], [6.0, 6.0])
    assert np.allclose(pt.closed_from_open(pt.open_from_closed(x14)), x14)


def test_input_torques(params):
    t = pt.input_torques(False, engine_torque_nm=300.0, sync_torque_nm=12.0,
                         resistance_torque_nm=50.0)
    assert t[pt.ENGINE] == 300.0 and t[pt.GEAR2] == 12.0 and t[pt.SYNC2] == -12.0
    assert t[pt.VEHICLE] == -50.0 and np.count_nonzero(t) == 4
    tc = pt.input_torques(True, engine_torque_nm=300.0, sync_torque_nm=12.0,
                          resistance_torque_nm=50.0)
    assert tc.shape == (14,) and tc[pt.GEAR2_SYNC2] == 0.0 and tc[pt.VEHICLE_CLOSED] == -50.0


def _random_open_state(params, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(0.0, 1e-3, 15)
    q[pt.GEAR2] += 2.7                  # gear2 has slipped well ahead of sync2
    q[pt.CLUTCH2] += 2.7 * pt.gamma2(params)
    w = pt.rigid_speeds(params, 40.0) + rng.normal(0.0, 0.5, 15)
    return q, w


def test_merge_at_lockup_conserves_momentum_and_elastic_energy(params):
    q, w = _random_open_state(params)
    mo, mc = pt.build_matrices(params, False), pt.build_matrices(params, True)
    q14, w14 = pt.merge_at_lockup(params, q, w)
    assert q14.shape == w14.shape == (14,)
    jg, js = mo.J[pt.GEAR2, pt.GEAR2], mo.J[pt.SYNC2, pt.SYNC2]
    # angular momentum of gear2 + sync2 (and hence of the whole drivetrain) is kept
    assert mc.J[5, 5] * w14[5] == pytest.approx(jg * w[pt.GEAR2] + js * w[pt.SYNC2], rel=1e-12)
    assert np.sum(np.diag(mc.J) * w14 * _coord_weights(params, True)) == pytest.approx(
        np.sum(np.diag(mo.J) * w * _coord_weights(params, False)), rel=1e-12)
    # every other speed unchanged; merged angle = sync2's
    assert np.allclose(np.delete(w14, 5), np.delete(np.delete(w, pt.SYNC2), 5))
    assert q14[5] == q[pt.SYNC2]
    # elastic energy unchanged (clutch2 re-referenced with gear2), kinetic energy only lost
    assert 0.5 * q14 @ mc.K @ q14 == pytest.approx(0.5 * q @ mo.K @ q, rel=1e-9)
    ke_lost = 0.5 * w @ mo.J @ w - 0.5 * w14 @ mc.J @ w14
    assert ke_lost == pytest.approx(0.5 * jg * js / (jg + js) * (w[pt.GEAR2] - w[pt.SYNC2]) ** 2,
                                    rel=1e-9)
    # the springs' torques on all the DOFs other than the merged pair are unchanged
    f15, f14 = mo.K @ q, mc.K @ q14
    assert np.allclose(np.delete(f14, [4, 5]), np.delete(f15, [4, 5, 6]), atol=1e-6)


def _coord_weights(params, locked):
    """The closed state's rigid-body motion (its K null vector, in open or closed coordinates).
    u^T J w is the drivetrain's angular momentum about that motion: u^T K = u^T C = 0, so no
    internal spring or damper changes it, and the lockup impulse must not either."""
    u = pt.rigid_speeds(params, 1.0, locked=True)
    return u if locked else pt.lockup_map() @ u


@pytest.mark.parametrize("locked", [False, True])
def test_undamped_free_vibration_conserves_energy(params, locked):
    m = pt.build_matrices(params, locked)
    n = m.J.shape[0]
    Jinv = np.diag(1.0 / np.diag(m.J))
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Jinv @ m.K, np.zeros((n, n))]])
    rng = np.random.default_rng(3)
    x = np.concatenate((rng.normal(0, 1e-3, n), rng.normal(0, 1.0, n)))
    e0 = pt.energy_j(m, x[:n], x[n:])
    step = expm(A * 1e-4)                       # exact propagator over 0.1 ms
    big = np.linalg.matrix_power(step, 50)      # 5 ms
    for _ in range(40):                         # 0.2 s, several shuffle periods
        x = big @ x
        assert pt.energy_j(m, x[:n], x[n:]) == pytest.approx(e0, rel=1e-8)
    # and with damping the energy only decreases
    Ad = A.copy()
    Ad[n:, n:] = -Jinv @ m.C
    xd = np.concatenate((rng.normal(0, 1e-3, n), rng.normal(0, 1.0, n)))
    e_prev = pt.energy_j(m, xd[:n], xd[n:])
    sd = expm(Ad * 5e-4)
    for _ in range(40):
        xd = sd @ xd
        e = pt.energy_j(m, xd[:n], xd[n:])
        assert e <= e_prev * (1 + 1e-12)
        e_prev = e


def test_build_matrices_accepts_config_and_drag_switch(params):
    class Cfg:
        powertrain = params
    a = pt.build_matrices(Cfg(), False)
    b = pt.build_matrices(params, False)
    assert np.array_equal(a.K, b.K)
    nod = pt.build_matrices(params, False, clutch_drag=False)
    dc = b.C - nod.C
    c = params.c_wet_clutch_drag_nm_s_rad
    assert dc[pt.CLUTCH_DRUM, pt.CLUTCH2] == pytest.approx(-c)
    assert dc[pt.CLUTCH2, pt.CLUTCH2] == pytest.approx(c)


def test_config_errors_name_the_key():
    data = yaml.safe_load(PT_YAML.read_text())
    bad = dict(data, k_tyre_nm_rad=-1.0)
    with pytest.raises(ConfigError, match="k_tyre_nm_rad = -1.0: expected a positive number"):
        build(pt.PowertrainParams, bad, "powertrain.yaml")
    missing = {k: v for k, v in data.items() if k != "ratio_gear4"}
    with pytest.raises(ConfigError, match="ratio_gear4"):
        build(pt.PowertrainParams, missing, "powertrain.yaml")
    with pytest.raises(ConfigError, match="j_vehicle_extra_kg_m2"):
        build(pt.PowertrainParams, dict(data, j_vehicle_extra_kg_m2=-0.1), "powertrain.yaml")
    p = build(pt.PowertrainParams, data, "powertrain.yaml")
    assert dataclasses.is_dataclass(p)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.ratio_gear3 = 2.0


def test_every_value_in_yaml_has_a_reason():
    for line in PT_YAML.read_text().splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            assert "#" in line and len(line.split("#", 1)[1].strip()) > 5, line
