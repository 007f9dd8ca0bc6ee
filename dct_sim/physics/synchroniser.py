"""Synchroniser torque laws (eqs. 4 and 5), sleeve resistances (eqs. 6 and 7) and geometry.

Pure functions of scalars; the phase logic that decides which law applies lives in
:mod:`dct_sim.physics.plant`. Sign convention: the synchroniser torque acts on gear2 (the target
gear) and its reaction on sync2 (hub and sleeve); slip speed = gear2 speed - sync2 speed.
"""
from __future__ import annotations

import dataclasses
import math

from dct_sim.physics.jit import kernel
from dct_sim.schema import spec


@dataclasses.dataclass(frozen=True)
class ConeParams:
    mean_radius_m: float = spec("m", positive=True)
    cone_angle_rad: float = spec("rad", positive=True, maximum=0.5)
    half_generatrix_m: float = spec("m", positive=True)
    friction_dynamic: float = spec("1", positive=True, maximum=1.0)
    friction_static: float = spec("1", positive=True, maximum=1.0)
    oil_viscosity_pa_s: float = spec("Pa s", positive=True)
    oil_film_neutral_m: float = spec("m", positive=True)
    oil_film_contact_m: float = spec("m", positive=True)

    def validate(self):
        if self.friction_static < self.friction_dynamic:
            return ("friction_static", self.friction_static,
                    f"at least friction_dynamic ({self.friction_dynamic})")
        if self.oil_film_contact_m > self.oil_film_neutral_m:
            return ("oil_film_contact_m", self.oil_film_contact_m,
                    f"at most oil_film_neutral_m ({self.oil_film_neutral_m} m)")
        return None


@dataclasses.dataclass(frozen=True)
class ChamferParams:
    pitch_radius_m: float = spec("m", positive=True)
    chamfer_angle_rad: float = spec("rad", positive=True, maximum=1.5)
    friction: float = spec("1", nonnegative=True, maximum=1.0)
    ring_chamfer_depth_m: float = spec("m", positive=True)
    hub_teeth: int = spec("1", positive=True)
    hub_gap_half_width_rad: float = spec("rad", nonnegative=True)
    hub_initial_offset_rad: float = spec("rad", doc="sleeve tooth vs hub gap centre at first contact")

    def validate(self):
        if self.friction * math.tan(self.chamfer_angle_rad) >= 1.0:
            return ("friction", self.friction,
                    "friction * tan(chamfer_angle_rad) < 1 (else the chamfers self-lock)")
        half_pitch = math.pi / self.hub_teeth
        if not self.hub_gap_half_width_rad < half_pitch:
            return ("hub_gap_half_width_rad", self.hub_gap_half_width_rad,
                    f"less than half the tooth pitch ({half_pitch:.4f} rad)")
        if abs(self.hub_initial_offset_rad) > half_pitch:
            return ("hub_initial_offset_rad", self.hub_initial_offset_rad,
                    f"within +/- half the tooth pitch ({half_pitch:.4f} rad)")
        return None


@dataclasses.dataclass(frozen=True)
class SleeveParams:
    mass_kg: float = spec("kg", positive=True)
    detent_preload_n: float = spec("N", nonnegative=True)
    detent_peak_force_n: float = spec("N", positive=True)
    detent_peak_position_m: float = spec("m", positive=True)
    detent_travel_m: float = spec("m", positive=True)
    ring_contact_position_m: float = spec("m", positive=True)
    hub_contact_position_m: float = spec("m", positive=True)
    engaged_position_m: float = spec("m", positive=True)
    seal_drag_coulomb_n: float = spec("N", nonnegative=True)
    seal_drag_viscous_n_s_m: float = spec("N s/m", nonnegative=True)
    squeeze_film_n_s_m: float = spec("N s/m", nonnegative=True)
    ring_slide_friction: float = spec("1", nonnegative=True, maximum=1.0)

    def validate(self):
        order = [("detent_peak_position_m", self.detent_peak_position_m),
                 ("detent_travel_m", self.detent_travel_m),
                 ("ring_contact_position_m", self.ring_contact_position_m),
                 ("hub_contact_position_m", self.hub_contact_position_m),
                 ("engaged_position_m", self.engaged_position_m)]
        for (name_a, a), (name_b, b) in zip(order, order[1:]):
            if not b > a:
                return (name_b, b, f"greater than {name_a} ({a} m)")
        if self.detent_peak_force_n < self.detent_preload_n:
            return ("detent_peak_force_n", self.detent_peak_force_n,
                    f"at least detent_preload_n ({self.detent_preload_n} N)")
        return None


