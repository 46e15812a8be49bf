import numpy as np
import pytest
from scipy import stats

from rigval.geometry import make_transform, perturb_pose, rotvec_to_matrix
from rigval.io import InputError
from rigval.io.reference_files import read_reference_points
from rigval.metrology.decision import CONFORMS, DOES_NOT_CONFORM, INCONCLUSIVE, decide, overall
from rigval.metrology.instruments import LaserTracker
from rigval.simulate.reference import laser_tracker_measure, smr_positions
from rigval.metrology.registration import register_lever_arm
from rigval.metrology.statistics import describe, mean_interval, pose_errors, std_interval
from rigval.metrology.timesync import estimate_time_offset, interpolate_positions, nearest_positions
from rigval.metrology.uncertainty import (Budget, monte_carlo, type_a, type_b_normal, type_b_rectangular)


def test_statistics_agree_with_scipy(rng):
    x = rng.normal(3.0, 0.7, 25)
    s = describe(x, "e", "mm")
    assert s.n == 25 and s.std == pytest.approx(np.std(x, ddof=1))
    lo, hi = stats.t.interval(0.95, 24, loc=x.mean(), scale=stats.sem(x))
    assert (s.mean_ci.low, s.mean_ci.high) == pytest.approx((lo, hi))
    chi = stats.chi2.ppf([0.975, 0.025], 24)
    assert (s.std_ci.low, s.std_ci.high) == pytest.approx(tuple(np.sqrt(24 * x.var(ddof=1) / chi)))
    assert s.rms == pytest.approx(np.sqrt(np.mean(x**2)))
    assert s.rms_ci.low < s.rms < s.rms_ci.high and s.max_abs == pytest.approx(np.abs(x).max())


def test_interval_coverage_of_mean_and_std_over_10000_experiments():
    rng = np.random.default_rng(1)
    n, trials, mu, sigma = 8, 10_000, 1.5, 0.3
    X = rng.normal(mu, sigma, (trials, n))
    m, s = X.mean(1), X.std(1, ddof=1)
    half = stats.t.ppf(0.975, n - 1) * s / np.sqrt(n)
    cover_mean = np.mean(np.abs(m - mu) <= half)
    lo = np.sqrt((n - 1) * s**2 / stats.chi2.ppf(0.975, n - 1))
    hi = np.sqrt((n - 1) * s**2 / stats.chi2.ppf(0.025, n - 1))
    cover_std = np.mean((lo <= sigma) & (sigma <= hi))
    # the library functions give these same intervals
    ci = mean_interval(X[0]), std_interval(X[0])
    assert (ci[0].low, ci[1].high) == pytest.approx((m[0] - half[0], hi[0]))
    assert 0.94 <= cover_mean <= 0.96 and 0.94 <= cover_std <= 0.96, (cover_mean, cover_std)


@pytest.mark.slow
def test_coverage_of_a_distance_error_with_a_type_b_reference_term():
    """Each experiment: 9 rig-minus-tracker length errors sharing one tracker bias drawn within
    its MPE. The budget combines Type A (s/sqrt(n)) and Type B (MPE/sqrt(3)) with the
    Welch-Satterthwaite k; the interval must cover the rig's true error 95 % of the time."""
    rng = np.random.default_rng(2)
    trials, n, true_error, s_rig, mpe = 10_000, 9, 0.05, 0.12, 0.06
    bias = rng.uniform(-mpe, mpe, trials)
    E = true_error + bias[:, None] + rng.normal(0, s_rig, (trials, n))
    hit = 0
    for e in E:
        b = Budget([type_a(e, "repeatability"), type_b_rectangular(mpe, "tracker MPE")])
        hit += abs(e.mean() - true_error) <= b.U
    assert 0.94 <= hit / trials <= 0.96, hit / trials


def test_budget_combines_correlated_inputs_and_uses_welch_satterthwaite():
    a = type_b_normal(0.3, "a", sensitivity=2.0, dof=10)
    b = type_b_normal(0.4, "b", sensitivity=-1.0, dof=20)
    r = np.array([[1.0, 0.5], [0.5, 1.0]])
    bud = Budget([a, b], correlation=r)
    cu = np.array([0.6, -0.4])
    assert bud.u_c == pytest.approx(np.sqrt(cu @ r @ cu))
    ind = Budget([a, b])
    nu = ind.u_c**4 / (0.6**4 / 10 + 0.4**4 / 20)
    assert ind.dof_eff == pytest.approx(nu) and ind.k == pytest.approx(stats.t.ppf(0.975, nu))
    assert Budget([type_b_rectangular(1.0, "x")]).k == pytest.approx(1.959964, abs=1e-5)


