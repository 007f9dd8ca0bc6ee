"""Multi-rate exchange (issue 9, deliverable 4): the exchange step apart from the subsystems'
own steps. The engine's torque table over crank angle, the actuator's predicted force table,
the plant evaluating both in its sub-steps, events located at the plant's sub-step resolution,
the scenario parameters and the bag -> series rebuild of the in-step events. ROS-free."""
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from dct_sim.config import config_dir, load_config
from dct_sim.cosim import EVENT_TIME_FIELDS, events, plant_inputs, simulate, summarise
from dct_sim.physics import powertrain as pt
from dct_sim.physics.engine import EngineInputs, interpolate_table, make_engine
from dct_sim.physics.hydraulics import Actuator, ActuatorInputs
from dct_sim.physics.plant import BLOCKING, DETENT, EVENT_CONE_STICK, INDEXING, STEP_PEAK_OUTPUTS, \
    UNBLOCKING, Plant, PlantInputs
from dct_sim.schema import ConfigError


@pytest.fixture(scope="module")
def cfg():
    return load_config()


# --- parameters ------------------------------------------------------------------------------

def test_default_exchange_step_and_internal_steps(cfg):
    sc = cfg.scenario
    assert sc.exchange_step_s == pytest.approx(1e-3)          # chosen from docs/VALIDATION.md §6
    assert sc.macro_step_s == sc.exchange_step_s              # deprecated read-only alias
    assert sc.plant_max_sub_step_s <= sc.plant_input_sub_step_s <= sc.exchange_step_s
    assert cfg.replace_scenario(macro_step_s=2e-4).scenario.exchange_step_s == 2e-4


def test_old_key_macro_step_s_still_loads_with_one_deprecation_line(tmp_path, capsys):
    for f in config_dir().glob("*.yaml"):
        shutil.copy(f, tmp_path / f.name)
    path = tmp_path / "scenario_paper.yaml"
    data = yaml.safe_load(path.read_text())
    data["scenario"]["macro_step_s"] = data["scenario"].pop("exchange_step_s")
    data["scenario"]["macro_step_s"] = 5e-4
    path.write_text(yaml.safe_dump(data))
    assert load_config(path).scenario.exchange_step_s == 5e-4
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "macro_step_s is deprecated" in err[0] and "exchange_step_s" in err[0]


