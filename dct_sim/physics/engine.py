"""Engine torque models (paper Section 3.4, Fig. 5): a mean torque map and a harmonic model.

Two algebraic models share one interface (see ``docs/ARCHITECTURE.md`` and ``docs/ENGINE.md``)::

    engine = make_engine(params, "mean" | "harmonic")
    state = engine.initial()                                    # EngineState (empty)
    state, out = engine.step(state, EngineInputs(speed, angle, throttle), dt)

``MeanTorqueEngine``
    Fig. 5 (a): torque from a speed x throttle table, bilinear interpolation, clamped to the
    grid outside it.

``HarmonicEngine``
    Fig. 5 (b): torque of a four-stroke in-line engine over its 720 deg cycle after Taylor,
    *The Internal Combustion Engine in Theory and Practice*: for each cylinder

        T_i = [ (p_gas(theta_i) - p_crankcase) A_p  -  m_rec s''(theta_i) omega^2 ] s'(theta_i)

    with s(theta) the piston displacement from TDC of the slider-crank (radius r = stroke/2,
    conrod l, lambda = l/r), s'(theta) = r (sin theta + sin 2theta / (2 sqrt(lambda^2 -
    sin^2 theta))), the gas pressure from a single-zone first-law model with a Wiebe heat release
    and one polytropic exponent, and cylinders phased 720/n deg apart in the firing order. A
    friction torque constant over the cycle is subtracted.

    Calibration: the heat released per cylinder and cycle, Q(omega, throttle), is solved so that
    the cycle-mean torque equals the mean map at every speed and throttle (the pressure is linear
    in Q and in the intake pressure, so this is algebraic); the friction torque is the one that
    makes the motored cycle (Q = 0, zero throttle) give the map's zero-throttle torque. So both
    models have the same mean torque everywhere, in particular 326 Nm at the paper's operating
    point (182 rad/s, 50 % throttle, Section 5.1).

    Inertia terms, to avoid double counting with J_e = 0.4 kg m^2 of the engine DOF: the torque
    includes the gas torque and the oscillating inertia torque of the reciprocating masses at the
    current speed, -m_rec s'' s' omega^2 (zero mean over a cycle). It excludes every rotating
    inertia (crank, flywheel side, the rotating part of the conrods: they are in J_e) and the
    omega-dot term of the reciprocating masses, -m_rec s'^2 omega_dot, whose cycle mean
    (n m_rec r^2 (1/2 + 1/(8 lambda^2)), about 0.004 kg m^2 here) is taken as part of J_e.

Crank angle convention: 0 is the firing TDC of cylinder 1, the angle runs over one cycle
[0, 4 pi); callers pass the engine DOF angle unwrapped and it is wrapped here.

ROS-free; numpy is used only when a model is built and in the validation helpers. ``step`` does
scalar ``math``/``bisect`` work on precomputed Python lists.

    .venv/bin/python -m dct_sim.physics.engine --report     # validation numbers (docs/ENGINE.md)
"""
from __future__ import annotations

import bisect
import dataclasses
import math
from typing import Sequence

import numpy as np

from dct_sim.physics.jit import kernel
from dct_sim.schema import spec

FOUR_PI = 4.0 * math.pi
MODEL_MEAN = 0          # EngineOutput.msg MODEL_MEAN
MODEL_HARMONIC = 1      # EngineOutput.msg MODEL_HARMONIC
MODEL_CODES = {"mean": MODEL_MEAN, "harmonic": MODEL_HARMONIC}
_RK4_SUBSTEPS = 4       # per table step when integrating the cylinder pressure


# --------------------------------------------------------------------------- parameters

def _strictly_increasing(values: Sequence[float]) -> bool:
    return all(b > a for a, b in zip(values, values[1:]))


@dataclasses.dataclass(frozen=True)
class MeanMapParams:
    """Fig. 5 (a): brake torque table, one row per throttle, one column per speed."""
    speed_grid_rad_s: tuple[float, ...] = spec("rad/s", positive=True, min_length=2,
                                               doc="engine speeds, strictly increasing")
    throttle_grid: tuple[float, ...] = spec("1", minimum=0.0, maximum=1.0, min_length=2,
                                            doc="throttle openings, strictly increasing, 0 .. 1")
    torque_nm: tuple[tuple[float, ...], ...] = spec("Nm", min_length=2,
                                                    doc="torque_nm[i][j] at throttle i, speed j")

    def validate(self):
        if not _strictly_increasing(self.speed_grid_rad_s):
            return ("speed_grid_rad_s", list(self.speed_grid_rad_s), "strictly increasing speeds")
        if not _strictly_increasing(self.throttle_grid):
            return ("throttle_grid", list(self.throttle_grid), "strictly increasing throttles")
        if self.throttle_grid[0] != 0.0 or self.throttle_grid[-1] != 1.0:
            return ("throttle_grid", list(self.throttle_grid), "a grid from 0 to 1")
        if len(self.torque_nm) != len(self.throttle_grid):
            return ("torque_nm", f"<{len(self.torque_nm)} rows>",
                    f"one row per throttle_grid entry ({len(self.throttle_grid)})")
        for i, row in enumerate(self.torque_nm):
            if len(row) != len(self.speed_grid_rad_s):
                return (f"torque_nm[{i}]", list(row),
                        f"one value per speed_grid_rad_s entry ({len(self.speed_grid_rad_s)})")
        for i in range(1, len(self.torque_nm)):
            for j, (lo, hi) in enumerate(zip(self.torque_nm[i - 1], self.torque_nm[i])):
                if hi < lo:
                    return (f"torque_nm[{i}][{j}]", hi,
                            f"a torque >= the one at the lower throttle ({lo} Nm)")
        return None


