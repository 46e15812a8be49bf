"""The distance protocol finds a scale error of the control field and never absorbs it.

The scale error is injected here, not by the simulator: the session's believed LED coordinates are
scaled about the room centre after the capture was made, so the images (detections) are those of the
true field. A rigid rig in a scaled room does not scale exactly; its length errors are 93-102 % of
s L, so 0.9 s L is taken as a lower bound of each length's true error."""

import copy

import numpy as np
import pytest

from rigval.geometry.rig import ControlField
from rigval.metrology.decision import CONFORMS, DOES_NOT_CONFORM, INCONCLUSIVE
from rigval.protocols import load_spec, run_protocol
from rigval.protocols.base import derive_spec
from rigval.protocols.builtin.distance import synthetic_session

SCALE = 5e-4                 # 0.05 %
SEEDS = range(20)
FRAMES = 50


def _scaled(session, s):
    out = copy.copy(session)
    f = session.control_field
    centre = np.array([0.0, 0.0, f.xyz[:, 2].max() / 2.0])
    out.control_field = ControlField(f.ids, centre + (f.xyz - centre) * (1.0 + s), f.sigma)
    return out


def _spec(n_lengths, seed, **scenario):
    spec = load_spec("distance")
    return derive_spec(spec, {"frames_per_station": FRAMES, "n_lengths": n_lengths, "seed": 100 + seed},
                       {"capture": {"seed": 200 + seed, "pixel_sigma_px": 0.3}, **scenario})


@pytest.mark.slow
@pytest.mark.parametrize("n_lengths", [5, 9])            # 10- and 18-station designs
def test_scale_error_fails_every_length_beyond_mpe_plus_u_and_is_measured(n_lengths):
    """The registration fits the scale too, so its consistency tests do not reject a scaled field (their
    false alarms stay at their alpha); the scale and the lengths judge it."""
    within_u, nominal, tests, alarms = 0, [], 0, 0
    for seed in SEEDS:
        spec = _spec(n_lengths, seed)
        session = synthetic_session(spec)
        bad = run_protocol(spec, _scaled(session, SCALE))
        consistency = [v for v in bad.verdicts if v.criterion.startswith("registration")]
        tests += len(consistency)
        alarms += sum(v.outcome != CONFORMS for v in consistency)
        if any(v.outcome != CONFORMS for v in consistency):      # a false alarm: every statement withheld
            # the camera check rests on the field and the spots alone, not on the tracker's registration
            assert all(v.outcome == INCONCLUSIVE for v in bad.verdicts if not v.criterion.startswith("camera ") and
                       (v.outcome != CONFORMS or not v.criterion.startswith("registration"))), seed
            continue
        lengths = bad.tables["lengths"]
        for (_, row), v in zip(lengths.iterrows(), bad.verdicts):
            if 0.9 * SCALE * row["L_tracker_mm"] > row["mpe_mm"] + row["U_mm"]:
                assert v.outcome == DOES_NOT_CONFORM, (seed, v)
        assert bad.outcome == DOES_NOT_CONFORM
        scale = next(v for v in bad.verdicts if v.criterion.startswith("scale"))
        assert scale.outcome == DOES_NOT_CONFORM
        within_u += abs(scale.value - SCALE * 1e6) <= scale.U
        if seed < 5:
            nominal.append(run_protocol(spec, session).outcome)
    # alpha = 1 % per test: more than 4 alarms in 40 tests has probability 0.0008
    assert alarms <= 4, (alarms, tests)
    from scipy import stats
    judged = len(SEEDS) - alarms             # 95 % intervals: fewer than the binomial's 1 % quantile fails
    assert within_u >= stats.binom.ppf(0.01, judged, 0.95), (within_u, judged)
    assert nominal == [CONFORMS] * len(nominal), nominal


@pytest.mark.slow
def test_lever_arm_error_in_the_stated_calibration_fails_the_consistency_test():
    base = _spec(5, 0)
    ref = dict(base.scenario["reference"])
    ref["smr_nest"] = {"u_mm": 0.01, "error_mm": [1.0, 0.0, 0.0]}
    result = run_protocol(derive_spec(base, scenario={"reference": ref}))
    consistency = [v for v in result.verdicts if v.criterion.startswith("registration")]
    assert consistency and all("withheld (does not conform as computed)" in v.uncertainty for v in consistency)
    # the model is rejected: no statement about the rig from it, neither a pass nor a fail; the camera check,
    # which the nest's calibration does not enter, still judges each camera
    assert all(v.outcome == INCONCLUSIVE for v in result.verdicts if not v.criterion.startswith("camera "))
    cameras = [v for v in result.verdicts if v.criterion.startswith("camera ")]
    assert cameras and all(v.outcome == CONFORMS for v in cameras) and result.outcome == INCONCLUSIVE


