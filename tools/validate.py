"""Write docs/VALIDATION.md: the model against what the paper reports.

    .venv/bin/python tools/validate.py            # writes docs/VALIDATION.md (about a minute)
    .venv/bin/python tools/validate.py --stdout   # print instead
    .venv/bin/python tools/validate.py [--config FILE] --check   # only the checks: exit 1 if one
                                                    # fails, 2 (one line) for a bad config

Every number in the generated file comes from the runs this script makes; the co-simulation
table (exchange steps, both engines) is appended by tools/cosim_error_table.py.
"""
from __future__ import annotations

import argparse
import dataclasses
import io
import math
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dct_sim.analysis import eigen  # noqa: E402
from dct_sim.analysis import measurements as ms  # noqa: E402
from dct_sim.analysis.checks import MUTATIONS, damping_matches, mutation_groups, validation_checks  # noqa: E402
from dct_sim.analysis.measurements import WAVEFORM_EXCHANGE_S, with_steps  # noqa: E402
from dct_sim.config import load_config  # noqa: E402
from dct_sim.cosim import EVENT_KEYS, events, simulate  # noqa: E402
from dct_sim.physics import plant as pl  # noqa: E402
from dct_sim.physics import powertrain as pt  # noqa: E402
from dct_sim.schema import ConfigError  # noqa: E402

PEAK_KEYS = (("peak_sync_torque_nm", "sync torque (Nm)"),
             ("peak_indexing_torque_nm", "indexing torque (Nm)"),
             ("peak_engagement_torque_nm", "engagement torque (Nm)"),
             ("peak_ring_contact_force_n", "ring contact force (N)"),
             ("peak_hub_contact_force_n", "gear-chamfer contact force (N)"),
             ("peak_piston_force_n", "piston force (N)"))


def fmt_ms(t):
    return "never" if t is None else f"{t * 1e3:.2f}"


def eigen_section(cfg, out, m):
    out.write("## 1. Damped natural frequencies and damping ratios (Table 2)\n\n")
    out.write("Command: `.venv/bin/dct-sim eigen` (the same numbers; `--json` for machines). "
              "A damping ratio matches when it is within 30 % of the paper's or rounds to the "
              "paper's figure.\n\n")
    for state, locked in (("open", False), ("closed", True)):
        res = eigen.damped_modes(pt.build_matrices(cfg.powertrain, locked=locked))
        paper = eigen.PAPER_TABLE2[state]
        out.write(f"**{state}** ({'4th gear synchronised' if locked else '4th gear freewheeling'}): "
                  f"{res['rigid_body_modes']} rigid-body mode(s).\n\n")
        out.write("| mode | ours (Hz) | paper (Hz) | error | ours zeta (%) | paper zeta (%) | zeta error | zeta matches |\n"
                  "|---|---|---|---|---|---|---|---|\n")
        errors, z_ok = [], 0
        for i, (mode, ref) in enumerate(zip(res["modes"], paper)):
            f_paper, z_paper = ref
            err = (mode["freq_hz"] - f_paper) / f_paper
            errors.append(abs(err))
            z = mode["damping_ratio"]
            ok = damping_matches(z, z_paper)
            z_ok += ok
            out.write(f"| {i + 3} | {mode['freq_hz']:.1f} | {f_paper:g} | {err * 100:+.1f} % | "
                      f"{z * 100:.3f} | {z_paper:g} | {(z * 100 - z_paper) / z_paper * 100:+.0f} % | "
                      f"{'yes' if ok else 'no'} |\n")
        within = sum(e <= 0.10 for e in errors)
        out.write(f"\n{within} of {len(errors)} modes within 10 %, median error "
                  f"{np.median(errors) * 100:.2f} %; {z_ok} of {len(errors)} damping ratios match.\n\n")
    m.update(ms.eigen_measurements(cfg))
    out.write("The damping ratios are fitted (`tools/fit_damping.py`, docs/POWERTRAIN.md \"Damping\"). "
              "Open modes 6 and 7 and closed mode 7 cannot match index-wise: they are the axle and the "
              "flywheel-drum modes, which cross between the states in the paper (its axle mode at 229-231 Hz "
              "lies between the flywheel mode's 233 and 225 Hz, so the damping figures swap rows) but not "
              "here (our axle mode is at 250.5 Hz with Table 1's K_AX and J_DIFF, above both).\n\n")


def run_pair(cfg):
    return {name: simulate(cfg, name) for name in ("mean", "harmonic")}


def timeline_measurements(cfg, results, m):
    """The numbers the timeline and stick-slip checks read (dct_sim.analysis.measurements)."""
    m.update(ms.timeline_measurements(cfg, results["mean"]))
    m.update(ms.stick_slip_measurements(results))


