"""Plant: the 15/14-DOF powertrain, the synchroniser and the sleeve, stepped together.

Between events the powertrain is linear with piecewise-constant inputs, so every sub-step is
the exact zero-order-hold discretisation x+ = Phi x + Gamma u (matrix exponential, computed once
per topology and step size). The nonlinear synchroniser enters as a torque pair on gear2/sync2
held over a sub-step; stiction and lockup switch to the constrained coordinates (gear2 and sync2
merged), where the sticking torque is computed from the constrained dynamics.

Phases (PlantState.msg): neutral -> detent -> free fly to the ring -> blocking (sleeve held,
cone synchronises) -> unblocking (ring turned back with the gear; sleeve follows the chamfer
rotation kinematically) -> free fly to the hub -> indexing (hub chamfers turn the gear;
sleeve follows kinematically) -> locked (14 DOF).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.linalg import expm, null_space

from dct_sim.physics import powertrain as pt
from dct_sim.physics import synchroniser as sy
from dct_sim.physics.engine import interpolate_table
from dct_sim.physics.vehicle import resistance_torque_nm

NEUTRAL, DETENT, FREE_FLY_RING, BLOCKING, UNBLOCKING, FREE_FLY_HUB, INDEXING, LOCKED = range(8)
PHASE_NAMES = ("neutral", "detent", "free_fly_ring", "blocking", "unblocking",
               "free_fly_hub", "indexing", "locked")

EVENT_CONE_STICK, EVENT_CONE_SLIP = 8, 9      # PlantState.msg; 0-7: the phase entered
EVENT_NAMES = PHASE_NAMES + ("cone_stick", "cone_slip")

#: sleeve velocity below which the force table's velocity correction is linear (_piston_force_at)
ORIFICE_CORRECTION_MIN_VELOCITY_M_S = 1e-3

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
    lockup_impulse_nm: float               # |angular impulse| of lockup / step length, else 0
    # transitions inside the step that ended at time_s, at the sub-step resolution
    # (PlantState.msg): kinds 0-7 phase entered, EVENT_CONE_STICK, EVENT_CONE_SLIP
    event_times_s: tuple = ()
    event_kinds: tuple = ()
    step_peak_sync_torque_nm: float = 0.0  # max |sync torque| over the sub-steps (no lockup impulse)
    step_peak_sleeve_force_n: float = 0.0  # max axial sleeve force over the sub-steps


class _Discretisation:
    """Exact ZOH matrices of J q'' + C q' + K q = u for one step size."""

    def __init__(self, J: np.ndarray, C: np.ndarray, K: np.ndarray, h: float):
        n = J.shape[0]
        Jinv = np.diag(1.0 / np.diag(J))
        M = np.zeros((3 * n, 3 * n))
        M[:n, n:2 * n] = np.eye(n)
        M[n:2 * n, :n] = -Jinv @ K
        M[n:2 * n, n:2 * n] = -Jinv @ C
        M[n:2 * n, 2 * n:] = Jinv
        E = expm(M * h)
        self.PhiGamma = np.ascontiguousarray(E[:2 * n, :])   # [Phi | Gamma]
        self.n = n
        self._x = np.empty(3 * n)                            # scratch: [q, w, u]

    def step(self, q: np.ndarray, w: np.ndarray, u: np.ndarray):
        """New (q, w) arrays after one step; the arguments are not modified."""
        n, x = self.n, self._x
        x[:n], x[n:2 * n], x[2 * n:] = q, w, u
        y = self.PhiGamma @ x
        return y[:n], y[n:]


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
        self._disc: dict = {}
        cone, ch = self.sp.cone, self.sp.chamfer
        self.travel_per_rad = sy.chamfer_travel_per_rad_m(ch)
        self.unblock_angle_rad = ch.ring_chamfer_depth_m / self.travel_per_rad
        self.half_pitch = sy.hub_half_pitch_rad(ch)
        self.hub_depth = sy.hub_chamfer_depth_m(ch)
        self.visc_contact = sy.viscous_cone_coefficient(cone, cone.oil_film_contact_m)

    # --- helpers -------------------------------------------------------------------------
    def _discretisation(self, reduced: bool, h: float) -> _Discretisation:
        key = (reduced, h)
        d = self._disc.get(key)
        if d is None:
            d = _Discretisation(self.Jr, self.Cr, self.Kr, h) if reduced else \
                _Discretisation(self.J, self.C, self.K, h)
            self._disc[key] = d
        return d

    def _initial_engine_torque_nm(self) -> float:
        from dct_sim.physics.engine import EngineInputs, make_engine
        sc = self.cfg.scenario
        engine = make_engine(self.cfg.engine, "mean")       # the cycle mean for either model
        w0 = float(pt.rigid_speeds(self.ptp, sc.initial_wheel_speed_rad_s, locked=False)[pt.ENGINE])
        return engine.step(engine.initial(), EngineInputs(w0, 0.0, sc.throttle), 0.0)[1].torque_nm

    def _force(self, inputs: PlantInputs, v: float) -> float:
        return inputs.piston_force_n + inputs.force_velocity_gradient_n_s_m * (v - inputs.force_velocity_m_s)

    def _piston_force_at(self, inputs: PlantInputs, t_in_step_s: float, v: float) -> float:
        """Piston force at time ``t_in_step_s`` after the step's start plus the velocity
        correction. Without a force table: the held force, corrected linearly (``_force``).
        With one (multi-rate exchange): the table interpolated in time, corrected along the
        orifice law, which makes the chamber pressure drops quadratic in the sleeve velocity
        (F = F_stall - c v|v|, c fitted to the gradient at force_velocity_m_s): the linear
        correction doubles the quasi-steady force rise when the sleeve stops on the ring over a
        long exchange step (docs/SYNCHRONISER.md). Below ORIFICE_CORRECTION_MIN_VELOCITY_M_S
        (laminar, near rest) it is linear."""
        table = inputs.force_table_n
        if not table:
            return self._force(inputs, v)
        f = interpolate_table(0.0, inputs.force_table_step_s, table, t_in_step_s)
        g, v_ref = inputs.force_velocity_gradient_n_s_m, inputs.force_velocity_m_s
        if abs(v_ref) > ORIFICE_CORRECTION_MIN_VELOCITY_M_S:
            return f + g * (v * abs(v) - v_ref * abs(v_ref)) / (2.0 * abs(v_ref))
        return f + g * (v - v_ref)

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

    def _viscous_coefficient(self, x: float) -> float:
        cone = self.sp.cone
        film = sy.oil_film_m(cone, x, self.sp.sleeve.ring_contact_position_m)
        return sy.viscous_cone_coefficient(cone, film)

    def _sticking_torque(self, q, w, u) -> float:
        """Torque the cone must put on gear2 to keep it moving with sync2 (T_ST)."""
        f = u - self.K[[G2, S2]] @ q - self.C[[G2, S2]] @ w
        acc = (f[0] + f[1]) / (self.jg2 + self.js2)
        return self.jg2 * acc - f[0]

    def _wrap_hub(self, delta: float) -> float:
        p = 2.0 * self.half_pitch
        return (delta + self.half_pitch) % p - self.half_pitch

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
        """Advance [t, t+dt]. Quiet phases (neutral with the sleeve held, blocking, locked) take
        the whole step at once while the inputs are held, which the exact discretisation allows,
        and sub-steps of at most ``input_sub_step_s`` while a torque/force table varies or the
        cone is stuck; if an event (slip zero crossing, breakaway, sleeve release) falls inside,
        the step is redone in sub-steps of at most ``max_sub_step_s``, which locates it to one
        such sub-step (``PlantOutputs.event_times_s``)."""
        n_fine = max(1, math.ceil(dt / self.max_sub_step_s - 1e-9))
        if n_fine > 1 and self._quiet(state, inputs):
            # held inputs: one step; varying tables, or a stuck cone (breakaway and unblocking
            # are decided at each sub-step's start): sub-steps of at most input_sub_step_s
            n_coarse = max(1, math.ceil(dt / self.input_sub_step_s - 1e-9)) \
                if self._inputs_vary(inputs) or (state.phase == BLOCKING and state.cone_stuck) else 1
            if n_coarse < n_fine:
                coarse = self._advance(state, inputs, dt, n_coarse)
                if not coarse[1].event_kinds:          # no transition inside: accepted
                    return coarse
        return self._advance(state, inputs, dt, n_fine)

    def _quiet(self, state: PlantState, inputs: PlantInputs) -> bool:
        if state.phase == LOCKED or state.phase == BLOCKING:
            return True
        if state.phase == NEUTRAL:
            sl = self.sp.sleeve
            f = self._force(inputs, 0.0)
            if inputs.force_table_n:
                f += max(inputs.force_table_n) - inputs.piston_force_n
            return f <= sl.detent_preload_n + sl.seal_drag_coulomb_n
        return False

    def _advance(self, state: PlantState, inputs: PlantInputs, dt: float, n_sub: int):
        h = dt / n_sub
        q, w = state.angle_rad.copy(), state.speed_rad_s.copy()
        x, v = state.sleeve_position_m, state.sleeve_velocity_m_s
        phase, stuck, locked = state.phase, state.cone_stuck, state.locked
        s, rel_ref, hub_off, d_off = state.slip_sign, state.rel_ref_rad, state.hub_offset_rad, \
            state.merge_offset_rad
        sl, ch, cone = self.sp.sleeve, self.sp.chamfer, self.sp.cone
        sum_cone = sum_chamfer = sum_sync = sum_axial = 0.0   # means over the step, on gear2
        last_phase, last_stuck = phase, stuck
        impulse_nm = 0.0
        u = np.zeros(q.shape[0])
        t_v = 0.0
        ev_t, ev_k, peak_sync, peak_axial = [], [], 0.0, 0.0   # in-step events and peaks
        eng_off = self._engine_angle_offset(inputs, q[pt.ENGINE])
        for i_sub in range(n_sub):
            t_mid = (i_sub + 0.5) * h                           # inputs at the sub-step's middle
            u[:] = 0.0
            u[pt.ENGINE] = self._engine_torque_at(inputs, q[pt.ENGINE] + 0.5 * h * w[pt.ENGINE] - eng_off)
            t_v = resistance_torque_nm(self.vp, w[pt.VEHICLE])
            u[pt.VEHICLE] = -t_v
            slip = w[G2] - w[S2]
            t_cone = t_chamfer = t_sync = f_axial = 0.0
            # ---- synchroniser torque and free sleeve motion for this sub-step -----------
            if phase in (NEUTRAL, DETENT, FREE_FLY_RING, FREE_FLY_HUB):
                f_h = self._piston_force_at(inputs, t_mid, v)
                if phase == FREE_FLY_HUB:
                    t_cone = -self.visc_contact * slip
                    resist = math.copysign(sy.ring_slide_friction_n(sl, ch, t_cone), v)
                else:
                    t_cone = -self._viscous_coefficient(x) * slip
                    resist = sy.detent_force_n(sl, x)
                    if phase == FREE_FLY_RING:
                        resist += sy.squeeze_film_n(sl, v)
                t_sync = t_cone
                f_axial = max(f_h, 0.0)
                if phase == NEUTRAL and f_h <= sl.detent_preload_n + sl.seal_drag_coulomb_n:
                    x = v = 0.0
                else:
                    if phase == NEUTRAL:
                        phase = DETENT
                    drag = sy.seal_drag_n(sl, v) if v != 0.0 else sl.seal_drag_coulomb_n
                    v += (f_h - resist - drag) / sl.mass_kg * h
                    x += v * h
            elif phase == BLOCKING:
                f_axial = max(self._piston_force_at(inputs, t_mid, v), 0.0)
                t_b = sy.chamfer_torque_nm(ch, f_axial)
                t_chamfer = -s * t_b
                if stuck:
                    t_st = self._sticking_torque(q, w, u[[G2, S2]])
                    t_lim = sy.cone_friction_torque_nm(cone, f_axial, static=True)
                    if s * t_st < -t_lim:                      # breakaway: the cone slips again
                        stuck = False
                        t_cone = -s * sy.cone_friction_torque_nm(cone, f_axial)
                    elif s * t_st <= -t_b:                     # ring held on its index lug
                        t_cone = t_st
                    else:                                      # chamfer torque wins: unblocking
                        phase, rel_ref = UNBLOCKING, q[G2] - q[S2]
                        t_cone = t_chamfer = -s * min(t_b, t_lim)
                else:
                    direction = 1.0 if slip > 0 else -1.0 if slip < 0 else float(s)
                    t_cone = -direction * sy.cone_friction_torque_nm(cone, f_axial)
                t_sync = t_cone
            elif phase == UNBLOCKING:
                f_axial = max(self._piston_force_at(inputs, t_mid, v) - sy.seal_drag_n(sl, v), 0.0)
                t_b = sy.chamfer_torque_nm(ch, f_axial, sleeve_forward=v >= 0.0)
                t_lim = sy.cone_friction_torque_nm(cone, f_axial, static=True)
                t_cone = t_chamfer = t_sync = -s * min(t_b, t_lim)   # ring between: in series
            elif phase == INDEXING:
                f_axial = max(self._piston_force_at(inputs, t_mid, v) - sy.seal_drag_n(sl, v), 0.0)
                sigma = 1.0 if hub_off >= 0 else -1.0
                t_chamfer = -sigma * sy.chamfer_torque_nm(ch, f_axial, sleeve_forward=v >= 0.0)
                t_cone = -self.visc_contact * slip
                t_sync = t_cone + t_chamfer
            # ---- powertrain sub-step ----------------------------------------------------
            if locked or (stuck and phase == BLOCKING):
                ur = self.T.T @ u - self.kd_r * d_off
                qr, wr = self._discretisation(True, h).step(q[self.keep], w[self.keep], ur)
                q[self.keep], w[self.keep] = qr, wr
                q[G2], w[G2] = q[S2] + d_off, w[S2]
            else:
                u[G2] += t_sync
                u[S2] -= t_sync
                q, w = self._discretisation(False, h).step(q, w, u)
                if phase == BLOCKING and not stuck and slip != 0.0 and (w[G2] > w[S2]) != (slip > 0):
                    stuck = True                               # slip crossed zero: stick
                    w[G2] = w[S2] = (self.jg2 * w[G2] + self.js2 * w[S2]) / (self.jg2 + self.js2)
                    d_off = q[G2] - q[S2]
            # ---- phase boundaries and kinematic sleeve phases ---------------------------
            rel = q[G2] - q[S2]
            if phase == DETENT and x <= 0.0 or phase == FREE_FLY_RING and x <= 0.0:
                x, v, phase = 0.0, 0.0, NEUTRAL
            elif phase == DETENT and x >= sl.detent_travel_m:
                phase = FREE_FLY_RING
            elif phase == FREE_FLY_RING and x >= sl.ring_contact_position_m:
                x, v, phase, stuck = sl.ring_contact_position_m, 0.0, BLOCKING, False
                s = 1 if w[G2] >= w[S2] else -1
            elif phase == UNBLOCKING:
                progress = -s * (rel - rel_ref)
                x_new = sl.ring_contact_position_m + progress * self.travel_per_rad
                x, v = x_new, (x_new - x) / h
                if progress <= 0.0:                            # ring back on its lug
                    phase, x, v, stuck = BLOCKING, sl.ring_contact_position_m, 0.0, False
                elif progress >= self.unblock_angle_rad:       # ring chamfers passed
                    phase, stuck, rel_ref = FREE_FLY_HUB, False, rel
                    x, v = sl.ring_contact_position_m + ch.ring_chamfer_depth_m, max(v, 0.0)
            elif phase == FREE_FLY_HUB:
                delta = self._wrap_hub(hub_off + rel - rel_ref)
                if abs(delta) <= ch.hub_gap_half_width_rad:
                    if x >= sl.hub_contact_position_m + self.hub_depth:
                        phase = LOCKED
                elif x >= self._hub_surface_m(delta):
                    phase, rel_ref, hub_off = INDEXING, rel, delta
                    x, v = self._hub_surface_m(delta), 0.0
            elif phase == INDEXING:
                delta = hub_off + rel - rel_ref
                x_new = self._hub_surface_m(delta)
                x, v = x_new, (x_new - x) / h
                if abs(delta) <= ch.hub_gap_half_width_rad:
                    phase, x = LOCKED, sl.hub_contact_position_m + self.hub_depth
                elif abs(delta) >= self.half_pitch:            # pushed back over the tooth tip
                    phase, x, v = FREE_FLY_HUB, sl.hub_contact_position_m, 0.0
                    hub_off, rel_ref = self._wrap_hub(delta), rel
            if phase == LOCKED and not locked:                 # lockup: merge, momentum kept
                locked, stuck = True, False
                w_common = (self.jg2 * w[G2] + self.js2 * w[S2]) / (self.jg2 + self.js2)
                impulse_nm = self.jg2 * (w_common - w[G2]) / dt
                w[G2] = w[S2] = w_common
                d_off = q[G2] - q[S2]
            elif phase == LOCKED:
                x, v = (x + v * h, v) if x + v * h < sl.engaged_position_m else (sl.engaged_position_m, 0.0)
            sum_cone += t_cone
            sum_chamfer += t_chamfer
            sum_sync += t_sync
            sum_axial += f_axial
            # ---- in-step events (at the end of this sub-step) and peaks -------------------
            if phase != last_phase:
                ev_t.append(state.time_s + (i_sub + 1) * h)
                ev_k.append(phase)
                last_phase = phase
            if stuck != last_stuck:
                ev_t.append(state.time_s + (i_sub + 1) * h)
                ev_k.append(EVENT_CONE_STICK if stuck else EVENT_CONE_SLIP)
                last_stuck = stuck
            peak_sync = max(peak_sync, abs(t_sync))
            peak_axial = max(peak_axial, f_axial)
        new_state = PlantState(state.time_s + dt, q, w, x, v, phase, stuck, locked, s, rel_ref,
                               hub_off, d_off)
        return new_state, self._outputs(new_state, sum_cone / n_sub, sum_chamfer / n_sub,
                                        sum_sync / n_sub + impulse_nm, sum_axial / n_sub, t_v,
                                        abs(impulse_nm))._replace(
            event_times_s=tuple(ev_t), event_kinds=tuple(ev_k),
            step_peak_sync_torque_nm=float(peak_sync), step_peak_sleeve_force_n=float(peak_axial))

    def _hub_surface_m(self, delta: float) -> float:
        """Sleeve position when its tooth tip touches the hub chamfer at relative angle delta."""
        return self.sp.sleeve.hub_contact_position_m \
            + (self.half_pitch - abs(delta)) * self.travel_per_rad

    def _outputs(self, st: PlantState, t_cone, t_chamfer, t_sync, f_axial, t_v, impulse):
        if st.locked:
            q, w, names = st.angle_rad[self.keep], st.speed_rad_s[self.keep], self.names_closed
        else:     # shared with the state: neither is ever modified after a step returns
            q, w, names = st.angle_rad, st.speed_rad_s, self.names_open
        return PlantOutputs(
            time_s=st.time_s, dof_names=names, angle_rad=q, speed_rad_s=w,
            sleeve_position_m=st.sleeve_position_m, sleeve_velocity_m_s=st.sleeve_velocity_m_s,
            sleeve_force_n=float(f_axial), phase=st.phase, cone_torque_nm=float(t_cone),
            chamfer_torque_nm=float(t_chamfer), sync_torque_nm=float(t_sync),
            slip_speed_rad_s=float(st.speed_rad_s[G2] - st.speed_rad_s[S2]),
            cone_stuck=st.cone_stuck, locked=st.locked,
            engine_speed_rad_s=float(st.speed_rad_s[pt.ENGINE]),
            engine_crank_angle_rad=float(st.angle_rad[pt.ENGINE] % FOUR_PI),
            vehicle_resistance_torque_nm=float(t_v), lockup_impulse_nm=float(impulse))