@dataclasses.dataclass(frozen=True)
class ContactParams:
    """Penalty contacts of the end of the engagement (docs/SYNCHRONISER.md, "Contacts"):
    axial spring-dampers on the sleeve/ring and sleeve/gear chamfers, a torsional one on the
    dog-tooth flanks (gear2 - sync2) once the sleeve is in the dog gaps."""
    ring_stiffness_n_m: float = spec("N/m", positive=True, doc="sleeve-ring chamfers + ring seat on the cone, axial")
    ring_damping_n_s_m: float = spec("N s/m", nonnegative=True)
    hub_stiffness_n_m: float = spec("N/m", positive=True, doc="sleeve-gear (hub) chamfers, axial")
    hub_damping_n_s_m: float = spec("N s/m", nonnegative=True)
    dog_stiffness_nm_rad: float = spec("N m/rad", positive=True, doc="dog-tooth flanks, torsional")
    dog_damping_nm_s_rad: float = spec("N m s/rad", nonnegative=True)
    seal_coulomb_regularisation_m_s: float = spec("m/s", positive=True,
                                                  doc="seal Coulomb drag ramps linearly below this speed")
    settled_speed_m_s: float = spec("m/s", positive=True,
                                    doc="sleeve speed below which a blocking step may be taken whole")


@dataclasses.dataclass(frozen=True)
class SynchroniserParams:
    cone: ConeParams = spec()
    chamfer: ChamferParams = spec()
    sleeve: SleeveParams = spec()
    contact: ContactParams = spec()

    def validate(self):
        s, c = self.sleeve, self.chamfer
        if s.ring_contact_position_m + c.ring_chamfer_depth_m >= s.hub_contact_position_m:
            return ("sleeve.hub_contact_position_m", s.hub_contact_position_m,
                    "beyond ring_contact_position_m + chamfer.ring_chamfer_depth_m")
        hub_depth = hub_chamfer_depth_m(c)
        if s.hub_contact_position_m + hub_depth > s.engaged_position_m:
            return ("sleeve.engaged_position_m", s.engaged_position_m,
                    f"at least hub_contact_position_m + the hub chamfer depth ({hub_depth:.5f} m)")
        return None


# Each law is a compiled scalar kernel (dct_sim.physics.jit) of plain numbers, which the plant's
# sub-step loop calls; the ``*_n`` / ``*_nm`` functions below take the parameter records and
# call the same kernel.

# --- eq. 4: cone clutch -------------------------------------------------------------------

@kernel("f8(f8, f8, f8, f8)")
def viscous_coefficient(viscosity_pa_s, mean_radius_m, half_generatrix_m, film_m):
    return 4.0 * math.pi * viscosity_pa_s * mean_radius_m ** 3.0 * half_generatrix_m / film_m


@kernel("f8(f8, f8, f8, f8)")
def film_thickness(film_neutral_m, film_contact_m, sleeve_position_m, ring_contact_position_m):
    f = min(max(sleeve_position_m / ring_contact_position_m, 0.0), 1.0)
    return film_neutral_m + f * (film_contact_m - film_neutral_m)


@kernel("f8(f8, f8, f8, f8)")
def cone_friction(friction, axial_force_n, mean_radius_m, cone_angle_rad):
    return friction * max(axial_force_n, 0.0) * mean_radius_m / math.sin(cone_angle_rad)


def viscous_cone_coefficient(cone: ConeParams, film_m: float) -> float:
    """Viscous cone drag coefficient 4*pi*mu*Rc^3*b/h (N m s/rad), eq. 4 part 1."""
    return viscous_coefficient(cone.oil_viscosity_pa_s, cone.mean_radius_m, cone.half_generatrix_m,
                               film_m)


def oil_film_m(cone: ConeParams, sleeve_position_m: float, ring_contact_position_m: float) -> float:
    """Cone separation: squeezed linearly from its neutral value to the contact value as the
    sleeve pushes the ring towards the cone."""
    return film_thickness(cone.oil_film_neutral_m, cone.oil_film_contact_m, sleeve_position_m,
                          ring_contact_position_m)


def cone_friction_torque_nm(cone: ConeParams, axial_force_n: float, static: bool = False) -> float:
    """Coulomb cone torque f*F*Rc/sin(alpha), eq. 4 parts 2 and 4 (magnitude, >= 0)."""
    f = cone.friction_static if static else cone.friction_dynamic
    return cone_friction(f, axial_force_n, cone.mean_radius_m, cone.cone_angle_rad)


# --- eq. 5: chamfers ----------------------------------------------------------------------

@kernel("f8(f8, f8, f8, f8, b1)")
def chamfer_torque(pitch_radius_m, chamfer_angle_rad, friction, axial_force_n, sleeve_forward):
    t, f = math.tan(chamfer_angle_rad), friction
    F = max(axial_force_n, 0.0)
    if sleeve_forward:
        return F * pitch_radius_m * (1.0 - f * t) / (f + t)
    return F * pitch_radius_m * (1.0 + f * t) / (t - f)