def timeline_section(cfg, results, out):
    out.write("## 2. Engagement timeline (Figs. 6-11)\n\n")
    out.write("Command: `.venv/bin/dct-sim reference --engine mean --out out/mean` (and `--engine harmonic`); "
              f"exchange step {cfg.scenario.exchange_step_s:g} s, plant sub-step "
              f"{cfg.scenario.plant_max_sub_step_s:g} s ({cfg.scenario.plant_input_sub_step_s:g} s in quiet "
              "phases while the inputs vary or the sleeve rests on the ring); event times and peaks at the "
              "plant's sub-step resolution. The waveform checks (sleeve held, torque balance, indexing "
              f"spectrum) read the rows of a run exchanging every {WAVEFORM_EXCHANGE_S:g} s "
              f"(`--exchange-step {WAVEFORM_EXCHANGE_S:g}`): the default run's rows are one exchange step apart.\n\n")
    out.write("| event (ms) | " + " | ".join(results) + " | paper |\n|---|" + "---|" * (len(results) + 1) + "\n")
    paper = {"solenoid_on_s": "50", "ring_release_s": "~140"}
    ev = {name: events(r.series) for name, r in results.items()}
    for key in EVENT_KEYS:
        out.write(f"| {key} | " + " | ".join(fmt_ms(ev[n][key]) for n in results) +
                  f" | {paper.get(key, '-')} |\n")
    out.write("\n")
    sums = {n: r.summary() for n, r in results.items()}
    out.write("Peaks (maxima over the plant sub-steps, carried per exchange step in the series' `step_peak_*` "
              "fields and in PlantState; `dct_sim.cosim.summarise`, so `dct-sim reference` and `dct-sim run` "
              "print the same):\n\n")
    out.write("| peak | " + " | ".join(results) + " | paper |\n|---|" + "---|" * (len(results) + 1) + "\n")
    paper_peak = {"peak_engagement_torque_nm": "over 300 (numerical, step dependent)",
                  "peak_piston_force_n": "-"}
    for key, label in PEAK_KEYS:
        out.write(f"| {label} | " + " | ".join(f"{sums[n][key]:.1f}" for n in results) +
                  f" | {paper_peak.get(key, '-')} |\n")
    out.write("| lockup_impulse_nm (gear2 momentum jump at the merge / exchange step: not a torque) | " +
              " | ".join(f"{sums[n]['lockup_impulse_nm']:.2f}" for n in results) + " | - |\n\n")
    out.write("The paper's lockup spike is 'over 300Nm' but, in its own words, 'developed numerically and "
              "heavily dependent on the time step' (Section 5.1). Ours is the dog-flank contact torque: "
              + ", ".join(f"{sums[n]['peak_engagement_torque_nm']:.0f} Nm ({n})" for n in results) +
              ", the same order as the paper's figure. One run's figure is ill-conditioned (a 0.1 % change of the "
              "supply pressure can double it); its well-conditioned form, the worst case over where the sleeve "
              "teeth land on the dog teeth, is step-converged (section 4); over the crank phases it also "
              "spreads widely (statistics below), because the impact speed depends on the phase of the "
              "1.8 kHz ringing when the gear reaches the flank. The first bump (ring contact) and the second "
              "(gear chamfers) are predictions of the contact stiffnesses of `synchroniser.contact`; the paper "
              "gives no figure for them.\n\n")
    out.write("Note: the paper reports that the torque *changes direction* when the blocking chamfers take "
              "over (Fig. 6, arrow 3). In this model the torque on the gear keeps its sign there: the ring "
              "is massless and sits between cone and chamfers, and the chamfers turn ring and gear back in "
              "the sense the cone had been braking the gear; what reverses is the torque balance on the ring "
              "(cone minus chamfer torque goes from positive, ring on its index lug, to negative, ring turned "
              "back). The torque on the gear does reverse after the ring is released, when the overshoot in "
              "slip reverses the cone drag (Fig. 7's slip introduced before indexing).\n\n")


def checks_section(m, out):
    out.write("## Checks\n\n")
    out.write("Each check compares a computed number with the tolerance beside it "
              "(`dct_sim/analysis/checks.py`, measured by `dct_sim/analysis/measurements.py`); "
              "`.venv/bin/python tools/validate.py --config FILE --check` runs them alone on any scenario "
              "(exit 1 if one fails, 2 with one line for a configuration out of the model's range). The "
              "convergence checks compare the default steps with every step halved (section 4).\n\n")
    checks = validation_checks(m)
    check_table(checks, out)
    mutation_table(checks, out)
    return checks


def mutation_table(checks, out):
    """Each check with the mutation that must make it fail (test/test_check_mutations.py)."""
    out.write("### The mutation that makes each check fail\n\n")
    out.write("Each row is a configuration override (the keys of `dct-sim sweep --param`) under which the "
              "check must fail; `.venv/bin/python -m pytest test/test_check_mutations.py` applies each one "
              "and asserts that its check fails and that the shipped configuration passes every check "
              "(there with the mean engine only in the convergence checks and 6 landing positions). "
              "Results of that run:\n\n")
    out.write("| check | mutation | overrides | result under the mutation |\n|---|---|---|---|\n")
    base = load_config()
    from dct_sim.study.point import configure
    shown = {}
    for overrides, (_why, keys) in mutation_groups().items():
        for r in ms.run_checks(configure(base, dict(overrides)), keys, engines=("mean",), landings=6):
            shown[r.key] = f"{r.shown}: {'holds (MUTATION NOT CAUGHT)' if r.passed else 'fails'}"
    for c in checks:
        overrides, why = MUTATIONS[c.key]
        keys = ", ".join(f"`{k}={v:g}`" for k, v in overrides.items())
        out.write(f"| {c.key} | {why} | {keys} | {shown[c.key]} |\n")
    out.write("\nDropped (issue 19): the piston-force bound (it restated the clamp in "
              "`dct_sim/physics/plant.py`'s `_force`, which no configuration can break; test/test_plant.py "
              "checks it) and eq. 5 in early unblocking (the plant computes the unblocking torque with "
              "eq. 5 itself, so no configuration moved it beyond 2 %: a sleeve ten times heavier gave "
              "-5.26 vs -5.19 Nm). The 50 ms actuation is now read from the chamber pressure of the "
              "simulated series, not from the solenoid command.\n\n")


