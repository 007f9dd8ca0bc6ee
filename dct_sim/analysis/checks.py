"""The validation checks of docs/VALIDATION.md as pure functions of measured numbers.

``dct_sim.analysis.measurements`` measures (runs the model) and :func:`validation_checks` reads
the dict of numbers; every check compares one computed number with a tolerance stated beside it,
taken from the paper or from physics. Each check has a mutation of the configuration that must
make it fail (:data:`MUTATIONS`; test/test_check_mutations.py applies each one, and
test/test_validation_checks.py perturbs each input). Nothing here runs the model. ROS-free.
"""
from __future__ import annotations

import dataclasses
from typing import Callable

PAPER_SOLENOID_DELAY_S = 0.050        # Section 2.2 / Fig. 6: actuation at 50 ms
ACTUATION_TOLERANCE_S = 0.001         # the chamber pressure rises within 1 ms of it (the paper's
                                      # figures resolve about a millisecond)
PAPER_INITIAL_DISPLACEMENT_S = 0.005  # Fig. 6 arrow 1: "less than 5ms"
PAPER_RING_RELEASE_S = 0.140          # Fig. 6 arrow 4: "approximately 140ms"
RING_RELEASE_TOLERANCE_S = 0.015      # "approximately": +/- 15 ms (about 10 %, the target)
PAPER_INDEXING_HZ = 1788.0            # Section 5.1: chamfer-torque oscillation while indexing
INDEXING_TOLERANCE = 0.02             # 2 %: Table 2 rounds to 1 Hz; covers our mode (+0.3 %) and
                                      # the bias of a Hann-window tone estimate on ~1 ms of signal
HELD_FRACTION_OF_CHAMFER = 0.02       # "sleeve remains stationary": the sleeve moves < 2 % of the
                                      # ring chamfer depth while blocking (after the contact bump)
EVENT_CONVERGENCE = 0.005             # halving every step moves each event by < 0.5 % of its time
PEAK_CONVERGENCE = 0.05               # ... and each peak by < 5 %
SYNC_PEAK_CONVERGENCE = 0.02          # ... the synchroniser-torque peak by < 2 %
FITTED_MODE_TOLERANCE = 0.015         # a Table 2 mode set by a fitted parameter within 1.5 %
                                      # (the fit leaves them within 0.94 %; 5 % off in the
                                      # parameter moves one by 1.7-2.9 %, docs/VALIDATION.md)
TABLE2_FREQ_TOLERANCE = 0.10          # dct_sim.analysis.eigen: a mode matches within 10 %,
TABLE2_FREQ_WITHIN = 11               # ... at least 11 of 13,
TABLE2_FREQ_MEDIAN = 0.03             # ... median error at most 3 %
TABLE2_DAMPING_WITHIN = 9             # damping ratio within 30 % or the paper's rounding, >= 9 of 13


@dataclasses.dataclass(frozen=True)
class Check:
    key: str            # short identifier (MUTATIONS, --check output)
    name: str
    shown: str          # the computed number(s), formatted
    criterion: str      # the tolerance and where it comes from
    passed: bool
    inputs: tuple       # the measurement keys it reads (for the perturbation test)