def chamfer_torque_nm(chamfer: ChamferParams, axial_force_n: float, sleeve_forward: bool = True) -> float:
    """Chamfer (blocking / indexing) torque magnitude from the axial force, eq. 5.

    Moving forward (or at rest, pushing) friction opposes the sleeve advancing:
    T = F*R*(1 - f*tan(phi))/(f + tan(phi)). Pushed backward by the chamfer, friction reverses:
    T = F*R*(1 + f*tan(phi))/(tan(phi) - f) (Hoshino's direction change).
    """
    return chamfer_torque(chamfer.pitch_radius_m, chamfer.chamfer_angle_rad, chamfer.friction,
                          float(axial_force_n), bool(sleeve_forward))


def hub_half_pitch_rad(chamfer: ChamferParams) -> float:
    return math.pi / chamfer.hub_teeth


def hub_chamfer_depth_m(chamfer: ChamferParams) -> float:
    """Axial depth of the hub chamfers, from tooth tip (half pitch) to the gap edge."""
    return (hub_half_pitch_rad(chamfer) - chamfer.hub_gap_half_width_rad) \
        * chamfer_travel_per_rad_m(chamfer)


def chamfer_travel_per_rad_m(chamfer: ChamferParams) -> float:
    """Axial sleeve travel per radian of relative chamfer rotation: R_I / tan(phi)."""
    return chamfer.pitch_radius_m / math.tan(chamfer.chamfer_angle_rad)


# --- eqs. 6 and 7: sleeve resistances ------------------------------------------------------

@kernel("f8(f8, f8, f8, f8, f8)")
def detent_force(preload_n, peak_force_n, peak_position_m, travel_m, x):
    if x < 0.0 or x >= travel_m:
        return 0.0
    if x < peak_position_m:
        return preload_n + (peak_force_n - preload_n) * x / peak_position_m
    return peak_force_n * (travel_m - x) / (travel_m - peak_position_m)


@kernel("f8(f8, f8, f8)")
def seal_drag(coulomb_n, viscous_n_s_m, velocity_m_s):
    if velocity_m_s == 0.0:
        return 0.0
    return math.copysign(coulomb_n, velocity_m_s) + viscous_n_s_m * velocity_m_s


@kernel
def unit_ramp(r):
    """r clamped to [-1, 1]: a Coulomb sign regularised linearly near zero."""
    return 1.0 if r > 1.0 else -1.0 if r < -1.0 else r


@kernel("f8(f8, f8, f8, f8)")
def seal_drag_regularised(coulomb_n, viscous_n_s_m, velocity_m_s, v_reg_m_s):
    return coulomb_n * unit_ramp(velocity_m_s / v_reg_m_s) + viscous_n_s_m * velocity_m_s


@kernel("f8(f8, f8, f8)")
def ring_slide_friction(ring_slide_friction_coefficient, ring_torque_nm, pitch_radius_m):
    return ring_slide_friction_coefficient * abs(ring_torque_nm) / pitch_radius_m


def detent_force_n(sleeve: SleeveParams, position_m: float) -> float:
    """Detent resistance (>= 0, against forward motion): preload rising to the peak, then
    falling to zero at the end of the detent travel."""
    return detent_force(sleeve.detent_preload_n, sleeve.detent_peak_force_n,
                        sleeve.detent_peak_position_m, sleeve.detent_travel_m, float(position_m))


def seal_drag_n(sleeve: SleeveParams, velocity_m_s: float) -> float:
    """Seal drag F_L (signed, opposing velocity)."""
    return seal_drag(sleeve.seal_drag_coulomb_n, sleeve.seal_drag_viscous_n_s_m, float(velocity_m_s))


@kernel("f8(f8, f8)")
def squeeze_film(squeeze_film_n_s_m, velocity_m_s):
    return squeeze_film_n_s_m * velocity_m_s


def squeeze_film_n(sleeve: SleeveParams, velocity_m_s: float) -> float:
    """Fluid-film squeeze force F_F while the ring is pushed onto the cone (signed)."""
    return squeeze_film(sleeve.squeeze_film_n_s_m, float(velocity_m_s))


def ring_slide_friction_n(sleeve: SleeveParams, chamfer: ChamferParams, ring_torque_nm: float) -> float:
    """Friction as the sleeve slides over the ring, f_R * T / R_I (eq. 7, magnitude)."""
    return ring_slide_friction(sleeve.ring_slide_friction, float(ring_torque_nm), chamfer.pitch_radius_m)


def seal_drag_regularised_n(sleeve: SleeveParams, velocity_m_s: float, v_reg_m_s: float) -> float:
    """Seal drag F_L (signed) with the Coulomb part ramped linearly below ``v_reg_m_s``, so a
    sleeve held in contact (velocity oscillating about zero) sees no force chatter."""
    return seal_drag_regularised(sleeve.seal_drag_coulomb_n, sleeve.seal_drag_viscous_n_s_m,
                                 float(velocity_m_s), float(v_reg_m_s))


@kernel("f8(f8, f8, f8, f8)")
def penalty_force_n(stiffness, damping, penetration, rate):
    """Compressive spring-damper contact force (>= 0): zero when apart, never pulling."""
    if penetration <= 0.0:
        return 0.0
    return max(stiffness * penetration + damping * rate, 0.0)