def test_gum_and_monte_carlo_agree_for_a_linear_model_and_differ_for_a_nonlinear_one():
    # linear: y = 2 x1 - x2
    lin = monte_carlo(lambda x1, x2: 2 * x1 - x2,
                      lambda rng, n: (rng.normal(1.0, 0.1, n), rng.uniform(-0.2, 0.2, n)), seed=3)
    gum = Budget([type_b_normal(0.1, "x1", 2.0), type_b_rectangular(0.2, "x2", -1.0)])
    assert lin.converged and lin.u == pytest.approx(gum.u_c, rel=0.01)
    assert lin.high - lin.low == pytest.approx(2 * gum.U, rel=0.03)
    # strongly non-linear: y = x^2 with x ~ N(0.1, 0.5): the GUM's first order sees u = |2x| u_x = 0.1
    nl = monte_carlo(lambda x: x**2, lambda rng, n: (rng.normal(0.1, 0.5, n),), seed=4)
    gum_nl = Budget([type_b_normal(0.5, "x", 2 * 0.1)])
    assert nl.u > 3 * gum_nl.u_c
    assert nl.low >= 0.0 > 0.01 - gum_nl.U                   # MC knows y >= 0; the GUM interval does not


def test_decision_rules_reach_each_outcome_with_guard_band_exactly_U():
    U = 0.125                                  # exact in binary, so the zone edges are exact
    ok = decide(0.25, U, upper=0.5, criterion="E", unit="mm")
    assert ok.outcome == CONFORMS and ok.guard_band == U and ok.margin == pytest.approx(0.25)
    edge_in = decide(0.5 - U, U, upper=0.5)
    just_in = decide(0.5 - U + 1e-9, U, upper=0.5)
    assert edge_in.outcome == CONFORMS and just_in.outcome == INCONCLUSIVE
    edge_out = decide(0.5 + U, U, upper=0.5)
    just_out = decide(0.5 + U - 1e-9, U, upper=0.5)
    assert edge_out.outcome == DOES_NOT_CONFORM and just_out.outcome == INCONCLUSIVE
    simple = decide(0.49, U, upper=0.5, rule="simple")
    assert simple.outcome == CONFORMS and simple.guard_band == 0.0 and simple.risk > 0.4
    assert decide(-0.7, U, lower=-0.5, upper=0.5).outcome == DOES_NOT_CONFORM
    assert overall([ok, just_in]) == INCONCLUSIVE and overall([ok, edge_out]) == DOES_NOT_CONFORM
    assert "ISO 14253-1" in ok.rule_text and ok.risk < 0.025
    with pytest.raises(ValueError):
        decide(0.1, U, rule="optimistic", upper=1.0)


def stations(rng, n=12):
    base = make_transform(rotvec_to_matrix(np.radians([1, -2, 17])), [230.0, -410.0, 1500.0])
    return np.stack([perturb_pose(base, np.r_[np.radians(rng.uniform(-25, 25, 3)), rng.uniform(-500, 500, 3)])
                     for _ in range(n)])