def validation_checks(m: dict, partial: bool = False) -> list[Check]:
    """Every check of the validation; ``m`` holds the measured numbers
    (dct_sim.analysis.measurements). ``partial``: only the checks whose inputs ``m`` holds."""
    c = []

    def check(key, name, inputs, shown, criterion, test):
        if partial and not all(k in m for k in inputs):
            return
        values = [m[k] for k in inputs]
        c.append(Check(key, name, shown(*values), criterion, bool(test(*values)), inputs))

    check("actuation", "actuation at 50 ms: the chamber pressure rises (solenoid delay)",
          ("actuation_s",), lambda t: f"{t * 1e3:.2f} ms",
          "half-way from exhaust to supply pressure within 1 ms after 50 ms (Section 2.2), "
          "measured on the simulated chamber pressure",
          lambda t: 0.0 <= t - PAPER_SOLENOID_DELAY_S <= ACTUATION_TOLERANCE_S)
    check("initial_displacement", "initial displacement (pressure rise to ring contact)",
          ("initial_displacement_s",), lambda t: f"{t * 1e3:.2f} ms", "under 5 ms (Fig. 6, arrow 1)",
          lambda t: 0.0 < t < PAPER_INITIAL_DISPLACEMENT_S)
    check("sleeve_held",
          "sleeve held while the cone synchronises (travel while blocking, after the ring-contact bump)",
          ("blocking_sleeve_travel_m", "ring_chamfer_depth_m"), lambda d, depth: f"{d * 1e6:.2f} um",
          f"under {HELD_FRACTION_OF_CHAMFER * 100:.0f} % of the ring chamfer depth (Fig. 6 arrow 2: "
          "'the sleeve remains stationary')",
          lambda d, depth: d < HELD_FRACTION_OF_CHAMFER * depth)
    check("blocking",
          "blocking: while slipping the cone torque exceeds the blocking-chamfer torque (Section 2.1)",
          ("cone_before_nm", "chamfer_before_nm"),
          lambda a, b: f"cone {a:+.2f} Nm vs chamfer {b:+.2f} Nm",
          "|cone| > |chamfer| (else the ring would not block)", lambda a, b: abs(a) > abs(b))
    check("ring_release", "ring released near 140 ms", ("ring_release_s",),
          lambda t: f"{t * 1e3:.1f} ms ({(t - PAPER_RING_RELEASE_S) / PAPER_RING_RELEASE_S * 100:+.1f} %)",
          "140 +/- 15 ms (Fig. 6, arrow 4: 'approximately 140ms')",
          lambda t: abs(t - PAPER_RING_RELEASE_S) <= RING_RELEASE_TOLERANCE_S)
    check("indexing_frequency",
          "indexing oscillation at the freewheeling components' local mode: dominant line above "
          "300 Hz of the gear2 speed from indexing to the dog-flank impact", ("indexing_freq_hz",),
          lambda f: f"{f:.0f} Hz ({(f - PAPER_INDEXING_HZ) / PAPER_INDEXING_HZ * 100:+.1f} %)",
          f"1788 Hz +/- {INDEXING_TOLERANCE * 100:.0f} % (Section 5.1)",
          lambda f: abs(f - PAPER_INDEXING_HZ) <= INDEXING_TOLERANCE * PAPER_INDEXING_HZ)
    check("stick_slip",
          "stick-slip holds up unblocking more with the harmonic engine (shipped crank phase): more "
          "cone breakaways at the ring, and a longer span from the first to the last stick",
          ("stick_slip_harmonic", "stick_slip_mean", "stick_span_harmonic_s", "stick_span_mean_s"),
          lambda a, b, ta, tb: f"{a} vs {b} breakaways, {ta * 1e3:.2f} vs {tb * 1e3:.2f} ms",
          "harmonic > mean in both, harmonic > 0 (Fig. 8: 'minimal stick-slip ... unblocking then "
          "commences rapidly'; Fig. 11: 'increased stick slip that restricts initiation of unblocking')",
          lambda a, b, ta, tb: a > 0 and a > b and ta > tb)
    check("event_convergence", "events under step halving (every step halved)", ("event_change",),
          lambda r: f"max change {r * 100:.3f} % of the event time",
          f"< {EVENT_CONVERGENCE * 100:.1f} % (physics: a converged timeline)",
          lambda r: r < EVENT_CONVERGENCE)
    check("sync_peak_convergence", "peak synchroniser torque under step halving", ("sync_peak_change",),
          lambda r: f"{r * 100:.2f} %", f"< {SYNC_PEAK_CONVERGENCE * 100:.0f} %",
          lambda r: r < SYNC_PEAK_CONVERGENCE)
    for key, label in (("ring_force_peak_change", "peak axial contact force at the ring (first bump)"),
                       ("hub_force_peak_change", "peak axial contact force at the gear chamfers (second bump)"),
                       ("piston_peak_change", "peak piston force"),
                       ("engagement_worst_change", "worst-case engagement (dog-flank) torque over "
                        "the tooth landing positions")):
        check(key.replace("_change", "_convergence"), f"{label} under step halving", (key,),
              lambda r: f"{r * 100:.2f} %", f"< {PEAK_CONVERGENCE * 100:.0f} %",
              lambda r: r < PEAK_CONVERGENCE)
    for state in ("open", "closed"):
        check(f"table2_freq_{state}", f"Table 2 frequencies, {state}",
              (f"{state}_freq_within", f"{state}_freq_median"),
              lambda n, med: f"{n} of 13 within 10 %, median {med * 100:.2f} %",
              ">= 11 within 10 % and median <= 3 %",
              lambda n, med: n >= TABLE2_FREQ_WITHIN and med <= TABLE2_FREQ_MEDIAN)
        check(f"table2_damping_{state}", f"Table 2 damping ratios, {state}", (f"{state}_damping_within",),
              lambda n: f"{n} of 13 within 30 % or the rounding", ">= 9 of 13",
              lambda n: n >= TABLE2_DAMPING_WITHIN)
    for name, label in FITTED_MODE_LABELS.items():
        check(f"table2_fitted_{name}", f"Table 2: {label}", (f"fitted_{name}_error",),
              lambda e: f"largest error {e * 100:.2f} %", f"each within {FITTED_MODE_TOLERANCE * 100:.1f} %",
              lambda e: e <= FITTED_MODE_TOLERANCE)
    return c


