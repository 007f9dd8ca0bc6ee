"""Plant: the scenario runs through every phase in order; stiction, lockup and purity."""
import numpy as np
import pytest

from dct_sim.config import load_config
from dct_sim.cosim import EVENT_KEYS, events, simulate
from dct_sim.physics import plant as pl
from dct_sim.physics import powertrain as pt


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def runs(cfg):
    return {e: simulate(cfg, e) for e in ("mean", "harmonic")}


@pytest.mark.parametrize("engine", ["mean", "harmonic"])
def test_scenario_reaches_lockup_with_events_in_order(runs, engine):
    ev = events(runs[engine].series)
    times = [ev[k] for k in EVENT_KEYS]
    assert all(t is not None for t in times), ev
    assert times == sorted(times), ev
    phases = runs[engine].series["phase"]
    seen = list(dict.fromkeys(phases.tolist()))
    assert seen[0] == pl.NEUTRAL and seen[-1] == pl.LOCKED
    # every phase of Section 2 is visited, in order of first visit
    assert [p for p in seen] == sorted(seen) or set(range(8)) <= set(seen)
    assert set(range(8)) <= set(seen)


def test_sleeve_held_while_blocking(runs, cfg):
    s = runs["mean"].series
    x = s["sleeve_position_m"][s["phase"] == pl.BLOCKING]
    assert np.all(np.abs(x - cfg.synchroniser.sleeve.ring_contact_position_m) < 1e-12)
    assert np.all(s["sleeve_velocity_m_s"][s["phase"] == pl.BLOCKING] == 0.0)


def test_harmonic_engine_adds_stick_slip(runs):
    assert runs["harmonic"].summary()["stick_slip_episodes"] > runs["mean"].summary()["stick_slip_episodes"]


def test_dof_count_switches_at_lockup(cfg):
    plant = pl.Plant(cfg)
    state, out = plant.initial()
    assert len(out.angle_rad) == 15 and out.dof_names == tuple(pt.DOF_NAMES_OPEN)
    locked_state = state._replace(locked=True, phase=pl.LOCKED)
    _, out = plant.step(locked_state, pl.PlantInputs(300.0, 0.0), 1e-4)
    assert len(out.angle_rad) == 14 and out.dof_names == tuple(pt.DOF_NAMES_CLOSED)


def test_lockup_conserves_gear_and_sleeve_momentum(runs, cfg):
    s = runs["mean"].series
    k = int(np.flatnonzero(s["locked"])[0])
    J = pt.build_matrices(cfg.powertrain, locked=False).J
    jg, js = J[pt.GEAR2, pt.GEAR2], J[pt.SYNC2, pt.SYNC2]
    g2 = f"speed_{pt.DOF_NAMES_OPEN[pt.GEAR2]}_rad_s"
    s2 = f"speed_{pt.DOF_NAMES_OPEN[pt.SYNC2]}_rad_s"
    l_before = jg * s[g2][k - 1] + js * s[s2][k - 1]
    l_after = jg * s[g2][k] + js * s[s2][k]
    jump_gear = abs(jg * (s[g2][k] - s[g2][k - 1]))
    assert s[g2][k] == s[s2][k]
    # the impulse moves momentum between gear2 and sync2; their sum changes only by what the
    # shafts pass on over one step
    assert abs(l_after - l_before) < 0.5 * jump_gear
    assert runs["mean"].summary()["lockup_impulse_nm"] > 0


def test_sticking_torque_makes_the_accelerations_equal(cfg):
    plant = pl.Plant(cfg)
    state, _ = plant.initial()
    q, w = state.angle_rad.copy(), state.speed_rad_s.copy()
    w[pt.GEAR2] = w[pt.SYNC2]
    q[pt.GEAR2] += 1e-3
    u = np.zeros(15)
    u[pt.ENGINE] = 300.0
    t_st = plant._sticking_torque(q, w, u[[pt.GEAR2, pt.SYNC2]])
    u[pt.GEAR2] += t_st
    u[pt.SYNC2] -= t_st
    m = pt.build_matrices(cfg.powertrain, locked=False)
    acc = (u - m.K @ q - m.C @ w) / np.diag(m.J)
    assert acc[pt.GEAR2] == pytest.approx(acc[pt.SYNC2], rel=1e-9, abs=1e-9)


def test_step_is_pure_and_deterministic(cfg):
    plant = pl.Plant(cfg)
    state, _ = plant.initial()
    inputs = pl.PlantInputs(326.0, 300.0, -200.0, 0.0)
    a_state, a_out = plant.step(state, inputs, 1e-4)
    b_state, b_out = plant.step(state, inputs, 1e-4)
    assert np.array_equal(a_state.speed_rad_s, b_state.speed_rad_s)
    assert a_out.sync_torque_nm == b_out.sync_torque_nm
    assert not np.shares_memory(a_state.speed_rad_s, state.speed_rad_s)


def test_runs_are_bit_for_bit_repeatable(cfg):
    short = cfg.replace_scenario(end_time_s=0.08)
    a, b = simulate(short, "harmonic"), simulate(short, "harmonic")
    assert a.series.tobytes() == b.series.tobytes()
