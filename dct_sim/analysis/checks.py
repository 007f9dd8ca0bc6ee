"""The validation checks of docs/VALIDATION.md as pure functions of measured numbers.

``tools/validate.py`` measures (runs the model) and calls :func:`validation_checks` with a dict
of numbers; every check compares one computed number with a tolerance stated beside it, taken
from the paper or from physics, so each can fail (test/test_validation_checks.py perturbs each
input and sees its check fail). Nothing here runs the model. ROS-free.
"""
from __future__ import annotations

import dataclasses
from typing import Callable

PAPER_SOLENOID_DELAY_S = 0.050        # Section 2.2 / Fig. 6: actuation at 50 ms
PAPER_INITIAL_DISPLACEMENT_S = 0.005  # Fig. 6 arrow 1: "less than 5ms"
PAPER_RING_RELEASE_S = 0.140          # Fig. 6 arrow 4: "approximately 140ms"
RING_RELEASE_TOLERANCE_S = 0.015      # "approximately": +/- 15 ms (about 10 %, the target)
PAPER_INDEXING_HZ = 1788.0            # Section 5.1: chamfer-torque oscillation while indexing
INDEXING_TOLERANCE = 0.02             # 2 %: Table 2 rounds to 1 Hz; covers our mode (+0.3 %) and
                                      # the bias of a Hann-window tone estimate on ~1 ms of signal
HELD_FRACTION_OF_CHAMFER = 0.02       # "sleeve remains stationary": the sleeve moves < 2 % of the
                                      # ring chamfer depth while blocking (after the contact bump)
EQ5_TOLERANCE = 0.05                  # torque on the gear in early unblocking vs eq. 5 with the
                                      # contact force (the two differ only by the sleeve's motion)
EVENT_CONVERGENCE = 0.005             # halving every step moves each event by < 0.5 % of its time
PEAK_CONVERGENCE = 0.05               # ... and each peak by < 5 %
SYNC_PEAK_CONVERGENCE = 0.02          # ... the synchroniser-torque peak by < 2 %
FORCE_BOUND_SLACK_N = 1e-6            # the piston force applied never exceeds the pressure bound
TABLE2_FREQ_TOLERANCE = 0.10          # dct_sim.analysis.eigen: a mode matches within 10 %,
TABLE2_FREQ_WITHIN = 11               # ... at least 11 of 13,
TABLE2_FREQ_MEDIAN = 0.03             # ... median error at most 3 %
TABLE2_DAMPING_WITHIN = 9             # damping ratio within 30 % or the paper's rounding, >= 9 of 13


@dataclasses.dataclass(frozen=True)
class Check:
    name: str
    shown: str          # the computed number(s), formatted
    criterion: str      # the tolerance and where it comes from
    passed: bool
    inputs: tuple       # the measurement keys it reads (for the perturbation test)


def _check(name: str, inputs: tuple, m: dict, shown: Callable, criterion: str,
           test: Callable) -> Check:
    values = [m[k] for k in inputs]
    return Check(name, shown(*values), criterion, bool(test(*values)), inputs)


