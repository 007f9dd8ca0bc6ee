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
    # every phase of Section 2 is entered (at the plant's sub-step resolution: a row is one
    # exchange step apart, so a short visit may fall between rows), first entries in order
    ev = runs[engine].events
    first = [float(ev["time_s"][np.flatnonzero(ev["kind"] == p)[0]]) for p in range(1, 8)]
    assert first == sorted(first), first


def test_sleeve_rests_on_the_compliant_ring_while_blocking(runs, cfg):
    """Blocking: the sleeve keeps its inertia and sits on the ring-chamfer contact (penalty
    spring-damper); once the ring-contact bump has decayed its deflection is the contact force
    over the contact stiffness, never more than the supply-limited piston force allows."""
    s = runs["mean"].series
    ct, sl, hy = cfg.synchroniser.contact, cfg.synchroniser.sleeve, cfg.hydraulics
    blocking = s["phase"] == pl.BLOCKING
    t_contact = s["time_s"][blocking][0]
    settled = blocking & (s["time_s"] > t_contact + 0.01)     # the bump decays in ~5 ms
    assert np.all(np.abs(s["sleeve_velocity_m_s"][settled]) < ct.settled_speed_m_s)
    deflection = s["sleeve_position_m"][settled] - sl.ring_contact_position_m
    f_max = np.pi * hy.piston_diameter_m ** 2 / 4 * (hy.supply_pressure_pa - hy.exhaust_pressure_pa)
    assert np.all(deflection > 0) and np.all(deflection < f_max / ct.ring_stiffness_n_m)
    force = s["sleeve_force_n"][settled]              # the contact force while blocking
    assert np.allclose(force, ct.ring_stiffness_n_m * deflection, rtol=0.02)
    # the bump at ring contact is a physical impact: above the static force, below v sqrt(k m)
    k = int(np.flatnonzero(blocking)[0])
    v_hit = s["sleeve_velocity_m_s"][k - 1]
    bump = runs["mean"].summary()["peak_ring_contact_force_n"]
    assert f_max < bump < v_hit * np.sqrt(ct.ring_stiffness_n_m * sl.mass_kg) + f_max


def test_piston_force_never_exceeds_what_the_pressures_give(runs, cfg):
    """With the held force (``derivative`` coupling) the plant's first-order extrapolation of
    the piston force stays within the supply-limited force A (p_supply - p_exhaust) or the
    force the chambers hold at the step start. (With a force table the bound applies where the
    pressures impose it: the next test.)"""
    hy = cfg.hydraulics
    f_max = np.pi * hy.piston_diameter_m ** 2 / 4 * (hy.supply_pressure_pa - hy.exhaust_pressure_pa)
    held = {e: simulate(cfg, e, coupling="derivative") for e in runs}
    for run in held.values():
        s = run.series
        bound = np.maximum(f_max, s["piston_force_n"][:-1])       # row k: actuator at t_k
        applied = s["step_peak_piston_force_n"][1:]               # row k+1: step [t_k, t_k+1]
        assert np.all(applied <= bound + 1e-9)
        assert np.max(applied) > 0.95 * f_max                    # the bound is reached


def test_ring_slide_friction_of_eq7_slows_the_free_fly(cfg):
    """Eq. 7: f_R T_ST / R_I resists the sleeve sliding over the ring in free fly to the hub."""
    import dataclasses
    plant = pl.Plant(cfg, max_sub_step_s=1e-4)       # one sub-step: T_ST of the start state
    state, _ = plant.initial()
    sl = cfg.synchroniser.sleeve
    state = state._replace(phase=pl.FREE_FLY_HUB, sleeve_position_m=sl.ring_contact_position_m + 6e-4,
                           sleeve_velocity_m_s=0.2)
    inputs = pl.PlantInputs(326.0, 300.0)
    with_friction = plant.step(state, inputs, 1e-4)[0].sleeve_velocity_m_s
    cfg0 = dataclasses.replace(cfg, synchroniser=dataclasses.replace(
        cfg.synchroniser, sleeve=dataclasses.replace(sl, ring_slide_friction=0.0)))
    without = pl.Plant(cfg0, max_sub_step_s=1e-4).step(state, inputs, 1e-4)[0].sleeve_velocity_m_s
    q, w = state.angle_rad, state.speed_rad_s
    u = np.zeros(15)
    u[pt.ENGINE] = 326.0
    t_st = plant._sticking_torque(q, w, u[[pt.GEAR2, pt.SYNC2]])
    expected_dv = sl.ring_slide_friction * abs(t_st) / cfg.synchroniser.chamfer.pitch_radius_m \
        / sl.mass_kg * 1e-4
    assert without - with_friction == pytest.approx(expected_dv, rel=0.05)
    assert expected_dv > 0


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
    """The dog-flank impact is a contact (spring-damper in the exact step); the pair is merged
    at zero relative speed, so the merge itself moves (almost) no momentum."""
    s = runs["mean"].series
    k = int(np.flatnonzero(s["locked"])[0])
    J = pt.build_matrices(cfg.powertrain, locked=False).J
    jg, js = J[pt.GEAR2, pt.GEAR2], J[pt.SYNC2, pt.SYNC2]
    g2 = f"speed_{pt.DOF_NAMES_OPEN[pt.GEAR2]}_rad_s"
    s2 = f"speed_{pt.DOF_NAMES_OPEN[pt.SYNC2]}_rad_s"
    assert s[g2][k] == s[s2][k]
    summ = runs["mean"].summary()
    # momentum jump at the merge, as a torque over one exchange step, is tiny beside the impact
    assert summ["lockup_impulse_nm"] < 0.1 * summ["peak_engagement_torque_nm"]
    # the impact happened before the merge: flank torque seen while still unmerged
    flank = np.flatnonzero(s["step_peak_engagement_torque_nm"] > 0)
    assert flank.size and flank[0] <= k and np.all(~s["locked"][flank[:-1]])
    # the dog stiffness sets the impact: torque / stiffness is a fraction of the free play
    ch = cfg.synchroniser.chamfer
    assert summ["peak_engagement_torque_nm"] / cfg.synchroniser.contact.dog_stiffness_nm_rad \
        < ch.hub_gap_half_width_rad
    del jg, js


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


