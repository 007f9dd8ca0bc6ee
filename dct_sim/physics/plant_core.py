"""The plant's sub-step loop, compiled (dct_sim.physics.jit): synchroniser phases, sleeve motion
and the powertrain's exact steps over one exchange step.

:class:`dct_sim.physics.plant.Plant` owns the model (matrices, parameters, the coarse/fine step
choice) and calls :func:`advance`; this module is the arithmetic of ``Plant._advance``, the one
implementation. Inputs and results are plain numbers and arrays, laid out by the index
constants below (``P_*`` the parameter vector, ``R_*`` the result vector).
"""
from __future__ import annotations

import numpy as np

from dct_sim.physics import synchroniser as sy
from dct_sim.physics.engine import interpolate
from dct_sim.physics.jit import kernel
from dct_sim.physics.phases import (BLOCKING, DETENT, FREE_FLY_HUB, FREE_FLY_RING, INDEXING,
                                    LOCKED, NEUTRAL, UNBLOCKING)
from dct_sim.physics.powertrain import ENGINE, GEAR2, SYNC2, VEHICLE
from dct_sim.physics.vehicle import resistance_torque

EVENT_CONE_STICK, EVENT_CONE_SLIP = 8, 9      # PlantState.msg; 0-7: the phase entered
#: sleeve velocity below which the force table's velocity correction is linear (_piston_force_at)
ORIFICE_CORRECTION_MIN_VELOCITY_M_S = 1e-3

#: the parameter vector ``params`` of :func:`advance`, in this order (Plant builds it once)
PARAMETERS = (
    # sleeve
    "ring_contact_position_m", "hub_contact_position_m", "engaged_position_m", "detent_travel_m",
    "sleeve_mass_kg", "detent_preload_n", "detent_peak_force_n", "detent_peak_position_m",
    "seal_drag_coulomb_n", "seal_drag_viscous_n_s_m", "squeeze_film_n_s_m", "ring_slide_friction",
    # chamfers and hub
    "pitch_radius_m", "chamfer_angle_rad", "chamfer_friction", "hub_gap_half_width_rad",
    "travel_per_rad_m", "unblock_angle_rad", "hub_half_pitch_rad", "hub_chamfer_depth_m",
    # cone
    "cone_radius_m", "cone_angle_rad", "friction_dynamic", "friction_static",
    "oil_viscosity_pa_s", "half_generatrix_m", "oil_film_neutral_m", "oil_film_contact_m",
    "viscous_contact_nm_s_rad",
    # contacts
    "ring_stiffness_n_m", "ring_damping_n_s_m", "hub_stiffness_n_m", "hub_damping_n_s_m",
    "dog_stiffness_nm_rad", "dog_damping_nm_s_rad", "seal_coulomb_regularisation_m_s",
    # piston bound, inertias of the synchronised pair
    "piston_force_max_n", "gear2_inertia_kg_m2", "sync2_inertia_kg_m2",
    # vehicle (vehicle.resistance_parameters order)
    "wheel_radius_m", "road_grade_rad", "vehicle_mass_kg", "gravity_m_s2", "air_density_kg_m3",
    "frontal_area_m2", "drag_coefficient", "rolling_resistance_coefficient",
)
(P_X_RING, P_X_HUB, P_X_ENGAGED, P_DETENT_TRAVEL, P_MASS, P_DETENT_PRELOAD, P_DETENT_PEAK,
 P_DETENT_PEAK_X, P_SEAL_COULOMB, P_SEAL_VISCOUS, P_SQUEEZE, P_RING_SLIDE,
 P_PITCH_R, P_CHAMFER_ANGLE, P_CHAMFER_FRICTION, P_GAP, P_TRAVEL, P_UNBLOCK, P_HALF_PITCH,
 P_HUB_DEPTH, P_CONE_R, P_CONE_ANGLE, P_F_DYN, P_F_STAT, P_MU, P_HALF_GEN, P_FILM_NEUTRAL,
 P_FILM_CONTACT, P_VISC_CONTACT, P_RING_K, P_RING_C, P_HUB_K, P_HUB_C, P_DOG_K, P_DOG_C,
 P_V_REG, P_F_MAX, P_JG2, P_JS2, P_WHEEL_R, P_GRADE, P_VEH_MASS, P_GRAVITY, P_RHO, P_AREA,
 P_CD, P_CT) = range(len(PARAMETERS))