@dataclasses.dataclass(frozen=True)
class HarmonicParams:
    """Fig. 5 (b): in-line four-stroke engine geometry and cylinder pressure model."""
    firing_order: tuple[int, ...] = spec(minimum=1, min_length=1,
                                         doc="cylinder numbers in firing order; n = its length")
    bore_m: float = spec("m", positive=True)
    stroke_m: float = spec("m", positive=True)
    conrod_length_m: float = spec("m", positive=True, doc="big-end to small-end centres")
    compression_ratio: float = spec("1", minimum=1.5, maximum=30.0)
    reciprocating_mass_kg: float = spec("kg", nonnegative=True,
                                        doc="per cylinder: piston, pin, rings, small-end share")
    rotating_mass_kg: float = spec("kg", nonnegative=True,
                                   doc="per cylinder at the crank pin: conrod big-end share; "
                                       "its inertia is in J_e, reported only")
    crankcase_pressure_pa: float = spec("Pa", nonnegative=True, doc="under the pistons")
    intake_pressure_zero_throttle_pa: float = spec("Pa", positive=True,
                                                   doc="cylinder pressure at IVC, throttle 0")
    intake_pressure_full_throttle_pa: float = spec("Pa", positive=True,
                                                   doc="cylinder pressure at IVC, throttle 1 "
                                                       "(linear in between)")
    exhaust_to_intake_pressure_ratio: float = spec("1", positive=True,
                                                   doc="exhaust stroke / intake stroke pressure")
    polytropic_exponent: float = spec("1", minimum=1.0, maximum=1.67,
                                      doc="compression and expansion")
    combustion_start_deg: float = spec("deg", minimum=-60.0, maximum=30.0,
                                       doc="start of heat release, relative to firing TDC")
    combustion_duration_deg: float = spec("deg", positive=True)
    wiebe_efficiency: float = spec("1", positive=True, doc="Wiebe a: 1 - exp(-a) burnt at end")
    wiebe_form: float = spec("1", nonnegative=True, doc="Wiebe m")
    table_step_deg: float = spec("deg", positive=True, maximum=1.0,
                                 doc="crank-angle step of the precomputed torque tables")

    def validate(self):
        n = len(self.firing_order)
        if sorted(self.firing_order) != list(range(1, n + 1)):
            return ("firing_order", list(self.firing_order),
                    f"each cylinder number 1..{n} exactly once")
        if not self.conrod_length_m > 0.5 * self.stroke_m:
            return ("conrod_length_m", self.conrod_length_m,
                    f"longer than the crank radius ({0.5 * self.stroke_m} m)")
        end = self.combustion_start_deg + self.combustion_duration_deg
        if end > 180.0:
            return ("combustion_duration_deg", self.combustion_duration_deg,
                    f"heat release ending by exhaust opening at BDC (180 deg), not {end} deg")
        steps = 720.0 / self.table_step_deg
        if abs(steps - round(steps)) > 1e-9 or round(steps) % n:
            return ("table_step_deg", self.table_step_deg,
                    f"a step dividing 720/{n} deg into whole steps")
        return None


@dataclasses.dataclass(frozen=True)
class CalibrationParams:
    """The operating point at which the engine must give the paper's mean torque."""
    speed_rad_s: float = spec("rad/s", positive=True, doc="Section 5.1: 182 rad/s")
    throttle: float = spec("1", minimum=0.0, maximum=1.0, doc="Section 5.1: 50 %")
    mean_torque_nm: float = spec("Nm", doc="Section 3.4: 326 Nm")
    tolerance: float = spec("1", positive=True, maximum=0.1, doc="relative")


@dataclasses.dataclass(frozen=True)
class EngineParams:
    """Section ``engine`` of the configuration (``config/engine.yaml``)."""
    mean_map: MeanMapParams
    harmonic: HarmonicParams
    calibration: CalibrationParams

    def validate(self):
        cal = self.calibration
        value = MeanMap(self.mean_map).torque(cal.speed_rad_s, cal.throttle)
        if abs(value - cal.mean_torque_nm) > cal.tolerance * abs(cal.mean_torque_nm):
            return ("mean_map.torque_nm", f"<{value:g} Nm at {cal.speed_rad_s:g} rad/s, "
                    f"throttle {cal.throttle:g}>",
                    f"{cal.mean_torque_nm:g} Nm within {cal.tolerance:.1%} (calibration)")
        return None


# --------------------------------------------------------------------------- records

@dataclasses.dataclass(frozen=True, slots=True)
class EngineState:
    """Both models are algebraic: no state."""