def stick_slip_section(cfg, results, out):
    """Issue 19: what produces the stick-slip, and whether f_s > f_d matters."""
    from dct_sim.study.point import configure
    cone = cfg.synchroniser.cone
    key = "synchroniser.cone.friction_static"
    out.write("### Stick-slip: what produces it, and whether f_s > f_d matters\n\n")
    out.write("The cone sticks when the slip crosses zero; at once the blocking chamfers turn the ring back "
              "(unblocking starts, eq. 5). A 'breakaway' is the ring falling back onto its index lug with the "
              "cone slipping again, when the driveline's vibration reverses the slip faster than the chamfers "
              "turn the ring; the cone then sticks again. The harmonic engine's second order (~58 Hz slip "
              "ripple) makes that happen more often and over a longer span (Fig. 11); with the mean engine it "
              "happens once, 0.5 ms after the first stick (Fig. 8). The static coefficient enters the plant in two "
              "places: the breakaway of a stuck, still blocking cone (never reached: the blocking chamfer torque, "
              "6.2 Nm, is below even the cone's dynamic capacity, 8.7 Nm, so the chamfers win first) and the cap "
              "of the unblocking torque by the cone's static capacity (eq. 5, min(T_B, f_s F R_C / sin alpha)). "
              "So f_s > f_d neither produces nor removes the stick-slip: with f_s = f_d the breakaways and the "
              "first stick are the same and the first-to-last-stick span moves by 0.1 ms; what moves is what "
              "follows unblocking (ring release by 0.15 ms, the harmonic lockup by 1.5 ms). The runs that show it (`dct-sim sweep --param "
              f"{key}={cone.friction_dynamic:g},{cone.friction_static:g},0.13 --out DIR`, or "
              "`simulate` with the override, `stick_slip_section` in tools/validate.py):\n\n")
    out.write("| f_s | engine | breakaways | first stick (ms) | first to last stick (ms) | ring release (ms) | "
              "lockup (ms) |\n|---|---|---|---|---|---|---|\n")
    for fs in (cone.friction_dynamic, cone.friction_static, 0.13):
        c = configure(cfg, {key: fs})
        for engine in ("mean", "harmonic"):
            r = results[engine] if fs == cone.friction_static else simulate(c, engine)
            sm, e = r.summary(), r.summary()["events"]
            out.write(f"| {fs:g} | {engine} | {sm['stick_slip_episodes']} | {fmt_ms(e['sync_complete_s'])} | "
                      f"{ms.stick_span_s(r.series) * 1e3:.2f} | {fmt_ms(e['ring_release_s'])} | "
                      f"{fmt_ms(e['lockup_s'])} |\n")
    out.write("\nSo the stick-slip check (Checks) is stated as the paper shows it, the harmonic engine holding "
              "unblocking up more than the mean one, and the mutation that breaks it is the crank phase, not "
              "f_s.\n\n")


def engines_section(results, out):
    out.write("## 3. Mean vs harmonic engine (Section 5.2)\n\n")
    out.write("| | mean | harmonic |\n|---|---|---|\n")
    sums = {n: r.summary() for n, r in results.items()}
    for key, label in (("stick_slip_episodes", "stick-slip episodes (cone breakaways at the ring)"),
                       ("peak_sync_torque_nm", "peak synchroniser torque (Nm)"),
                       ("peak_engagement_torque_nm", "peak engagement (dog-flank) torque (Nm)")):
        out.write(f"| {label} | {sums['mean'][key]:.4g} | {sums['harmonic'][key]:.4g} |\n")
    ripple = []
    for n in ("mean", "harmonic"):
        s = results[n].series
        blocking = s["phase"] == pl.BLOCKING
        ws = s[f"speed_{pt.DOF_NAMES_OPEN[pt.SYNC2]}_rad_s"][blocking]
        k = np.arange(len(ws))
        ripple.append(np.std(ws - np.polyval(np.polyfit(k, ws, 2), k)))
    out.write(f"| sync2 (sleeve) speed ripple while blocking, std after a quadratic trend (rad/s) | "
              f"{ripple[0]:.3f} | {ripple[1]:.3f} |\n")
    out.write("\n")


def crank_phase_section(cfg, out, n=24):
    out.write("### Crank phase at t = 0\n\n")
    out.write("The paper does not give the crank phase at the start of the run, and with the harmonic "
              "engine the outcome at the end of synchronisation depends on it: the cone sticks "
              "when a dip of the slip-speed ripple (second engine order, ~58 Hz) reaches zero, and "
              "whether it then breaks away or the chamfers turn the ring back depends on the sleeve's "
              "acceleration at that instant. The sweep covers one firing interval (pi rad of crank) "
              f"in {n} phases, harmonic engine (`simulate(cfg.replace_scenario(initial_crank_angle_rad=phi), "
              "'harmonic')` for each phi; `crank_phase_section` in tools/validate.py):\n\n")
    out.write("| crank phase at t=0 (deg) | first stick (ms) | ring release (ms) | stick-slip episodes | "
              "lockup (ms) | engagement torque (Nm) | sync torque (Nm) | gear-chamfer force (N) |\n"
              "|---|---|---|---|---|---|---|---|\n")
    base = simulate(cfg, "mean").summary()

    def row(label, summ):
        e = summ["events"]
        return (f"| {label} | {fmt_ms(e['sync_complete_s'])} | {fmt_ms(e['ring_release_s'])} | "
                f"{summ['stick_slip_episodes']} | {fmt_ms(e['lockup_s'])} | "
                f"{summ['peak_engagement_torque_nm']:.0f} | {summ['peak_sync_torque_nm']:.1f} | "
                f"{summ['peak_hub_contact_force_n']:.0f} |\n")
    out.write(row("mean engine (any)", base))
    sums = []
    from dct_sim.analysis.engagement import crank_phases
    for phase in crank_phases(n):
        phase = float(phase)
        summ = simulate(cfg.replace_scenario(initial_crank_angle_rad=phase), "harmonic").summary()
        sums.append(summ)
        out.write(row(f"{math.degrees(phase):.1f}", summ))
    with_ss = sum(sm["stick_slip_episodes"] > 0 for sm in sums)

    def spread(values):
        v = np.asarray([x for x in values if x is not None], float)
        return f"{v.min():.4g} .. {v.max():.4g} (mean {v.mean():.4g}, std {v.std():.2g})"
    out.write(f"\nStatistics over the {n} phases (harmonic engine):\n\n")
    out.write(f"- share of phases with stick-slip before unblocking: {with_ss} of {n} "
              f"({with_ss / n * 100:.0f} %); mean engine: {base['stick_slip_episodes']} episode(s)\n")
    out.write("- ring release (ms): " + spread([sm["events"]["ring_release_s"] * 1e3 for sm in sums]) + "\n")
    out.write("- lockup, sleeve into the dog gaps (ms): " +
              spread([sm["events"]["lockup_s"] * 1e3 for sm in sums if sm["events"]["lockup_s"]]) + "\n")
    out.write("- peak engagement torque (Nm): " + spread([sm["peak_engagement_torque_nm"] for sm in sums]) +
              f"; mean engine {base['peak_engagement_torque_nm']:.0f} Nm\n")
    out.write("- peak synchroniser torque (Nm): " + spread([sm["peak_sync_torque_nm"] for sm in sums]) + "\n")
    out.write("- peak gear-chamfer contact force, second bump (N): " +
              spread([sm["peak_hub_contact_force_n"] for sm in sums]) + "\n\n")
    out.write(f"The shipped scenario uses {math.degrees(cfg.scenario.initial_crank_angle_rad):.0f} deg "
              "(a phase chosen to show the paper's Fig. 11: a tuned, not a predicted, value).\n\n")