#: the result vector of :func:`advance`
RESULTS = ("sleeve_position_m", "sleeve_velocity_m_s", "phase", "cone_stuck", "locked",
           "slip_sign", "rel_ref_rad", "hub_offset_rad", "merge_offset_rad",
           "mean_cone_torque_nm", "mean_chamfer_torque_nm", "mean_sync_torque_nm",
           "mean_sleeve_force_n", "vehicle_resistance_torque_nm", "lockup_impulse_nm",
           "step_peak_sync_torque_nm", "step_peak_sleeve_force_n", "step_peak_indexing_torque_nm",
           "step_peak_engagement_torque_nm", "step_peak_ring_contact_force_n",
           "step_peak_hub_contact_force_n", "step_peak_piston_force_n", "n_events")
(R_X, R_V, R_PHASE, R_STUCK, R_LOCKED, R_SLIP_SIGN, R_REL_REF, R_HUB_OFF, R_D_OFF, R_CONE,
 R_CHAMFER, R_SYNC, R_AXIAL, R_T_V, R_IMPULSE, R_P_SYNC, R_P_AXIAL, R_P_INDEX, R_P_DOG,
 R_P_RING, R_P_HUB, R_P_APPLIED, R_N_EVENTS) = range(len(RESULTS))
#: the step peaks, in PlantOutputs' STEP_PEAK_OUTPUTS order
PEAK_SLICE = slice(R_P_SYNC, R_P_APPLIED + 1)


@kernel
def _viscous(c, x):
    film = sy.film_thickness(c[P_FILM_NEUTRAL], c[P_FILM_CONTACT], x, c[P_X_RING])
    return sy.viscous_coefficient(c[P_MU], c[P_CONE_R], c[P_HALF_GEN], film)


@kernel("f8(f8[:, ::1], f8[:, ::1], f8, f8, f8[::1], f8[::1], f8, f8)")
def sticking_torque(k_gs, c_gs, jg2, js2, q, w, u_g2, u_s2):
    """Torque the cone must put on gear2 to keep it moving with sync2 (T_ST); k_gs, c_gs: the
    gear2 and sync2 rows of K and C."""
    kq = np.dot(k_gs, q)
    cw = np.dot(c_gs, w)
    f0 = u_g2 - kq[0] - cw[0]
    f1 = u_s2 - kq[1] - cw[1]
    acc = (f0 + f1) / (jg2 + js2)
    return jg2 * acc - f0


@kernel
def wrap_hub(half_pitch, delta):
    p = 2.0 * half_pitch
    return (delta + half_pitch) % p - half_pitch


@kernel
def hub_surface(c, delta):
    """Sleeve position when its tooth tip touches the hub chamfer at relative angle delta."""
    return c[P_X_HUB] + (c[P_HALF_PITCH] - abs(delta)) * c[P_TRAVEL]


@kernel
def _chamfer(c, f_contact, forward):
    return sy.chamfer_torque(c[P_PITCH_R], c[P_CHAMFER_ANGLE], c[P_CHAMFER_FRICTION], f_contact,
                             forward)


@kernel
def _cone(c, f_contact, static):
    return sy.cone_friction(c[P_F_STAT] if static else c[P_F_DYN], f_contact, c[P_CONE_R],
                            c[P_CONE_ANGLE])


@kernel
def _vehicle(c, w_vehicle):
    return resistance_torque(c[P_WHEEL_R], c[P_GRADE], c[P_VEH_MASS], c[P_GRAVITY], c[P_RHO],
                             c[P_AREA], c[P_CD], c[P_CT], w_vehicle)


@kernel(
    'void(f8[::1], f8[::1], i8[::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], '
    'f8[::1], f8[:, ::1], f8[:, ::1], f8, f8, i8, b1, b1, i8, f8, f8, f8, f8, f8, i8, '
    'f8, f8, f8, f8[::1], f8, f8[::1], f8, f8, f8, f8, f8[::1], i8[::1], f8[::1])')
