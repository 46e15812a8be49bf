"""Every stated figure means what it says: intervals cover what they claim, risks are the risks of the
rule used, uncertainties are refused where their formula does not hold. Checked against scipy.stats,
closed forms, simulation and evo."""

import numpy as np
import pytest
from scipy import stats

from rigval.metrology.decision import (CONFORMS, DOES_NOT_CONFORM, INCONCLUSIVE, decide, decide_consistency,
                                       decide_std)
from rigval.metrology.statistics import describe, quantile_interval, rms_interval
from rigval.metrology.uncertainty import Budget, Component, type_a


# --- specific risk -------------------------------------------------------------------------------------------

def test_value_on_a_closed_limit_with_no_uncertainty_conforms_with_no_risk():
    v = decide(0.0, 0.0, upper=0.0)
    assert v.outcome == CONFORMS and v.risk == 0.0


def test_risk_counts_both_limits_of_the_normal_model():
    v = decide(0.0, 0.125, lower=-0.125, upper=0.125, k=2.0)
    assert v.outcome == CONFORMS
    assert v.risk == pytest.approx(2 * stats.norm.sf(2.0), rel=1e-12)          # 4.55 %, not 2.28 %


def test_inconclusive_states_no_risk_and_rejection_states_its_own():
    assert np.isnan(decide(0.1, 0.05, upper=0.12).risk)
    v = decide(0.3, 0.1, upper=0.12, k=2.0)
    assert v.outcome == DOES_NOT_CONFORM
    assert v.risk == pytest.approx(stats.norm.cdf((0.12 - 0.3) / 0.05), rel=1e-12)


# --- standard deviations against a limit --------------------------------------------------------------------

def test_std_whose_lower_bound_is_above_the_limit_does_not_conform():
    n, s, limit = 30, 1.5, 1.0
    lo = np.sqrt((n - 1) * s**2 / stats.chi2.ppf(0.975, n - 1))
    assert lo > limit                                                           # the case of the defect
    v = decide_std(s, n, upper=limit)
    assert v.outcome == DOES_NOT_CONFORM
    assert v.U_low == pytest.approx(s - lo, rel=1e-12)
    assert v.risk == pytest.approx(stats.chi2.sf((n - 1) * s**2 / limit**2, n - 1), rel=1e-9)


def test_std_verdicts_follow_the_chi_square_bounds_on_each_side():
    n, limit = 50, 1.0
    hi_factor = np.sqrt((n - 1) / stats.chi2.ppf(0.025, n - 1))
    lo_factor = np.sqrt((n - 1) / stats.chi2.ppf(0.975, n - 1))
    assert decide_std(0.99 / hi_factor, n, upper=limit).outcome == CONFORMS
    assert decide_std(1.01 / hi_factor, n, upper=limit).outcome == INCONCLUSIVE
    assert decide_std(0.99 / lo_factor, n, upper=limit).outcome == INCONCLUSIVE
    assert decide_std(1.01 / lo_factor, n, upper=limit).outcome == DOES_NOT_CONFORM


def test_consistency_test_rejects_at_its_level():
    dof = 27
    crit = stats.chi2.ppf(0.99, dof)
    assert decide_consistency(0.99 * crit, dof, alpha=0.01).outcome == CONFORMS
    v = decide_consistency(1.01 * crit, dof, alpha=0.01)
    assert v.outcome == DOES_NOT_CONFORM and v.risk == pytest.approx(stats.chi2.sf(1.01 * crit, dof))
    assert decide_consistency(np.nan, 0).outcome == INCONCLUSIVE


# --- GUM: refuse where the formula does not hold --------------------------------------------------------------

def test_welch_satterthwaite_refuses_correlated_finite_dof_inputs():
    b = Budget([Component("a", 1.0, 1.0, 10, "A"), Component("b", 1.0, 1.0, 10, "A")],
               correlation=np.array([[1.0, -0.9], [-0.9, 1.0]]))
    with pytest.raises(ValueError, match="Welch-Satterthwaite"):
        b.dof_eff
    ok = Budget([Component("a", 1.0), Component("b", 1.0)], correlation=np.array([[1.0, -0.9], [-0.9, 1.0]]))
    assert ok.u_c == pytest.approx(np.sqrt(2 - 1.8)) and np.isinf(ok.dof_eff)


def test_zero_dof_and_single_sample_type_a_are_refused():
    with pytest.raises(ValueError, match="degrees of freedom"):
        Component("a", 1.0, dof=0)
    with pytest.raises(ValueError, match="at least 2 samples"):
        type_a([1.0], "x")