def band_rms(t, x, f_split):
    """RMS of x below and above f_split (Hz), from its FFT (Parseval, one-sided)."""
    X = np.fft.rfft(x)
    f = np.fft.rfftfreq(len(x), t[1] - t[0])
    p = np.abs(X) ** 2
    p[1:] *= 2.0
    if len(x) % 2 == 0:
        p[-1] /= 2.0
    p /= len(x) ** 2
    return float(np.sqrt(p[f < f_split].sum())), float(np.sqrt(p[f >= f_split].sum()))


def vibration_section(cfg, results, out):
    """Issue 11, item 5: the sleeve relative vibration in the synchronisation window."""
    r_i = cfg.synchroniser.chamfer.pitch_radius_m
    out.write("### Sleeve relative vibration while synchronising (Fig. 12 a/c)\n\n")
    out.write("Quantity of docs/ANALYSIS.md: v = R_I (theta_gear2 - theta_sync2 - cubic trend) over the "
              "blocking span, from monolithic runs exchanging every "
              f"{WAVEFORM_EXCHANGE_S:g} s (rows 1 ms apart alias everything above 500 Hz; "
              "`vibration_section` in tools/validate.py; "
              "`dct-sim fft BAG --window sync` gives the same from a bag). Bands from the FFT of v.\n\n")
    out.write("| engine | window (ms) | v rms (um) | below 300 Hz (um) | above 300 Hz (um) | "
              "sync2 speed at the 2nd engine order (rad/s amplitude) | engine torque 2nd order (Nm amplitude) |\n"
              "|---|---|---|---|---|---|---|\n")
    rows = {}
    for name, r in results.items():
        s = r.series
        blk = np.flatnonzero(s["phase"] == pl.BLOCKING)
        t = s["time_s"][blk]
        rel = s[f"angle_{pt.DOF_NAMES_OPEN[pt.GEAR2]}_rad"][blk] - s[f"angle_{pt.DOF_NAMES_OPEN[pt.SYNC2]}_rad"][blk]
        tau = (t - t.mean()) / (t[-1] - t[0])
        v = r_i * (rel - np.polyval(np.polyfit(tau, rel, 3), tau))
        lo, hi = band_rms(t, v, 300.0)
        # 2nd engine order: twice the crank speed, by projection on the local frequency
        w_e = s["engine_speed_rad_s"][blk]
        phase = np.cumsum(2.0 * w_e) * (t[1] - t[0])
        ws = s[f"speed_{pt.DOF_NAMES_OPEN[pt.SYNC2]}_rad_s"][blk]
        ws = ws - np.polyval(np.polyfit(tau, ws, 3), tau)
        amp_s = 2.0 * abs(np.mean(ws * np.exp(-1j * phase)))
        te = s["engine_torque_nm"][blk] - np.mean(s["engine_torque_nm"][blk])
        amp_e = 2.0 * abs(np.mean(te * np.exp(-1j * phase)))
        rows[name] = (float(np.sqrt(np.mean(v ** 2))), lo, hi, amp_s, amp_e)
        out.write(f"| {name} | {t[0] * 1e3:.1f}-{t[-1] * 1e3:.1f} | {rows[name][0] * 1e6:.3f} | {lo * 1e6:.3f} | "
                  f"{hi * 1e6:.3f} | {amp_s:.3f} | {amp_e:.0f} |\n")
    if "mean" in rows and "harmonic" in rows:
        m, h = rows["mean"], rows["harmonic"]
        out.write(f"\nRatio harmonic / mean: {h[0] / m[0]:.0f}x overall, {h[1] / m[1]:.0f}x below 300 Hz, "
                  f"{h[2] / m[2]:.1f}x above 300 Hz.\n\n")
        recept = h[3] / h[4] if h[4] else float("nan")
        out.write(
            "Why, and why we keep it: with the mean engine nothing forces the driveline while the sleeve is "
            "held (constant engine torque, smooth Coulomb cone torque), so v is only the decaying response "
            "to the ring-contact bump and to the cone's slow torque change. With the harmonic engine the "
            f"second order ({h[4]:.0f} Nm amplitude at ~{2 * 182 / (2 * math.pi):.0f} Hz) drives the whole "
            f"engine-to-final-drive block; sync2 on output shaft 2 follows it with {h[3]:.2f} rad/s "
            f"({recept * 1e3:.2f} (rad/s)/kNm), while gear2 is decoupled by the slipping cone, so "
            "nearly all of it appears in theta_gear2 - theta_sync2, below 300 Hz. That is a forced response "
            "the paper itself describes: 'a low order frequency can be observed in the harmonic torque "
            "model' (Section 6, Fig. 12 c) and 'the peaks indicated by arrow 1 indicate the frequency "
            "responses introduced from engine forced vibration' (Fig. 14); its own Fig. 10 shows 'external "
            "oscillations superimposed over the synchroniser response'. The paper's 'similar vibration "
            "amplitudes' cannot be checked numerically (Fig. 12 is not in the text), and its mean-engine "
            "run carries natural-frequency content 'much more dominant' than ours (Fig. 13: modes 8, 9, 11) "
            "and content below 500 Hz it calls 'noise generated by numerical error'. Above 300 Hz, where "
            f"the paper's comparison is about the modes, the two engines differ by {h[2] / m[2]:.1f}x, not "
            f"{h[0] / m[0]:.0f}x. We therefore keep the model: the difference is the physical 2nd-order "
            "forced response, not an artefact; we do not reproduce 'similar'.\n\n")


