"""Plant: the 15/14-DOF powertrain, the synchroniser and the sleeve, stepped together.

Between events the powertrain is linear with piecewise-constant inputs, so every sub-step is
the exact zero-order-hold discretisation x+ = Phi x + Gamma u (matrix exponential, computed once
per topology and step size). The nonlinear synchroniser enters as a torque pair on gear2/sync2
held over a sub-step; stiction and lockup switch to the constrained coordinates (gear2 and sync2
merged), where the sticking torque is computed from the constrained dynamics.

Phases (PlantState.msg): neutral -> detent -> free fly to the ring -> blocking (sleeve on the
ring chamfers, cone synchronises) -> unblocking (ring turned back with the gear) -> free fly to
the hub (eq. 7) -> indexing (gear chamfers turn the gear) -> locked (in the dog gaps: free play,
then the flank impact; merged to 14 DOF at zero relative speed on the flank). The sleeve keeps
its inertia throughout; it meets the ring and gear chamfers through penalty spring-dampers and
the dog flanks through a torsional one inside the exact step (docs/SYNCHRONISER.md, "Contacts").
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.linalg import expm, null_space

from dct_sim.physics import plant_core as core
from dct_sim.physics import powertrain as pt
from dct_sim.physics import synchroniser as sy
from dct_sim.physics.engine import interpolate_table
from dct_sim.physics.plant_core import (EVENT_CONE_SLIP, EVENT_CONE_STICK,  # noqa: F401
                                        ORIFICE_CORRECTION_MIN_VELOCITY_M_S)
from dct_sim.physics.vehicle import resistance_parameters, resistance_torque_nm

from dct_sim.physics.phases import (BLOCKING, DETENT, FREE_FLY_HUB, FREE_FLY_RING,  # noqa: F401
                                    INDEXING, LOCKED, NEUTRAL, PHASE_NAMES, UNBLOCKING)

EVENT_NAMES = PHASE_NAMES + ("cone_stick", "cone_slip")

G2, S2 = pt.GEAR2, pt.SYNC2
FOUR_PI = 4.0 * math.pi


class PlantInputs(NamedTuple):
    engine_torque_nm: float
    piston_force_n: float
    force_velocity_gradient_n_s_m: float = 0.0
    force_velocity_m_s: float = 0.0        # sleeve velocity the force was evaluated at
    # multi-rate exchange (docs/SYNCHRONISER.md): torque over crank angle, force over time in
    # the step; an empty table holds engine_torque_nm / piston_force_n over the step
    engine_table_crank_angle_start_rad: float = 0.0
    engine_table_crank_angle_step_rad: float = 0.0
    engine_table_torque_nm: tuple = ()
    force_table_step_s: float = 0.0
    force_table_n: tuple = ()


class PlantState(NamedTuple):
    time_s: float
    angle_rad: np.ndarray                  # always in the 15-DOF open coordinates
    speed_rad_s: np.ndarray
    sleeve_position_m: float
    sleeve_velocity_m_s: float
    phase: int
    cone_stuck: bool
    locked: bool
    slip_sign: int                         # +1: gear2 was faster than sync2 at ring contact
    rel_ref_rad: float                     # gear2-sync2 angle at the start of the current phase
    hub_offset_rad: float                  # sleeve tooth vs hub gap at rel_ref (signed)
    merge_offset_rad: float                # gear2-sync2 angle while stuck or locked


class PlantOutputs(NamedTuple):
    time_s: float
    dof_names: tuple
    angle_rad: np.ndarray
    speed_rad_s: np.ndarray
    sleeve_position_m: float
    sleeve_velocity_m_s: float
    sleeve_force_n: float
    phase: int
    cone_torque_nm: float
    chamfer_torque_nm: float
    sync_torque_nm: float
    slip_speed_rad_s: float
    cone_stuck: bool
    locked: bool
    engine_speed_rad_s: float
    engine_crank_angle_rad: float
    vehicle_resistance_torque_nm: float
    lockup_impulse_nm: float               # |gear2 momentum jump at the merge| / step length (not a
                                           # physical torque; ~0 since the merge is at zero slip)
    # transitions inside the step that ended at time_s, at the sub-step resolution
    # (PlantState.msg): kinds 0-7 phase entered, EVENT_CONE_STICK, EVENT_CONE_SLIP
    event_times_s: tuple = ()
    event_kinds: tuple = ()
    # maxima over the internal sub-steps of the step that ended at time_s (PlantState.msg
    # step_peak_*), each over the sub-steps that started in the phase(s) named
    step_peak_sync_torque_nm: float = 0.0  # |cone + chamfer torque| on gear2, sleeve at the ring (blocking, unblocking)
    step_peak_sleeve_force_n: float = 0.0  # axial sleeve force (sleeve_force_n), every phase
    step_peak_indexing_torque_nm: float = 0.0     # |cone + gear-chamfer torque| on gear2, indexing
    step_peak_engagement_torque_nm: float = 0.0   # |dog-flank torque| on gear2 (locked, free play)
    step_peak_ring_contact_force_n: float = 0.0   # ring-chamfer contact force (blocking, unblocking)
    step_peak_hub_contact_force_n: float = 0.0    # gear-chamfer contact force (indexing)
    step_peak_piston_force_n: float = 0.0         # actuator force applied to the sleeve (bounded)


#: the per-step peak fields of PlantOutputs (and of PlantState.msg, SERIES_DTYPE), in order
STEP_PEAK_OUTPUTS = ("step_peak_sync_torque_nm", "step_peak_sleeve_force_n",
                     "step_peak_indexing_torque_nm", "step_peak_engagement_torque_nm",
                     "step_peak_ring_contact_force_n", "step_peak_hub_contact_force_n",
                     "step_peak_piston_force_n")
_NO_TAIL = ((), (), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def phi_gamma(J: np.ndarray, C: np.ndarray, K: np.ndarray, h: float) -> np.ndarray:
    """Exact ZOH matrix [Phi | Gamma] of J q'' + C q' + K q = u for one step size h:
    [q, w](t+h) = [Phi | Gamma] @ [q, w, u](t)."""
    n = J.shape[0]
    Jinv = np.diag(1.0 / np.diag(J))
    M = np.zeros((3 * n, 3 * n))
    M[:n, n:2 * n] = np.eye(n)
    M[n:2 * n, :n] = -Jinv @ K
    M[n:2 * n, n:2 * n] = -Jinv @ C
    M[n:2 * n, 2 * n:] = Jinv
    E = expm(M * h)
    return np.ascontiguousarray(E[:2 * n, :])


class Plant:
    """Powertrain + synchroniser + sleeve. Immutable; ``step`` is a pure function."""

    def __init__(self, config, max_sub_step_s: float | None = None):
        self.cfg = config
        self.ptp = config.powertrain
        self.sp = config.synchroniser
        self.vp = config.vehicle
        self.max_sub_step_s = max_sub_step_s or config.scenario.plant_max_sub_step_s
        self.input_sub_step_s = max(config.scenario.plant_input_sub_step_s, self.max_sub_step_s)
        m = pt.build_matrices(self.ptp, locked=False)
        self.J, self.C, self.K = m.J, m.C, m.K
        self.names_open = tuple(m.dof_names)
        self.names_closed = tuple(pt.DOF_NAMES_CLOSED)
        n = self.J.shape[0]
        # merge map T (15x14): gear2 follows sync2
        keep = [i for i in range(n) if i != G2]
        T = np.zeros((n, n - 1))
        for j, i in enumerate(keep):
            T[i, j] = 1.0
        T[G2, keep.index(S2)] = 1.0
        self.T, self.keep = T, np.array(keep)
        self.Jr, self.Cr, self.Kr = T.T @ self.J @ T, T.T @ self.C @ T, T.T @ self.K @ T
        self.kd_r = T.T @ self.K[:, G2]            # reduced load of a unit gear2 offset
        self.jg2, self.js2 = self.J[G2, G2], self.J[S2, S2]
        self._K_gs, self._C_gs = self.K[[G2, S2]].copy(), self.C[[G2, S2]].copy()
        self._disc: dict = {}
        cone, ch = self.sp.cone, self.sp.chamfer
        self.travel_per_rad = sy.chamfer_travel_per_rad_m(ch)
        self.unblock_angle_rad = ch.ring_chamfer_depth_m / self.travel_per_rad
        self.half_pitch = sy.hub_half_pitch_rad(ch)
        self.hub_depth = sy.hub_chamfer_depth_m(ch)
        self.visc_contact = sy.viscous_cone_coefficient(cone, cone.oil_film_contact_m)
        hy = config.hydraulics
        self.f_max_n = math.pi * hy.piston_diameter_m ** 2 / 4 * (hy.supply_pressure_pa - hy.exhaust_pressure_pa)
        ct = self.sp.contact
        a = np.zeros(n)
        a[G2], a[S2] = 1.0, -1.0
        self.K_dog = self.K + ct.dog_stiffness_nm_rad * np.outer(a, a)
        self.C_dog = self.C + ct.dog_damping_nm_s_rad * np.outer(a, a)
        # the compiled core's operands (plant_core.advance)
        self._keep_idx = np.ascontiguousarray(self.keep, dtype=np.int64)
        self._TT = np.ascontiguousarray(self.T.T)
        self._core_params = self._parameter_vector()

    def _parameter_vector(self) -> np.ndarray:
        """The numbers of plant_core.PARAMETERS, in that order."""
        sl, ch, cone, ct = self.sp.sleeve, self.sp.chamfer, self.sp.cone, self.sp.contact
        values = (
            sl.ring_contact_position_m, sl.hub_contact_position_m, sl.engaged_position_m,
            sl.detent_travel_m, sl.mass_kg, sl.detent_preload_n, sl.detent_peak_force_n,
            sl.detent_peak_position_m, sl.seal_drag_coulomb_n, sl.seal_drag_viscous_n_s_m,
            sl.squeeze_film_n_s_m, sl.ring_slide_friction,
            ch.pitch_radius_m, ch.chamfer_angle_rad, ch.friction, ch.hub_gap_half_width_rad,
            self.travel_per_rad, self.unblock_angle_rad, self.half_pitch, self.hub_depth,
            cone.mean_radius_m, cone.cone_angle_rad, cone.friction_dynamic, cone.friction_static,
            cone.oil_viscosity_pa_s, cone.half_generatrix_m, cone.oil_film_neutral_m,
            cone.oil_film_contact_m, self.visc_contact,
            ct.ring_stiffness_n_m, ct.ring_damping_n_s_m, ct.hub_stiffness_n_m,
            ct.hub_damping_n_s_m, ct.dog_stiffness_nm_rad, ct.dog_damping_nm_s_rad,
            ct.seal_coulomb_regularisation_m_s,
            self.f_max_n, self.jg2, self.js2,
            *resistance_parameters(self.vp))
        assert len(values) == len(core.PARAMETERS)
        return np.array(values, dtype=np.float64)

    # --- helpers -------------------------------------------------------------------------
    def _phi_gammas(self, h: float) -> tuple:
        """[Phi | Gamma] at step h of the three topologies: 15 DOF open, gear2 and sync2
        merged (14 DOF), and 15 DOF with the dog-flank spring-damper between gear2 and sync2."""
        d = self._disc.get(h)
        if d is None:
            d = self._disc[h] = (phi_gamma(self.J, self.C, self.K, h),
                                 phi_gamma(self.Jr, self.Cr, self.Kr, h),
                                 phi_gamma(self.J, self.C_dog, self.K_dog, h))
        return d

    def _initial_engine_torque_nm(self) -> float:
        from dct_sim.physics.engine import EngineInputs, make_engine
        sc = self.cfg.scenario
        engine = make_engine(self.cfg.engine, "mean")       # the cycle mean for either model
        w0 = float(pt.rigid_speeds(self.ptp, sc.initial_wheel_speed_rad_s, locked=False)[pt.ENGINE])
        return engine.step(engine.initial(), EngineInputs(w0, 0.0, sc.throttle), 0.0)[1].torque_nm

    def _force(self, inputs: PlantInputs, v: float) -> float:
        """Piston force at sleeve velocity v (first-order coupling), kept within what the
        pressures can give: the supply-limited force A (p_supply - p_exhaust), or the force the
        chambers hold now if that is larger (a chamber compressed above supply by a sleeve
        pushed back). The linear extrapolation of the quasi-steady force/velocity gradient
        alone overshoots it when the sleeve stops suddenly (477 N against 342 N at ring
        contact before this bound)."""
        f0 = inputs.piston_force_n
        f = f0 + inputs.force_velocity_gradient_n_s_m * (v - inputs.force_velocity_m_s)
        return min(max(f, min(-self.f_max_n, f0)), max(self.f_max_n, f0))

    def _piston_force_at(self, inputs: PlantInputs, t_in_step_s: float, v: float) -> float:
        """Piston force at time ``t_in_step_s`` after the step's start plus the velocity
        correction, within the pressure bound of ``_force``. Without a force table: the held
        force, corrected linearly (``_force``). With one (multi-rate exchange): the table
        interpolated in time, corrected along the orifice law, which makes the chamber pressure
        drops quadratic in the sleeve velocity (F = F_stall - c v|v|, c fitted to the gradient
        at force_velocity_m_s): the linear correction doubles the quasi-steady force rise when
        the sleeve stops on the ring over a long exchange step (docs/SYNCHRONISER.md). Below
        ORIFICE_CORRECTION_MIN_VELOCITY_M_S (laminar, near rest) it is linear. The bound
        A (p_supply - p_exhaust) (or the table's force at that time if larger) holds where the
        pressures impose it: the upper one while the sleeve moves forward or rests (chamber 1
        fed from supply, expanding), the lower one while it moves back. A sleeve pushed back
        (bouncing off the gear chamfers) compresses chamber 1 above supply, which the orifice
        law gives (v|v| < 0) and the symmetric bound cut off: with that, the harmonic engine's
        lockup at a 1 ms exchange step was 0.62 ms from the 1e-5 s exchange, with this one
        0.31 ms (docs/SYNCHRONISER.md). ``_advance`` has the same arithmetic inline."""
        table = inputs.force_table_n
        if not table:
            return self._force(inputs, v)
        f0 = interpolate_table(0.0, inputs.force_table_step_s, table, t_in_step_s)
        g, v_ref = inputs.force_velocity_gradient_n_s_m, inputs.force_velocity_m_s
        if abs(v_ref) > ORIFICE_CORRECTION_MIN_VELOCITY_M_S:
            f = f0 + g * (v * abs(v) - v_ref * abs(v_ref)) / (2.0 * abs(v_ref))
        else:
            f = f0 + g * (v - v_ref)
        if v >= 0.0:
            f = min(f, max(self.f_max_n, f0))
        if v <= 0.0:
            f = max(f, min(-self.f_max_n, f0))
        return f

    def _engine_torque_at(self, inputs: PlantInputs, engine_angle_rad: float) -> float:
        """Engine torque at the plant's engine angle ``engine_angle_rad`` in the table's
        coordinate (see ``_engine_angle_offset``); the held torque without a table."""
        table = inputs.engine_table_torque_nm
        if not table:
            return inputs.engine_torque_nm
        return interpolate_table(inputs.engine_table_crank_angle_start_rad,
                                 inputs.engine_table_crank_angle_step_rad, table, engine_angle_rad)

    @staticmethod
    def _engine_angle_offset(inputs: PlantInputs, engine_angle_rad: float) -> float:
        """Whole cycles (4 pi) between the plant's unwrapped engine angle at the step's start
        and the table's coordinate (the wrapped crank angle the engine was given, continued)."""
        if not inputs.engine_table_torque_nm:
            return 0.0
        return FOUR_PI * round((engine_angle_rad - inputs.engine_table_crank_angle_start_rad)
                               / FOUR_PI)

    def _inputs_vary(self, inputs: PlantInputs) -> bool:
        return len(inputs.engine_table_torque_nm) > 1 or len(inputs.force_table_n) > 1

    def _sticking_torque(self, q, w, u) -> float:
        """Torque the cone must put on gear2 to keep it moving with sync2 (T_ST); u: the
        torques on gear2 and sync2."""
        return core.sticking_torque(self._K_gs, self._C_gs, self.jg2, self.js2,
                                    np.ascontiguousarray(q, dtype=np.float64),
                                    np.ascontiguousarray(w, dtype=np.float64),
                                    float(u[0]), float(u[1]))

    # --- interface -----------------------------------------------------------------------
    def initial(self):
        """Steady running at the scenario's speeds: every shaft wound up by the torque it carries
        (engine torque at t=0 against inertia, drag and road load), so the run starts without
        a start-up shuffle transient."""
        sc = self.cfg.scenario
        w = np.asarray(pt.rigid_speeds(self.ptp, sc.initial_wheel_speed_rad_s, locked=False), float)
        u = np.zeros_like(w)
        u[pt.ENGINE] = self._initial_engine_torque_nm()
        u[pt.VEHICLE] = -resistance_torque_nm(self.vp, w[pt.VEHICLE])
        f = u - self.C @ w
        N = null_space(self.K)
        a = np.linalg.solve(N.T @ self.J @ N, N.T @ f)      # rigid-body accelerations
        q = np.linalg.lstsq(self.K, f - self.J @ N @ a, rcond=None)[0]
        q += w * ((sc.initial_crank_angle_rad - q[pt.ENGINE]) / w[pt.ENGINE])  # rigid shift: engine angle = crank angle
        state = PlantState(0.0, q, w, 0.0, 0.0, NEUTRAL, False, False, 1, 0.0,
                           self.sp.chamfer.hub_initial_offset_rad, 0.0)
        return state, self._outputs(state, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def step(self, state: PlantState, inputs: PlantInputs, dt: float):
        """Advance [t, t+dt]. Quiet phases (neutral with the sleeve held, blocking with the
        sleeve settled on the ring, locked off the dog flanks) are tried coarse: the whole step
        at once while the inputs are held, which the exact discretisation allows, and sub-steps
        of at most ``input_sub_step_s`` while a torque/force table varies or the sleeve rests on
        the ring contact (its spring-damper, and breakaway/unblocking decided at each
        sub-step's start). The coarse attempt is accepted only if nothing happened inside it
        (no phase or stiction change, no merge, no dog flank reached); otherwise the step is
        redone in sub-steps of at most ``max_sub_step_s``, which locates the event to one such
        sub-step (``PlantOutputs.event_times_s``)."""
        n_fine = max(1, math.ceil(dt / self.max_sub_step_s - 1e-9))
        if n_fine > 1 and self._quiet(state, inputs):
            n_coarse = max(1, math.ceil(dt / self.input_sub_step_s - 1e-9)) \
                if self._inputs_vary(inputs) or state.phase == BLOCKING else 1
            if n_coarse < n_fine:
                coarse = self._advance(state, inputs, dt, n_coarse)
                c, out = coarse
                if not out.event_kinds and c.locked == state.locked and not self._on_dog_flank(c):
                    return coarse
        return self._advance(state, inputs, dt, n_fine)

    def _on_dog_flank(self, state: PlantState) -> bool:
        if state.phase != LOCKED or state.locked:
            return False
        d = state.hub_offset_rad + state.angle_rad[G2] - state.angle_rad[S2] - state.rel_ref_rad
        return abs(d) > self.sp.chamfer.hub_gap_half_width_rad

    def _quiet(self, state: PlantState, inputs: PlantInputs) -> bool:
        """May the step be tried whole (then redone in sub-steps if the phase, stiction or
        lockup changes, or a dog flank is reached)? Smooth phases only: no contact active. Not
        the free fly to the hub: eq. 7's friction follows T_ST, which rings at 1.8 kHz after
        unblocking; one value per macro step would alias it into the sleeve's flight."""
        if state.phase == LOCKED:         # merged, or in the dog free play off the flanks
            return not self._on_dog_flank(state)
        if state.phase == BLOCKING:       # sleeve settled on the ring chamfers
            return abs(state.sleeve_velocity_m_s) < self.sp.contact.settled_speed_m_s \
                and state.sleeve_position_m > self.sp.sleeve.ring_contact_position_m
        if state.phase == NEUTRAL:
            sl = self.sp.sleeve
            f = self._force(inputs, 0.0)
            if inputs.force_table_n:
                f = max(f, max(self._piston_force_at(inputs, 0.0, 0.0), max(inputs.force_table_n)))
            return f <= sl.detent_preload_n + sl.seal_drag_coulomb_n
        return False

    def _advance(self, state: PlantState, inputs: PlantInputs, dt: float, n_sub: int):
        """``n_sub`` sub-steps of the compiled core (plant_core.advance): the sleeve's phases
        and contacts, the synchroniser torques and each sub-step's exact powertrain step."""
        n = state.angle_rad.shape[0]
        X = np.empty(3 * n)                   # [q, w, u]: updated in place by the core
        X[:n], X[n:2 * n] = state.angle_rad, state.speed_rad_s
        pg_open, pg_red, pg_dog = self._phi_gammas(dt / n_sub)
        f_tab = np.array(inputs.force_table_n, dtype=np.float64)
        e_tab = np.array(inputs.engine_table_torque_nm, dtype=np.float64)
        ev_t, ev_k = np.empty(2 * n_sub), np.empty(2 * n_sub, dtype=np.int64)
        res = np.empty(len(core.RESULTS))
        core.advance(
            self._core_params, X, self._keep_idx, pg_open, pg_red, pg_dog, self._TT, self.kd_r,
            self._K_gs, self._C_gs,
            float(state.sleeve_position_m), float(state.sleeve_velocity_m_s), int(state.phase),
            bool(state.cone_stuck), bool(state.locked), int(state.slip_sign),
            float(state.rel_ref_rad), float(state.hub_offset_rad), float(state.merge_offset_rad),
            float(state.time_s), float(dt), int(n_sub),
            float(inputs.piston_force_n), float(inputs.force_velocity_gradient_n_s_m),
            float(inputs.force_velocity_m_s), f_tab, float(inputs.force_table_step_s),
            e_tab, float(inputs.engine_table_crank_angle_start_rad),
            float(inputs.engine_table_crank_angle_step_rad),
            self._engine_angle_offset(inputs, X.item(pt.ENGINE)), float(inputs.engine_torque_nm),
            ev_t, ev_k, res)
        r = res.tolist()
        n_ev = int(r[core.R_N_EVENTS])
        new_state = PlantState(state.time_s + dt, X[:n].copy(), X[n:2 * n].copy(),
                               r[core.R_X], r[core.R_V], int(r[core.R_PHASE]),
                               bool(r[core.R_STUCK]), bool(r[core.R_LOCKED]),
                               int(r[core.R_SLIP_SIGN]), r[core.R_REL_REF], r[core.R_HUB_OFF],
                               r[core.R_D_OFF])
        return new_state, self._outputs(
            new_state, r[core.R_CONE], r[core.R_CHAMFER], r[core.R_SYNC], r[core.R_AXIAL],
            r[core.R_T_V], r[core.R_IMPULSE],
            (tuple(ev_t[:n_ev].tolist()), tuple(ev_k[:n_ev].tolist()), *r[core.PEAK_SLICE]))

    def _outputs(self, st: PlantState, t_cone, t_chamfer, t_sync, f_axial, t_v, impulse,
                 tail=_NO_TAIL):
        if st.locked:
            q, w, names = st.angle_rad[self.keep], st.speed_rad_s[self.keep], self.names_closed
        else:     # shared with the state: neither is ever modified after a step returns
            q, w, names = st.angle_rad, st.speed_rad_s, self.names_open
        # positional, in PlantOutputs' field order (time_s ... lockup_impulse_nm, then the events
        # and STEP_PEAK_OUTPUTS)
        return PlantOutputs(
            st.time_s, names, q, w, st.sleeve_position_m, st.sleeve_velocity_m_s, float(f_axial),
            st.phase, float(t_cone), float(t_chamfer), float(t_sync),
            float(st.speed_rad_s[G2] - st.speed_rad_s[S2]), st.cone_stuck, st.locked,
            float(st.speed_rad_s[pt.ENGINE]), float(st.angle_rad[pt.ENGINE] % FOUR_PI),
            float(t_v), float(impulse), *tail)