@dataclasses.dataclass(frozen=True, slots=True)
class EngineInputs:
    speed_rad_s: float          # engine DOF speed at t_k
    crank_angle_rad: float      # engine DOF angle at t_k, unwrapped (0 = cylinder 1 firing TDC)
    throttle: float             # 0..1


@dataclasses.dataclass(frozen=True, slots=True)
class EngineOutputs:
    torque_nm: float            # at t_k; held over [t_k, t_k+1) when the table is empty
    crank_angle_rad: float      # wrapped to [0, 4 pi)
    speed_rad_s: float
    throttle: float
    model: int                  # MODEL_MEAN | MODEL_HARMONIC (EngineOutput.msg)
    # multi-rate exchange: torque_nm over crank angle for the exchange step ahead (EngineOutput.msg)
    table_crank_angle_start_rad: float = 0.0  # angle of table_torque_nm[0]: crank_angle_rad's
                                              # coordinate continued without wrapping
    table_crank_angle_step_rad: float = 0.0   # table spacing (> 0 when the table is not empty)
    table_torque_nm: tuple = ()               # empty: the torque does not depend on crank angle


#: the crank-angle table covers the angle the step would cover at the speed of t_k, this much
#: more (relative), and TABLE_MARGIN_STEPS table steps more at either end
TABLE_SPEED_MARGIN = 0.5
TABLE_MARGIN_STEPS = 2


@kernel("f8(f8, f8, f8[::1], f8)")
def interpolate(start, step, table, x):
    """Linear interpolation of the array ``table`` (values at start + i*step) at ``x``, clamped
    to its ends (compiled: the plant's sub-step loop calls it)."""
    n = table.shape[0]
    if n == 1 or step <= 0.0:
        return table[0]
    u = (x - start) / step
    if u <= 0.0:
        return table[0]
    if u >= n - 1:
        return table[n - 1]
    i = int(u)
    f = u - i
    return table[i] + f * (table[i + 1] - table[i])


def interpolate_table(start: float, step: float, table, x: float) -> float:
    """Linear interpolation of ``table`` (values at start + i*step) at ``x``, clamped to its
    ends. Shared by the plant for the engine torque (x = crank angle) and the piston force
    (x = time in the step)."""
    return float(interpolate(float(start), float(step), np.asarray(table, dtype=np.float64), float(x)))


def wrap_crank_angle(angle_rad: float) -> float:
    """Angle in [0, 4 pi): one four-stroke cycle."""
    a = angle_rad % FOUR_PI
    return 0.0 if a >= FOUR_PI else a      # -1e-17 % 4 pi rounds to 4 pi


# --------------------------------------------------------------------------- mean map

class MeanMap:
    """Bilinear interpolation in a speed x throttle table, clamped to the grid."""

    def __init__(self, p: MeanMapParams):
        self.speeds = [float(v) for v in p.speed_grid_rad_s]
        self.throttles = [float(v) for v in p.throttle_grid]
        self.table = [[float(v) for v in row] for row in p.torque_nm]

    @staticmethod
    def _locate(grid: list, x: float) -> tuple[int, float]:
        if x <= grid[0]:
            return 0, 0.0
        if x >= grid[-1]:
            return len(grid) - 2, 1.0
        j = bisect.bisect_right(grid, x) - 1
        return j, (x - grid[j]) / (grid[j + 1] - grid[j])

    def speed_weights(self, speed_rad_s: float) -> tuple[int, float]:
        return self._locate(self.speeds, speed_rad_s)

    def torque_at(self, j: int, fs: float, throttle: float) -> float:
        """Torque at a located speed (``speed_weights``) and a throttle."""
        i, ft = self._locate(self.throttles, throttle)
        lo, hi = self.table[i], self.table[i + 1]
        t_lo = lo[j] + fs * (lo[j + 1] - lo[j])
        t_hi = hi[j] + fs * (hi[j + 1] - hi[j])
        return t_lo + ft * (t_hi - t_lo)

    def torque(self, speed_rad_s: float, throttle: float) -> float:
        j, fs = self._locate(self.speeds, speed_rad_s)
        return self.torque_at(j, fs, throttle)


class MeanTorqueEngine:
    """Fig. 5 (a): mean torque from the map; varies with speed at constant throttle."""
    model = MODEL_MEAN

    def __init__(self, params: EngineParams):
        self.params = params
        self.map = MeanMap(params.mean_map)

    def initial(self) -> EngineState:
        return EngineState()

    def torque(self, speed_rad_s: float, crank_angle_rad: float, throttle: float) -> float:
        return self.map.torque(speed_rad_s, throttle)

    def step(self, state: EngineState, inputs: EngineInputs, dt: float
             ) -> tuple[EngineState, EngineOutputs]:
        torque = self.map.torque(inputs.speed_rad_s, inputs.throttle)
        return state, EngineOutputs(torque, wrap_crank_angle(inputs.crank_angle_rad),
                                    inputs.speed_rad_s, inputs.throttle, MODEL_MEAN)


# --------------------------------------------------------------------------- harmonic