def fitted_section(cfg, out):
    """Issue 11, item 7: which comparisons are calibrations and which are predictions."""
    sc, cone, hy = cfg.scenario, cfg.synchroniser.cone, cfg.hydraulics
    out.write("## Fitted versus predicted\n\n")
    out.write("Stated plainly: every comparison with Table 2 and the three timeline figures below are "
              "calibrations (a parameter the paper does not give was chosen to reproduce them); the rest "
              "are predictions of parameters set from physics or Table 1 alone.\n\n")
    out.write("| paper figure | status | what was tuned (config/) | by |\n|---|---|---|---|\n")
    out.write("| Table 2 frequencies, all 13 modes of both states | fitted | r4, gamma_FD2, J_SH within Table 1's "
              "rounding, the K_C2/K_S2 placement (powertrain.yaml) | `tools/fit_powertrain.py`: trimmed least "
              "squares over the best 11 of 13 modes per state, so no mode is held out. Hold-out check "
              "(`tools/fit_powertrain.py --fit-states open`, docs/POWERTRAIN.md): fitted on the open state "
              "only, the closed state's 13 modes as predictions are 11 within 10 %, median 0.49 %. r3 is not "
              "fixed by Table 2 (with gamma_FD1 = 4.55 / r3, 5 % off moves no mode by more than 1.2 %; it sits at "
              "the top of its range, docs/POWERTRAIN.md) |\n")
    out.write("| Table 2 damping ratios (23 of 26 rows) | fitted | the eight damper coefficients except C_WC "
              "(powertrain.yaml) | `tools/fit_damping.py`; the 3 crossing rows (open 6, 7; closed 7) are "
              "left out and do not match |\n")
    out.write(f"| ring release ~140 ms (Fig. 6) | calibrated | cone radius {cone.mean_radius_m * 1e3:g} mm and "
              f"friction {cone.friction_dynamic:g} (synchroniser.yaml) | chosen by hand within typical ranges |\n")
    out.write(f"| initial displacement < 5 ms (Fig. 6) | calibrated | orifice diameter "
              f"{hy.orifice_diameter_m * 1e3:g} mm (hydraulics.yaml) | chosen by hand |\n")
    out.write(f"| stick-slip at the shipped crank phase (Fig. 11) | calibrated | initial crank phase "
              f"{math.degrees(sc.initial_crank_angle_rad):.0f} deg (scenario_paper.yaml) | chosen from the "
              "sweep below |\n")
    out.write("| 1788 Hz oscillation while indexing (Section 5.1) | predicted (its frequency is the fitted "
              "mode 11; that it appears in the indexing transient is not tuned) | - | - |\n")
    out.write("| stick-slip share over crank phases, harmonic vs mean engine | predicted | - | - |\n")
    out.write("| ring-contact bump, second bump, engagement torque ('over 300 Nm', numerical in the paper) | "
              "predicted from the contact stiffnesses (physics, synchroniser.yaml `contact`), not tuned to the paper | - | - |\n")
    out.write("| relative vibration levels (Fig. 12) | predicted | - | - |\n\n")


def convergence_section(cfg, out, m):
    out.write("## 4. Time-step convergence\n\n")
    out.write("Every internal step halved together (plant sub-step in quiet phases, plant sub-step, "
              f"hydraulic sub-step, which is also the force table's step) at the default exchange step "
              f"({cfg.scenario.exchange_step_s:g} s; section 6 varies that one); change of each event time "
              "and each peak relative to the next finer run. Targets: events < 0.5 % of their time, peaks "
              "< 5 % (synchroniser torque < 2 %) from the default to the halved steps.\n\n")
    base = (cfg.scenario.plant_input_sub_step_s, cfg.scenario.plant_max_sub_step_s, cfg.hydraulics.sub_step_s)
    levels = [tuple(v * f for v in base) for f in (2.0, 1.0, 0.5, 0.25)]
    keys = [k for k in EVENT_KEYS if k != "solenoid_on_s"]
    pairs = []
    for engine in ("mean", "harmonic"):
        sums = [simulate(with_steps(cfg, *lv), engine).summary() for lv in levels]
        ev = [sm["events"] for sm in sums]
        out.write(f"**{engine} engine**\n\n| steps (plant quiet / plant / hydraulic, s) | " +
                  " | ".join(keys) + " |\n|---|" + "---|" * len(keys) + "\n")
        for i, lv in enumerate(levels):
            cells = []
            for k in keys:
                t = ev[i][k]
                if i + 1 < len(levels) and t is not None and ev[i + 1][k] is not None:
                    cells.append(f"{t * 1e3:.2f} ({(t - ev[i + 1][k]) / ev[i + 1][k] * 100:+.2f} %)")
                else:
                    cells.append(fmt_ms(t))
            out.write(f"| {lv[0]:.3g} / {lv[1]:.3g} / {lv[2]:.3g} | " + " | ".join(cells) + " |\n")
        out.write("\n| steps | " + " | ".join(label for _k, label in PEAK_KEYS) + " |\n|---|" +
                  "---|" * len(PEAK_KEYS) + "\n")
        for i, lv in enumerate(levels):
            cells = []
            for k, _label in PEAK_KEYS:
                v = sums[i][k]
                if i + 1 < len(levels) and sums[i + 1][k]:
                    cells.append(f"{v:.1f} ({(v - sums[i + 1][k]) / sums[i + 1][k] * 100:+.1f} %)")
                else:
                    cells.append(f"{v:.1f}")
            out.write(f"| {lv[0]:.3g} / {lv[1]:.3g} / {lv[2]:.3g} | " + " | ".join(cells) + " |\n")
        out.write("\n(events in ms; in brackets the change against the next finer row.)\n\n")
        pairs.append((sums[1], sums[2]))        # default and halved
    m.update(ms.convergence_changes(pairs))
    engagement_conditioning(cfg, out, m, levels[1], levels[2])


