"""Vehicle resistance torque at the wheels (paper Section 3.5, eq. 9). ROS-free; compiled (dct_sim.physics.jit).

    T_V = (1/2 rho_air A_v C_D V^2 + M_v g C_T) R_W,      V = omega_wheel R_W

extended by the incline load M_v g sin(grade) R_W (the paper's road angle is zero, so the term
vanishes and eq. 9 is exact). ``resistance_torque_nm`` returns T_V with the sign of the wheel
speed: positive while the vehicle rolls forward, zero at standstill. The plant applies it as
``-T_V`` at the vehicle DOF (torque vector of Section 3.2), so it always opposes motion. The
incline term, when the grade is not zero, does not change sign with the speed (gravity).
"""
from __future__ import annotations

import dataclasses
import math

from dct_sim.physics.jit import kernel
from dct_sim.schema import spec


@dataclasses.dataclass(frozen=True)
class VehicleParams:
    """Section ``vehicle`` of the configuration (``config/vehicle.yaml``)."""
    mass_kg: float = spec("kg", positive=True, doc="M_v")
    frontal_area_m2: float = spec("m^2", positive=True, doc="A_v")
    drag_coefficient: float = spec("1", positive=True, maximum=2.0, doc="C_D")
    rolling_resistance_coefficient: float = spec("1", nonnegative=True, maximum=0.1, doc="C_T")
    wheel_radius_m: float = spec("m", positive=True, maximum=1.0, doc="R_W")
    air_density_kg_m3: float = spec("kg/m^3", positive=True, doc="rho_air")
    gravity_m_s2: float = spec("m/s^2", positive=True, doc="g")
    road_grade_rad: float = spec("rad", minimum=-0.5, maximum=0.5,
                                 doc="road angle, uphill positive; 0 in the paper")


def vehicle_speed_m_s(params: VehicleParams, wheel_speed_rad_s: float) -> float:
    return wheel_speed_rad_s * params.wheel_radius_m


@kernel("f8(f8, f8, f8, f8, f8, f8, f8, f8, f8)")
def resistance_torque(wheel_radius_m, road_grade_rad, mass_kg, gravity_m_s2, air_density_kg_m3,
                      frontal_area_m2, drag_coefficient, rolling_resistance_coefficient,
                      wheel_speed_rad_s):
    """T_V of eq. 9 from plain numbers (compiled; :func:`resistance_torque_nm` takes the record)."""
    r = wheel_radius_m
    v = wheel_speed_rad_s * r
    grade = road_grade_rad
    weight = mass_kg * gravity_m_s2
    incline = weight * math.sin(grade) * r if grade else 0.0
    if v == 0.0:
        return incline
    drag = 0.5 * air_density_kg_m3 * frontal_area_m2 * drag_coefficient * v * v
    rolling = weight * rolling_resistance_coefficient * (math.cos(grade) if grade else 1.0)
    return math.copysign((drag + rolling) * r, v) + incline


def resistance_parameters(params: VehicleParams) -> tuple:
    """The record's numbers in :func:`resistance_torque`'s order."""
    return (params.wheel_radius_m, params.road_grade_rad, params.mass_kg, params.gravity_m_s2,
            params.air_density_kg_m3, params.frontal_area_m2, params.drag_coefficient,
            params.rolling_resistance_coefficient)


def resistance_torque_nm(params: VehicleParams, wheel_speed_rad_s: float) -> float:
    """T_V of eq. 9 at the wheel speed (rad/s), signed with the speed (see the module doc)."""
    return resistance_torque(*resistance_parameters(params), float(wheel_speed_rad_s))