@pytest.mark.slow
def test_distance_verdicts_carry_the_budget_coverage_factor():
    result = run_protocol(_spec(5, 1))
    lengths = result.tables["lengths"]
    for (_, row), v in zip(lengths.iterrows(), result.verdicts):
        assert v.k == pytest.approx(row["k"]) and v.U == pytest.approx(row["U_mm"])
        assert v.U == pytest.approx(v.k * row["u_c_mm"])
        assert "nu_eff" in v.uncertainty


def test_a_session_without_the_nest_calibration_is_refused_by_name():
    from rigval.io import InputError
    spec = _spec(5, 2)
    session = synthetic_session(spec)
    del session.metadata["smr_nest"]
    with pytest.raises(InputError, match="smr_nest"):
        run_protocol(spec, session)


def _opencv_session(seed: int, field_scale: float = 0.0, n_pairs: int = 5, n_frames: int = 40):
    """A distance session whose detections are made with cv2.projectPoints and whose tracker export is a
    plain rigid transform plus normal noise, none of it by the suite's simulator. The rig and LED layout
    are the default scenario's; ``n_pairs`` pairs of stations about 900 mm apart, ``n_frames`` frames each
    at 0.3 px."""
    import cv2
    import pandas as pd
    from rigval.io.session import Session
    from rigval.simulate.scene import default_pose, make_scene
    rng = np.random.default_rng(seed)
    scene = make_scene()
    rig, field = scene.rig, scene.control_field
    base = default_pose()
    poses, names = [], []
    for i in range(n_pairs):
        centre = base[:3, 3] + np.r_[rng.uniform(-500, 500, 2), rng.uniform(-200, 200)]
        d = rng.uniform(0, 2 * np.pi)
        for j, sign in enumerate((-1, 1)):
            yaw = np.radians(rng.uniform(-25, 25))
            R = cv2.Rodrigues(np.array([0.0, 0.0, yaw]))[0] @ base[:3, :3]
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, centre + sign * 450.0 * np.array([np.cos(d), np.sin(d), 0.0])
            poses.append(T)
            names.append(f"{'AB'[j]}{i + 1}")
    rows, frame = [], 0
    for T_world_rig in poses:
        for _ in range(n_frames):
            for k, cam in enumerate(rig.cameras):
                T_cam_world = rig.T_cam_rig[k] @ np.linalg.inv(T_world_rig)
                Xc = field.xyz @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
                front = Xc[:, 2] > 300.0
                ray = Xc[front, :2] / Xc[front, 2:3]
                front[front] = np.all(np.abs(ray) < 0.45, axis=1)          # well inside the field of view
                uv, _ = cv2.projectPoints(field.xyz[front], cv2.Rodrigues(T_cam_world[:3, :3])[0],
                                          T_cam_world[:3, 3], cam.K, cam.dist8)
                uv = uv.reshape(-1, 2) + rng.normal(0.0, 0.3, (front.sum(), 2))
                inside = (uv[:, 0] > 5) & (uv[:, 1] > 5) & (uv[:, 0] < cam.width - 5) & (uv[:, 1] < cam.height - 5)
                for led, (u, v) in zip(field.ids[front][inside], uv[inside]):
                    rows.append((frame, frame / 10.0, rig.names[k], u, v, led))
            frame += 1
    det = pd.DataFrame(rows, columns=["frame", "time_s", "camera", "u_px", "v_px", "led_id"])
    lever = np.array([60.0, -35.0, 140.0])
    R_tw = cv2.Rodrigues(np.radians([0.0, 0.0, 35.0]))[0]
    t_tw = np.array([-2500.0, 1800.0, -900.0])
    smr = np.stack([T[:3, :3] @ lever + T[:3, 3] for T in poses])
    q = smr @ R_tw.T + t_tw + rng.normal(0.0, 0.005, smr.shape)
    stations = pd.DataFrame({"station": names, "first_frame": np.arange(len(poses)) * n_frames,
                             "last_frame": np.arange(len(poses)) * n_frames + n_frames - 1})
    c = field.xyz.mean(axis=0)
    believed = ControlField(field.ids, c + (field.xyz - c) * (1.0 + field_scale), field.sigma)
    metadata = {"session_id": f"opencv-{seed}", "stations": stations.to_dict(orient="records"),
                "smr_nest": {"lever_arm_rig_mm": (lever + rng.normal(0.0, 0.01, 3)).tolist(), "u_mm": 0.01},
                "instruments": [{"role": "laser tracker", "certificate_u_mm": 0.005}]}
    return Session(metadata, rig, believed, det,
                   references={"laser_tracker": pd.DataFrame({"station": names, "x_mm": q[:, 0], "y_mm": q[:, 1],
                                                              "z_mm": q[:, 2]})})