# --- intervals cover what they claim ----------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("n", [5, 10, 30, 600])
def test_rms_interval_covers_95_percent(n):
    rng = np.random.default_rng(n)
    trials = 4000
    x = rng.normal(0.0, 2.0, (trials, n))
    hits = sum(iv.low <= 2.0 <= iv.high for iv in (rms_interval(row) for row in x))
    assert 0.94 <= hits / trials <= 0.96, hits / trials


def test_p95_interval_covers_at_least_95_percent_or_is_refused():
    for n in (5, 10, 30):
        iv = quantile_interval(np.abs(np.random.default_rng(n).normal(size=n)), 0.95)
        assert np.isnan(iv.low) and iv.method.startswith("none")
    rng = np.random.default_rng(600)
    true_p95 = stats.norm.ppf(0.975)                                            # of |e| for e ~ N(0, 1)
    trials = 2000
    hits = 0
    for _ in range(trials):
        iv = quantile_interval(np.abs(rng.normal(size=600)), 0.95)
        hits += iv.low <= true_p95 <= iv.high
    assert 0.94 <= hits / trials <= 0.98, hits / trials
    # the upper end is not tied to the sample maximum
    e = np.abs(rng.normal(size=600))
    assert quantile_interval(e, 0.95).high < e.max()


def test_the_sample_maximum_is_given_no_interval():
    row = describe(np.random.default_rng(1).normal(size=50), "e", "mm").row()
    assert "max_abs" in row and "max_abs_low" not in row and "max_abs_high" not in row


# --- relative pose error pairs ----------------------------------------------------------------------------

def test_rpe_pairs_on_an_exact_30_hz_clock_and_agrees_with_evo():
    from evo.core import metrics, trajectory
    from rigval.geometry import make_transform, rotvec_to_matrix
    from rigval.protocols.builtin.dynamic import relative_pose_errors
    rng = np.random.default_rng(3)
    n, delta = 570, 10
    t = np.arange(n) / 30.0
    T_ref = make_transform(rotvec_to_matrix(np.cumsum(rng.normal(0, 0.01, (n, 3)), axis=0)),
                           np.cumsum(rng.normal(0, 5.0, (n, 3)), axis=0))
    T_est = make_transform(rotvec_to_matrix(rng.normal(0, 1e-4, (n, 3))) @ T_ref[:, :3, :3],
                           T_ref[:, :3, 3] + rng.normal(0, 0.3, (n, 3)))
    ours = relative_pose_errors(t, T_est, T_ref, delta / 30.0)
    assert len(ours) == n - delta and np.array_equal(ours["time_s"].to_numpy(), t[: n - delta])
    ref = trajectory.PoseTrajectory3D(poses_se3=list(T_ref), timestamps=t)
    est = trajectory.PoseTrajectory3D(poses_se3=list(T_est), timestamps=t)
    for relation, column in ((metrics.PoseRelation.translation_part, "rpe_translation_mm"),
                             (metrics.PoseRelation.rotation_angle_deg, "rpe_angle_deg")):
        rpe = metrics.RPE(relation, delta=delta, delta_unit=metrics.Unit.frames, all_pairs=True)
        rpe.process_data((ref, est))
        np.testing.assert_allclose(ours[column].to_numpy(), rpe.error, rtol=0, atol=1e-9)
    # a lost frame leaves no false partner
    keep = np.ones(n, bool)
    keep[100] = False
    gap = relative_pose_errors(t[keep], T_est[keep], T_ref[keep], delta / 30.0)
    assert len(gap) == n - delta - 2


def test_the_risk_comes_from_the_t_distribution_that_gave_k():
    """nu = 5: k = t(0.975; 5) = 2.571; the risk of a result 0.3 U inside the limit is the t tail, not the
    normal one (the seen case: 0.10 % printed against 1.37 %)."""
    from scipy import stats
    from rigval.metrology.decision import decide
    k = float(stats.t.ppf(0.975, 5))
    U = 0.1
    v = decide(0.85, U, upper=1.0, k=k, dof=5)
    assert v.outcome == "conforms"
    assert abs(v.risk - stats.t.sf((1.0 - 0.85) / (U / k), 5)) < 1e-6
    assert abs(decide(0.85, U, upper=1.0, k=k).risk - stats.norm.sf((1.0 - 0.85) / (U / k))) < 1e-6
