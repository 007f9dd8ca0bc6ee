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


def _chamber_pressure(p_old: float, p_src: float, volume_m3: float, dvdt: float, h: float,
                      beta: float, p_exh: float, ko: float, kl: float, pt2: float) -> float:
    """Backward Euler with Newton for one chamber (:meth:`Actuator._chamber_step`), every
    constant passed in: the hot loop of the actuator, called twice per sub-step."""
    g = beta / volume_m3 * h
    p = p_old
    p_prev_floor = False
    for _ in range(30):
        # the two regularised orifice flows and their derivatives (Actuator._flow, inlined)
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
                return 0.0
            p = 0.0
        p_prev_floor = p == 0.0
        if abs(dp) < 1e-3:       # 1 mPa
            return p
    raise FloatingPointError(
        f"hydraulic chamber pressure did not converge in 30 Newton iterations "
        f"(pressure {p:.6g} Pa, last correction {dp:.3g} Pa, source {p_src:.6g} Pa, "
        f"volume {volume_m3:.3g} m^3, volume rate {dvdt:.3g} m^3/s)")


class Actuator:
    """Solenoid delay + double-acting cylinder. ``step`` integrates the chambers over
    [t_k-1, t_k] along the sleeve motion x_k-1 -> x_k, then registers the command of step k."""

    def __init__(self, params: HydraulicsParams):
        self.p = params
        self.area_m2 = math.pi * params.piston_diameter_m ** 2 / 4
        self._orifice_k = params.discharge_coefficient * math.pi * params.orifice_diameter_m ** 2 / 4 \
            * math.sqrt(2.0 / params.oil_density_kg_m3)
        self._leak_k = params.discharge_coefficient * math.pi * params.piston_diameter_m \
            * params.radial_clearance_m * math.sqrt(2.0 / params.oil_density_kg_m3)
        self._pt2 = params.transition_pressure_pa ** 2

    # --- flows ----------------------------------------------------------------------------
    def _flow(self, k: float, dp: float) -> tuple[float, float]:
        """Regularised orifice flow k*dp/(dp^2+pt^2)^(1/4) and its derivative d/d(dp)."""
        s = dp * dp + self._pt2
        r = s ** -0.25
        return k * dp * r, k * (0.5 * dp * dp + self._pt2) * r / s

    def _chamber_step(self, p_old: float, p_src: float, volume_m3: float, dvdt: float, h: float) -> float:
        """Backward Euler for one chamber: p = p_old + h*beta/V*(Q_in(p) - Q_leak(p) - dV/dt)."""
        return _chamber_pressure(p_old, p_src, volume_m3, dvdt, h, self.p.bulk_modulus_pa,
                                 self.p.exhaust_pressure_pa, self._orifice_k, self._leak_k, self._pt2)

    def _settled(self, p: float, p_src: float, h: float, dvdt: float = 0.0) -> bool:
        """Would the pressure move by less than 100 Pa over h (chamber volume changing at dvdt)?"""
        q = self._flow(self._orifice_k, p_src - p)[0] - self._flow(self._leak_k, p - self.p.exhaust_pressure_pa)[0]
        return abs(q - dvdt) * self.p.bulk_modulus_pa / self.p.dead_volume_m3 * h < 100.0

    def _advance(self, p1: float, p2: float, x0: float, x1: float, h_total: float,
                 active: tuple) -> tuple[float, float]:
        if h_total <= 0.0:
            return p1, p2
        engage, release, supply = active
        p_src1 = supply if engage else self.p.exhaust_pressure_pa
        p_src2 = supply if release else self.p.exhaust_pressure_pa
        n = max(1, math.ceil(h_total / self.p.sub_step_s - 1e-9))
        dvdt = self.area_m2 * (x1 - x0) / h_total
        if n > 1 and self._settled(p1, p_src1, h_total, dvdt) and self._settled(p2, p_src2, h_total, -dvdt):
            n = 1          # chambers at equilibrium (sleeve at rest or all but): one L-stable step is enough
        h = h_total / n
        v = (x1 - x0) / h_total
        a = self.area_m2
        dead, beta, pe = self.p.dead_volume_m3, self.p.bulk_modulus_pa, self.p.exhaust_pressure_pa
        ko, kl, pt2 = self._orifice_k, self._leak_k, self._pt2
        chamber = _chamber_pressure
        for i in range(1, n + 1):
            x = x0 + (x1 - x0) * i / n
            p1 = chamber(p1, p_src1, dead + a * x, a * v, h, beta, pe, ko, kl, pt2)
            p2 = chamber(p2, p_src2, dead - a * x, -a * v, h, beta, pe, ko, kl, pt2)
        return p1, p2

    def _through_switchings(self, p1: float, p2: float, t: float, t_to: float, position_at,
                            active: tuple, pending: list) -> tuple[float, float, tuple]:
        """Integrate the chambers from t to t_to along the sleeve path ``position_at(t)``,
        splitting the interval at every solenoid switching that falls due (taken off
        ``pending``); returns the pressures and the solenoid states at t_to."""
        while True:
            t_switch = pending[0][0] if pending else math.inf
            t_stop = min(t_switch, t_to)
            p1, p2 = self._advance(p1, p2, position_at(t), position_at(t_stop), t_stop - t, active)
            t = t_stop
            if t_switch <= t_to:
                active = pending.pop(0)[1:]
            else:
                return p1, p2, active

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
            span = t_new - t_old

            def position_at(t):            # the sleeve moved linearly from x_old to x_new
                return x_old + (x_new - x_old) * (t - t_old) / span if span > 0 else x_new
            p1, p2, active = self._through_switchings(p1, p2, t_old, t_new, position_at, active,
                                                      pending)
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
        active, pending = state.active, list(state.pending)
        t_end = t0 + horizon_s
        if v == 0.0 and not (pending and pending[0][0] < t_end):
            engage, release, supply = active
            pe = self.p.exhaust_pressure_pa
            if self._settled(p1, supply if engage else pe, horizon_s) and \
                    self._settled(p2, supply if release else pe, horizon_s):
                return 0.0, ()
        n = max(1, math.ceil(horizon_s / self.p.sub_step_s - 1e-9))
        step = horizon_s / n
        a = self.area_m2
        forces = [(p1 - p2) * a]
        x_max = self.p.max_stroke_m

        def position_at(t):                # extrapolated at its current velocity
            return min(max(x0 + v * (t - t0), 0.0), x_max)
        # Each interval is one _through_switchings(t, t_i); without a switching in it and with
        # one sub-step (the usual case) that is one backward-Euler step of each chamber, done
        # here inline with the same arithmetic (bit for bit: test_hydraulics.py::
        # test_force_table_equals_the_interval_by_interval_integration).
        sub, dead = self.p.sub_step_s, self.p.dead_volume_m3
        beta, pe = self.p.bulk_modulus_pa, self.p.exhaust_pressure_pa
        ko, kl, pt2 = self._orifice_k, self._leak_k, self._pt2
        chamber, ceil = _chamber_pressure, math.ceil
        t, x_t = t0, position_at(t0)
        src = None
        for i in range(1, n + 1):
            t_i = t0 + i * step
            x_i = position_at(t_i)
            h_i = t_i - t
            if (pending and pending[0][0] <= t_i) or h_i <= 0.0 \
                    or max(1, ceil(h_i / sub - 1e-9)) != 1:
                p1, p2, active = self._through_switchings(p1, p2, t, t_i, position_at, active,
                                                          pending)
                src = None
            else:
                if src is None:
                    engage, release, supply = active
                    src = (supply if engage else pe, supply if release else pe)
                v_i = (x_i - x_t) / h_i
                x = x_t + (x_i - x_t) * 1 / 1
                p1 = chamber(p1, src[0], dead + a * x, a * v_i, h_i / 1, beta, pe, ko, kl, pt2)
                p2 = chamber(p2, src[1], dead - a * x, -a * v_i, h_i / 1, beta, pe, ko, kl, pt2)
            t, x_t = t_i, x_i
            forces.append((p1 - p2) * a)
        return step, tuple(forces)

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