@pytest.mark.slow
def test_on_a_scene_made_with_opencv_alone_the_nominal_field_conforms_and_a_scaled_one_fails():
    spec = load_spec("distance")
    for seed in range(3):
        good = run_protocol(spec, _opencv_session(seed))
        assert good.outcome == CONFORMS, [(v.criterion, v.outcome, v.value, v.U) for v in good.verdicts]
        assert abs(good.summary["scale_ppm"]) <= good.summary["scale_U_ppm"]
        bad = run_protocol(spec, _opencv_session(seed, SCALE))
        assert bad.outcome == DOES_NOT_CONFORM
        scale = next(v for v in bad.verdicts if v.criterion.startswith("scale"))
        assert scale.outcome == DOES_NOT_CONFORM and abs(scale.value - SCALE * 1e6) <= scale.U
        assert all(v.outcome == DOES_NOT_CONFORM for v in bad.verdicts if v.criterion.startswith("length"))


@pytest.mark.slow
@pytest.mark.parametrize("ppm", [50.0, 100.0])
@pytest.mark.parametrize("n_pairs", [5, 9])                 # 10- and 18-station designs
def test_a_field_scale_inside_its_limit_is_no_failure_on_a_scene_made_with_opencv_alone(ppm, n_pairs):
    """+50 and +100 ppm against a 150 ppm limit, 20 seeds. The scale is in the registration's model, so its
    consistency tests alarm at their alpha only (1 % per test); no verdict ever states 'does not conform';
    every length conforms; the scale conforms unless its interval reaches the limit (the guard band's
    inconclusive); at +50 ppm the rig conforms in at least 18 of 20 seeds."""
    from scipy import stats
    spec = load_spec("distance")
    limit = spec.limits["scale_ppm"]
    outcomes, alarms, tests = [], 0, 0
    for seed in range(20):
        r = run_protocol(spec, _opencv_session(1000 + seed, ppm * 1e-6, n_pairs=n_pairs))
        assert DOES_NOT_CONFORM not in {v.outcome for v in r.verdicts}, [(v.criterion, v.outcome) for v in r.verdicts]
        consistency = [v for v in r.verdicts if v.criterion.startswith("registration")]
        tests += len(consistency)
        alarms += sum(v.outcome != CONFORMS for v in consistency)
        outcomes.append(r.outcome)
        if any(v.outcome != CONFORMS for v in consistency):
            continue
        assert all(v.outcome == CONFORMS for v in r.verdicts if v.criterion.startswith("length"))
        scale = next(v for v in r.verdicts if v.criterion.startswith("scale"))
        assert scale.outcome == CONFORMS or abs(scale.value) + scale.U > limit, scale
    assert alarms <= stats.binom.isf(0.001, tests, 0.01), (alarms, tests)
    if ppm == 50.0:
        assert outcomes.count(CONFORMS) >= 18, outcomes


@pytest.mark.slow
@pytest.mark.parametrize("offset_mm", [[1.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 0.0, 0.3]])
def test_a_wrong_nest_calibration_is_found_or_stated_as_untestable_never_judged(offset_mm):
    """The stated SMR nest off by 1 or 3 mm in x, or 0.3 mm in z, on a scene made with OpenCV alone (the rig and
    field perfect). No length or scale verdict says 'does not conform' (the rig's true errors are zero).
    Either the consistency test rejects the model and every length and scale verdict is withheld, or the
    nest error is one the report states could pass: each of its components below twice the detectable
    error of its direction, or along a direction the design cannot test and that moves no length. With
    stations differing by rotations about the vertical, that direction is the rig's world-vertical axis."""
    spec = load_spec("distance")
    for seed in (50, 51):
        session = _opencv_session(seed)
        nest = session.metadata["smr_nest"]
        nest["lever_arm_rig_mm"] = (np.asarray(nest["lever_arm_rig_mm"]) + offset_mm).tolist()
        r = run_protocol(spec, session)
        judged = [v for v in r.verdicts if v.criterion.startswith(("length", "scale"))]
        assert DOES_NOT_CONFORM not in {v.outcome for v in judged}, [(v.criterion, v.outcome) for v in judged]
        obs = r.tables["nest_observability"]
        directions = np.array([[float(x) for x in d.strip("[]").split(",")] for d in obs["direction_rig"]])
        untestable = ~np.isfinite(obs["detectable_mm"].to_numpy())
        vertical_in_rig = default_pose_rotation()[2]
        assert untestable.sum() == 1 and abs(directions[untestable][0] @ vertical_in_rig) > 0.99
        assert obs["largest_undetected_length_error_mm"].to_numpy()[untestable][0] == 0.0
        rejected = any(v.outcome != CONFORMS for v in r.verdicts if v.criterion.startswith("registration"))
        if rejected:
            assert all(v.outcome == INCONCLUSIVE for v in judged)
        else:
            along = np.abs(directions @ np.asarray(offset_mm))
            passes = (along <= 2 * obs["detectable_mm"].to_numpy()) | untestable
            assert passes.all(), (along, obs)
        assert len(r.notes) >= 3 and any("cannot be tested" in n and "moves no test length" in n for n in r.notes)
        if offset_mm[0] >= 1.0:
            assert rejected                 # 1 mm across the vertical is several times the detectable error


