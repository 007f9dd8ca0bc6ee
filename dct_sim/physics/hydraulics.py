"""Hydraulic actuator: on/off solenoids with a delay feeding a double-acting cylinder.

Eqs. 1-2 and A.1-A.6 of the paper: each chamber's pressure follows
    dp/dt = beta / V(x) * (Q_orifice - Q_leak -/+ A_p * dx/dt)
with a sharp-edged orifice to supply (solenoid on) or exhaust (off), annular leakage past the
piston to drain, and the volume change of the moving piston. The orifice law is regularised
below ``transition_pressure_pa`` (laminar flow), which keeps dQ/dp finite at zero pressure drop.
Integration: backward Euler with Newton per chamber, sub-steps of ``sub_step_s``; it is
L-stable for this stiff system (pressure time constants of tens of microseconds), so the step
size is set by accuracy only. Newton converges in at most 11 iterations in the paper's scenario;
if it has not after 30, the step raises FloatingPointError (the run stops with a diagnostic).
"""
from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from dct_sim.physics.jit import kernel
from dct_sim.schema import spec


@dataclasses.dataclass(frozen=True)
class HydraulicsParams:
    bulk_modulus_pa: float = spec("Pa", positive=True)
    oil_density_kg_m3: float = spec("kg/m^3", positive=True)
    discharge_coefficient: float = spec("1", positive=True, maximum=1.0)
    piston_diameter_m: float = spec("m", positive=True)
    orifice_diameter_m: float = spec("m", positive=True)
    radial_clearance_m: float = spec("m", positive=True)
    dead_volume_m3: float = spec("m^3", positive=True)
    supply_pressure_pa: float = spec("Pa", positive=True)
    exhaust_pressure_pa: float = spec("Pa", nonnegative=True)
    solenoid_delay_s: float = spec("s", nonnegative=True)
    transition_pressure_pa: float = spec("Pa", positive=True)
    sub_step_s: float = spec("s", positive=True)
    max_stroke_m: float = spec("m", positive=True)

    def validate(self):
        if self.exhaust_pressure_pa >= self.supply_pressure_pa:
            return ("exhaust_pressure_pa", self.exhaust_pressure_pa,
                    f"below supply_pressure_pa ({self.supply_pressure_pa} Pa)")
        area = math.pi * self.piston_diameter_m ** 2 / 4
        if area * self.max_stroke_m >= self.dead_volume_m3:
            return ("dead_volume_m3", self.dead_volume_m3,
                    f"more than piston area * max_stroke_m ({area * self.max_stroke_m:.3e} m^3), "
                    "so the release chamber keeps a positive volume")
        return None


class ActuatorInputs(NamedTuple):
    time_s: float
    sleeve_position_m: float
    engage_solenoid_on: bool
    release_solenoid_on: bool
    supply_pressure_pa: float = 0.0     # 0 or NaN: configured default


class ActuatorState(NamedTuple):
    time_s: float | None                 # time of the last step (None before the first)
    chamber1_pressure_pa: float
    chamber2_pressure_pa: float
    sleeve_position_m: float
    sleeve_velocity_m_s: float           # mean velocity over the last interval
    commanded: tuple                     # (engage_on, release_on, supply_pa) last commanded
    active: tuple                        # (engage_on, release_on, supply_pa) at the chambers now
    pending: tuple                       # ((t_effective, engage_on, release_on, supply_pa), ...)


class ActuatorOutputs(NamedTuple):
    time_s: float
    chamber1_pressure_pa: float
    chamber2_pressure_pa: float
    supply_pressure_pa: float
    exhaust_pressure_pa: float
    piston_force_n: float
    force_velocity_gradient_n_s_m: float
    sleeve_position_m: float
    sleeve_velocity_m_s: float
    engage_solenoid_on: bool
    release_solenoid_on: bool
    # multi-rate exchange (ActuatorOutput.msg): piston force predicted at t_k + i*force_table_step_s
    # over the exchange step, chambers integrated ahead with the sleeve moving at
    # sleeve_velocity_m_s; empty: piston_force_n held (sleeve at rest, chambers settled)
    force_table_step_s: float = 0.0
    force_table_n: tuple = ()