class SliderCrank:
    """Piston kinematics: s(theta) from TDC and its first two derivatives in theta."""

    def __init__(self, stroke_m: float, conrod_length_m: float):
        self.r = 0.5 * stroke_m
        self.l = conrod_length_m

    def s(self, th):
        r, l = self.r, self.l
        return r * (1.0 - np.cos(th)) + l - np.sqrt(l * l - (r * np.sin(th)) ** 2)

    def ds(self, th):
        r, lam = self.r, self.l / self.r
        sn = np.sin(th)
        return r * (sn + np.sin(2.0 * th) / (2.0 * np.sqrt(lam * lam - sn * sn)))

    def d2s(self, th):
        r, lam = self.r, self.l / self.r
        sn, cs = np.sin(th), np.cos(th)
        root = np.sqrt(lam * lam - sn * sn)
        return r * (cs + np.cos(2.0 * th) / root + (sn * cs) ** 2 / root ** 3)


@kernel
def wiebe_rate(combustion_start_deg, combustion_duration_deg, efficiency, form, alpha_deg):
    """d x_b / d theta (per rad) at crank angle ``alpha_deg`` after firing TDC (may be < 0)."""
    y = (alpha_deg - combustion_start_deg) / combustion_duration_deg
    if y <= 0.0 or y >= 1.0:        # released: 1 - exp(-a) of Q, the rest never
        return 0.0
    a, m = efficiency, form
    return (a * (m + 1.0) * y ** m * math.exp(-a * y ** (m + 1.0))
            / math.radians(combustion_duration_deg))


@kernel("void(f8, f8, f8, f8, f8, f8[::1], i8, i8, f8, i8, f8[::1], f8[::1])")
def _closed_cycle(r, l, area, v_c, n, wiebe, k0, k1, step_deg, n_sub, p_m, p_q):
    """The closed part of one cylinder's cycle (IVC at table index k0 to EVO at k1), RK4 with
    ``n_sub`` steps per table step, into ``p_m`` (unit intake pressure) and ``p_q`` (unit heat);
    ``wiebe``: (combustion start deg, duration deg, efficiency, form)."""
    lam = l / r
    n_steps = p_m.shape[0]
    h = math.radians(step_deg) / n_sub
    pm, pq = 1.0, 0.0
    th = math.radians(540.0)
    for k in range(k0, k1 + 1):
        p_m[k % n_steps], p_q[k % n_steps] = pm, pq
        if k == k1:
            break
        for _ in range(n_sub):
            a1m, a1q = _pressure_rates(r, l, lam, area, v_c, n, wiebe, th, pm, pq)
            a2m, a2q = _pressure_rates(r, l, lam, area, v_c, n, wiebe, th + h / 2,
                                       pm + h / 2 * a1m, pq + h / 2 * a1q)
            a3m, a3q = _pressure_rates(r, l, lam, area, v_c, n, wiebe, th + h / 2,
                                       pm + h / 2 * a2m, pq + h / 2 * a2q)
            a4m, a4q = _pressure_rates(r, l, lam, area, v_c, n, wiebe, th + h, pm + h * a3m,
                                       pq + h * a3q)
            pm += h / 6 * (a1m + 2 * a2m + 2 * a3m + a4m)
            pq += h / 6 * (a1q + 2 * a2q + 2 * a3q + a4q)
            th += h


@kernel
def _pressure_rates(r, l, lam, area, v_c, n, wiebe, th, pm, pq):
    """d/dtheta of the unit pressures: polytropic compression/expansion plus heat release."""
    sn = math.sin(th)
    vol = v_c + area * (r * (1.0 - math.cos(th)) + l - math.sqrt(l ** 2.0 - (r * sn) ** 2.0))
    dvol = area * r * (sn + math.sin(2.0 * th) / (2.0 * math.sqrt(lam * lam - sn * sn)))
    k = -n * dvol / vol
    src = (n - 1.0) / vol * wiebe_rate(wiebe[0], wiebe[1], wiebe[2], wiebe[3],
                                       math.degrees(th) - 720.0)
    return k * pm, k * pq + src


def _unit_pressures(params: HarmonicParams, step_deg: float, n_steps: int):
    """Pressure of one cylinder over its cycle for a unit intake pressure (Q = 0) and for a unit
    heat release (1 J, zero intake pressure): two arrays at theta_k = k step, k < n_steps."""
    geo = SliderCrank(params.stroke_m, params.conrod_length_m)
    area = math.pi * params.bore_m ** 2 / 4.0
    v_d = area * params.stroke_m
    v_c = v_d / (params.compression_ratio - 1.0)
    p_m = np.empty(n_steps)
    p_q = np.empty(n_steps)
    # open strokes: exhaust (180, 360] deg, intake (360, 540) deg; heat release absent
    for k in range(n_steps):
        deg = k * step_deg
        if 180.0 < deg <= 360.0:
            p_m[k], p_q[k] = params.exhaust_to_intake_pressure_ratio, 0.0
        elif 360.0 < deg < 540.0:
            p_m[k], p_q[k] = 1.0, 0.0
    # closed part: IVC at 540 deg (BDC) through firing TDC (720 = 0) to EVO at 900 = 180 deg
    wiebe = np.array((params.combustion_start_deg, params.combustion_duration_deg,
                      params.wiebe_efficiency, params.wiebe_form), dtype=np.float64)
    _closed_cycle(geo.r, geo.l, area, v_c, float(params.polytropic_exponent), wiebe,
                  round(540.0 / step_deg), round(900.0 / step_deg), float(step_deg),
                  _RK4_SUBSTEPS, p_m, p_q)
    return p_m, p_q