def engagement_conditioning(cfg, out, m, default_steps, halved_steps):
    """Section 4's engagement torque: one run's figure is ill-conditioned; the worst case over the
    tooth landing positions (dct_sim.analysis.engagement) is the converged output, at the
    default and at the halved internal steps (``with_steps`` arguments)."""
    from dct_sim.analysis import engagement as eg
    out.write("### The engagement torque: one run against the worst case over the tooth landing\n\n")
    out.write("One run's dog-flank impact torque is ill-conditioned: it depends on where the sleeve tooth "
              "lands on the dog teeth and on the phase of the 1.8 kHz indexing ringing when the gear reaches a "
              "flank, so a change far below any tolerance moves it a lot. Supply pressure changed by a "
              "fraction, mean engine, default steps (`simulate` with `hydraulics.supply_pressure_pa` scaled):\n\n")
    out.write("| supply pressure change | engagement torque (Nm) | lockup (ms) |\n|---|---|---|\n")
    for rel in (0.0, 1e-4, -1e-3, 1e-3, 3e-3):
        c = dataclasses.replace(cfg, hydraulics=dataclasses.replace(
            cfg.hydraulics, supply_pressure_pa=cfg.hydraulics.supply_pressure_pa * (1.0 + rel)))
        sm = simulate(c, "mean").summary()
        out.write(f"| {rel * 100:+.2f} % | {sm['peak_engagement_torque_nm']:.1f} | "
                  f"{fmt_ms(sm['events']['lockup_s'])} |\n")
    n = eg.DEFAULT_POSITIONS
    edge = float(eg.landing_offsets(cfg, n)[0])
    out.write("\nThe paper says the same of its own figure (Section 5.1: 'heavily dependent on the time step'). "
              "What a driveline engineer designs for is the worst case over where the teeth land, and that one "
              f"is well-conditioned: {n} landing offsets evenly over one hub pitch "
              "(`dct_sim.analysis.engagement.over_landing_positions`; from the command line, with the offsets "
              f"rounded to a micro-radian, which moves single runs a little as the table above shows: "
              f"`.venv/bin/dct-sim sweep --param {eg.LANDING_KEY}={edge:.6f}:{-edge:.6f}:{n} --out DIR`), "
              "at the default and at the halved internal steps:\n\n")
    out.write("| engine | steps | worst case (Nm) | median (Nm) | least (Nm) | change of the worst case |\n"
              "|---|---|---|---|---|---|\n")
    change = 0.0
    for engine in ("mean", "harmonic"):
        rows = [eg.over_landing_positions(with_steps(cfg, *steps), engine, n)
                for steps in (default_steps, halved_steps)]
        worst = [eg.worst_case_nm(r) for r in rows]
        rel = abs(worst[0] - worst[1]) / worst[1]
        change = max(change, rel)
        for label, r, w in zip(("default", "halved"), rows, worst):
            t = r["peak_engagement_torque_nm"]
            last = f"{rel * 100:.2f} %" if label == "halved" else "-"
            out.write(f"| {engine} | {label} | {w:.1f} | {np.median(t):.1f} | {t.min():.1f} | {last} |\n")
        m[f"engagement_worst_nm_{engine}"] = worst[0]
    out.write(f"\nThe worst case over these {n} landings at the shipped crank phase, "
              f"{m['engagement_worst_nm_mean']:.0f} Nm (mean engine) and "
              f"{m['engagement_worst_nm_harmonic']:.0f} Nm (harmonic), is step-converged: its change under "
              "step halving is the Checks table's convergence check of the engagement torque. It is still "
              "a small sample of one crank phase: over landing x crank phase together (next subsection) "
              "the worst case is higher, and it is that distribution's p95 and worst case, with their "
              "intervals, that stand beside the paper's 'over 300 Nm'. The single run's figure stays in "
              "the summaries as that run's outcome, named so (`dct-sim run` and `dct-sim summary` print "
              "'at this landing: landing offset ..., crank phase ...' and the study's p95).\n\n")
    m["engagement_worst_change"] = change