def validation_checks(m: dict) -> list[Check]:
    """Every check of the validation; ``m`` holds the measured numbers (see tools/validate.py)."""
    c = []
    c.append(_check(
        "actuation at 50 ms (solenoid delay)", ("solenoid_on_s", "macro_step_s"), m,
        lambda t, h: f"{t * 1e3:.2f} ms",
        "within one macro step of 50 ms (Section 2.2)",
        lambda t, h: abs(t - PAPER_SOLENOID_DELAY_S) <= h + 1e-12))
    c.append(_check(
        "initial displacement (actuation to ring contact)", ("initial_displacement_s",), m,
        lambda t: f"{t * 1e3:.2f} ms", "under 5 ms (Fig. 6, arrow 1)",
        lambda t: 0.0 < t < PAPER_INITIAL_DISPLACEMENT_S))
    c.append(_check(
        "sleeve held while the cone synchronises (travel while blocking, after the ring-contact bump)",
        ("blocking_sleeve_travel_m", "ring_chamfer_depth_m"), m,
        lambda d, depth: f"{d * 1e6:.2f} um",
        f"under {HELD_FRACTION_OF_CHAMFER * 100:.0f} % of the ring chamfer depth (Fig. 6 arrow 2: "
        "'the sleeve remains stationary')",
        lambda d, depth: d < HELD_FRACTION_OF_CHAMFER * depth))
    c.append(_check(
        "blocking: while slipping the cone torque exceeds the blocking-chamfer torque (Section 2.1)",
        ("cone_before_nm", "chamfer_before_nm"), m,
        lambda a, b: f"cone {a:+.2f} Nm vs chamfer {b:+.2f} Nm",
        "|cone| > |chamfer| (else the ring would not block)",
        lambda a, b: abs(a) > abs(b)))
    c.append(_check(
        "unblocking: the torque on the gear follows eq. 5 with the sleeve's contact force",
        ("unblock_torque_nm", "unblock_eq5_torque_nm"), m,
        lambda a, b: f"{a:+.2f} Nm vs eq. 5 {b:+.2f} Nm",
        f"within {EQ5_TOLERANCE * 100:.0f} % (eq. 5 capped by the cone's static capacity)",
        lambda a, b: abs(a - b) <= EQ5_TOLERANCE * abs(b) and b != 0.0))
    c.append(_check(
        "ring released near 140 ms", ("ring_release_s",), m,
        lambda t: f"{t * 1e3:.1f} ms ({(t - PAPER_RING_RELEASE_S) / PAPER_RING_RELEASE_S * 100:+.1f} %)",
        "140 +/- 15 ms (Fig. 6, arrow 4: 'approximately 140ms')",
        lambda t: abs(t - PAPER_RING_RELEASE_S) <= RING_RELEASE_TOLERANCE_S))
    c.append(_check(
        "indexing oscillation at the freewheeling components' local mode: dominant line above "
        "300 Hz of the gear2 speed from indexing to the dog-flank impact",
        ("indexing_freq_hz",), m,
        lambda f: f"{f:.0f} Hz ({(f - PAPER_INDEXING_HZ) / PAPER_INDEXING_HZ * 100:+.1f} %)",
        f"1788 Hz +/- {INDEXING_TOLERANCE * 100:.0f} % (Section 5.1)",
        lambda f: abs(f - PAPER_INDEXING_HZ) <= INDEXING_TOLERANCE * PAPER_INDEXING_HZ))
    c.append(_check(
        "stick-slip with the harmonic engine at the shipped crank phase, more than with the mean "
        "engine", ("stick_slip_harmonic", "stick_slip_mean"), m,
        lambda a, b: f"{a} vs {b} breakaways",
        "harmonic > mean and harmonic > 0 (Figs. 8 and 11)",
        lambda a, b: a > 0 and a > b))
    c.append(_check(
        "piston force applied to the sleeve within what the pressures give (held force, coupling derivative)",
        ("piston_force_excess_n",), m,
        lambda e: f"max excess {e:+.3g} N",
        "<= 0: never above A (p_supply - p_exhaust) or the chambers' own force",
        lambda e: e <= FORCE_BOUND_SLACK_N))
    c.append(_check(
        "events under step halving (every step halved)", ("event_change",), m,
        lambda r: f"max change {r * 100:.3f} % of the event time",
        f"< {EVENT_CONVERGENCE * 100:.1f} % (physics: a converged timeline)",
        lambda r: r < EVENT_CONVERGENCE))
    c.append(_check(
        "peak synchroniser torque under step halving", ("sync_peak_change",), m,
        lambda r: f"{r * 100:.2f} %", f"< {SYNC_PEAK_CONVERGENCE * 100:.0f} %",
        lambda r: r < SYNC_PEAK_CONVERGENCE))
    for key, label in (("ring_force_peak_change", "peak axial contact force at the ring (first bump)"),
                       ("hub_force_peak_change", "peak axial contact force at the gear chamfers (second bump)"),
                       ("piston_peak_change", "peak piston force"),
                       ("engagement_worst_change", "worst-case engagement (dog-flank) torque over "
                        "the tooth landing positions")):
        c.append(_check(f"{label} under step halving", (key,), m,
                        lambda r: f"{r * 100:.2f} %", f"< {PEAK_CONVERGENCE * 100:.0f} %",
                        lambda r: r < PEAK_CONVERGENCE))
    for state in ("open", "closed"):
        c.append(_check(
            f"Table 2 frequencies, {state}", (f"{state}_freq_within", f"{state}_freq_median"), m,
            lambda n, med: f"{n} of 13 within 10 %, median {med * 100:.2f} %",
            ">= 11 within 10 % and median <= 3 %",
            lambda n, med: n >= TABLE2_FREQ_WITHIN and med <= TABLE2_FREQ_MEDIAN))
        c.append(_check(
            f"Table 2 damping ratios, {state}", (f"{state}_damping_within",), m,
            lambda n: f"{n} of 13 within 30 % or the rounding",
            ">= 9 of 13", lambda n: n >= TABLE2_DAMPING_WITHIN))
    return c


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