@kernel("f8(f8[:, ::1], f8, f8, f8, f8, f8)")
def _torque_at(rows, x, p_ivc, q, speed_rad_s, friction):
    """The harmonic torque at table coordinate x (crank angle / table step, wrapped), linear
    between the nodes of ``rows`` (motored, heat, base, inertia)."""
    n = rows.shape[1]
    k = int(x)
    if k >= n:
        k = n - 1
    f = x - k
    k1 = k + 1 if k + 1 < n else 0
    m = rows[0, k] + f * (rows[0, k1] - rows[0, k])
    h = rows[1, k] + f * (rows[1, k1] - rows[1, k])
    b = rows[2, k] + f * (rows[2, k1] - rows[2, k])
    i = rows[3, k] + f * (rows[3, k1] - rows[3, k])
    return p_ivc * m + q * h + b + speed_rad_s * speed_rad_s * i - friction


@kernel("f8[::1](f8[:, ::1], i8, i8, f8, f8, f8, f8)")
def _torque_at_nodes(rows, k0, k1, p_ivc, q, speed_rad_s, friction):
    """The harmonic torque at the table nodes k0..k1 (continued periodically)."""
    n = rows.shape[1]
    w2 = speed_rad_s * speed_rad_s
    out = np.empty(k1 - k0 + 1)
    for j in range(k1 - k0 + 1):
        i = (k0 + j) % n
        out[j] = p_ivc * rows[0, i] + q * rows[1, i] + rows[2, i] + w2 * rows[3, i] - friction
    return out


