"""Actuator (eqs. 1-2, A.1-A.6): delay, steady pressures, flow balance, velocity gradient."""
import math

import numpy as np

import pytest

from dct_sim.config import load_config
from dct_sim.physics.hydraulics import Actuator, ActuatorInputs


@pytest.fixture(scope="module")
def actuator():
    return Actuator(load_config().hydraulics)


def run(act, t_end, dt=1e-4, x_of_t=lambda t: 0.0, engage_from=0.0):
    state = act.initial()
    out = None
    n = int(round(t_end / dt))
    for k in range(n + 1):
        t = k * dt
        state, out = act.step(state, ActuatorInputs(t, x_of_t(t), t >= engage_from, False), dt)
    return state, out


def test_solenoid_delay(actuator):
    p = actuator.p
    _, before = run(actuator, p.solenoid_delay_s - 2e-4)
    assert before.chamber1_pressure_pa == pytest.approx(p.exhaust_pressure_pa, abs=1.0)
    assert not before.engage_solenoid_on
    _, after = run(actuator, p.solenoid_delay_s + 2e-3)
    assert after.engage_solenoid_on
    assert after.chamber1_pressure_pa > 0.9 * p.supply_pressure_pa


def test_steady_state_balances_orifice_and_leakage(actuator):
    p = actuator.p
    _, out = run(actuator, p.solenoid_delay_s + 0.02)
    p1 = out.chamber1_pressure_pa
    # orifice inflow equals annular leakage at steady state
    q_in = actuator._flow(actuator._orifice_k, p.supply_pressure_pa - p1)[0]
    q_leak = actuator._flow(actuator._leak_k, p1 - p.exhaust_pressure_pa)[0]
    assert q_in == pytest.approx(q_leak, rel=1e-3)
    assert p.exhaust_pressure_pa < p1 < p.supply_pressure_pa
    assert out.piston_force_n == pytest.approx((p1 - out.chamber2_pressure_pa) * actuator.area_m2)


def test_moving_piston_lowers_the_driving_pressure(actuator):
    p = actuator.p
    t0 = p.solenoid_delay_s + 0.01
    v = 0.3   # m/s
    _, still = run(actuator, t0 + 2e-3)
    _, moving = run(actuator, t0 + 2e-3, x_of_t=lambda t: max(0.0, t - t0) * v)
    assert moving.chamber1_pressure_pa < still.chamber1_pressure_pa
    assert moving.chamber2_pressure_pa > still.chamber2_pressure_pa
    # quasi-steady: the inflow through the orifice supplies A*v plus the leakage
    p1 = moving.chamber1_pressure_pa
    q_in = actuator._flow(actuator._orifice_k, p.supply_pressure_pa - p1)[0]
    q_leak = actuator._flow(actuator._leak_k, p1 - p.exhaust_pressure_pa)[0]
    assert q_in == pytest.approx(actuator.area_m2 * v + q_leak, rel=0.02)
    assert moving.sleeve_velocity_m_s == pytest.approx(v, rel=1e-6)
    assert moving.force_velocity_gradient_n_s_m < 0


def test_velocity_gradient_predicts_the_force_change(actuator):
    p = actuator.p
    t0 = p.solenoid_delay_s + 0.01
    _, a = run(actuator, t0 + 2e-3, x_of_t=lambda t: max(0.0, t - t0) * 0.10)
    _, b = run(actuator, t0 + 2e-3, x_of_t=lambda t: max(0.0, t - t0) * 0.11)
    predicted = a.piston_force_n + a.force_velocity_gradient_n_s_m * 0.01
    assert b.piston_force_n == pytest.approx(predicted, rel=0.02)


def test_release_vents_the_chamber(actuator):
    p = actuator.p
    state = actuator.initial()
    dt = 1e-4
    for k in range(int(0.2 / dt)):
        t = k * dt
        state, out = actuator.step(state, ActuatorInputs(t, 0.0, t < 0.1, False), dt)
    assert out.chamber1_pressure_pa == pytest.approx(p.exhaust_pressure_pa, abs=2e3)
    assert not out.engage_solenoid_on


def test_step_is_pure(actuator):
    state = actuator.initial()
    inputs = ActuatorInputs(0.0, 0.0, True, False)
    a = actuator.step(state, inputs, 1e-4)
    b = actuator.step(state, inputs, 1e-4)
    assert a == b