def test_cli_bad_exchange_step_is_one_line_exit_2(tmp_path):
    import subprocess
    import sys
    for f in config_dir().glob("*.yaml"):
        shutil.copy(f, tmp_path / f.name)
    path = tmp_path / "scenario_paper.yaml"
    data = yaml.safe_load(path.read_text())
    data["scenario"]["plant_input_sub_step_s"] = -1.0
    path.write_text(yaml.safe_dump(data))
    dct_sim = str(Path(sys.executable).parent / "dct-sim")
    proc = subprocess.run([dct_sim, "reference", "--config", str(path), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "scenario.plant_input_sub_step_s" in lines[0] and "positive" in lines[0]


# --- engine table ----------------------------------------------------------------------------

def test_harmonic_table_is_the_model_over_the_step_and_mean_table_empty(cfg):
    eng = make_engine(cfg.engine, "harmonic")
    w, theta, h = 182.0, 4 * math.pi - 0.05, 1e-3        # the step crosses the cycle end
    _, out = eng.step(eng.initial(), EngineInputs(w, theta + 8 * math.pi, 0.5), h)
    tab = out.table_torque_nm
    start, step = out.table_crank_angle_start_rad, out.table_crank_angle_step_rad
    assert out.crank_angle_rad == pytest.approx(theta)
    assert step == pytest.approx(math.radians(cfg.engine.harmonic.table_step_deg))
    assert start <= theta and start + step * (len(tab) - 1) >= theta + w * h   # covers the step
    assert len(tab) < 100                                                       # and no more
    rng = np.random.default_rng(1)
    for a in theta + rng.uniform(0.0, w * h, 20):
        assert interpolate_table(start, step, tab, a) == pytest.approx(eng.torque(w, a, 0.5), abs=1e-6)
    assert interpolate_table(start, step, tab, theta) == pytest.approx(out.torque_nm, abs=1e-6)
    mean = make_engine(cfg.engine, "mean")
    _, mo = mean.step(mean.initial(), EngineInputs(w, theta, 0.5), h)
    assert mo.table_torque_nm == () and mo.torque_nm == pytest.approx(326.0, abs=1.0)


# --- actuator table --------------------------------------------------------------------------

def test_actuator_force_table_predicts_the_switch_inside_the_step(cfg):
    act = Actuator(cfg.hydraulics)
    h = 1e-3
    st = act.initial(0.0)
    st, out = act.step(st, ActuatorInputs(0.0, 0.0, True, False), h)     # delay: on at 50 ms
    assert out.force_table_n == ()                                        # at rest and settled
    t_k = 0.0495                                                          # switch 0.5 ms ahead
    st, out = act.step(st, ActuatorInputs(t_k, 0.0, True, False), h)
    tab = np.array(out.force_table_n)
    assert out.force_table_step_s == pytest.approx(cfg.hydraulics.sub_step_s)
    assert len(tab) == round(h / out.force_table_step_s) + 1
    assert tab[0] == pytest.approx(out.piston_force_n)
    i_switch = round(0.5e-3 / out.force_table_step_s)
    assert np.all(np.abs(tab[:i_switch] - tab[0]) < 1.0)                  # nothing before 50 ms
    assert tab[-1] > tab[0] + 100.0                                       # pressure up after it
    # a prediction only: the state is the one step() integrated to t_k, and stepping to
    # t_k + h integrates along the real motion again and reproduces the table's end value
    st2, out2 = act.step(st, ActuatorInputs(t_k + h, 0.0, True, False), h)
    assert out2.piston_force_n == pytest.approx(tab[-1], rel=1e-9)


# --- plant uses the tables -------------------------------------------------------------------

def _fine(plant, state, h_ex, n, torque_of_angle=None, force_of_time=None):
    """Reference: n plant steps of h_ex/n with inputs held over each (a fine-step monolith)."""
    dt = h_ex / n
    for i in range(n):
        a = state.angle_rad[pt.ENGINE] + 0.5 * dt * state.speed_rad_s[pt.ENGINE]
        tq = torque_of_angle(a) if torque_of_angle else 326.0
        f = force_of_time((i + 0.5) * dt) if force_of_time else 0.0
        state, out = plant.step(state, PlantInputs(tq, f), dt)
    return state, out


def test_torque_table_ramp_matches_a_fine_step_monolith(cfg):
    plant = Plant(cfg)
    s0, o0 = plant.initial()
    h = 1e-3
    theta0 = o0.engine_crank_angle_rad
    step = 1e-3
    start = theta0 - 2 * step
    ramp = tuple(326.0 + 2000.0 * (start + i * step - theta0) for i in range(300))   # 2 kNm/rad

    def torque(a_unwrapped):
        return 326.0 + 2000.0 * (a_unwrapped - s0.angle_rad[pt.ENGINE])
    ref, _ = _fine(plant, s0, h, 100, torque)
    tab, _ = plant.step(s0, PlantInputs(326.0, 0.0, engine_table_crank_angle_start_rad=start,
                                        engine_table_crank_angle_step_rad=step,
                                        engine_table_torque_nm=ramp), h)
    held, _ = plant.step(s0, PlantInputs(326.0, 0.0), h)
    err_tab = abs(tab.speed_rad_s[pt.ENGINE] - ref.speed_rad_s[pt.ENGINE])
    err_held = abs(held.speed_rad_s[pt.ENGINE] - ref.speed_rad_s[pt.ENGINE])
    assert err_held > 1e-3                       # the ramp matters over the step ...
    assert err_tab < 0.02 * err_held             # ... and the table reproduces it


def test_force_table_starts_the_sleeve_inside_the_step(cfg):
    plant = Plant(cfg)
    s0, _ = plant.initial()
    h = 1e-3
    dt_f = 1e-5
    ramp = tuple(400.0 * i * dt_f / h for i in range(101))         # 0 -> 400 N over the step
    st, out = plant.step(s0, PlantInputs(326.0, 0.0, force_table_step_s=dt_f, force_table_n=ramp), h)
    held_st, held_out = plant.step(s0, PlantInputs(326.0, 0.0), h)
    assert held_st.phase == 0 and held_out.event_kinds == ()       # held force (0 N): nothing
    assert st.phase == DETENT and out.event_kinds[0] == DETENT
    t_ev = out.event_times_s[0]
    # breakaway when 400 N * t/h exceeds preload + seal friction (30 N): t = 75 us; the force is
    # taken at a sub-step's middle and the event stamped at its end: within two sub-steps
    sl = cfg.synchroniser.sleeve
    t_expect = (sl.detent_preload_n + sl.seal_drag_coulomb_n) / 400.0 * h
    assert 0.0 < t_ev - t_expect <= 2 * cfg.scenario.plant_max_sub_step_s + 1e-12
    assert abs(t_ev / h - round(t_ev / h)) > 0.01                  # not on the exchange grid
    ref, _ = _fine(plant, s0, h, 100, force_of_time=lambda t: interpolate_table(0.0, dt_f, ramp, t))
    assert st.sleeve_position_m == pytest.approx(ref.sleeve_position_m, rel=0.05)


def test_quiet_phase_resolves_a_varying_torque_table(cfg):
    """Neutral with held inputs takes one step; with a varying torque table sub-steps of at
    most plant_input_sub_step_s (not one long step)."""
    plant = Plant(cfg)
    s0, o0 = plant.initial()
    h = 1e-3
    calls = []
    orig = plant._advance

    def spy(state, inputs, dt, n_sub):
        calls.append(n_sub)
        return orig(state, inputs, dt, n_sub)
    plant._advance = spy
    plant.step(s0, PlantInputs(326.0, 0.0), h)
    assert calls == [1]
    calls.clear()
    tab = tuple(326.0 + 50 * math.sin(i) for i in range(60))
    plant.step(s0, PlantInputs(326.0, 0.0, engine_table_crank_angle_start_rad=o0.engine_crank_angle_rad - 0.01,
                               engine_table_crank_angle_step_rad=0.005, engine_table_torque_nm=tab), h)
    assert calls == [math.ceil(h / cfg.scenario.plant_input_sub_step_s - 1e-9)]


# --- whole runs ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def runs(cfg):
    return {(e, h, c): simulate(cfg, e, h, coupling=c) for e in ("mean", "harmonic")
            for h, c in ((1e-3, "tables"), (1e-4, "tables"), (1e-3, "zoh"))}


def test_events_at_internal_resolution_not_the_exchange_grid(runs):
    r = runs[("mean", 1e-3, "tables")]
    ev = r.summary()["events"]
    h = r.exchange_step_s
    off_grid = [k for k, t in ev.items() if t is not None and abs(t / h - round(t / h)) > 1e-3]
    assert len(off_grid) >= 5, ev
    assert len(r.events) >= 8 and np.all(np.diff(r.events["time_s"]) >= 0)
    # every event lies inside the exchange step that reported it
    t_row = r.series["time_s"][r.events["step"]]
    assert np.all(r.events["time_s"] <= t_row + 1e-12) and np.all(r.events["time_s"] > t_row - h - 1e-12)


def _event_errors(a, b, keys):
    return max(abs(a["events"][k] - b["events"][k]) for k in keys)


@pytest.mark.parametrize("engine", ["mean", "harmonic"])
def test_one_ms_exchange_with_tables_tracks_a_ten_times_finer_exchange(runs, engine):
    """Every event within 0.3 ms; with the harmonic engine the lockup (sleeve into the dog
    gaps) is left to the xfail test below since the merge with the contact mechanics."""
    fine = runs[(engine, 1e-4, "tables")].summary()
    coarse = runs[(engine, 1e-3, "tables")].summary()
    zoh = runs[(engine, 1e-3, "zoh")].summary()
    keys = [k for k in fine["events"] if engine == "mean" or k != "lockup_s"]
    err = _event_errors(coarse, fine, keys)
    err_zoh = _event_errors(zoh, fine, keys)
    assert err < 0.3e-3 and err_zoh > 2 * err
    assert coarse["peak_sync_torque_nm"] == pytest.approx(fine["peak_sync_torque_nm"], rel=0.05)
    if engine == "harmonic":
        assert coarse["stick_slip_episodes"] >= 2


def test_series_rows_carry_the_in_step_events(runs):
    r = runs[("harmonic", 1e-3, "tables")]
    s = r.series
    for (k, t, kind) in r.events[:5]:
        assert s[EVENT_TIME_FIELDS[kind]][k] <= t
    assert s["ring_breakaways"].sum() == r.summary()["stick_slip_episodes"]
    # the peaks bound the step means of their phases: a row whose step lay wholly at the ring
    # (phase at its start and end, no event inside) has |sync mean| <= the ring peak; wholly
    # indexing: <= the indexing peak; the axial force mean <= its peak in every row
    whole = np.r_[False, s["phase"][1:] == s["phase"][:-1]]
    whole &= np.all(np.isnan([s[f] for f in EVENT_TIME_FIELDS]), axis=0)
    ring = whole & np.isin(s["phase"], (BLOCKING, UNBLOCKING))
    idx = whole & (s["phase"] == INDEXING)
    assert ring.sum() > 20
    assert np.all(s["step_peak_sync_torque_nm"][ring] >= np.abs(s["sync_torque_nm"][ring]) - 1e-9)
    assert np.all(s["step_peak_indexing_torque_nm"][idx] >= np.abs(s["sync_torque_nm"][idx]) - 1e-9)
    assert np.all(s["step_peak_sleeve_force_n"] >= s["sleeve_force_n"] - 1e-9)
    assert np.all(s["step_peak_sleeve_force_n"] >= np.maximum(s["step_peak_ring_contact_force_n"],
                                                              s["step_peak_hub_contact_force_n"]))


def write_bag(r, path, cfg):
    """A bag of the four lockstep topics with the values of monolith run ``r`` (PlantState with
    the in-step events and peaks, as the nodes will publish them)."""
    from dct_sim import topics as T
    from dct_sim.bags.synthetic import make, typestore
    from dct_sim.bags.writer import BagWriter
    s, h = r.series, r.exchange_step_s
    store = typestore()
    ty = store.types
    w = BagWriter(path)
    ids = {t: w.add_topic(t, T.TOPIC_TYPES[t], [T.qos_spec(t)]) for t in T.LOCKSTEP_DATA_TOPICS}
    names = pt.DOF_NAMES_OPEN
    model = 1 if r.engine == "harmonic" else 0
    for k in range(len(s)):
        row = s[k]
        ns = int(round(k * h * 1e9))
        header = ty["std_msgs/msg/Header"](stamp=ty["builtin_interfaces/msg/Time"](
            sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id="")
        ev = r.events[r.events["step"] == k]
        locked = bool(row["locked"])
        q = np.array([row[f"angle_{n}_rad"] for n in names])
        v = np.array([row[f"speed_{n}_rad_s"] for n in names])
        dof = list(pt.DOF_NAMES_CLOSED if locked else names)
        if locked:
            q, v = np.delete(q, pt.GEAR2), np.delete(v, pt.GEAR2)
        common = dict(header=header, run_id=1, step=k)
        msgs = {
            T.PLANT_STATE: make(T.TOPIC_TYPES[T.PLANT_STATE], **common, dof_count=len(dof),
                                dof_names=dof, angle_rad=q, speed_rad_s=v,
                                **{f: row[f] for f in ("sleeve_position_m", "sleeve_velocity_m_s",
                                   "sleeve_force_n", "cone_torque_nm", "chamfer_torque_nm",
                                   "sync_torque_nm", "slip_speed_rad_s", "engine_speed_rad_s",
                                   "vehicle_resistance_torque_nm", "lockup_impulse_nm",
                                   *STEP_PEAK_OUTPUTS)},
                                phase=int(row["phase"]), cone_stuck=bool(row["cone_stuck"]),
                                locked=locked, engine_crank_angle_rad=row["crank_angle_rad"],
                                event_times_s=np.ascontiguousarray(ev["time_s"]),
                                event_kinds=np.ascontiguousarray(ev["kind"])),
            T.ENGINE_OUTPUT: make(T.TOPIC_TYPES[T.ENGINE_OUTPUT], **common, model=model,
                                  torque_nm=row["engine_torque_nm"], throttle=0.5,
                                  crank_angle_rad=row["crank_angle_rad"],
                                  speed_rad_s=row["engine_speed_rad_s"]),
            T.ACTUATOR_OUTPUT: make(T.TOPIC_TYPES[T.ACTUATOR_OUTPUT], **common,
                                    **{f: row[f] for f in ("chamber1_pressure_pa", "chamber2_pressure_pa",
                                       "supply_pressure_pa", "piston_force_n",
                                       "force_velocity_gradient_n_s_m")},
                                    exhaust_pressure_pa=cfg.hydraulics.exhaust_pressure_pa,
                                    engage_solenoid_on=bool(row["engage_solenoid_on"]),
                                    release_solenoid_on=bool(row["release_solenoid_on"])),
            T.TCU_COMMAND: make(T.TOPIC_TYPES[T.TCU_COMMAND], **common, shift_direction=1, target_gear=4,
                                engage_solenoid_on=bool(row["engage_command"])),
        }
        for topic, msg in msgs.items():
            w.write(ids[topic], ns, bytes(store.serialize_cdr(msg, T.TOPIC_TYPES[topic])))
    w.close()


def test_bag_series_rebuilds_the_same_summary(tmp_path, cfg, runs):
    """A bag of PlantState messages with the in-step fields (what the nodes will publish)
    gives, through series_from_bag, the monolith's summary."""
    from dct_sim.bags.series import series_from_bag
    r = runs[("harmonic", 1e-3, "tables")]
    write_bag(r, tmp_path / "bag", cfg)
    h = r.exchange_step_s
    got = series_from_bag(tmp_path / "bag", exchange_step_s=h)
    a = summarise(got, "harmonic", h, 0.0)
    b = summarise(r.series, "harmonic", h, 0.0)
    assert a == b
    assert a["stick_slip_episodes"] >= 2
    assert a["events"]["lockup_s"] is not None


def test_ros_parameter_old_name_sets_the_exchange_step():
    """`-p scenario.macro_step_s:=...` (what dct-sim run passes today) still sets the step."""
    rclpy = pytest.importorskip("rclpy")
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from dct_sim.ros_params import declare_config
    rclpy.init()
    try:
        node = Node("multirate_alias_check",
                    parameter_overrides=[Parameter("scenario.macro_step_s", value=5e-4)])
        try:
            assert declare_config(node, ("scenario",)).scenario.exchange_step_s == 5e-4
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown()


@pytest.mark.xfail(strict=True, reason="not met since the merge with the issue 11 contact mechanics: "
                   "the harmonic engine's lockup at the 1 ms exchange step is 0.33 ms from the 0.1 ms "
                   "exchange (0.31 ms from 1e-5 s; 0.62 ms before the one-sided piston force bound); "
                   "every other event within 0.03 ms; docs/VALIDATION.md section 6)")
def test_harmonic_lockup_at_one_ms_exchange_within_0p3_ms(runs):
    fine = runs[("harmonic", 1e-4, "tables")].summary()
    coarse = runs[("harmonic", 1e-3, "tables")].summary()
    assert _event_errors(coarse, fine, ["lockup_s"]) < 0.3e-3