# --- compiled core (dct_sim.physics.jit): the actuator's arithmetic, one implementation --------
#: HydraulicsConstants fields, in the order of the float64 array the kernels take
_C_AREA, _C_DEAD, _C_BETA, _C_PE, _C_KO, _C_KL, _C_PT2, _C_SUB, _C_XMAX = range(9)
#: the failure record a kernel fills when a chamber's Newton iteration does not converge
_F_FAILED, _F_P, _F_DP, _F_SRC, _F_VOL, _F_DVDT = range(6)


@kernel("UniTuple(f8, 2)(f8, f8, f8)")
def flow(k, dp, pt2):
    """Regularised orifice flow k*dp/(dp^2+pt^2)^(1/4) and its derivative d/d(dp)."""
    s = dp * dp + pt2
    r = s ** -0.25
    return k * dp * r, k * (0.5 * dp * dp + pt2) * r / s


@kernel
def chamber_pressure(p_old, p_src, volume_m3, dvdt, h, beta, p_exh, ko, kl, pt2):
    """Backward Euler with Newton for one chamber, p = p_old + h*beta/V*(Q_in(p) - Q_leak(p)
    - dV/dt): ``(p, last correction, converged)``. The hot loop of the actuator."""
    g = beta / volume_m3 * h
    p = p_old
    dp = 0.0
    p_prev_floor = False
    for _ in range(30):
        # the two regularised orifice flows and their derivatives (flow, inlined)
        d_in, d_lk = p_src - p, p - p_exh
        s_in, s_lk = d_in * d_in + pt2, d_lk * d_lk + pt2
        r_in, r_lk = s_in ** -0.25, s_lk ** -0.25
        res = p - p_old - g * (ko * d_in * r_in - kl * d_lk * r_lk - dvdt)
        jac = 1.0 + g * (ko * (0.5 * d_in * d_in + pt2) * r_in / s_in
                         + kl * (0.5 * d_lk * d_lk + pt2) * r_lk / s_lk)
        dp = res / jac
        p -= dp
        if p < 0.0:              # no pressure below zero: cavitation floor
            if p_prev_floor:     # the solution lies below zero again: the chamber cavitates
                return 0.0, dp, True
            p = 0.0
        p_prev_floor = p == 0.0
        if abs(dp) < 1e-3:       # 1 mPa
            return p, dp, True
    return p, dp, False


@kernel("f8(f8, f8, f8, f8, f8, f8[::1], f8[::1])")
def _chamber(p_old, p_src, volume_m3, dvdt, h, c, fail):
    """chamber_pressure with the constants of ``c``; a failure is written to ``fail``."""
    p, dp, ok = chamber_pressure(p_old, p_src, volume_m3, dvdt, h, c[_C_BETA], c[_C_PE],
                                 c[_C_KO], c[_C_KL], c[_C_PT2])
    if not ok and fail[_F_FAILED] == 0.0:
        fail[_F_FAILED], fail[_F_P], fail[_F_DP] = 1.0, p, dp
        fail[_F_SRC], fail[_F_VOL], fail[_F_DVDT] = p_src, volume_m3, dvdt
    return p


@kernel("b1(f8, f8, f8, f8, f8[::1])")
def settled(p, p_src, h, dvdt, c):
    """Would the pressure move by less than 100 Pa over h (chamber volume changing at dvdt)?"""
    q = flow(c[_C_KO], p_src - p, c[_C_PT2])[0] - flow(c[_C_KL], p - c[_C_PE], c[_C_PT2])[0]
    return abs(q - dvdt) * c[_C_BETA] / c[_C_DEAD] * h < 100.0


@kernel
def _source(on, supply, c):
    return supply if on else c[_C_PE]


@kernel
def advance(p1, p2, x0, x1, h_total, engage, release, supply, c, fail):
    """Both chambers from x0 to x1 (sleeve moving linearly) over h_total, in sub-steps of at
    most ``sub_step_s`` (one when both chambers are settled)."""
    if h_total <= 0.0:
        return p1, p2
    p_src1, p_src2 = _source(engage, supply, c), _source(release, supply, c)
    n = max(1, math.ceil(h_total / c[_C_SUB] - 1e-9))
    a = c[_C_AREA]
    dvdt = a * (x1 - x0) / h_total
    if n > 1 and settled(p1, p_src1, h_total, dvdt, c) and settled(p2, p_src2, h_total, -dvdt, c):
        n = 1          # chambers at equilibrium (sleeve at rest or all but): one L-stable step is enough
    h = h_total / n
    v = (x1 - x0) / h_total
    dead = c[_C_DEAD]
    for i in range(1, n + 1):
        x = x0 + (x1 - x0) * i / n
        p1 = _chamber(p1, p_src1, dead + a * x, a * v, h, c, fail)
        p2 = _chamber(p2, p_src2, dead - a * x, -a * v, h, c, fail)
    return p1, p2