def default_pose_rotation():
    from rigval.simulate.scene import default_pose
    return default_pose()[:3, :3]


def test_the_consistency_tests_false_alarms_are_at_their_alpha_over_2000_nominal_repetitions():
    """The registration's two tests (the fitting stations' variance factor, the held-out stations jointly), the
    same functions the protocol runs, on 2000 repetitions of data drawn from the stated model of the default
    18-station design: each station's tracker and rig noise independent, the nest calibration's error common to
    all. Both tests take the stations' correlation into account; each false-alarm rate at alpha = 1 % lies within
    the binomial's 99.9 % limits (the fitting stations' variance factor alone, ignoring the correlation, alarms
    almost never: a test without power against a wrong nest)."""
    from scipy import stats
    from rigval.metrology.registration import fit_residual_chi2, register_lever_arm
    from rigval.protocols.builtin.distance import _held_out_chi2, _joint_covariance, station_poses
    T = station_poses(9, 900.0, 1200.0, 7)
    n, alpha, reps = len(T), 0.01, 2000
    R_st = T[:, :3, :3]
    lever = np.array([60.0, -35.0, 140.0])
    C_l = np.eye(3) * 0.01 ** 2
    R_tw = np.array([[0.8191520, -0.5735764, 0.0], [0.5735764, 0.8191520, 0.0], [0.0, 0.0, 1.0]])
    t_tw = np.array([-2500.0, 1800.0, -900.0])
    C_own = np.eye(3) * (0.01 ** 2 + 0.005 ** 2)                    # tracker and rig, per station, independent
    C_q = C_own + np.einsum("ij,njk,kl,nml,pm->nip", R_tw, R_st, C_l, R_st, R_tw)
    fit, held = np.arange(0, n, 2), np.arange(1, n, 2)
    crit_fit = stats.chi2.isf(alpha, 3 * fit.size - 7)
    crit_held = stats.chi2.isf(alpha, 3 * held.size)
    rng = np.random.default_rng(2025)
    alarms_fit = alarms_held = alarms_blockwise = 0
    for _ in range(reps):
        true_lever = lever + rng.multivariate_normal(np.zeros(3), C_l)
        p = np.einsum("nij,j->ni", R_st, true_lever) + T[:, :3, 3]
        q = p @ R_tw.T + t_tw + rng.multivariate_normal(np.zeros(3), C_own, n)
        reg = register_lever_arm(T, q, C_q, fit=fit, lever_arm_rig=lever, scale=True)
        chi2_fit, dof_fit = fit_residual_chi2(reg, T, C_q, _joint_covariance(C_q[fit], R_tw @ R_st[fit], C_l))
        alarms_fit += chi2_fit > crit_fit
        alarms_blockwise += reg.sigma0 ** 2 * dof_fit > crit_fit
        chi2_held = _held_out_chi2(reg.residuals(T[held], q[held]), C_q[held],
                                   reg.prediction_covariance(T[held], joint=True), R_tw @ R_st[held], C_l)
        alarms_held += chi2_held > crit_held
    low, high = stats.binom.ppf(0.0005, reps, alpha), stats.binom.isf(0.0005, reps, alpha)
    assert low <= alarms_fit <= high, (alarms_fit, low, high)
    assert alarms_blockwise < low, alarms_blockwise
    assert low <= alarms_held <= high, (alarms_held, low, high)
