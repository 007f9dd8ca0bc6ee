"""The DCT powertrain as a torsional lumped-mass model: J, C, K for 15 DOF (4th gear
freewheeling, synchroniser open) and 14 DOF (synchroniser locked). ROS-free, numpy only.

Equation of motion (the paper's eq. 8 with the usual sign convention):

    J theta'' + C theta' + K theta = T

Every angle/speed is in its element's own coordinate (no reflection to the engine): the
engine, flywheel, drum and gear1 turn at engine speed in 3rd gear; gear2 and sync2 at output
shaft 2 speed; final drive, propeller shaft, differential, hub and vehicle at wheel speed.
Ratios enter only through the spring and damper connection vectors, so K and C are built
from a list of two-terminal elements: element e with connection vector a_e (a_e[i] = c_i,
a_e[j] = -c_j) stores energy k_e (a_e . theta)^2 / 2 and dissipates c_e (a_e . theta')^2.

Topology and the parameter choices are explained in docs/POWERTRAIN.md.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from dct_sim.schema import spec

# ---- degrees of freedom (order fixed by dct_interfaces/msg/PlantState.msg) -------------------
DOF_NAMES_OPEN = ("engine", "flywheel", "clutch_drum", "gear1", "clutch2", "gear2", "sync2",
                  "final_drive", "shaft1", "shaft2", "shaft3", "shaft4", "differential", "hub",
                  "vehicle")
DOF_NAMES_CLOSED = DOF_NAMES_OPEN[:5] + ("gear2_sync2",) + DOF_NAMES_OPEN[7:]
N_OPEN, N_CLOSED = len(DOF_NAMES_OPEN), len(DOF_NAMES_CLOSED)

# open (15 DOF) indices
(ENGINE, FLYWHEEL, CLUTCH_DRUM, GEAR1, CLUTCH2, GEAR2, SYNC2, FINAL_DRIVE, SHAFT1, SHAFT2,
 SHAFT3, SHAFT4, DIFFERENTIAL, HUB, VEHICLE) = range(N_OPEN)
# closed (14 DOF) indices; the first five are the same as open
GEAR2_SYNC2 = 5
(FINAL_DRIVE_CLOSED, SHAFT1_CLOSED, SHAFT2_CLOSED, SHAFT3_CLOSED, SHAFT4_CLOSED,
 DIFFERENTIAL_CLOSED, HUB_CLOSED, VEHICLE_CLOSED) = range(6, N_CLOSED)


def dof_index(name: str, locked: bool = False) -> int:
    """Index of DOF ``name`` in the open (15) or closed (14) coordinates."""
    names = DOF_NAMES_CLOSED if locked else DOF_NAMES_OPEN
    if locked and name in ("gear2", "sync2"):
        name = "gear2_sync2"
    return names.index(name)


def dof_names(locked: bool) -> tuple:
    return DOF_NAMES_CLOSED if locked else DOF_NAMES_OPEN


# ---- parameters ------------------------------------------------------------------------------
def _p(unit: str, doc: str):
    return spec(unit, positive=True, doc=doc)


@dataclasses.dataclass(frozen=True)
class PowertrainParams:
    """Table 1 of the paper plus the ratios it does not give (config/powertrain.yaml)."""
    # inertias (Table 1)
    j_engine_kg_m2: float = _p("kg m^2", "J_e, engine")
    j_flywheel_kg_m2: float = _p("kg m^2", "J_F, flywheel")
    j_clutch_drum_kg_m2: float = _p("kg m^2", "J_CD, clutch drum (engine side of both clutches)")
    j_clutch_pack1_kg_m2: float = _p("kg m^2", "J_C1, clutch pack 1 (engaged: lumped with the drum)")
    j_gear1_kg_m2: float = _p("kg m^2", "J_G1, 3rd gear fixed on input shaft 1")
    j_pinion1_kg_m2: float = _p("kg m^2", "J_P1, 3rd-gear partner on output shaft 1")
    j_sync1_kg_m2: float = _p("kg m^2", "J_S1, synchroniser 1 (engaged) on output shaft 1")
    j_clutch_pack2_kg_m2: float = _p("kg m^2", "J_C2, clutch pack 2 (open) on input shaft 2")
    j_gear2_kg_m2: float = _p("kg m^2", "J_G2, 4th idler gear on output shaft 2")
    j_pinion2_kg_m2: float = _p("kg m^2", "J_P2, 4th-gear pinion fixed on input shaft 2")
    j_sync2_kg_m2: float = _p("kg m^2", "J_S2, synchroniser 2 hub + sleeve on output shaft 2")
    j_final_drive_pinion1_kg_m2: float = _p("kg m^2", "J_FD1, final-drive pinion of output shaft 1")
    j_final_drive_pinion2_kg_m2: float = _p("kg m^2", "J_FD2, final-drive pinion of output shaft 2")
    j_final_drive_ring_kg_m2: float = _p("kg m^2", "J_FD3, final-drive ring gear")
    j_propshaft_quarter_kg_m2: float = _p("kg m^2", "J_SH, one quarter of the propeller shaft")
    j_differential_kg_m2: float = _p("kg m^2", "J_DIFF, differential")
    j_hub_kg_m2: float = _p("kg m^2", "J_H, one hub (two are lumped)")
    j_wheel_vehicle_kg_m2: float = _p("kg m^2", "J_T, vehicle + tyre per driven wheel (two lumped)")
    j_vehicle_extra_kg_m2: float = spec("kg m^2", nonnegative=True,
                                        doc="J_V, extra vehicle inertia added to 2 J_T")
    # stiffnesses (Table 1), named by where they sit
    k_engine_flywheel_nm_rad: float = _p("N m/rad", "K_e, crankshaft: engine - flywheel")
    k_flywheel_drum_nm_rad: float = _p("N m/rad", "K_DM, flywheel - clutch drum")
    k_input_shaft1_nm_rad: float = _p("N m/rad", "K_C1, input shaft 1: drum - 3rd gear")
    k_output_shaft1_nm_rad: float = _p("N m/rad", "K_S1, output shaft 1: 3rd gear - FD pinion 1")
    k_input_shaft2_nm_rad: float = _p("N m/rad", "K_C2, input shaft 2: clutch pack 2 - 4th pinion")
    k_output_shaft2_nm_rad: float = _p("N m/rad", "K_S2, output shaft 2: sync2 - FD pinion 2")
    k_final_drive_propshaft_nm_rad: float = _p("N m/rad", "K_FD3, ring gear - propeller shaft")
    k_propshaft_nm_rad: float = _p("N m/rad", "K_SH, each of the other four propeller-shaft springs")
    k_axle_nm_rad: float = _p("N m/rad", "K_AX, one axle shaft (two in parallel)")
    k_tyre_nm_rad: float = _p("N m/rad", "K_T, one tyre (two in parallel)")
    # damping (Table 1); every one is a relative damper in parallel with a spring (or the drag)
    c_flywheel_nm_s_rad: float = _p("N m s/rad", "C_F, across flywheel - drum (K_DM)")
    c_wet_clutch_drag_nm_s_rad: float = _p("N m s/rad", "C_WC, open clutch 2: drum - clutch pack 2")
    c_gear1_nm_s_rad: float = _p("N m s/rad", "C_G1, across input shaft 1 (K_C1)")
    c_gear2_nm_s_rad: float = _p("N m s/rad", "C_G2, across input shaft 2 (K_C2)")
    c_final_drive1_nm_s_rad: float = _p("N m s/rad", "C_FD1, across output shaft 1 (K_S1)")
    c_final_drive2_nm_s_rad: float = _p("N m s/rad", "C_FD2, across output shaft 2 (K_S2)")
    c_differential_nm_s_rad: float = _p("N m s/rad", "C_DIFF, across the axles (differential - hub)")
    c_propshaft_nm_s_rad: float = _p("N m s/rad", "C_SH, across each propeller-shaft spring")
    c_tyre_nm_s_rad: float = _p("N m s/rad", "C_T, one tyre (two in parallel)")
    # ratios (not in the paper; fitted, see docs/POWERTRAIN.md)
    ratio_gear3: float = _p("1", "r3 = input shaft 1 speed / output shaft 1 speed")
    ratio_gear4: float = _p("1", "r4 = input shaft 2 speed / output shaft 2 speed when engaged")
    ratio_final_drive1: float = _p("1", "gamma_FD1 = output shaft 1 speed / ring gear speed")
    ratio_final_drive2: float = _p("1", "gamma_FD2 = output shaft 2 speed / ring gear speed")


# ---- ratios and rigid motion -------------------------------------------------------------------
def gamma1(p: PowertrainParams) -> float:
    """Output shaft 1 speed / input shaft 1 (gear1) speed = 1/r3."""
    return 1.0 / p.ratio_gear3


def gamma2(p: PowertrainParams) -> float:
    """4th pinion (= clutch pack 2) speed / 4th idler (gear2) speed = r4."""
    return p.ratio_gear4


def overall_ratio_gear3(p: PowertrainParams) -> float:
    """Engine speed / wheel speed in 3rd gear = r3 * gamma_FD1 (4.55 in the paper's scenario)."""
    return p.ratio_gear3 * p.ratio_final_drive1


def overall_ratio_gear4(p: PowertrainParams) -> float:
    """Engine speed / wheel speed once 4th gear is engaged through clutch 2 = r4 * gamma_FD2."""
    return p.ratio_gear4 * p.ratio_final_drive2


def rigid_speeds(p: PowertrainParams, wheel_speed_rad_s: float, locked: bool = False) -> np.ndarray:
    """Every DOF's speed when the drivetrain turns rigidly in 3rd gear at this wheel speed.

    Open: clutch pack 2 is dragged by the wet clutch to the drum speed, gear2 = clutch2 / r4
    (the target gear runs faster than the sleeve, Section 5.1), sync2 = gamma_FD2 * wheel.
    Closed: gear2_sync2 = gamma_FD2 * wheel and clutch2 = r4 * gamma_FD2 * wheel.
    """
    w = float(wheel_speed_rad_s)
    eng = overall_ratio_gear3(p) * w
    s2 = p.ratio_final_drive2 * w
    v = np.empty(N_OPEN)
    v[[ENGINE, FLYWHEEL, CLUTCH_DRUM, GEAR1]] = eng
    v[CLUTCH2] = eng
    v[GEAR2] = eng / gamma2(p)
    v[SYNC2] = s2
    v[FINAL_DRIVE:] = w
    if locked:
        v[GEAR2] = s2
        v[CLUTCH2] = gamma2(p) * s2
        return closed_from_open(v)
    return v


# ---- elements ----------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Element:
    """Two-terminal spring or damper on a_i theta_i - a_j theta_j (open coordinates)."""
    name: str
    i: int
    a_i: float
    j: int
    a_j: float
    value: float

    def vector(self, n: int = N_OPEN) -> np.ndarray:
        a = np.zeros(n)
        a[self.i] += self.a_i
        a[self.j] -= self.a_j
        return a


def springs(p: PowertrainParams) -> tuple[Element, ...]:
    g1, g2 = gamma1(p), gamma2(p)
    fd1, fd2 = p.ratio_final_drive1, p.ratio_final_drive2
    ksh = p.k_propshaft_nm_rad
    return (
        Element("engine-flywheel (K_e)", ENGINE, 1.0, FLYWHEEL, 1.0, p.k_engine_flywheel_nm_rad),
        Element("flywheel-drum (K_DM)", FLYWHEEL, 1.0, CLUTCH_DRUM, 1.0, p.k_flywheel_drum_nm_rad),
        Element("input shaft 1 (K_C1)", CLUTCH_DRUM, 1.0, GEAR1, 1.0, p.k_input_shaft1_nm_rad),
        Element("output shaft 1 (K_S1)", GEAR1, g1, FINAL_DRIVE, fd1, p.k_output_shaft1_nm_rad),
        Element("input shaft 2 (K_C2)", CLUTCH2, 1.0, GEAR2, g2, p.k_input_shaft2_nm_rad),
        Element("output shaft 2 (K_S2)", SYNC2, 1.0, FINAL_DRIVE, fd2, p.k_output_shaft2_nm_rad),
        Element("ring-propshaft (K_FD3)", FINAL_DRIVE, 1.0, SHAFT1, 1.0,
                p.k_final_drive_propshaft_nm_rad),
        Element("propshaft 1-2 (K_SH)", SHAFT1, 1.0, SHAFT2, 1.0, ksh),
        Element("propshaft 2-3 (K_SH)", SHAFT2, 1.0, SHAFT3, 1.0, ksh),
        Element("propshaft 3-4 (K_SH)", SHAFT3, 1.0, SHAFT4, 1.0, ksh),
        Element("propshaft 4-differential (K_SH)", SHAFT4, 1.0, DIFFERENTIAL, 1.0, ksh),
        Element("axles (2 K_AX)", DIFFERENTIAL, 1.0, HUB, 1.0, 2.0 * p.k_axle_nm_rad),
        Element("tyres (2 K_T)", HUB, 1.0, VEHICLE, 1.0, 2.0 * p.k_tyre_nm_rad),
    )


def dampers(p: PowertrainParams) -> tuple[Element, ...]:
    """Relative dampers: each in parallel with a spring, plus the open wet clutch's drag.
    None acts to ground, so the rigid-body modes stay undamped by K and C alike."""
    out = []
    c_of = {
        "flywheel-drum (K_DM)": ("C_F", p.c_flywheel_nm_s_rad),
        "input shaft 1 (K_C1)": ("C_G1", p.c_gear1_nm_s_rad),
        "output shaft 1 (K_S1)": ("C_FD1", p.c_final_drive1_nm_s_rad),
        "input shaft 2 (K_C2)": ("C_G2", p.c_gear2_nm_s_rad),
        "output shaft 2 (K_S2)": ("C_FD2", p.c_final_drive2_nm_s_rad),
        "axles (2 K_AX)": ("C_DIFF", p.c_differential_nm_s_rad),
        "tyres (2 K_T)": ("2 C_T", 2.0 * p.c_tyre_nm_s_rad),
    }
    for s in springs(p):
        if s.name in c_of:
            label, c = c_of[s.name]
        elif "K_SH" in s.name or "K_FD3" in s.name:
            label, c = "C_SH", p.c_propshaft_nm_s_rad
        else:
            continue
        out.append(dataclasses.replace(s, name=f"{label} across {s.name.split(' (')[0]}", value=c))
    out.append(Element("C_WC wet-clutch drag drum-clutch2", CLUTCH_DRUM, 1.0, CLUTCH2, 1.0,
                       p.c_wet_clutch_drag_nm_s_rad))
    return tuple(out)


def inertias_open(p: PowertrainParams) -> np.ndarray:
    g1, g2 = gamma1(p), gamma2(p)
    fd1, fd2 = p.ratio_final_drive1, p.ratio_final_drive2
    return np.array([
        p.j_engine_kg_m2,
        p.j_flywheel_kg_m2,
        p.j_clutch_drum_kg_m2 + p.j_clutch_pack1_kg_m2,
        p.j_gear1_kg_m2 + g1 ** 2 * (p.j_sync1_kg_m2 + p.j_pinion1_kg_m2),
        p.j_clutch_pack2_kg_m2,
        p.j_gear2_kg_m2 + g2 ** 2 * p.j_pinion2_kg_m2,
        p.j_sync2_kg_m2,
        fd1 ** 2 * p.j_final_drive_pinion1_kg_m2 + fd2 ** 2 * p.j_final_drive_pinion2_kg_m2
        + p.j_final_drive_ring_kg_m2,
        p.j_propshaft_quarter_kg_m2,
        p.j_propshaft_quarter_kg_m2,
        p.j_propshaft_quarter_kg_m2,
        p.j_propshaft_quarter_kg_m2,
        p.j_differential_kg_m2,
        2.0 * p.j_hub_kg_m2,
        2.0 * p.j_wheel_vehicle_kg_m2 + p.j_vehicle_extra_kg_m2,
    ])


# ---- open <-> closed -----------------------------------------------------------------------------
def lockup_map() -> np.ndarray:
    """P (15x14): theta_open = P theta_closed. gear2 and sync2 both follow gear2_sync2.
    Closed matrices are P^T M P, closed torques P^T T_open."""
    P = np.zeros((N_OPEN, N_CLOSED))
    for i in range(N_OPEN):
        P[i, i if i <= GEAR2 else i - 1] = 1.0
    return P


def closed_from_open(x: np.ndarray) -> np.ndarray:
    """15 -> 14 for angle/speed-like vectors (last axis): the merged entry is sync2's value
    (gear2's entry is dropped). For torques use :func:`closed_torque_from_open`."""
    x = np.asarray(x, float)
    if x.shape[-1] != N_OPEN:
        raise ValueError(f"expected {N_OPEN} entries, got {x.shape[-1]}")
    return np.delete(x, GEAR2, axis=-1)


def open_from_closed(x: np.ndarray) -> np.ndarray:
    """14 -> 15 for angle/speed-like vectors: gear2 and sync2 both get the merged value."""
    x = np.asarray(x, float)
    if x.shape[-1] != N_CLOSED:
        raise ValueError(f"expected {N_CLOSED} entries, got {x.shape[-1]}")
    return np.insert(x, GEAR2, x[..., GEAR2_SYNC2], axis=-1)


def closed_torque_from_open(t: np.ndarray) -> np.ndarray:
    """15 -> 14 for torque-like vectors: gear2's and sync2's torques add (P^T t)."""
    return lockup_map().T @ np.asarray(t, float)


def merge_at_lockup(p: PowertrainParams, angle_rad: np.ndarray,
                    speed_rad_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Open state (15) -> closed state (14) at the instant the sleeve interlocks.

    Speed: the common gear2/sync2 speed conserves their angular momentum (both are in output
    shaft 2 coordinates): w = (J_g2 w_g2 + J_s2 w_s2) / (J_g2 + J_s2). The other DOFs keep
    their speeds (the lockup impulse is internal to the pair; the shafts are compliant).

    Angle: the merged angle is sync2's. gear2 was slipping, so in absolute angles it sits
    anywhere relative to sync2; the pair {clutch2, gear2} is connected to the rest only through
    the synchroniser and the drag damper (no spring), so it is rotated rigidly to put gear2 on
    sync2: clutch2's angle shifts by r4 (theta_s2 - theta_g2). K_C2's wind-up (theta_c2 -
    r4 theta_g2) and every other spring deflection are unchanged, so the elastic energy is
    exactly conserved and the closed model needs no offset term. (Keeping the 15-DOF angles and
    carrying the gear2 - sync2 offset instead, as physics/plant.py does, is equivalent.)
    """
    q = np.array(angle_rad, float)
    w = np.array(speed_rad_s, float)
    J = inertias_open(p)
    jg, js = J[GEAR2], J[SYNC2]
    w_common = (jg * w[GEAR2] + js * w[SYNC2]) / (jg + js)
    q[CLUTCH2] += gamma2(p) * (q[SYNC2] - q[GEAR2])
    q[GEAR2] = q[SYNC2]
    w[GEAR2] = w[SYNC2] = w_common
    return closed_from_open(q), closed_from_open(w)


# ---- matrices ----------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Matrices:
    J: np.ndarray
    C: np.ndarray
    K: np.ndarray
    dof_names: tuple


def _assemble(elements, n: int = N_OPEN) -> np.ndarray:
    M = np.zeros((n, n))
    for e in elements:
        a = e.vector(n)
        M += e.value * np.outer(a, a)
    return M


def build_matrices(params: PowertrainParams, locked: bool = False,
                   clutch_drag: bool = True) -> Matrices:
    """J (diagonal), C, K for the open (15 DOF) or locked (14 DOF) synchroniser.

    ``clutch_drag=False`` leaves C_WC out of C (e.g. to see the paper's undamped rigid-body
    pair); the plant and ``dct-sim eigen`` use it.
    """
    params = getattr(params, "powertrain", params)      # a whole SimConfig works too
    J = np.diag(inertias_open(params))
    K = _assemble(springs(params))
    ds = [d for d in dampers(params) if clutch_drag or not d.name.startswith("C_WC")]
    C = _assemble(ds)
    if locked:
        P = lockup_map()
        J, C, K = P.T @ J @ P, P.T @ C @ P, P.T @ K @ P
    for M in (J, C, K):
        M[:] = 0.5 * (M + M.T)          # exactly symmetric
    return Matrices(J=J, C=C, K=K, dof_names=dof_names(locked))


# ---- inputs ------------------------------------------------------------------------------------
def input_torques(locked: bool = False, engine_torque_nm: float = 0.0,
                  sync_torque_nm: float = 0.0, resistance_torque_nm: float = 0.0) -> np.ndarray:
    """Torque vector T: engine torque on ENGINE; synchroniser torque +T on GEAR2 and -T on
    SYNC2 (open; internal, hence absent, when locked); vehicle resistance (eq. 9, positive
    when it opposes forward motion) as -T on VEHICLE."""
    t = np.zeros(N_OPEN)
    t[ENGINE] = engine_torque_nm
    t[GEAR2] += sync_torque_nm
    t[SYNC2] -= sync_torque_nm
    t[VEHICLE] -= resistance_torque_nm
    return closed_torque_from_open(t) if locked else t


def energy_j(matrices: Matrices, angle_rad: np.ndarray, speed_rad_s: np.ndarray) -> float:
    """Kinetic + elastic energy of a state (J)."""
    q, w = np.asarray(angle_rad, float), np.asarray(speed_rad_s, float)
    return 0.5 * float(w @ matrices.J @ w + q @ matrices.K @ q)
