"""Every validation check (dct_sim.analysis.checks) holds for in-tolerance numbers and fails
when its input is perturbed beyond the stated tolerance: none is hard-coded to pass."""
import pytest

from dct_sim.analysis import checks as ck

NOMINAL = {
    "actuation_s": 0.05005, "initial_displacement_s": 0.0044,
    "blocking_sleeve_travel_m": 1e-7, "ring_chamfer_depth_m": 5e-4,
    "cone_before_nm": -8.7, "chamfer_before_nm": -6.2,
    "ring_release_s": 0.1375, "indexing_freq_hz": 1795.0,
    "stick_slip_harmonic": 2, "stick_slip_mean": 1, "stick_span_harmonic_s": 0.016,
    "stick_span_mean_s": 0.0017,
    "event_change": 0.001, "sync_peak_change": 0.003, "ring_force_peak_change": 0.003,
    "hub_force_peak_change": 0.01, "piston_peak_change": 0.005, "engagement_worst_change": 0.02,
    "open_freq_within": 12, "open_freq_median": 0.006, "open_damping_within": 10,
    "closed_freq_within": 11, "closed_freq_median": 0.003, "closed_damping_within": 10,
    "fitted_r4_error": 0.003, "fitted_fd2_error": 0.009, "fitted_jsh_error": 0.0005,
}

# one perturbation per input, each beyond the tolerance of the check that reads it
PERTURBED = {
    "actuation_s": 0.0511, "initial_displacement_s": 0.0051,
    "blocking_sleeve_travel_m": 1.1e-5, "ring_chamfer_depth_m": 4e-6,
    "cone_before_nm": -6.0, "chamfer_before_nm": -9.0,
    "ring_release_s": 0.1551, "indexing_freq_hz": 1788.0 * 1.025,
    "stick_slip_harmonic": 1, "stick_slip_mean": 3, "stick_span_harmonic_s": 0.001,
    "stick_span_mean_s": 0.02,
    "event_change": 0.0051, "sync_peak_change": 0.021, "ring_force_peak_change": 0.051,
    "hub_force_peak_change": 0.051, "piston_peak_change": 0.051, "engagement_worst_change": 0.051,
    "open_freq_within": 10, "open_freq_median": 0.031, "open_damping_within": 8,
    "closed_freq_within": 10, "closed_freq_median": 0.031, "closed_damping_within": 8,
    "fitted_r4_error": 0.016, "fitted_fd2_error": 0.016, "fitted_jsh_error": 0.016,
}


def test_nominal_numbers_pass_every_check():
    results = ck.validation_checks(NOMINAL)
    assert results and all(c.passed for c in results), [c.name for c in results if not c.passed]


def test_every_input_is_read_by_a_check():
    read = {k for c in ck.validation_checks(NOMINAL) for k in c.inputs}
    assert read == set(NOMINAL) == set(PERTURBED)


@pytest.mark.parametrize("key", sorted(PERTURBED))
def test_each_check_fails_when_its_input_is_perturbed(key):
    m = dict(NOMINAL, **{key: PERTURBED[key]})
    failed = [c for c in ck.validation_checks(m) if not c.passed]
    assert failed and all(key in c.inputs for c in failed), (key, [c.name for c in failed])


def test_actuation_must_follow_50_ms_not_precede_it():
    for t, ok in ((0.0500, True), (0.0509, True), (0.0499, False), (0.0511, False)):
        check = next(c for c in ck.validation_checks(dict(NOMINAL, actuation_s=t)) if c.key == "actuation")
        assert check.passed is ok, t


def test_partial_gives_only_the_checks_whose_inputs_are_there():
    got = ck.validation_checks({"ring_release_s": 0.14}, partial=True)
    assert [c.key for c in got] == ["ring_release"] and got[0].passed


def test_indexing_check_is_not_a_resolution_band():
    """Was 1788 +/- 179 Hz (one FFT bin): now 2 %."""
    for f, ok in ((1788 * 1.019, True), (1788 * 0.981, True), (1788 * 1.05, False), (1700, False)):
        m = dict(NOMINAL, indexing_freq_hz=f)
        check = next(c for c in ck.validation_checks(m) if "indexing_freq_hz" in c.inputs)
        assert check.passed is ok, f


@pytest.mark.parametrize("ours,paper,ok", [
    (0.0026, 0.26, True), (0.0019, 0.26, True), (0.0017, 0.26, False),
    (0.00013, 0.01, True),       # 0.013 % is within 30 % of 0.01 %
    (0.000149, 0.01, True),      # 0.0149 % rounds to 0.01 %
    (0.00022, 0.01, False), (0.0058, 0.19, False), (0.00145, 0.2, True), (0.0012, 0.44, False),
])
def test_damping_match_rule(ours, paper, ok):
    assert ck.damping_matches(ours, paper) is ok