def _halved(cfg):
    """Every internal step halved at the default exchange step (tools/validate.py section 4)."""
    import dataclasses
    sc = cfg.scenario
    c = cfg.replace_scenario(plant_input_sub_step_s=sc.plant_input_sub_step_s / 2,
                             plant_max_sub_step_s=sc.plant_max_sub_step_s / 2)
    return dataclasses.replace(c, hydraulics=dataclasses.replace(c.hydraulics, sub_step_s=cfg.hydraulics.sub_step_s / 2))


@pytest.mark.parametrize("engine", ["mean", "harmonic"])
def test_events_and_peaks_converge_when_every_step_is_halved(runs, cfg, engine):
    """Issue 11 targets: every event moves by < 0.5 % of its time, every peak by < 5 % (the
    synchroniser torque by < 2 %) from the default steps to all internal steps halved."""
    a = runs[engine].summary()
    b = simulate(_halved(cfg), engine).summary()
    for key, t in a["events"].items():
        assert abs(t - b["events"][key]) <= 0.005 * b["events"][key], key
    assert abs(a["peak_sync_torque_nm"] - b["peak_sync_torque_nm"]) < 0.02 * b["peak_sync_torque_nm"]
    for key in ("peak_sleeve_force_n", "peak_ring_contact_force_n", "peak_hub_contact_force_n",
                "peak_piston_force_n", "peak_indexing_torque_nm"):
        assert abs(a[key] - b[key]) < 0.05 * b[key], (key, a[key], b[key])
    # and the engagement torque is an impact, not a held load: well above the ring-phase torque
    # (mean engine 116 Nm against 29 Nm at the 1 ms exchange step)
    assert a["peak_engagement_torque_nm"] > 3 * a["peak_sync_torque_nm"]


@pytest.mark.parametrize("engine", ["mean", "harmonic"])
def test_worst_case_engagement_torque_over_the_landing_positions_converges(cfg, engine):
    """Issue 11 target for the dog-flank impact torque, on its well-conditioned form: the worst
    case over 12 tooth landing positions changes by < 5 % from the default to the halved internal
    steps (one run's figure is ill-conditioned: docs/VALIDATION.md section 4)."""
    from dct_sim.analysis import engagement as eg
    a = eg.over_landing_positions(cfg, engine)
    b = eg.over_landing_positions(_halved(cfg), engine)
    assert np.array_equal(a["hub_initial_offset_rad"], b["hub_initial_offset_rad"])
    assert not np.isnan(a["lockup_s"]).any() and not np.isnan(b["lockup_s"]).any()
    wa, wb = eg.worst_case_nm(a), eg.worst_case_nm(b)
    assert abs(wa - wb) < 0.05 * wb, (wa, wb)
    # the impact is a real load: the worst case well above the ring phase's torque, and the
    # landing position matters (a spread, not one value)
    t = a["peak_engagement_torque_nm"]
    assert wa > 5 * 29.0 and t.min() < 0.5 * wa, t


def test_landing_offsets_cover_one_hub_pitch(cfg):
    from dct_sim.analysis import engagement as eg
    off = eg.landing_offsets(cfg, 4)
    half_pitch = np.pi / cfg.synchroniser.chamfer.hub_teeth
    assert np.allclose(off, [-0.75 * half_pitch, -0.25 * half_pitch, 0.25 * half_pitch, 0.75 * half_pitch])
    with pytest.raises(ValueError, match="landing positions"):
        eg.landing_offsets(cfg, 0)


def test_piston_force_bound_with_a_force_table_holds_where_the_pressures_impose_it(cfg):
    """With a force table (multi-rate exchange) the orifice-law correction is bounded by
    A (p_supply - p_exhaust) while the sleeve moves forward or rests, and not while it is pushed
    back (chamber 1 compressed above supply); ``_piston_force_at`` is what ``_advance`` applies."""
    hy = cfg.hydraulics
    f_max = np.pi * hy.piston_diameter_m ** 2 / 4 * (hy.supply_pressure_pa - hy.exhaust_pressure_pa)
    plant = pl.Plant(cfg)
    inputs = pl.PlantInputs(326.0, 300.0, -2000.0, 0.2, force_table_step_s=1e-5,
                            force_table_n=(300.0, 300.0))
    stall = plant._piston_force_at(inputs, 0.0, 0.0)     # 300 + 2000 * 0.2 / 2 = 500 N > f_max
    assert stall == pytest.approx(f_max)
    assert plant._piston_force_at(inputs, 0.0, 0.05) <= f_max
    back = plant._piston_force_at(inputs, 0.0, -0.1)      # 300 + 2000 (0.01 + 0.04) / 0.4 = 550 N
    assert back == pytest.approx(300.0 + 2000.0 * (0.1 ** 2 + 0.2 ** 2) / (2 * 0.2))
    assert back > f_max