class HarmonicEngine:
    """Fig. 5 (b): crank-angle resolved torque of the in-line four-stroke engine.

    ``torque(omega, theta, u) = p_ivc(u) Tm(theta) + Q(omega, u) Tq(theta) - p_cc Tcc(theta)
    + omega^2 Ti(theta) - T_f(omega)``, with the four engine tables (sums over cylinders)
    precomputed on a uniform crank-angle grid and interpolated linearly.
    """
    model = MODEL_HARMONIC

    def __init__(self, params: EngineParams):
        self.params = params
        hp = params.harmonic
        self.map = MeanMap(params.mean_map)
        self.n_cyl = len(hp.firing_order)
        self.n_steps = round(720.0 / hp.table_step_deg)
        self.step_rad = FOUR_PI / self.n_steps
        self.theta = np.arange(self.n_steps) * self.step_rad
        geo = SliderCrank(hp.stroke_m, hp.conrod_length_m)
        self.geometry = geo
        self.piston_area_m2 = math.pi * hp.bore_m ** 2 / 4.0
        self.displacement_m3 = self.piston_area_m2 * hp.stroke_m * self.n_cyl
        self.unit_pressure_motored, self.unit_pressure_heat = _unit_pressures(
            hp, hp.table_step_deg, self.n_steps)
        ds, d2s = geo.ds(self.theta), geo.d2s(self.theta)
        a = self.piston_area_m2
        one_cyl = {
            "m": a * self.unit_pressure_motored * ds,       # Nm per Pa of intake pressure
            "q": a * self.unit_pressure_heat * ds,          # Nm per J of heat release
            "cc": a * ds,                                   # Nm per Pa of crankcase pressure
            "i": -hp.reciprocating_mass_kg * d2s * ds,      # Nm per (rad/s)^2
        }
        # cylinder firing k-th fires k*720/n deg after cylinder 1: T(theta) = sum tau(theta - phi)
        shift = self.n_steps // self.n_cyl
        self.cylinder_phase_rad = {cyl: k * shift * self.step_rad
                                   for k, cyl in enumerate(hp.firing_order)}
        tables = {key: sum(np.roll(tau, k * shift) for k in range(self.n_cyl))
                  for key, tau in one_cyl.items()}
        self.tables = tables
        # cycle means of the piecewise-linear periodic tables are the node means
        self.mean_motored = float(np.mean(tables["m"]))     # pumping work, Nm/Pa
        self.mean_heat = float(np.mean(tables["q"]))        # Nm/J
        self.p0 = hp.intake_pressure_zero_throttle_pa
        self.dp = hp.intake_pressure_full_throttle_pa - self.p0
        self.p_cc = hp.crankcase_pressure_pa
        if not self.mean_heat > 0.0:
            raise ValueError("harmonic engine: heat release gives no mean torque (check "
                             "combustion_start_deg and geometry)")
        # per-node heat release, checked >= 0 (bilinear in each cell, so then >= 0 everywhere)
        for j, w in enumerate(self.map.speeds):
            for u in self.map.throttles:
                if self.heat_release_j(w, u) < -1e-9:
                    raise ValueError(f"harmonic engine: the mean map at {w} rad/s, throttle {u} "
                                     "needs a negative heat release")
        # the kernels' operand: rows motored, heat, base (folds the crankcase term), inertia
        self._rows = np.ascontiguousarray(np.stack(
            [tables["m"], tables["q"], tables["cc"] * -self.p_cc, tables["i"]]), dtype=np.float64)
        self._inv_step = 1.0 / self.step_rad

    # --- calibration -------------------------------------------------------
    def intake_pressure_pa(self, throttle: float) -> float:
        u = min(max(throttle, 0.0), 1.0)
        return self.p0 + self.dp * u

    def friction_torque_nm(self, speed_rad_s: float) -> float:
        """Constant over the cycle: motored mean at zero throttle minus the map's zero-throttle
        torque."""
        return self.p0 * self.mean_motored - self.map.torque(speed_rad_s, 0.0)

    def heat_release_j(self, speed_rad_s: float, throttle: float) -> float:
        """Heat released per cylinder and cycle so that the cycle mean equals the mean map."""
        j, fs = self.map.speed_weights(speed_rad_s)
        return self._heat(j, fs, throttle)

    def _heat(self, j: int, fs: float, throttle: float) -> float:
        t_u = self.map.torque_at(j, fs, throttle)
        t_0 = self.map.torque_at(j, fs, 0.0)
        u = min(max(throttle, 0.0), 1.0)
        return (t_u - t_0 - self.dp * u * self.mean_motored) / self.mean_heat

    # --- torque ------------------------------------------------------------
    def _operating_point(self, speed_rad_s: float, throttle: float) -> tuple[float, float, float]:
        """(intake pressure at IVC, heat-release scale, friction torque) at a speed and throttle:
        the terms of the torque that do not depend on the crank angle."""
        j, fs = self.map.speed_weights(speed_rad_s)
        t_u = self.map.torque_at(j, fs, throttle)
        t_0 = self.map.torque_at(j, fs, 0.0)
        u = 0.0 if throttle < 0.0 else 1.0 if throttle > 1.0 else throttle
        p_ivc = self.p0 + self.dp * u
        q = (t_u - t_0 - self.dp * u * self.mean_motored) / self.mean_heat
        return p_ivc, q, self.p0 * self.mean_motored - t_0

    def torque(self, speed_rad_s: float, crank_angle_rad: float, throttle: float) -> float:
        p_ivc, q, friction = self._operating_point(speed_rad_s, throttle)
        return _torque_at(self._rows, wrap_crank_angle(crank_angle_rad) * self._inv_step,
                          float(p_ivc), float(q), float(speed_rad_s), float(friction))

    def torque_array(self, speed_rad_s: float, theta_rad, throttle: float) -> np.ndarray:
        """Vectorised ``torque`` at constant speed and throttle over angles ``theta_rad``."""
        th = np.mod(np.asarray(theta_rad, dtype=float), FOUR_PI)
        grid = np.append(self.theta, FOUR_PI)

        def interp(table):
            return np.interp(th, grid, np.append(table, table[0]))
        p_ivc = self.intake_pressure_pa(throttle)
        q = self.heat_release_j(speed_rad_s, throttle)
        return (p_ivc * interp(self.tables["m"]) + q * interp(self.tables["q"])
                - self.p_cc * interp(self.tables["cc"])
                + speed_rad_s ** 2 * interp(self.tables["i"])
                - self.friction_torque_nm(speed_rad_s))

    def cylinder_pressure_pa(self, speed_rad_s: float, throttle: float) -> np.ndarray:
        """Cylinder 1 pressure at the table angles (0 = its firing TDC)."""
        return (self.intake_pressure_pa(throttle) * self.unit_pressure_motored
                + self.heat_release_j(speed_rad_s, throttle) * self.unit_pressure_heat)

    def initial(self) -> EngineState:
        return EngineState()

    def step(self, state: EngineState, inputs: EngineInputs, dt: float
             ) -> tuple[EngineState, EngineOutputs]:
        """Torque at t_k and, for dt > 0, its table over the crank angle of [t_k, t_k + dt]
        (:meth:`torque_table`)."""
        torque = self.torque(inputs.speed_rad_s, inputs.crank_angle_rad, inputs.throttle)
        theta = wrap_crank_angle(inputs.crank_angle_rad)
        start, step, table = self.torque_table(inputs.speed_rad_s, theta, inputs.throttle, dt)
        return state, EngineOutputs(torque, theta, inputs.speed_rad_s, inputs.throttle,
                                    MODEL_HARMONIC, start, step, table)

    def torque_table(self, speed_rad_s: float, crank_angle_rad: float, throttle: float,
                     dt: float) -> tuple[float, float, tuple]:
        """``(start, step, torques)``: the torque at speed ``speed_rad_s`` and ``throttle`` at
        crank angles start + i*step covering the angle the engine turns through in ``dt`` from
        ``crank_angle_rad`` (TABLE_SPEED_MARGIN more, TABLE_MARGIN_STEPS steps either side).
        The step is the engine's own table step and the points are its grid nodes (continued
        without wrapping from ``crank_angle_rad``), so linear interpolation in the table is the
        model's own torque at that speed. ``dt <= 0``: an empty table."""
        if not dt > 0.0:
            return 0.0, 0.0, ()
        turn = speed_rad_s * dt * (1.0 + TABLE_SPEED_MARGIN)
        lo = crank_angle_rad + min(turn, 0.0)
        hi = crank_angle_rad + max(turn, 0.0)
        k0 = math.floor(lo * self._inv_step) - TABLE_MARGIN_STEPS
        k1 = math.ceil(hi * self._inv_step) + TABLE_MARGIN_STEPS
        # torque() at the grid nodes, with the speed and throttle terms evaluated once
        p_ivc, q, friction = self._operating_point(speed_rad_s, throttle)
        table = _torque_at_nodes(self._rows, k0, k1, float(p_ivc), float(q), float(speed_rad_s),
                                 float(friction))
        return k0 * self.step_rad, self.step_rad, tuple(table.tolist())