def test_registration_recovers_transform_and_lever_arm_within_stated_uncertainty():
    rng = np.random.default_rng(5)
    T_tw = make_transform(rotvec_to_matrix([0.2, -0.1, 2.0]), [3000.0, -1500.0, -800.0])
    lever = np.array([80.0, -40.0, 150.0])
    tracker = LaserTracker()
    nees = []
    for _ in range(200):
        T = stations(rng)
        q_true = smr_positions(T, lever, T_tw)
        C = tracker.point_covariance(q_true)
        q = np.stack([rng.multivariate_normal(qq, c) for qq, c in zip(q_true, C)])
        reg = register_lever_arm(T, q, C, fit=np.arange(9))
        e = np.r_[np.degrees(np.zeros(3)), reg.T_tracker_world[:3, 3] - T_tw[:3, 3], reg.lever_arm_rig - lever]
        dR = reg.T_tracker_world[:3, :3] @ T_tw[:3, :3].T
        e[:3] = np.degrees([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / 2
        nees.append(e @ np.linalg.solve(reg.covariance, e))
        held = reg.residuals(T[9:], q[9:])
        assert held.shape == (3, 3) and reg.fit_residuals_mm.shape == (9, 3)
    assert abs(np.mean(nees) / 9.0 - 1.0) < 0.15, np.mean(nees)


def test_registration_with_a_fitted_scale_recovers_it_within_its_stated_uncertainty():
    """World coordinates 120 ppm too small for the tracker: the scale is recovered, the 10-parameter NEES is
    10 on average, and the variance factor stays 1 (the scale is no misfit)."""
    rng = np.random.default_rng(8)
    T_tw = make_transform(rotvec_to_matrix([0.1, 0.2, -1.0]), [2500.0, 800.0, -400.0])
    lever = np.array([60.0, 20.0, 120.0])
    tracker = LaserTracker()
    nees, s0 = [], []
    for _ in range(200):
        T = stations(rng)
        p = np.einsum("nij,j->ni", T[:, :3, :3], lever) + T[:, :3, 3]
        q_true = (1 + 120e-6) * p @ T_tw[:3, :3].T + T_tw[:3, 3]
        C = tracker.point_covariance(q_true)
        q = np.stack([rng.multivariate_normal(qq, c) for qq, c in zip(q_true, C)])
        reg = register_lever_arm(T, q, C, scale=True)
        dR = reg.T_tracker_world[:3, :3] @ T_tw[:3, :3].T
        e = np.r_[np.degrees([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / 2,
                  reg.T_tracker_world[:3, 3] - T_tw[:3, 3], reg.lever_arm_rig - lever, (reg.scale - 120e-6) * 1e6]
        nees.append(e @ np.linalg.solve(reg.covariance, e))
        s0.append(reg.sigma0 ** 2)
    assert abs(np.mean(nees) / 10.0 - 1.0) < 0.15, np.mean(nees)
    assert abs(np.mean(s0) - 1.0) < 0.1, np.mean(s0)


def test_held_out_residuals_are_larger_than_fit_residuals_on_average():
    rng = np.random.default_rng(6)
    T_tw = make_transform(np.eye(3), [2000.0, 0.0, 0.0])
    lever = np.array([50.0, 0.0, 100.0])
    fit_rms, held_rms = [], []
    for _ in range(100):
        T = stations(rng, 10)
        q = smr_positions(T, lever, T_tw) + rng.normal(0, 0.02, (10, 3))
        reg = register_lever_arm(T, q, fit=np.arange(6))
        fit_rms.append(np.sqrt(np.mean(reg.fit_residuals_mm**2)))
        held_rms.append(np.sqrt(np.mean(reg.residuals(T[6:], q[6:]) ** 2)))
    assert np.mean(held_rms) > 1.2 * np.mean(fit_rms)


def test_time_offset_recovered_to_a_tenth_of_the_frame_period_and_interpolation_beats_nearest():
    rate = 30.0
    t_rig = np.arange(300) / rate
    path = lambda t: np.stack([800 * np.sin(1.3 * t), 500 * np.cos(0.7 * t), 100 * t], 1)
    offset = 0.0123                                     # reference clock ahead by 12.3 ms
    t_ref = np.arange(0.0, 10.5, 1 / 50.0) - 0.2        # reference stream at 50 Hz on its own clock
    p_ref = path(t_ref - offset)
    rng = np.random.default_rng(7)
    p_rig = path(t_rig) + rng.normal(0, 0.3, (t_rig.size, 3))
    est = estimate_time_offset(t_rig, p_rig, t_ref, p_ref)
    assert abs(est.offset_s - offset) < 0.1 / rate, est.offset_s
    q_int = interpolate_positions(t_ref, p_ref, t_rig + est.offset_s)
    q_near = nearest_positions(t_ref, p_ref, t_rig + est.offset_s)
    truth = path(t_rig)
    rms = lambda q: np.sqrt(np.mean(np.sum((q - truth) ** 2, axis=1)))
    assert rms(q_int) < 0.2 * rms(q_near)


def test_pose_errors_per_axis_in_world_and_rig_axes():
    T_ref = np.stack([make_transform(rotvec_to_matrix([0, 0, np.pi / 2]), [1.0, 2.0, 3.0])])
    T_est = T_ref.copy()
    T_est[0, :3, 3] += [1.0, 0.0, 0.0]
    w = pose_errors(T_est, T_ref, "world")
    r = pose_errors(T_est, T_ref, "rig")
    assert w["x_mm"][0] == pytest.approx(1.0) and r["y_mm"][0] == pytest.approx(-1.0)
    assert w["position_mm"][0] == pytest.approx(1.0)


def test_reference_export_with_column_mapping_and_units(tmp_path):
    p = tmp_path / "lt.csv"
    p.write_text("Point,X [m],Y [m],Z [m]\nS1,1.0,2.0,0.5\nS2,1.5,bad,0.5\n")
    mapping = {"station": "Point", "x_mm": "X [m]", "y_mm": "Y [m]", "z_mm": "Z [m]"}
    with pytest.raises(InputError) as e:
        read_reference_points(p, mapping, "m")
    assert e.value.line == 3 and e.value.field == "y_mm"
    p.write_text("Point,X [m],Y [m],Z [m]\nS1,1.0,2.0,0.5\n")
    df = read_reference_points(p, mapping, "m")
    assert df["x_mm"].iloc[0] == 1000.0 and df["station"].iloc[0] == "S1"
    with pytest.raises(InputError, match="Pt"):
        read_reference_points(p, {"station": "Pt"})


def test_laser_tracker_simulation_stays_within_its_mpe():
    tr = LaserTracker()
    rng = np.random.default_rng(8)
    p = np.tile([[3000.0, 1000.0, 500.0]], (20000, 1))
    m = laser_tracker_measure(tr, p, rng)
    d = p[0] / np.linalg.norm(p[0])
    err = m - p
    along = err @ d
    across = np.linalg.norm(err - along[:, None] * d, axis=1)
    L = np.linalg.norm(p[0])
    assert np.abs(along).max() <= tr.ranging.at(L) + 1e-12
    assert across.max() <= np.sqrt(2) * tr.transverse.at(L) + 1e-12
    assert np.std(along) == pytest.approx(tr.ranging.at(L) / np.sqrt(3), rel=0.03)