#: the modes each fitted parameter sets (dct_sim.analysis.measurements.FITTED_MODES)
FITTED_MODE_LABELS = {
    "r4": "open mode 11 (1788 Hz, the freewheeling 4th-gear pair), set by r4 and the K_C2/K_S2 placement",
    "fd2": "open mode 12 (1965 Hz) and closed mode 8 (325 Hz), set by gamma_FD2",
    "jsh": "modes 13-15 of both states (2970, 4085, 4801 Hz), set by J_SH",
}

DAMPERS_X10 = {"powertrain.c_propshaft_nm_s_rad": 2.9, "powertrain.c_gear2_nm_s_rad": 0.093,
               "powertrain.c_final_drive2_nm_s_rad": 0.013}

COARSE_STEPS = {"scenario.plant_max_sub_step_s": 1e-4, "scenario.plant_input_sub_step_s": 1e-3}
STIFF_RING_COARSE = {"synchroniser.contact.ring_stiffness_n_m": 5.0e8, "scenario.plant_max_sub_step_s": 1e-4}

#: check key -> (the mutation that must make it fail, as configuration overrides; why).
#: test/test_check_mutations.py applies each; docs/VALIDATION.md tabulates them.
MUTATIONS = {
    "actuation": ({"hydraulics.solenoid_delay_s": 0.052}, "solenoid delay 50 -> 52 ms"),
    "initial_displacement": ({"hydraulics.orifice_diameter_m": 0.0025}, "orifice 3.5 -> 2.5 mm"),
    "sleeve_held": ({"synchroniser.contact.ring_stiffness_n_m": 1.0e5}, "ring contact stiffness 1e5 N/m"),
    "blocking": ({"synchroniser.cone.friction_dynamic": 0.05}, "cone friction 0.09 -> 0.05"),
    "ring_release": ({"synchroniser.cone.friction_dynamic": 0.07}, "cone friction 0.09 -> 0.07"),
    "indexing_frequency": ({"powertrain.ratio_gear4": 1.124 * 1.05}, "r4 +5 %"),
    "stick_slip": ({"scenario.initial_crank_angle_rad": 0.0}, "crank phase at t = 0: 0 deg"),
    "event_convergence": (COARSE_STEPS, "plant sub-steps 10x"),
    "sync_peak_convergence": (STIFF_RING_COARSE, "ring contact 100x stiffer, plant event sub-step 10x"),
    "ring_force_peak_convergence": (STIFF_RING_COARSE, "ring contact 100x stiffer, plant event sub-step 10x"),
    "hub_force_peak_convergence": (COARSE_STEPS, "plant sub-steps 10x"),
    "piston_peak_convergence": (COARSE_STEPS, "plant sub-steps 10x"),
    "engagement_worst_convergence": (COARSE_STEPS, "plant sub-steps 10x"),
    "table2_freq_open": ({"powertrain.k_input_shaft2_nm_rad": 870000.0,
                          "powertrain.k_output_shaft2_nm_rad": 470000.0},
                         "K_C2/K_S2 placement as Table 1 labels them"),
    "table2_freq_closed": ({"powertrain.j_differential_kg_m2": 0.15}, "J_DIFF 0.16 -> 0.15 kg m2"),
    "table2_damping_open": (DAMPERS_X10, "C_SH, C_G2, C_FD2 10x"),
    "table2_damping_closed": (DAMPERS_X10, "C_SH, C_G2, C_FD2 10x"),
    "table2_fitted_r4": ({"powertrain.ratio_gear4": 1.124 * 0.95}, "r4 -5 %"),
    "table2_fitted_fd2": ({"powertrain.ratio_final_drive2": 3.351 * 1.05}, "gamma_FD2 +5 %"),
    "table2_fitted_jsh": ({"powertrain.j_propshaft_quarter_kg_m2": 0.000655 * 1.05}, "J_SH +5 %"),
}


def damping_matches(ours: float, paper_percent: float) -> bool:
    """Damping ratio ``ours`` (fraction) matches Table 2's ``paper_percent`` if it is within the
    paper's rounding (half a unit of the last printed decimal: 0.01 % means 0.005..0.015 %) or
    within 30 % of it."""
    ours_pct = ours * 100.0
    text = repr(float(paper_percent))
    decimals = len(text.split(".")[1].rstrip("0")) if "." in text else 0
    half_unit = 0.5 * 10.0 ** -decimals
    return abs(ours_pct - paper_percent) <= half_unit * (1 + 1e-9) or \
        abs(ours_pct - paper_percent) <= 0.30 * paper_percent


def mutation_groups() -> dict:
    """The checks of :data:`MUTATIONS` grouped by mutation (so each mutation is run once):
    sorted overrides (tuple of items) -> (its description, [check keys])."""
    groups: dict = {}
    for key, (overrides, why) in MUTATIONS.items():
        groups.setdefault(tuple(sorted(overrides.items())), (why, []))[1].append(key)
    return groups