def test_orifice_law_is_the_sharp_edged_one_above_the_transition(actuator):
    p = actuator.p
    dp = 100 * p.transition_pressure_pa
    exact = p.discharge_coefficient * math.pi * p.orifice_diameter_m ** 2 / 4 * math.sqrt(2 * dp / p.oil_density_kg_m3)
    q, dq = actuator._flow(actuator._orifice_k, dp)
    assert q == pytest.approx(exact, rel=1e-4)
    assert dq == pytest.approx(exact / (2 * dp), rel=1e-3)
    assert actuator._flow(actuator._orifice_k, -dp)[0] == pytest.approx(-q)
    assert math.isfinite(actuator._flow(actuator._orifice_k, 0.0)[1])


def test_newton_failure_stops_with_a_diagnostic(actuator):
    with pytest.raises(FloatingPointError, match="did not converge in 30 Newton iterations"):
        actuator._chamber_step(1e5, float("nan"), actuator.p.dead_volume_m3, 0.0, 1e-5)


def test_cavitating_chamber_settles_at_zero_pressure(actuator):
    """A chamber expanding faster than its orifice can fill it (the sleeve thrown back by a
    contact) cavitates: the backward-Euler solution would lie below zero, the step returns the
    floor instead of failing Newton."""
    p = actuator.p
    v0 = 0.86 * p.dead_volume_m3
    expand = 5.2e-5                                            # m^3/s, the rate that used to fail
    out = actuator._chamber_step(0.0, p.exhaust_pressure_pa, v0, expand, 1e-5)
    assert out == 0.0
    # slower expansion, which the orifice can feed: a positive pressure below the source
    slow = actuator._chamber_step(p.exhaust_pressure_pa, p.exhaust_pressure_pa, v0, 1e-7, 1e-5)
    assert 0.0 < slow < p.exhaust_pressure_pa


def _force_table_by_intervals(act, state, horizon_s):
    """force_table as it was written before its inline fast path: one _through_switchings per
    interval (the reference the fast path must reproduce bit for bit)."""
    t0, x0, v = state.time_s or 0.0, state.sleeve_position_m, state.sleeve_velocity_m_s
    p1, p2 = state.chamber1_pressure_pa, state.chamber2_pressure_pa
    active, pending = state.active, list(state.pending)
    n = max(1, math.ceil(horizon_s / act.p.sub_step_s - 1e-9))
    step = horizon_s / n
    a = act.area_m2
    forces = [(p1 - p2) * a]
    # extrapolated at the state's velocity within the stroke (hydraulics.position_on_path)
    path = np.array((1.0, t0, x0, v, 0.0, act.p.max_stroke_m))
    t = t0
    for i in range(1, n + 1):
        t_i = t0 + i * step
        p1, p2, active = act._through_switchings(p1, p2, t, t_i, path, active, pending)
        t = t_i
        forces.append((p1 - p2) * a)
    return step, tuple(forces)


def test_force_table_equals_the_interval_by_interval_integration(actuator):
    """The inline fast path of force_table gives the same floats as integrating each interval
    through _through_switchings: sleeve moving, chambers filling, a switching falling inside the
    horizon, and a horizon that is not a multiple of the sub-step."""
    dt = 1e-4
    delay = actuator.p.solenoid_delay_s
    state = actuator.initial()
    checked = switching = 0
    k_switch = int(round((delay - 5e-4) / dt))       # the solenoid switches inside 1 ms from here
    for k in range(int(round((delay + 0.01) / dt)) + 1):
        t = k * dt
        x = 0.0 if t < delay + 2e-3 else min(1e-3 * (t - delay - 2e-3) / 5e-3, 4e-3)
        state, _ = actuator.step(state, ActuatorInputs(t, x, True, False), dt)
        if k % 7 == 0 or k == k_switch:
            for horizon in (dt, 1e-3, 7.3e-4):
                got = actuator.force_table(state, horizon)
                if got == (0.0, ()):
                    continue
                assert got == _force_table_by_intervals(actuator, state, horizon)
                checked += 1
                switching += bool(state.pending) and state.pending[0][0] < t + horizon
    assert checked >= 30 and switching >= 1