@kernel
def position_on_path(path, t):
    """The sleeve path ``path`` = (kind, t_a, x_a, x_b_or_v, span) at time t. kind 0: moved
    linearly from x_a (at t_a) to x_b over span (the step's real motion); kind 1: extrapolated
    from x_a at velocity v, within [0, max stroke] (the force table's prediction)."""
    kind, t_a, x_a, b, span, x_max = path[0], path[1], path[2], path[3], path[4], path[5]
    if kind == 0.0:
        return x_a + (b - x_a) * (t - t_a) / span if span > 0 else b
    return min(max(x_a + b * (t - t_a), 0.0), x_max)


@kernel(
    'Tuple((f8, f8, b1, b1, f8, i8))(f8, f8, f8, f8, f8[::1], b1, b1, f8, f8[:, ::1], '
    'i8, f8[::1], f8[::1])')
def through_switchings(p1, p2, t, t_to, path, engage, release, supply, pending, i_pend, c, fail):
    """Integrate the chambers from t to t_to along ``path``, splitting the interval at every
    solenoid switching that falls due (rows i_pend.. of ``pending``: t_effective, engage,
    release, supply); returns the pressures, the solenoid states at t_to and the next row."""
    while True:
        t_switch = pending[i_pend, 0] if i_pend < pending.shape[0] else math.inf
        t_stop = min(t_switch, t_to)
        p1, p2 = advance(p1, p2, position_on_path(path, t), position_on_path(path, t_stop),
                         t_stop - t, engage, release, supply, c, fail)
        t = t_stop
        if t_switch <= t_to:
            engage, release = pending[i_pend, 1] != 0.0, pending[i_pend, 2] != 0.0
            supply = pending[i_pend, 3]
            i_pend += 1
        else:
            return p1, p2, engage, release, supply, i_pend


@kernel(
    'Tuple((f8, f8[::1]))(f8, f8, f8, f8, f8, b1, b1, f8, f8[:, ::1], f8, f8[::1], '
    'f8[::1])')
def force_table(t0, x0, v, p1, p2, engage, release, supply, pending, horizon_s, c, fail):
    """The piston forces at t0 + i*step, i = 0..n (``Actuator.force_table``), into a new array;
    returns (step, forces). Each interval is one through_switchings(t, t_i); without a
    switching in it and with one sub-step (the usual case) that is one backward-Euler step of
    each chamber, done inline with the same arithmetic."""
    sub = c[_C_SUB]
    n = max(1, math.ceil(horizon_s / sub - 1e-9))
    step = horizon_s / n
    a, dead = c[_C_AREA], c[_C_DEAD]
    forces = np.empty(n + 1)
    forces[0] = (p1 - p2) * a
    path = np.array((1.0, t0, x0, v, 0.0, c[_C_XMAX]))
    i_pend = 0
    n_pend = pending.shape[0]
    t, x_t = t0, position_on_path(path, t0)
    src_known = False
    src1 = src2 = 0.0
    for i in range(1, n + 1):
        t_i = t0 + i * step
        x_i = position_on_path(path, t_i)
        h_i = t_i - t
        if (i_pend < n_pend and pending[i_pend, 0] <= t_i) or h_i <= 0.0 \
                or max(1, math.ceil(h_i / sub - 1e-9)) != 1:
            p1, p2, engage, release, supply, i_pend = through_switchings(
                p1, p2, t, t_i, path, engage, release, supply, pending, i_pend, c, fail)
            src_known = False
        else:
            if not src_known:
                src1, src2, src_known = _source(engage, supply, c), _source(release, supply, c), True
            v_i = (x_i - x_t) / h_i
            x = x_t + (x_i - x_t) * 1 / 1
            p1 = _chamber(p1, src1, dead + a * x, a * v_i, h_i / 1, c, fail)
            p2 = _chamber(p2, src2, dead - a * x, -a * v_i, h_i / 1, c, fail)
        t, x_t = t_i, x_i
        forces[i] = (p1 - p2) * a
    return step, forces