def advance(c, X, keep, pg_open, pg_red, pg_dog, tt, kd_r, k_gs, c_gs,
            x, v, phase, stuck, locked, s, rel_ref, hub_off, d_off,
            t0, dt, n_sub,
            f0, grad, v0, f_tab, f_tab_step, e_tab, e_start, e_step, eng_off, t_eng,
            ev_t, ev_k, res):
    """``n_sub`` sub-steps of dt / n_sub from the plant state (X = [q, w, u], updated in place;
    the scalars x ... d_off) under the step's inputs; the new scalars, the step's means and
    peaks go to ``res`` (RESULTS), the in-step events to ``ev_t``/``ev_k`` (at least 2 n_sub
    long), their count to res[R_N_EVENTS]. Plant._advance documents the phases."""
    h = dt / n_sub
    n = pg_open.shape[0] // 2
    q, w, u = X[:n], X[n:2 * n], X[2 * n:]
    Y = np.empty(2 * n)
    nk = keep.shape[0]
    xr = np.empty(3 * nk)
    x_ring, gap, v_reg, mass = c[P_X_RING], c[P_GAP], c[P_V_REG], c[P_MASS]
    jg2, js2, f_max = c[P_JG2], c[P_JS2], c[P_F_MAX]
    a_cone = a_chamfer = a_sync = a_axial = 0.0                      # step sums
    p_sync = p_axial = p_index = p_dog = p_ring = p_hub = p_applied = 0.0   # step maxima
    f_hi, f_lo = max(f_max, f0), min(-f_max, f0)                    # see Plant._force
    has_f_tab = f_tab.shape[0] > 0
    orifice = has_f_tab and abs(v0) > ORIFICE_CORRECTION_MIN_VELOCITY_M_S
    c_orifice = grad / (2.0 * abs(v0)) if orifice else 0.0
    has_e_tab = e_tab.shape[0] > 0
    n_ev = 0
    impulse_nm = 0.0
    t_v = 0.0
    for i_sub in range(n_sub):
        ph_sub, stuck_sub = phase, stuck
        u[:] = 0.0
        if has_e_tab:                     # the engine torque at the sub-step's middle angle
            t_eng = interpolate(e_start, e_step, e_tab, q[ENGINE] + 0.5 * h * w[ENGINE] - eng_off)
        u[ENGINE] = t_eng                                 # the engine torque of this sub-step
        t_v = _vehicle(c, w[VEHICLE])
        u[VEHICLE] = -t_v
        slip = w[GEAR2] - w[SYNC2]
        t_cone = t_chamfer = t_dog = f_contact = t_sync = 0.0
        dog_contact, dog_sign = False, 0.0
        if has_f_tab:                     # = Plant._piston_force_at(inputs, t_mid, v)
            f_ref = interpolate(0.0, f_tab_step, f_tab, (i_sub + 0.5) * h)
            f_act = f_ref + (c_orifice * (v * abs(v) - v0 * abs(v0)) if orifice else grad * (v - v0))
            f_hi, f_lo = max(f_max, f_ref), min(-f_max, f_ref)
            if v >= 0.0 and f_act > f_hi:     # the bound where the pressures impose it
                f_act = f_hi
            elif v <= 0.0 and f_act < f_lo:
                f_act = f_lo
        else:                             # = Plant._force(inputs, v)
            f_act = f0 + grad * (v - v0)
            f_act = f_hi if f_act > f_hi else f_lo if f_act < f_lo else f_act
        # ---- synchroniser torque and sleeve motion for this sub-step -----------------------
        if phase == NEUTRAL or phase == DETENT or phase == FREE_FLY_RING:
            t_cone = -_viscous(c, x) * slip
            resist = sy.detent_force(c[P_DETENT_PRELOAD], c[P_DETENT_PEAK], c[P_DETENT_PEAK_X],
                                     c[P_DETENT_TRAVEL], x)
            if phase == FREE_FLY_RING:
                resist += sy.squeeze_film(c[P_SQUEEZE], v)
            f_axial = f_act if f_act > 0.0 else 0.0
            if phase == NEUTRAL and f_act <= c[P_DETENT_PRELOAD] + c[P_SEAL_COULOMB]:
                x = v = 0.0
            else:
                if phase == NEUTRAL:
                    phase = DETENT
                drag = sy.seal_drag(c[P_SEAL_COULOMB], c[P_SEAL_VISCOUS], v) if v != 0.0 \
                    else c[P_SEAL_COULOMB]
                v += (f_act - resist - drag) / mass * h
                x += v * h
        else:
            resist = 0.0
            if phase == BLOCKING:                          # ring on its index lug
                f_contact = sy.penalty_force_n(c[P_RING_K], c[P_RING_C], x - x_ring, v)
                t_b = _chamfer(c, f_contact, True)
                t_chamfer = -s * t_b
                if stuck:
                    t_st = sticking_torque(k_gs, c_gs, jg2, js2, q, w, u[GEAR2], u[SYNC2])
                    t_lim = _cone(c, f_contact, True)
                    if s * t_st < -t_lim:                  # breakaway: the cone slips again
                        stuck = False
                        t_cone = -s * _cone(c, f_contact, False)
                    elif s * t_st <= -t_b:                 # ring held on its index lug
                        t_cone = t_st
                    else:                                  # chamfer torque wins: unblocking
                        phase, rel_ref = UNBLOCKING, q[GEAR2] - q[SYNC2]
                        t_cone = t_chamfer = -s * min(t_b, t_lim)
                else:
                    direction = 1.0 if slip > 0 else -1.0 if slip < 0 else float(s)
                    t_cone = -direction * _cone(c, f_contact, False)
                t_sync = t_cone                            # the chamfer torque acts on the ring
            elif phase == UNBLOCKING:                      # ring turned back with the gear
                progress = -s * (q[GEAR2] - q[SYNC2] - rel_ref)
                f_contact = sy.penalty_force_n(
                    c[P_RING_K], c[P_RING_C], x - (x_ring + progress * c[P_TRAVEL]),
                    v + s * slip * c[P_TRAVEL])
                t_b = _chamfer(c, f_contact, v >= 0.0)
                t_lim = _cone(c, f_contact, True)
                t_cone = t_chamfer = -s * min(t_b, t_lim)  # ring between: in series
            elif phase == FREE_FLY_HUB:                    # eq. 7: sliding over the ring teeth
                t_cone = -c[P_VISC_CONTACT] * slip
                t_st = sticking_torque(k_gs, c_gs, jg2, js2, q, w, u[GEAR2], u[SYNC2])
                resist = sy.ring_slide_friction(c[P_RING_SLIDE], t_st, c[P_PITCH_R]) \
                    * sy.unit_ramp(v / v_reg)              # Coulomb sign, regularised
            elif phase == INDEXING:                        # sleeve on the gear (hub) chamfers
                delta = wrap_hub(c[P_HALF_PITCH], hub_off + q[GEAR2] - q[SYNC2] - rel_ref)
                sigma = 1.0 if delta >= 0 else -1.0
                f_contact = sy.penalty_force_n(
                    c[P_HUB_K], c[P_HUB_C], x - hub_surface(c, delta),
                    v + sigma * slip * c[P_TRAVEL])
                t_chamfer = -sigma * _chamfer(c, f_contact, v >= 0.0)
                t_cone = -c[P_VISC_CONTACT] * slip
            elif not locked:                               # LOCKED: in the dog gaps, free play
                t_cone = -c[P_VISC_CONTACT] * slip
                d = hub_off + q[GEAR2] - q[SYNC2] - rel_ref
                if abs(d) > gap:                           # on a dog flank
                    dog_contact, dog_sign = True, (1.0 if d > 0 else -1.0)
                    t_dog = -(c[P_DOG_K] * (d - dog_sign * gap) + c[P_DOG_C] * slip)
            drag = sy.seal_drag_regularised(c[P_SEAL_COULOMB], c[P_SEAL_VISCOUS], v, v_reg)
            v += (f_act - drag - resist - f_contact) / mass * h
            x += v * h
            if phase == LOCKED and x >= c[P_X_ENGAGED]:   # end stop
                x, v = c[P_X_ENGAGED], 0.0
            if phase == BLOCKING or phase == UNBLOCKING or phase == INDEXING:
                f_axial = f_contact
            else:
                f_axial = f_act if f_act > 0.0 else 0.0
        if phase != BLOCKING:
            t_sync = t_cone if phase == UNBLOCKING else t_cone + t_chamfer
        # ---- powertrain sub-step ------------------------------------------------------------
        if locked or (stuck and phase == BLOCKING):
            ur = np.dot(tt, u) - kd_r * d_off
            for j in range(nk):
                xr[j], xr[nk + j], xr[2 * nk + j] = q[keep[j]], w[keep[j]], ur[j]
            yr = np.dot(pg_red, xr)
            for j in range(nk):
                q[keep[j]], w[keep[j]] = yr[j], yr[nk + j]
            q[GEAR2], w[GEAR2] = q[SYNC2] + d_off, w[SYNC2]
        else:
            u[GEAR2] += t_sync
            u[SYNC2] -= t_sync
            if dog_contact:       # flank spring-damper inside the exact step, offset in u
                k0 = c[P_DOG_K] * (rel_ref - hub_off + dog_sign * gap)
                u[GEAR2] += k0
                u[SYNC2] -= k0
                Y[:] = np.dot(pg_dog, X)
            else:
                Y[:] = np.dot(pg_open, X)
            X[:2 * n] = Y                                  # q, w views now hold the step's end
            if phase == BLOCKING and not stuck and slip != 0.0 and (w[GEAR2] > w[SYNC2]) != (slip > 0):
                stuck = True                               # slip crossed zero: stick
                w[GEAR2] = w[SYNC2] = (jg2 * w[GEAR2] + js2 * w[SYNC2]) / (jg2 + js2)
                d_off = q[GEAR2] - q[SYNC2]
        t_sync += t_dog
        # ---- phase boundaries ---------------------------------------------------------------
        rel = q[GEAR2] - q[SYNC2]
        if phase == DETENT and x <= 0.0 or phase == FREE_FLY_RING and x <= 0.0:
            x, v, phase = 0.0, 0.0, NEUTRAL
        elif phase == DETENT and x >= c[P_DETENT_TRAVEL]:
            phase = FREE_FLY_RING
        elif phase == FREE_FLY_RING and x >= x_ring:       # sleeve meets the ring chamfers
            phase, stuck = BLOCKING, False
            s = 1 if w[GEAR2] >= w[SYNC2] else -1
        elif phase == UNBLOCKING:
            progress = -s * (rel - rel_ref)
            if progress <= 0.0:                            # ring back on its lug
                phase, stuck = BLOCKING, False
            elif progress >= c[P_UNBLOCK]:                 # ring chamfers passed
                phase, stuck, rel_ref = FREE_FLY_HUB, False, rel
        elif phase == FREE_FLY_HUB or phase == INDEXING:
            delta = wrap_hub(c[P_HALF_PITCH], hub_off + rel - rel_ref)
            if abs(delta) <= gap:
                if x >= c[P_X_HUB] + c[P_HUB_DEPTH]:       # into the dog gaps
                    phase, hub_off, rel_ref = LOCKED, delta, rel
                else:
                    phase = FREE_FLY_HUB
            elif x > hub_surface(c, delta):
                phase = INDEXING
            else:
                phase = FREE_FLY_HUB
        elif phase == LOCKED and dog_contact and dog_sign * (w[GEAR2] - w[SYNC2]) <= 0.0:
            # the flank impact has stopped the relative motion (peak compression): merge the
            # pair; momentum exact, the contact's stored energy is dropped (restitution 0 from
            # here on, see docs/SYNCHRONISER.md)
            locked, stuck = True, False
            w_common = (jg2 * w[GEAR2] + js2 * w[SYNC2]) / (jg2 + js2)
            impulse_nm = jg2 * (w_common - w[GEAR2]) / dt
            w[GEAR2] = w[SYNC2] = w_common
            d_off = q[GEAR2] - q[SYNC2]
        # ---- in-step events (at the end of this sub-step) and peaks -----------------------
        if phase != ph_sub:
            ev_t[n_ev], ev_k[n_ev] = t0 + (i_sub + 1) * h, phase
            n_ev += 1
        if stuck != stuck_sub:
            ev_t[n_ev] = t0 + (i_sub + 1) * h
            ev_k[n_ev] = EVENT_CONE_STICK if stuck else EVENT_CONE_SLIP
            n_ev += 1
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
    k = 1.0 / n_sub
    res[R_X], res[R_V], res[R_PHASE], res[R_STUCK], res[R_LOCKED] = x, v, phase, stuck, locked
    res[R_SLIP_SIGN], res[R_REL_REF], res[R_HUB_OFF], res[R_D_OFF] = s, rel_ref, hub_off, d_off
    res[R_CONE], res[R_CHAMFER], res[R_SYNC], res[R_AXIAL] = \
        a_cone * k, a_chamfer * k, a_sync * k, a_axial * k
    res[R_T_V], res[R_IMPULSE] = t_v, abs(impulse_nm)
    res[R_P_SYNC], res[R_P_AXIAL], res[R_P_INDEX], res[R_P_DOG] = p_sync, p_axial, p_index, p_dog
    res[R_P_RING], res[R_P_HUB], res[R_P_APPLIED] = p_ring, p_hub, p_applied
    res[R_N_EVENTS] = n_ev