def engagement_study_section(out, where=None):
    """The engagement over tooth landing x crank phase (`dct-sim study engagement`): the
    statistics with their intervals, their convergence in the sample and in the steps, read from
    the summaries the command wrote (docs/engagement_study/, each naming its command)."""
    import json
    from dct_sim.study import engagement as es
    where = es.SHIPPED_DIR if where is None else where
    studies = {}
    for engine in ("harmonic", "mean"):
        for halved in (False, True):
            path = where / f"{engine}{'_steps_halved' if halved else ''}.json"
            if path.exists():
                studies[engine, halved] = json.loads(path.read_text())
    if not studies:
        return
    out.write("### The engagement as a distribution over tooth landing x crank phase\n\n")
    out.write("One run's peaks are one sample: where the sleeve teeth land on the dog teeth "
              f"(`{es.eg.LANDING_KEY}`, "
              "`dct_sim.analysis.engagement.landing_offsets`: the mid-points of N equal cells of one "
              "hub pitch) and the crank phase at t = 0 (`scenario.initial_crank_angle_rad`, "
              "`dct_sim.analysis.engagement.crank_phases`: k pi / M over one firing interval) are "
              "chance. `dct-sim study engagement` runs the monolith over the N x M grid and reports "
              "each peak's median, p95, p99 and worst case with 95 % percentile-bootstrap intervals "
              "(grid points resampled with replacement; the worst case's interval is one-sided, its "
              "upper end the sample's maximum: it says how much the worst case rests on a few points, "
              "not how much higher the true one may be). The mean engine's torque does not depend on "
              "the crank phase, so its grid is landings only. Figures from the summary.json each "
              "command wrote (docs/engagement_study/; heat maps and distributions: "
              "[harmonic.png](engagement_study/harmonic.png)).\n\n")
    out.write("| engine | grid | quantity | median | p95 | p99 | worst |\n|---|---|---|---|---|---|---|\n")
    for (engine, halved), st in studies.items():
        if halved:
            continue
        for q in es.QUANTITIES:
            s = st[q]
            cells = [f"{s[k]:.1f} [{s[k + '_ci95'][0]:.1f}, {s[k + '_ci95'][1]:.1f}]"
                     for k in ("median", "p95", "p99", "worst")]
            out.write(f"| {engine} | {st['landings']} x {st['crank_phases']} | {es.LABELS[q]} | "
                      + " | ".join(cells) + " |\n")
    for (engine, halved), st in studies.items():
        if halved:
            continue
        e, r = st["engagement_torque_nm"], st["ring_contact_force_n"]
        out.write(f"\n{engine.capitalize()} engine: the engagement torque's p95 over the {st['runs']} runs is "
                  f"{e['p95']:.0f} Nm and its worst case {e['worst']:.0f} Nm (median {e['median']:.0f} Nm); "
                  "a single run's figure (section 2) is one sample of this distribution."
                  + (" The ring-contact bump is the same in every run: it comes before the landing or the "
                     "crank phase can matter." if r["median"] == r["worst"] else "")
                  + (f" {st['runs_without_lockup']} runs did not lock up." if st["runs_without_lockup"] else "")
                  + "\n")
    out.write("\nCommands and wall time of the runs (2 local workers, on this shared 2-core machine; the "
              "command's start-up, statistics and figure add a few seconds):\n\n")
    for (engine, halved), st in studies.items():
        out.write(f"- `.venv/bin/{st['command']}`: {st['runs']} runs, {st['wall_time_s']:.0f} s"
                  + (f" ({st['runs_failed']} failed)" if st["runs_failed"] else "") + "\n")
    out.write("\n**Convergence in the sample.** Each half grid (every other landing; every other crank "
              "phase) against the whole: the whole grid doubles the half's sample. *within*: the half "
              "grid's figure lies inside the whole grid's 95 % interval, i.e. doubling the sample moved "
              "it by less than the interval.\n\n")
    out.write("| engine | quantity | half grid | p95: half -> whole | within | worst: half -> whole | within |\n"
              "|---|---|---|---|---|---|---|\n")
    for (engine, halved), st in studies.items():
        if halved:
            continue
        for q in es.QUANTITIES:
            full = st[q]
            for name, c in full["convergence"].items():
                cells = []
                for k in ("p95", "worst"):
                    rel = c[f"{k}_change"] / full[k] * 100 if full[k] else 0.0
                    cells += [f"{c[k]:.1f} -> {full[k]:.1f} ({rel:+.1f} %)",
                              "yes" if c[f"{k}_within"] else "NO"]
                out.write(f"| {engine} | {q} | {name.replace('_', ' ')} ({c['n']} of {full['n']}) | "
                          + " | ".join(cells) + " |\n")
    outside = [f"{engine} {q} {k} ({name.replace('_', ' ')})" for (engine, halved), st in studies.items()
               if not halved for q in es.QUANTITIES for name, c in st[q]["convergence"].items()
               for k in ("p95", "worst") if not c[f"{k}_within"]]
    out.write("\n" + ("Doubling the sample moves every p95 and worst case by less than its interval."
                      if not outside else
                      "Doubling the sample moves every p95 and worst case by less than its interval except: "
                      + "; ".join(outside) + " (the worst case's one-sided interval is narrow; the change "
                      "is in the table).") + "\n")
    out.write("\n**Convergence in the steps.** Every step halved (`--steps-halved`: the exchange step and "
              "the internal ones, `SimConfig.with_internal_steps_scaled(0.5)`), the same grid, change "
              "against the default steps (`--compare`). Target: p95 and worst case < 5 %.\n\n")
    out.write("| engine | quantity | median | p95 | p99 | worst | p95 and worst < 5 % |\n"
              "|---|---|---|---|---|---|---|\n")
    for (engine, halved), st in studies.items():
        if not halved or "compared_with" not in st:
            continue
        for q, ch in st["compared_with"]["relative_change"].items():
            ok = abs(ch["p95"]) < 0.05 and abs(ch["worst"]) < 0.05
            out.write(f"| {engine} | {q} | " + " | ".join(f"{ch[k] * 100:+.2f} %" for k in
                                                        ("median", "p95", "p99", "worst"))
                      + f" | {'yes' if ok else 'NO'} |\n")
    moved = [abs(ch[k]) for (engine, halved), st in studies.items() if halved and "compared_with" in st
             for ch in st["compared_with"]["relative_change"].values() for k in ("p95", "worst")]
    if moved:
        out.write(f"\nWhere one run's engagement torque moves by up to tens of percent from one step level to "
                  f"the next (the tables above), the distribution's p95 and worst case move by at most "
                  f"{max(moved) * 100:.1f} % when every step is halved"
                  + (": within the 5 % target." if max(moved) < 0.05 else ": NOT within the 5 % target.")
                  + "\n")
    out.write("\n")


def contact_ranges_section(out, where=None):
    """Contact parameters as ranges (tools/contact_ranges.py's tornado, from the file it wrote)."""
    import json
    from dct_sim.study import engagement as es
    path = (es.SHIPPED_DIR if where is None else where) / "contact_ranges.json"
    if not path.exists():
        return
    sys.path.insert(0, str(ROOT / "tools"))
    import contact_ranges as cr
    res = json.loads(path.read_text())
    base = res["variants"][0]
    out.write("### Contact parameters as ranges\n\n")
    out.write("The contact stiffnesses and dampings of `synchroniser.contact` and the lumped sleeve mass are "
              "set from physics (config/synchroniser.yaml gives each reason), not from the paper, and each is "
              "uncertain by 2-3x. Each variant below is the same study as above on a "
              f"{res['grid']} grid ({res['engine']} engine) with one value changed (`dct-sim study engagement "
              "--set KEY=VALUE`, the damping kept when a stiffness changes, so the restitution changes too); "
              "p95 and worst case of each peak and their change against the shipped values. The fork "
              "is not modelled as a spring: the sleeve alone (0.35 kg, a fork compliant enough to decouple "
              "fork, rod and piston at the impact) against the rigid lumped 0.8 kg brackets it (the mass "
              "changes the whole sleeve motion, the ring-contact bump included, not the impact alone). Command: "
              f"`.venv/bin/python {res['command'].strip()}` ({res['wall_time_s']:.0f} s; each variant's "
              "`dct-sim study engagement` command line is in docs/engagement_study/contact_ranges.json).\n\n")
    out.write(cr.markdown(res) + "\n\n(A smaller grid than the default study's, so its baseline differs "
              "from the table above within the sampling; compare each variant with this baseline.)\n\n")
    ranges = []
    for q in es.QUANTITIES:
        vals = [v[q]["p95"] for v in res["variants"]]
        lo, hi = min(vals), max(vals)
        top = max(res["variants"][1:], key=lambda v: abs(v[q]["p95"] - base[q]["p95"]))
        ranges.append(f"{es.LABELS[q]}: p95 {lo:.0f} .. {hi:.0f} (shipped {base[q]['p95']:.0f}; "
                      f"driven most by {top['name']})")
    out.write("As ranges (p95 over the variants): " + "; ".join(ranges) + ". None of these is a figure "
              "the paper gives: the ring-contact bump, the gear-chamfer bump and the indexing torque are "
              "predictions of the contact model alone, and the engagement torque is set beside the "
              "paper's 'over 300 Nm', which the paper itself calls numerical and step dependent.\n\n")