def make_engine(params: EngineParams, model: str) -> MeanTorqueEngine | HarmonicEngine:
    """``model`` is ``"mean"`` (Fig. 5 a) or ``"harmonic"`` (Fig. 5 b)."""
    if model == "mean":
        return MeanTorqueEngine(params)
    if model == "harmonic":
        return HarmonicEngine(params)
    raise ValueError(f"engine model {model!r}: expected 'mean' or 'harmonic'")


# --------------------------------------------------------------------------- validation helpers

def harmonic_torque_cycle(params: EngineParams, speed_rad_s: float, throttle: float,
                          points: int = 1440, engine: HarmonicEngine | None = None
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Harmonic torque at constant speed and throttle over one 720 deg cycle:
    ``(theta_rad, torque_nm)`` at ``points`` equally spaced angles in [0, 4 pi)."""
    engine = engine or HarmonicEngine(params)
    theta = np.arange(points) * (FOUR_PI / points)
    return theta, engine.torque_array(speed_rad_s, theta, throttle)


def cycle_mean_torque(params: EngineParams, speed_rad_s: float, throttle: float,
                      model: str = "harmonic", points: int = 7200) -> float:
    """Mean torque over one cycle by sampling the model's own ``torque``."""
    engine = make_engine(params, model)
    theta = np.arange(points) * (FOUR_PI / points)
    return float(np.mean([engine.torque(speed_rad_s, t, throttle) for t in theta]))


def order_spectrum(params: EngineParams, speed_rad_s: float, throttle: float,
                   points: int = 2880, engine: HarmonicEngine | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Amplitudes (Nm, single-sided) of the engine orders of the harmonic torque.

    Order k means k oscillations per crankshaft revolution; the 720 deg cycle gives orders in
    steps of 0.5. Entry 0 is the mean torque."""
    _, torque = harmonic_torque_cycle(params, speed_rad_s, throttle, points, engine)
    c = np.fft.rfft(torque) / points
    amp = np.abs(c) * 2.0
    amp[0] = abs(c[0].real)
    return np.arange(len(c)) * 0.5, amp


def dominant_order(params: EngineParams, speed_rad_s: float, throttle: float,
                   engine: HarmonicEngine | None = None) -> float:
    """Engine order with the largest oscillating amplitude (2 for an in-line four-stroke four)."""
    orders, amp = order_spectrum(params, speed_rad_s, throttle, engine=engine)
    return float(orders[1 + int(np.argmax(amp[1:]))])


def firing_order_number(params: EngineParams) -> float:
    """Firing frequency in engine orders: n cylinders / 2 for a four-stroke."""
    return len(params.harmonic.firing_order) / 2.0


def order_frequency_hz(order: float, speed_rad_s: float) -> float:
    return order * speed_rad_s / (2.0 * math.pi)


def report(params: EngineParams) -> str:
    """The validation numbers quoted in docs/ENGINE.md."""
    cal = params.calibration
    w, u = cal.speed_rad_s, cal.throttle
    eng = HarmonicEngine(params)
    hp = params.harmonic
    _, torque = harmonic_torque_cycle(params, w, u, engine=eng)
    orders, amp = order_spectrum(params, w, u, engine=eng)
    p = eng.cylinder_pressure_pa(w, u)
    q = eng.heat_release_j(w, u)
    r, lam = eng.geometry.r, eng.geometry.l / eng.geometry.r
    n = eng.n_cyl
    rec_inertia = n * hp.reciprocating_mass_kg * r * r * (0.5 + 1.0 / (8.0 * lam * lam))
    rot_inertia = n * hp.rotating_mass_kg * r * r
    gas_i = np.argmax(p)
    dom = dominant_order(params, w, u, engine=eng)
    mean = cycle_mean_torque(params, w, u)
    lines = [
        f"operating point: {w:g} rad/s ({w * 30 / math.pi:.0f} rpm), throttle {u:g}",
        f"geometry: {n} cylinders, bore {hp.bore_m * 1e3:g} mm, stroke {hp.stroke_m * 1e3:g} mm,"
        f" conrod {hp.conrod_length_m * 1e3:g} mm (lambda = l/r = {lam:.3f}),"
        f" displacement {eng.displacement_m3 * 1e6:.0f} cm3, compression ratio"
        f" {hp.compression_ratio:g}, firing order {'-'.join(map(str, hp.firing_order))}",
        f"mean map torque: {MeanMap(params.mean_map).torque(w, u):.3f} Nm",
        f"harmonic cycle mean (7200-point sampling of step torque): {mean:.3f} Nm"
        f" ({(mean - cal.mean_torque_nm) / cal.mean_torque_nm:+.1e} relative to"
        f" {cal.mean_torque_nm:g} Nm)",
        f"harmonic min / max / peak-to-peak: {torque.min():.1f} / {torque.max():.1f} / "
        f"{torque.max() - torque.min():.1f} Nm",
        f"BMEP at the operating point: {4 * math.pi * np.mean(torque) / eng.displacement_m3 / 1e5:.1f} bar",
        f"intake (IVC) pressure: {eng.intake_pressure_pa(u) / 1e5:.2f} bar,"
        f" heat release per cylinder and cycle: {q:.0f} J"
        f" (= {q / 42.8e6 * 1e6:.1f} mg diesel at 42.8 MJ/kg),"
        f" friction torque: {eng.friction_torque_nm(w):.1f} Nm",
        f"peak cylinder pressure: {p[gas_i] / 1e5:.1f} bar at "
        f"{math.degrees(eng.theta[gas_i]) % 720:.1f} deg after firing TDC"
        f" (motored peak {eng.intake_pressure_pa(u) * eng.unit_pressure_motored.max() / 1e5:.1f} bar)",
        f"reciprocating inertia torque amplitude (order 2): "
        f"{amp_of(orders, order_spectrum_inertia(eng, w), 2.0):.1f} Nm",
        "order amplitudes (Nm): " + ", ".join(
            f"{o:g}: {a:.1f}" for o, a in zip(orders[1:], amp[1:]) if o % 2.0 == 0 and o <= 12)
        + f"; largest other order (not a multiple of 2): "
          f"{max(a for o, a in zip(orders[1:], amp[1:]) if o % 2.0):.1e} Nm",
        f"dominant order: {dom:g} (firing order number n/2 = {firing_order_number(params):g}),"
        f" {order_frequency_hz(dom, w):.2f} Hz at {w:g} rad/s",
        f"inertia not in the torque (part of J_e = 0.4 kg m2): reciprocating mean"
        f" {rec_inertia:.4f} kg m2, rotating conrod share {rot_inertia:.4f} kg m2",
    ]
    return "\n".join(lines)


def order_spectrum_inertia(engine: HarmonicEngine, speed_rad_s: float) -> np.ndarray:
    """Order amplitudes of the reciprocating inertia torque alone at ``speed_rad_s``."""
    t = speed_rad_s ** 2 * engine.tables["i"]
    c = np.fft.rfft(t) / len(t)
    return np.abs(c) * 2.0


def amp_of(orders: np.ndarray, amp: np.ndarray, order: float) -> float:
    return float(amp[int(round(order * 2))])


def _default_config_path():
    import os
    from pathlib import Path
    env = os.environ.get("DCT_SIM_CONFIG_DIR")
    base = Path(env) if env else Path(__file__).resolve().parents[2] / "config"
    return base / "engine.yaml"


def load_params(path=None) -> EngineParams:
    """``config/engine.yaml`` (or ``path``) validated into EngineParams."""
    import yaml
    from dct_sim.schema import build
    path = path or _default_config_path()
    with open(path) as fh:
        return build(EngineParams, yaml.safe_load(fh), str(path))


def _main(argv=None) -> int:
    import argparse
    import sys
    from dct_sim.schema import ConfigError
    ap = argparse.ArgumentParser(prog="python -m dct_sim.physics.engine",
                                 description="engine model validation numbers and figure")
    ap.add_argument("--config", help="engine YAML (default: config/engine.yaml)")
    ap.add_argument("--report", action="store_true", help="print the validation numbers")
    ap.add_argument("--figure", metavar="PNG", help="write a Fig. 5-like figure")
    args = ap.parse_args(argv)
    try:
        params = load_params(args.config)
    except (ConfigError, OSError) as err:
        print(err, file=sys.stderr)
        return 2
    if args.report or not args.figure:
        print(report(params))
    if args.figure:
        _figure(params, args.figure)
    return 0


def _figure(params: EngineParams, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cal = params.calibration
    mm = MeanMap(params.mean_map)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    speeds = np.linspace(mm.speeds[0], mm.speeds[-1], 200)
    for u in mm.throttles:
        ax1.plot(speeds, [mm.torque(w, u) for w in speeds], label=f"{u:.0%}")
    ax1.plot([cal.speed_rad_s], [cal.mean_torque_nm], "ko")
    ax1.set(xlabel="engine speed (rad/s)", ylabel="torque (Nm)", title="(a) mean torque map")
    ax1.legend(title="throttle", fontsize=8)
    theta, torque = harmonic_torque_cycle(params, cal.speed_rad_s, cal.throttle)
    ax2.plot(np.degrees(theta), torque)
    ax2.axhline(float(np.mean(torque)), color="k", ls="--", lw=0.8)
    ax2.set(xlabel="crank angle (deg)", ylabel="torque (Nm)", xlim=(0, 720),
            title=f"(b) harmonic torque, {cal.speed_rad_s:g} rad/s, {cal.throttle:.0%} throttle")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    raise SystemExit(_main())