def _pending_array(pending) -> np.ndarray:
    """``pending`` ((t_effective, engage, release, supply), ...) as the kernels' float rows."""
    return np.array(pending, dtype=np.float64).reshape(len(pending), 4)


def _raise_if_failed(fail: np.ndarray) -> None:
    if fail[_F_FAILED]:
        raise FloatingPointError(
            f"hydraulic chamber pressure did not converge in 30 Newton iterations "
            f"(pressure {fail[_F_P]:.6g} Pa, last correction {fail[_F_DP]:.3g} Pa, source "
            f"{fail[_F_SRC]:.6g} Pa, volume {fail[_F_VOL]:.3g} m^3, volume rate "
            f"{fail[_F_DVDT]:.3g} m^3/s)")


class Actuator:
    """Solenoid delay + double-acting cylinder. ``step`` integrates the chambers over
    [t_k-1, t_k] along the sleeve motion x_k-1 -> x_k, then registers the command of step k.
    The integration is the compiled core above; this class keeps the solenoid bookkeeping."""

    def __init__(self, params: HydraulicsParams):
        self.p = params
        self.area_m2 = math.pi * params.piston_diameter_m ** 2 / 4
        self._orifice_k = params.discharge_coefficient * math.pi * params.orifice_diameter_m ** 2 / 4 \
            * math.sqrt(2.0 / params.oil_density_kg_m3)
        self._leak_k = params.discharge_coefficient * math.pi * params.piston_diameter_m \
            * params.radial_clearance_m * math.sqrt(2.0 / params.oil_density_kg_m3)
        self._pt2 = params.transition_pressure_pa ** 2
        self._c = np.array((self.area_m2, params.dead_volume_m3, params.bulk_modulus_pa,
                            params.exhaust_pressure_pa, self._orifice_k, self._leak_k, self._pt2,
                            params.sub_step_s, params.max_stroke_m))

    # --- flows ----------------------------------------------------------------------------
    def _flow(self, k: float, dp: float) -> tuple[float, float]:
        """Regularised orifice flow k*dp/(dp^2+pt^2)^(1/4) and its derivative d/d(dp)."""
        return flow(k, dp, self._pt2)

    def _chamber_step(self, p_old: float, p_src: float, volume_m3: float, dvdt: float, h: float) -> float:
        """Backward Euler for one chamber: p = p_old + h*beta/V*(Q_in(p) - Q_leak(p) - dV/dt)."""
        fail = np.zeros(6)
        p = _chamber(p_old, p_src, volume_m3, dvdt, h, self._c, fail)
        _raise_if_failed(fail)
        return p

    def _through_switchings(self, p1: float, p2: float, t: float, t_to: float, path: np.ndarray,
                            active: tuple, pending: list) -> tuple[float, float, tuple]:
        """Integrate the chambers from t to t_to along the sleeve path ``path``
        (:func:`position_on_path`), splitting the interval at every solenoid switching that
        falls due (taken off ``pending``); returns the pressures and the solenoid states at t_to."""
        fail = np.zeros(6)
        engage, release, supply = active
        p1, p2, engage, release, supply, used = through_switchings(
            p1, p2, t, t_to, path, bool(engage), bool(release), float(supply),
            _pending_array(pending), 0, self._c, fail)
        _raise_if_failed(fail)
        del pending[:used]
        return p1, p2, (engage, release, supply)

    # --- co-simulation interface ----------------------------------------------------------
    def initial(self, sleeve_position_m: float = 0.0) -> ActuatorState:
        pe = self.p.exhaust_pressure_pa
        off = (False, False, self.p.supply_pressure_pa)
        return ActuatorState(None, pe, pe, sleeve_position_m, 0.0, off, off, ())

    def step(self, state: ActuatorState, inputs: ActuatorInputs, dt: float):
        t_new = inputs.time_s
        p1, p2 = state.chamber1_pressure_pa, state.chamber2_pressure_pa
        active, pending = state.active, list(state.pending)
        if state.time_s is not None:
            t_old, x_old, x_new = state.time_s, state.sleeve_position_m, inputs.sleeve_position_m
            # the sleeve moved linearly from x_old to x_new
            path = np.array((0.0, t_old, x_old, x_new, t_new - t_old, self.p.max_stroke_m))
            p1, p2, active = self._through_switchings(p1, p2, t_old, t_new, path, active, pending)
        else:
            while pending and pending[0][0] <= t_new:
                active = pending.pop(0)[1:]
        supply = inputs.supply_pressure_pa
        if not (supply > 0.0) or not math.isfinite(supply):
            supply = self.p.supply_pressure_pa
        command = (bool(inputs.engage_solenoid_on), bool(inputs.release_solenoid_on), supply)
        if command != state.commanded:
            t_eff = t_new + self.p.solenoid_delay_s
            pending.append((t_eff,) + command)
            if self.p.solenoid_delay_s == 0.0:
                active = pending.pop()[1:]
        v_mean = 0.0
        if state.time_s is not None and t_new > state.time_s:
            v_mean = (inputs.sleeve_position_m - state.sleeve_position_m) / (t_new - state.time_s)
        new_state = ActuatorState(t_new, p1, p2, inputs.sleeve_position_m, v_mean, command,
                                  active, tuple(pending))
        out = self.outputs(new_state)
        if dt > 0.0:
            step, table = self.force_table(new_state, dt)
            out = out._replace(force_table_step_s=step, force_table_n=table)
        return new_state, out

    def force_table(self, state: ActuatorState, horizon_s: float) -> tuple[float, tuple]:
        """``(step, forces)``: the piston force predicted at t_k + i*step, i = 0..n, step =
        ``sub_step_s`` (shortened so that n*step = ``horizon_s``), integrating the chambers
        ahead from ``state`` with the sleeve extrapolated at its current velocity and the
        pending solenoid switchings applied when they fall due. Only a prediction: ``state``
        is not advanced (the next ``step`` integrates along the real sleeve motion).
        ``(0.0, ())`` when nothing would change (sleeve at rest, chambers settled, no
        switching due): the plant then holds ``piston_force_n``."""
        t0, x0, v = state.time_s or 0.0, state.sleeve_position_m, state.sleeve_velocity_m_s
        p1, p2 = state.chamber1_pressure_pa, state.chamber2_pressure_pa
        engage, release, supply = state.active
        pending = state.pending
        c = self._c
        if v == 0.0 and not (pending and pending[0][0] < t0 + horizon_s):
            pe = self.p.exhaust_pressure_pa
            if settled(p1, supply if engage else pe, horizon_s, 0.0, c) and \
                    settled(p2, supply if release else pe, horizon_s, 0.0, c):
                return 0.0, ()
        fail = np.zeros(6)
        step, forces = force_table(t0, x0, v, p1, p2, bool(engage), bool(release), float(supply),
                                   _pending_array(pending), horizon_s, c, fail)
        _raise_if_failed(fail)
        return step, tuple(forces.tolist())

    def velocity_gradient_n_s_m(self, state: ActuatorState) -> float:
        """Quasi-steady d(force)/d(velocity): each chamber's pressure settles (time constant
        V/(beta*dQ/dp), microseconds) where its orifice and leakage flows balance A*v."""
        engage, release, supply = state.active
        pe = self.p.exhaust_pressure_pa
        g = []
        for p, on in ((state.chamber1_pressure_pa, engage), (state.chamber2_pressure_pa, release)):
            src = supply if on else pe
            g.append(self._flow(self._orifice_k, src - p)[1] + self._flow(self._leak_k, p - pe)[1])
        a2 = self.area_m2 ** 2
        return -a2 * (1.0 / g[0] + 1.0 / g[1])

    def outputs(self, state: ActuatorState) -> ActuatorOutputs:
        a, x = self.area_m2, state.sleeve_position_m
        engage, release, supply = state.active
        return ActuatorOutputs(
            time_s=state.time_s if state.time_s is not None else 0.0,
            chamber1_pressure_pa=state.chamber1_pressure_pa,
            chamber2_pressure_pa=state.chamber2_pressure_pa,
            supply_pressure_pa=supply if (engage or release) else self.p.exhaust_pressure_pa,
            exhaust_pressure_pa=self.p.exhaust_pressure_pa,
            piston_force_n=(state.chamber1_pressure_pa - state.chamber2_pressure_pa) * a,
            force_velocity_gradient_n_s_m=self.velocity_gradient_n_s_m(state),
            sleeve_position_m=x, sleeve_velocity_m_s=state.sleeve_velocity_m_s,
            engage_solenoid_on=engage, release_solenoid_on=release)