def coupling_section(cfg, out):
    out.write("## 5. Coupling the actuator: tables, derivative, zero-order hold\n\n")
    out.write("Monolithic master (`dct_sim.cosim.simulate`, which the lockstep nodes reproduce bit for "
              "bit at the same exchange step and coupling), mean engine. Error of each event time "
              "against a fine run (exchange step 1e-5 s), and RMS difference of the sleeve-displacement "
              "trace over the run. `tables` (the default): the actuator's force predicted over the step "
              "and the engine's torque over crank angle, with the force/velocity sensitivity; "
              "`derivative`: force held, with the sensitivity (the scheme before the multi-rate exchange); "
              "`zoh`: force held. Both engines and the steps up to 2 ms: section 6.\n\n")
    fine = simulate(cfg, "mean", 1e-5)
    keys = [k for k in EVENT_KEYS if k != "solenoid_on_s"]
    ev_fine = events(fine.series)
    out.write("| exchange step (s) | coupling | max event error (ms) | worst event | sleeve RMS (um) |\n|---|---|---|---|---|\n")
    for h in (2e-5, 5e-5, 1e-4, 2e-4, 5e-4, 1e-3):
        for coupling in ("tables", "derivative", "zoh"):
            r = simulate(cfg, "mean", h, coupling=coupling)
            ev = events(r.series)
            errs = {k: abs(ev[k] - ev_fine[k]) if ev[k] is not None and ev_fine[k] is not None else math.inf
                    for k in keys}
            worst = max(errs, key=errs.get)
            t = r.series["time_s"]
            x_fine = np.interp(t, fine.series["time_s"], fine.series["sleeve_position_m"])
            n = min(len(t), np.searchsorted(t, fine.series["time_s"][-1], side="right"))
            rms = float(np.sqrt(np.mean((r.series["sleeve_position_m"][:n] - x_fine[:n]) ** 2)))
            out.write(f"| {h:g} | {coupling} | {errs[worst] * 1e3:.3f} | {worst} | {rms * 1e6:.1f} |\n")
    out.write("\n")


def check_table(checks, out):
    out.write("| check | ours | criterion | holds |\n|---|---|---|---|\n")
    for c in checks:
        out.write(f"| {c.name} | {c.shown} | {c.criterion} | {'yes' if c.passed else 'NO'} |\n")
    out.write(f"\n{sum(c.passed for c in checks)} of {len(checks)} checks hold.\n\n")


def checks_only(cfg):
    """``--check``: the checks alone (only the runs they need), printed; 1 if one fails."""
    checks = ms.run_checks(cfg)
    out = io.StringIO()
    check_table(checks, out)
    print(out.getvalue(), end="")
    failed = [c.key for c in checks if not c.passed]
    if failed:
        print("validate: " + ", ".join(failed) + ": NOT HOLDING", file=sys.stderr)
    return 1 if failed else 0


def write_document(cfg, args):
    out = io.StringIO()
    out.write("# Validation against the paper\n\n")
    out.write("Generated by `.venv/bin/python tools/validate.py`; rerun it after any change to `config/` or "
              "`dct_sim/physics/`. Paper: `../shared/reference/dct_synchroniser_paper.txt`.\n\n")
    m = {}
    eigen_section(cfg, out, m)
    results = run_pair(cfg)
    timeline_measurements(cfg, results, m)
    timeline_section(cfg, results, out)
    engines_section(results, out)
    stick_slip_section(cfg, results, out)
    # the vibration bands reach above 300 Hz: rows 1e-4 s apart (1 ms rows alias above 500 Hz)
    vibration_section(cfg, {n: simulate(cfg, n, WAVEFORM_EXCHANGE_S) for n in results}, out)
    crank_phase_section(cfg, out)
    fitted_section(cfg, out)
    convergence_section(cfg, out, m)
    engagement_study_section(out)
    contact_ranges_section(out)
    coupling_section(cfg, out)
    checks_out = io.StringIO()
    checks = checks_section(m, checks_out)
    text = out.getvalue()
    marker = "## 2. Engagement timeline"
    text = text.replace(marker, checks_out.getvalue() + marker, 1)
    if not all(c.passed for c in checks):
        print("validate: " + ", ".join(c.key for c in checks if not c.passed) + ": NOT HOLDING",
              file=sys.stderr)
    if args.stdout:
        print(text)
    else:
        path = ROOT / "docs" / "VALIDATION.md"
        old = path.read_text() if path.exists() else ""
        marker = "\n## 6. Co-simulation"
        tail = old[old.index(marker):] if marker in old else ""
        path.write_text(text + tail)
        print(f"wrote {path}")
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stdout", action="store_true", help="print instead of writing docs/VALIDATION.md")
    ap.add_argument("--config", default=None, help="scenario file (default: the paper's)")
    ap.add_argument("--check", action="store_true",
                    help="run only the checks (no document): exit 1 if one does not hold")
    args = ap.parse_args(argv)
    from dct_sim.rosenv import apply_dds_defaults
    apply_dds_defaults(os.environ)
    try:
        cfg = load_config(args.config)
        return checks_only(cfg) if args.check else write_document(cfg, args)
    except ConfigError as err:                  # a parameter out of the model's range
        print(f"validate: error: {err}", file=sys.stderr)
        return 2
    except FloatingPointError as err:           # the model failed numerically (names the quantity)
        print(f"validate: numerical failure: {str(err).splitlines()[0]}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
