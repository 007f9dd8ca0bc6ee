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

from dct_sim.physics import powertrain as pt
from dct_sim.physics import synchroniser as sy
from dct_sim.physics.engine import interpolate_table
from dct_sim.physics.vehicle import resistance_torque_nm

from dct_sim.physics.phases import (BLOCKING, DETENT, FREE_FLY_HUB, FREE_FLY_RING,  # noqa: F401
                                    INDEXING, LOCKED, NEUTRAL, PHASE_NAMES, UNBLOCKING)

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

    # --- helpers -------------------------------------------------------------------------
    def _discretisation(self, reduced, h: float) -> _Discretisation:
        """reduced: False (15 DOF), True (gear2 and sync2 merged) or "dog" (15 DOF with the
        dog-flank contact spring-damper between gear2 and sync2)."""
        key = (reduced, h)
        d = self._disc.get(key)
        if d is None:
            if reduced == "dog":
                d = _Discretisation(self.J, self.C_dog, self.K_dog, h)
            elif reduced:
                d = _Discretisation(self.Jr, self.Cr, self.Kr, h)
            else:
                d = _Discretisation(self.J, self.C, self.K, h)
            self._disc[key] = d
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

    def _viscous_coefficient(self, x: float) -> float:
        cone = self.sp.cone
        film = sy.oil_film_m(cone, x, self.sp.sleeve.ring_contact_position_m)
        return sy.viscous_cone_coefficient(cone, film)

    def _sticking_torque(self, q, w, u) -> float:
        """Torque the cone must put on gear2 to keep it moving with sync2 (T_ST)."""
        f = u - self._K_gs @ q - self._C_gs @ w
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
        h = dt / n_sub
        n = state.angle_rad.shape[0]
        X = np.empty(3 * n)                   # [q, w, u]: the open 15-DOF steps update it in place
        Y = np.empty(2 * n)
        q, w, u = X[:n], X[n:2 * n], X[2 * n:]
        q[:], w[:] = state.angle_rad, state.speed_rad_s
        x, v = state.sleeve_position_m, state.sleeve_velocity_m_s
        phase, stuck, locked = state.phase, state.cone_stuck, state.locked
        s, rel_ref, hub_off, d_off = state.slip_sign, state.rel_ref_rad, state.hub_offset_rad, \
            state.merge_offset_rad
        sl, ch, cone, ct = self.sp.sleeve, self.sp.chamfer, self.sp.cone, self.sp.contact
        x_ring = sl.ring_contact_position_m
        gap = ch.hub_gap_half_width_rad
        v_reg = ct.seal_coulomb_regularisation_m_s
        vp = self.vp
        a_cone = a_chamfer = a_sync = a_axial = 0.0                      # step sums
        p_sync = p_axial = p_index = p_dog = p_ring = p_hub = p_applied = 0.0   # step maxima
        f0, grad, v0 = inputs.piston_force_n, inputs.force_velocity_gradient_n_s_m, inputs.force_velocity_m_s
        f_hi, f_lo = max(self.f_max_n, f0), min(-self.f_max_n, f0)      # see _force
        f_max = self.f_max_n
        # multi-rate exchange: the force table over time in the step (orifice-law velocity
        # correction, _piston_force_at) and the engine torque table over crank angle
        f_tab, f_tab_step = inputs.force_table_n, inputs.force_table_step_s
        orifice = bool(f_tab) and abs(v0) > ORIFICE_CORRECTION_MIN_VELOCITY_M_S
        c_orifice = grad / (2.0 * abs(v0)) if orifice else 0.0
        e_tab = inputs.engine_table_torque_nm
        e_start, e_step = inputs.engine_table_crank_angle_start_rad, inputs.engine_table_crank_angle_step_rad
        eng_off = self._engine_angle_offset(inputs, q.item(pt.ENGINE))
        t_eng = inputs.engine_torque_nm
        t0 = state.time_s
        ev_t, ev_k = [], []                   # in-step events (phase entered, cone stick/slip)
        impulse_nm = 0.0
        t_v = 0.0
        d_open = self._discretisation(False, h)
        d_red = d_dog = None                  # fetched when first needed
        for i_sub in range(n_sub):
            ph_sub, stuck_sub = phase, stuck
            u[:] = 0.0
            if e_tab:                         # the engine torque at the sub-step's middle angle
                t_eng = interpolate_table(e_start, e_step, e_tab,
                                          q.item(pt.ENGINE) + 0.5 * h * w.item(pt.ENGINE) - eng_off)
            u[pt.ENGINE] = t_eng                              # the engine torque of this sub-step
            t_v = resistance_torque_nm(vp, w.item(pt.VEHICLE))
            u[pt.VEHICLE] = -t_v
            slip = w.item(G2) - w.item(S2)
            t_cone = t_chamfer = t_dog = f_contact = 0.0
            dog_contact, dog_sign = False, 0.0
            if f_tab:                         # = self._piston_force_at(inputs, t_mid, v)
                f_ref = interpolate_table(0.0, f_tab_step, f_tab, (i_sub + 0.5) * h)
                f_act = f_ref + (c_orifice * (v * abs(v) - v0 * abs(v0)) if orifice else grad * (v - v0))
                f_hi, f_lo = max(f_max, f_ref), min(-f_max, f_ref)
            else:                             # = self._force(inputs, v)
                f_act = f0 + grad * (v - v0)
            if f_tab:     # the bound where the pressures impose it (_piston_force_at)
                if v >= 0.0 and f_act > f_hi:
                    f_act = f_hi
                elif v <= 0.0 and f_act < f_lo:
                    f_act = f_lo
            else:
                f_act = f_hi if f_act > f_hi else f_lo if f_act < f_lo else f_act
            # ---- synchroniser torque and sleeve motion for this sub-step -------------------
            if phase in (NEUTRAL, DETENT, FREE_FLY_RING):
                t_cone = -self._viscous_coefficient(x) * slip
                resist = sy.detent_force_n(sl, x)
                if phase == FREE_FLY_RING:
                    resist += sy.squeeze_film_n(sl, v)
                f_axial = f_act if f_act > 0.0 else 0.0
                if phase == NEUTRAL and f_act <= sl.detent_preload_n + sl.seal_drag_coulomb_n:
                    x = v = 0.0
                else:
                    if phase == NEUTRAL:
                        phase = DETENT
                    drag = sy.seal_drag_n(sl, v) if v != 0.0 else sl.seal_drag_coulomb_n
                    v += (f_act - resist - drag) / sl.mass_kg * h
                    x += v * h
            else:
                resist = 0.0
                if phase == BLOCKING:                          # ring on its index lug
                    f_contact = sy.penalty_force_n(ct.ring_stiffness_n_m, ct.ring_damping_n_s_m,
                                                   x - x_ring, v)
                    t_b = sy.chamfer_torque_nm(ch, f_contact)
                    t_chamfer = -s * t_b
                    if stuck:
                        t_st = self._sticking_torque(q, w, u[[G2, S2]])
                        t_lim = sy.cone_friction_torque_nm(cone, f_contact, static=True)
                        if s * t_st < -t_lim:                  # breakaway: the cone slips again
                            stuck = False
                            t_cone = -s * sy.cone_friction_torque_nm(cone, f_contact)
                        elif s * t_st <= -t_b:                 # ring held on its index lug
                            t_cone = t_st
                        else:                                  # chamfer torque wins: unblocking
                            phase, rel_ref = UNBLOCKING, q[G2] - q[S2]
                            t_cone = t_chamfer = -s * min(t_b, t_lim)
                    else:
                        direction = 1.0 if slip > 0 else -1.0 if slip < 0 else float(s)
                        t_cone = -direction * sy.cone_friction_torque_nm(cone, f_contact)
                    t_sync = t_cone                            # the chamfer torque acts on the ring
                elif phase == UNBLOCKING:                      # ring turned back with the gear
                    progress = -s * (q.item(G2) - q.item(S2) - rel_ref)
                    f_contact = sy.penalty_force_n(
                        ct.ring_stiffness_n_m, ct.ring_damping_n_s_m,
                        x - (x_ring + progress * self.travel_per_rad), v + s * slip * self.travel_per_rad)
                    t_b = sy.chamfer_torque_nm(ch, f_contact, sleeve_forward=v >= 0.0)
                    t_lim = sy.cone_friction_torque_nm(cone, f_contact, static=True)
                    t_cone = t_chamfer = -s * min(t_b, t_lim)  # ring between: in series
                elif phase == FREE_FLY_HUB:                    # eq. 7: sliding over the ring teeth
                    t_cone = -self.visc_contact * slip
                    t_st = self._sticking_torque(q, w, u[[G2, S2]])
                    ramp = v / v_reg                           # Coulomb sign, regularised
                    ramp = 1.0 if ramp > 1.0 else -1.0 if ramp < -1.0 else ramp
                    resist = sy.ring_slide_friction_n(sl, ch, t_st) * ramp
                elif phase == INDEXING:                        # sleeve on the gear (hub) chamfers
                    delta = self._wrap_hub(hub_off + q.item(G2) - q.item(S2) - rel_ref)
                    sigma = 1.0 if delta >= 0 else -1.0
                    f_contact = sy.penalty_force_n(
                        ct.hub_stiffness_n_m, ct.hub_damping_n_s_m, x - self._hub_surface_m(delta),
                        v + sigma * slip * self.travel_per_rad)
                    t_chamfer = -sigma * sy.chamfer_torque_nm(ch, f_contact, sleeve_forward=v >= 0.0)
                    t_cone = -self.visc_contact * slip
                elif not locked:                               # LOCKED: in the dog gaps, free play
                    t_cone = -self.visc_contact * slip
                    d = hub_off + q.item(G2) - q.item(S2) - rel_ref
                    if abs(d) > gap:                           # on a dog flank
                        dog_contact, dog_sign = True, (1.0 if d > 0 else -1.0)
                        t_dog = -(ct.dog_stiffness_nm_rad * (d - dog_sign * gap)
                                  + ct.dog_damping_nm_s_rad * slip)
                ramp = v / v_reg                   # = sy.seal_drag_regularised_n(sl, v, v_reg)
                ramp = 1.0 if ramp > 1.0 else -1.0 if ramp < -1.0 else ramp
                drag = sl.seal_drag_coulomb_n * ramp + sl.seal_drag_viscous_n_s_m * v
                v += (f_act - drag - resist - f_contact) / sl.mass_kg * h
                x += v * h
                if phase == LOCKED and x >= sl.engaged_position_m:   # end stop
                    x, v = sl.engaged_position_m, 0.0
                f_axial = f_contact if phase in (BLOCKING, UNBLOCKING, INDEXING) else \
                    f_act if f_act > 0.0 else 0.0
            if phase != BLOCKING:
                t_sync = t_cone if phase == UNBLOCKING else t_cone + t_chamfer
            # ---- powertrain sub-step ----------------------------------------------------
            if locked or (stuck and phase == BLOCKING):
                ur = self.T.T @ u - self.kd_r * d_off
                d_red = d_red or self._discretisation(True, h)
                qr, wr = d_red.step(q[self.keep], w[self.keep], ur)
                q[self.keep], w[self.keep] = qr, wr
                q[G2], w[G2] = q[S2] + d_off, w[S2]
            else:
                u[G2] += t_sync
                u[S2] -= t_sync
                if dog_contact:       # flank spring-damper inside the exact step, offset in u
                    k0 = ct.dog_stiffness_nm_rad * (rel_ref - hub_off + dog_sign * gap)
                    u[G2] += k0
                    u[S2] -= k0
                    d_dog = d_dog or self._discretisation("dog", h)
                    np.dot(d_dog.PhiGamma, X, out=Y)
                else:
                    np.dot(d_open.PhiGamma, X, out=Y)
                X[:2 * n] = Y                                  # q, w views now hold the step's end
                if phase == BLOCKING and not stuck and slip != 0.0 and (w[G2] > w[S2]) != (slip > 0):
                    stuck = True                               # slip crossed zero: stick
                    w[G2] = w[S2] = (self.jg2 * w[G2] + self.js2 * w[S2]) / (self.jg2 + self.js2)
                    d_off = q[G2] - q[S2]
            t_sync += t_dog
            # ---- phase boundaries -------------------------------------------------------
            rel = q.item(G2) - q.item(S2)
            if phase == DETENT and x <= 0.0 or phase == FREE_FLY_RING and x <= 0.0:
                x, v, phase = 0.0, 0.0, NEUTRAL
            elif phase == DETENT and x >= sl.detent_travel_m:
                phase = FREE_FLY_RING
            elif phase == FREE_FLY_RING and x >= x_ring:       # sleeve meets the ring chamfers
                phase, stuck = BLOCKING, False
                s = 1 if w[G2] >= w[S2] else -1
            elif phase == UNBLOCKING:
                progress = -s * (rel - rel_ref)
                if progress <= 0.0:                            # ring back on its lug
                    phase, stuck = BLOCKING, False
                elif progress >= self.unblock_angle_rad:       # ring chamfers passed
                    phase, stuck, rel_ref = FREE_FLY_HUB, False, rel
            elif phase in (FREE_FLY_HUB, INDEXING):
                delta = self._wrap_hub(hub_off + rel - rel_ref)
                if abs(delta) <= gap:
                    if x >= sl.hub_contact_position_m + self.hub_depth:   # into the dog gaps
                        phase, hub_off, rel_ref = LOCKED, delta, rel
                    else:
                        phase = FREE_FLY_HUB
                elif x > self._hub_surface_m(delta):
                    phase = INDEXING
                else:
                    phase = FREE_FLY_HUB
            elif phase == LOCKED and dog_contact and dog_sign * (w[G2] - w[S2]) <= 0.0:
                # the flank impact has stopped the relative motion (peak compression): merge
                # the pair; momentum exact, the contact's stored energy is dropped (restitution
                # 0 from here on, see docs/SYNCHRONISER.md)
                locked, stuck = True, False
                w_common = (self.jg2 * w[G2] + self.js2 * w[S2]) / (self.jg2 + self.js2)
                impulse_nm = self.jg2 * (w_common - w[G2]) / dt
                w[G2] = w[S2] = w_common
                d_off = q[G2] - q[S2]
            # ---- in-step events (at the end of this sub-step) and peaks -------------------
            if phase != ph_sub:
                ev_t.append(t0 + (i_sub + 1) * h)
                ev_k.append(phase)
            if stuck != stuck_sub:
                ev_t.append(t0 + (i_sub + 1) * h)
                ev_k.append(EVENT_CONE_STICK if stuck else EVENT_CONE_SLIP)
            f_applied = f_act if phase != NEUTRAL else 0.0
            a_cone += t_cone
            a_chamfer += t_chamfer
            a_sync += t_sync
            a_axial += f_axial
            if f_applied > p_applied:
                p_applied = f_applied
            if f_axial > p_axial:
                p_axial = f_axial
            if t_dog != 0.0 and abs(t_dog) > p_dog:
                p_dog = abs(t_dog)
            if ph_sub == BLOCKING or ph_sub == UNBLOCKING:
                if abs(t_sync) > p_sync:
                    p_sync = abs(t_sync)
                if f_contact > p_ring:
                    p_ring = f_contact
            elif ph_sub == INDEXING:
                if abs(t_sync) > p_index:
                    p_index = abs(t_sync)
                if f_contact > p_hub:
                    p_hub = f_contact
        new_state = PlantState(state.time_s + dt, q.copy(), w.copy(), x, v, phase, stuck, locked, s,
                               rel_ref, hub_off, d_off)
        k = 1.0 / n_sub
        return new_state, self._outputs(new_state, a_cone * k, a_chamfer * k, a_sync * k, a_axial * k,
                                        t_v, abs(impulse_nm),
                                        (tuple(ev_t), tuple(ev_k), p_sync, p_axial, p_index, p_dog,
                                         p_ring, p_hub, p_applied))

    def _hub_surface_m(self, delta: float) -> float:
        """Sleeve position when its tooth tip touches the hub chamfer at relative angle delta."""
        return self.sp.sleeve.hub_contact_position_m \
            + (self.half_pitch - abs(delta)) * self.travel_per_rad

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
