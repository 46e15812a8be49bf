"""Distance against a laser tracker (paper 5.1.2, Table 2), after VDI/VDE 2634 Part 1.

The rig is moved between pairs of stations (the paper: about 900 mm at 9 places spread
over the volume) and stands still at each. The tracker measures an SMR in a nest on the rig
whose position in the rig frame, the lever arm ``l``, is a stated calibration with its
uncertainty (``smr_nest`` in session.yaml), determined apart from this test: the lengths never
depend on a lever arm fitted to the same data, which would absorb a scale error of the field.
At each station the SMR is carried through the rig's mean pose (p = T_world_rig l), giving the
rig's test length; the length measurement error is E = L_rig - L_tracker. Its budget: Type A,
the rig's frame-to-frame scatter at both stations (s / sqrt(n)); Type B, the tracker's MPE for
a length (rectangular) and the SMR nest calibration (sensitivity (R_b - R_a)' e, so the same
lever-arm error reaches every length, correlated, as the scale fit accounts for).

Verdicts: each length's |E| against the MPE A + L/K; the scale of the field against the tracker
(E = s L fitted by generalized least squares over all lengths, in ppm) against its limit; and
the consistency of the registration of the rig's world frame to the tracker's with the stated
lever arm and a fitted scale: chi-square tests of the fitting stations' variance factor and of
the held-out stations' residuals against their stated uncertainties (tracker, rig scatter,
control-field survey, nest calibration; the held-out test with the full covariance, the nest
calibration's error common to the stations). A failed test withholds every length and scale verdict (inconclusive, the reason
stated): no verdict is drawn from a model the data reject. What the station design can find of an
error in the stated nest calibration, per direction, and the largest length error one it misses
could cause, is tabled (``nest_observability``) and stated in the notes.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pandas as pd
from scipy import stats

from ...estimator.calibration.extrinsics import station_observations
from ...estimator.pose.frames import resect_frames
from ...estimator.pose.resection import resect
from ...estimator.pose.pose_covariance import TO_REPORTED, control_field_pose_covariance
from ...geometry.transforms import make_transform, mean_pose, rotvec_to_matrix, skew
from ...io.errors import InputError
from ...io.point_files import frame_to_poses
from ...metrology.camera_check import camera_verdicts, check_cameras, check_notes
from ...metrology.field_check import leds_never_seen, never_seen_notes
from ...metrology.decision import DOES_NOT_CONFORM, decide, decide_consistency, withheld
from ...metrology.instruments import MPE, Identity, LaserTracker
from ...metrology.registration import (NO_LENGTH_EFFECT, fit_residual_chi2, lever_arm_observability,
                                      register_lever_arm, rigid_fit)
from ...metrology.uncertainty import Budget, Component, type_b_normal
from ...simulate.reference import DEFAULT_LEVER_ARM_RIG, add_laser_tracker_stations
from ...simulate.scene import default_pose
from ..parameters import CONFIDENCE, RESECTION, seed
from ..base import Protocol, ProtocolResult, ProtocolSpec, Schema, session_provenance
from ..paper import paper_table
from ..scenario import static_session
from ..stations import station_frames

NAME = "distance"
SCHEMA = Schema(
    parameters={"n_lengths": ("int", 9), "length_mm": ("float", 900.0), "frames_per_station": ("int", 300),
                "spread_mm": ("float", 1200.0), "seed": seed(7), **RESECTION,
                "fit_every": ("int", 2), "confidence": CONFIDENCE, "consistency_alpha": ("float", 0.01)},
    limits={"mpe_a_mm": ("mm", "constant term A of the MPE A + L/K"),
            "mpe_k": ("1", "K of the MPE A + L/K (the length term is L/K)"),
            "scale_ppm": ("ppm", "scale of the control field against the laser tracker, |s|"),
            "camera_turn_deg": ("deg", "largest turn of one camera against the rig file (camera check)"),
            "camera_shift_mm": ("mm", "largest shift of one camera's centre against the rig file (camera check)")},
    optional_limits=("camera_turn_deg", "camera_shift_mm"),
    bounds={"n_lengths": (1, None), "length_mm": (1e-9, None), "frames_per_station": (2, None), "spread_mm": (0, None),
            "fit_every": (1, None),
            "consistency_alpha": (1e-6, 0.5)},
    positive_limits=("mpe_k", "scale_ppm"),
)


def station_poses(n_lengths: int, length_mm: float, spread_mm: float, seed: int):
    """Pairs of still poses (2 n, 4, 4): station A_i, then B_i moved ``length_mm`` horizontally."""
    rng = np.random.default_rng(seed)
    base = default_pose()
    poses = []
    for i in range(n_lengths):
        yaw = rng.uniform(-30, 30)
        centre = base[:3, 3] + np.r_[rng.uniform(-spread_mm / 2, spread_mm / 2, 2), rng.uniform(-300, 300)]
        d = rng.uniform(0, 2 * np.pi)
        half = 0.5 * length_mm * np.array([np.cos(d), np.sin(d), 0.0])
        for sign in (-1, 1):
            R = rotvec_to_matrix(np.radians([rng.uniform(-5, 5), rng.uniform(-5, 5), yaw + sign * 10])) @ base[:3, :3]
            poses.append(make_transform(R, centre + sign * half))
    return np.stack(poses)


def synthetic_session(spec: ProtocolSpec):
    p = spec.parameters
    poses = station_poses(p["n_lengths"], p["length_mm"], p["spread_mm"], p["seed"])
    session = static_session(spec.scenario, poses, n_frames=p["frames_per_station"])
    n = p["frames_per_station"]
    names = [f"{'AB'[i % 2]}{i // 2 + 1}" for i in range(len(poses))]
    stations = pd.DataFrame({"station": names, "first_frame": np.arange(len(poses)) * n,
                             "last_frame": np.arange(len(poses)) * n + n - 1})
    # the tracker's errors and the nest's calibration error are drawn afresh for every capture seed and
    # station layout (spawned seeds), so that sessions of different seeds are independent
    capture_seed = int((spec.scenario.get("capture") or {}).get("seed", 2019))
    tracker_seed, nest_seed = np.random.SeedSequence([capture_seed, p["seed"]]).spawn(2)
    session = add_laser_tracker_stations(session, stations, _tracker_from_scenario(spec.scenario),
                                         seed=np.random.default_rng(tracker_seed))
    session.metadata["smr_nest"] = _smr_nest_from_scenario(spec.scenario, np.random.default_rng(nest_seed))
    return session


def _smr_nest_from_scenario(scenario: dict, rng: np.random.Generator) -> dict:
    """The stated SMR nest calibration of a synthetic rig: the true lever arm plus a calibration error
    drawn with its stated u, plus any injected ``error_mm``."""
    r = dict((scenario.get("reference") or {}).get("smr_nest") or {})
    u = float(r.get("u_mm", 0.01))
    stated = DEFAULT_LEVER_ARM_RIG + rng.normal(0.0, u, 3) + np.asarray(r.get("error_mm", [0.0, 0.0, 0.0]), float)
    return {"lever_arm_rig_mm": [float(v) for v in stated], "u_mm": u,
            "method": r.get("method", "simulated nest calibration")}


def smr_nest_calibration(session) -> tuple[np.ndarray, np.ndarray, str]:
    """The stated lever arm (3,) mm of the SMR nest in the rig frame, its covariance (3, 3) mm^2 and
    how it was determined, from ``session.yaml``'s ``smr_nest``."""
    where = (session.path / "session.yaml") if session.path is not None else "session"
    nest = session.metadata.get("smr_nest")
    expected = ("smr_nest: {lever_arm_rig_mm: [x, y, z], u_mm: <standard uncertainty per coordinate> "
                "(or covariance_mm2: 3 x 3), method: <how it was calibrated>}")
    if not isinstance(nest, dict):
        raise InputError(where, "the distance protocol (2.0) needs the SMR nest's calibrated position in the "
                         "rig frame; a lever arm fitted to the test's own stations would absorb a scale error",
                         field="smr_nest", expected=expected)
    try:
        l = np.asarray(nest["lever_arm_rig_mm"], float).reshape(3)
        if "covariance_mm2" in nest:
            C = np.asarray(nest["covariance_mm2"], float).reshape(3, 3)
        else:
            C = np.eye(3) * float(nest["u_mm"]) ** 2
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(where, f"incomplete or not numeric ({exc})", field="smr_nest", expected=expected) from None
    if not (np.all(np.isfinite(l)) and np.all(np.isfinite(C)) and np.allclose(C, C.T)
            and np.all(np.linalg.eigvalsh(C) >= 0)):
        raise InputError(where, "not finite, or the covariance is not symmetric positive semi-definite",
                         field="smr_nest", expected=expected)
    return l, C, str(nest.get("method", ""))


def _tracker_from_scenario(scenario: dict) -> LaserTracker:
    r = dict((scenario.get("reference") or {}).get("laser_tracker") or {})
    t = LaserTracker()
    if "ranging_mpe_um" in r:
        t.ranging = MPE(*r.pop("ranging_mpe_um"))
    if "transverse_mpe_um" in r:
        t.transverse = MPE(*r.pop("transverse_mpe_um"))
    if r:
        t.identity = Identity(**{**t.identity.to_dict(), **r})
    return t


def _tracker_from_metadata(session) -> LaserTracker:
    where = (session.path / "session.yaml") if session.path is not None else "session"
    for i, inst in enumerate(session.metadata.get("instruments", [])):
        if inst.get("role") == "laser tracker":
            for key, shape in (("ranging_mpe_um", 2), ("transverse_mpe_um", 2), ("certificate_u_mm", 1)):
                if key in inst and inst[key] is not None:
                    v = np.atleast_1d(np.asarray(inst[key], dtype=object))
                    if v.size != shape or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                  and np.isfinite(x) and x >= 0 for x in v) or \
                            (key == "certificate_u_mm" and not float(v[0]) > 0):
                        raise InputError(where, f"{inst[key]!r} is not an accuracy statement",
                                         field=f"instruments[{i}].{key}",
                                         expected="[A_um, B_um_per_m] (MPE A + B L), numbers >= 0" if shape == 2
                                         else "a standard uncertainty > 0 in mm")
            if inst.get("certificate_u_mm") is None and not ("ranging_mpe_um" in inst and "transverse_mpe_um" in inst):
                raise InputError(where, "the laser tracker has no accuracy statement", field=f"instruments[{i}]",
                                 expected="ranging_mpe_um and transverse_mpe_um ([A_um, B_um_per_m]) from its "
                                          "specification, or certificate_u_mm from its calibration certificate")
            ident = Identity(**{f.name: str(inst.get(f.name, "")) for f in fields(Identity)})
            return LaserTracker(ident, MPE(*inst.get("ranging_mpe_um", (10.0, 0.3))),
                                MPE(*inst.get("transverse_mpe_um", (15.0, 6.0))), inst.get("certificate_u_mm"))
    raise InputError(where, "no laser tracker among the instruments", field="instruments",
                     expected="an entry with role: laser tracker and its accuracy statement")


def _rms(x) -> float | None:
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x**2))) if x.size else None


def check_stations(session) -> pd.DataFrame:
    """The stations of ``session.yaml``, refused by ``stations[i]`` unless each names a still rig's frames
    that exist, do not overlap another station's, and has the tracker's measurement; pairs of stations
    (A, B) make the test lengths, so their number is even."""
    where = (session.path / "session.yaml") if session.path is not None else "session"
    raw = session.metadata["stations"]
    expected = "station: <name>, first_frame <= last_frame (frames of the detections), one tracker row each"
    if not isinstance(raw, list) or len(raw) < 2 or len(raw) % 2:
        raise InputError(where, f"{len(raw) if isinstance(raw, list) else 'no'} stations", field="stations",
                         expected="an even number (pairs A, B) of at least 2")
    frames = np.unique(session.detections["frame"].to_numpy())
    tracked = set(session.references["laser_tracker"]["station"].astype(str))
    seen, rows = set(), []
    for i, st in enumerate(raw):
        try:
            name, a, b = str(st["station"]), st["first_frame"], st["last_frame"]
            if isinstance(a, bool) or isinstance(b, bool) or int(a) != a or int(b) != b:
                raise ValueError
            a, b = int(a), int(b)
        except (KeyError, TypeError, ValueError):
            raise InputError(where, "incomplete or not whole frame numbers", field=f"stations[{i}]",
                             expected=expected) from None
        n = int(np.count_nonzero((frames >= a) & (frames <= b)))
        problem = ("first_frame is after last_frame" if a > b else
                   f"station name {name!r} is used twice" if name in seen else
                   f"frames {a}-{b} hold no detections" if n == 0 else
                   f"last_frame {b} is beyond the detections' last frame {frames.max()}" if b > frames.max() else
                   f"frames {a}-{b} overlap another station's" if any(a <= y and x <= b for x, y in rows) else
                   f"station {name!r} is not in reference/laser_tracker.csv" if name not in tracked else None)
        if problem:
            raise InputError(where, problem, field=f"stations[{i}]", expected=expected)
        seen.add(name)
        rows.append((a, b))
    return pd.DataFrame({"station": [str(st["station"]) for st in raw], "first_frame": [r[0] for r in rows],
                         "last_frame": [r[1] for r in rows]})


def _smr_points(T_world_rig: np.ndarray, l: np.ndarray) -> np.ndarray:
    """SMR centres (n, 3) in the world frame for rig poses (n, 4, 4)."""
    return np.einsum("nij,j->ni", T_world_rig[:, :3, :3], l) + T_world_rig[:, :3, 3]


def _station_observations(session, frame: int):
    """Camera index (m,), pixels (m, 2) and LED index (m,) of the labelled detections of one frame."""
    det = session.detections
    rows = det[(det["frame"] == frame) & det["led_id"].notna()]
    cam = rows["camera"].map({n: i for i, n in enumerate(session.rig.names)}).to_numpy()
    return cam, rows[["u_px", "v_px"]].to_numpy(float), session.control_field.indices(rows["led_id"].to_numpy())


def _station_covariance(session, obs, T_frames, T_mean, l) -> np.ndarray:
    """Covariance (3, 3) mm^2 of a station's mean SMR position in the world frame: the frames' scatter
    over n, plus the control-field survey's part, which the same LEDs in every frame do not average."""
    P = _smr_points(T_frames, l)
    C = np.cov(P.T, ddof=1) / P.shape[0]
    cam, _, idx = obs
    C_pose = control_field_pose_covariance(session.rig, cam, session.control_field.xyz[idx],
                                           session.control_field.sigma[idx], T_mean)
    J = np.hstack([-skew(T_mean[:3, :3] @ l) / TO_REPORTED[:3], np.eye(3)])   # d p / d (rotation deg, t mm)
    return C + J @ C_pose @ J.T


SCALE_STEP = 1e-4          # field scale step for the sensitivity of the rig's SMR positions (100 ppm)


def _scale_sensitivity(session, obs, T_mean, l) -> np.ndarray:
    """d p / d s (3,) mm per unit scale: how the station's SMR position, as the rig resects it, moves when
    the control field is scaled by (1 + s) about its centroid (a rigid rig in a scaled room does not
    simply scale, so this is computed, not assumed to be s p)."""
    cam, uv, idx = obs
    X = session.control_field.xyz
    c = X.mean(axis=0)
    moved = []
    for step in (-SCALE_STEP, SCALE_STEP):
        Xs = c + (X[idx] - c) * (1.0 + step)
        res = resect(session.rig, cam, uv, Xs, T_mean)
        moved.append(_smr_points(res.T_world_rig[None], l)[0])
    return (moved[1] - moved[0]) / (2 * SCALE_STEP)


def _joint_covariance(C_points, R_smr, C_lever) -> np.ndarray:
    """(3m, 3m) covariance of m stations' residuals: each station's own (``C_points``, (m, 3, 3), each with its
    share of the stated nest calibration) and the nest calibration's error common to all (``R_smr`` (m, 3, 3)
    the SMR's rotation into the tracker frame per station, ``C_lever`` (3, 3)), which correlates them."""
    A = np.concatenate(list(R_smr), axis=0)                      # (3m, 3)
    C = A @ C_lever @ A.T
    for i in range(len(C_points)):                # the diagonal blocks hold the nest term already
        C[3 * i:3 * i + 3, 3 * i:3 * i + 3] = C_points[i]
    return C


def _held_out_chi2(r, C_points, C_prediction, R_smr, C_lever) -> float:
    """The held-out stations' residuals ``r`` (m, 3) tested jointly: chi-square with the full covariance,
    the stations' (:func:`_joint_covariance`) plus the registration's prediction (``C_prediction``, (3m, 3m))."""
    v = r.reshape(-1)
    return float(v @ np.linalg.solve(_joint_covariance(C_points, R_smr, C_lever) + C_prediction, v))


def _nest_observability(reg, T_mean, C_q, n_st, alpha, fit, dp_ds) -> tuple[pd.DataFrame, list[str]]:
    """What the station design lets the registration's test on its fitting stations ``fit`` find of an error
    in the stated SMR nest calibration, per principal direction (rig axes), and what an error it misses does
    to the lengths (the held-out test adds to it: these bounds are the conservative side)."""
    pairs = np.array([(i, i + 1) for i in range(0, n_st - 1, 2)])
    obs = lever_arm_observability(reg, T_mean, C_q, pairs, alpha, tested=fit, scale_sensitivity=dp_ds)
    missed = obs.undetected_length_error_mm()
    table = pd.DataFrame({"direction_rig": [f"[{d[0]:+.2f}, {d[1]:+.2f}, {d[2]:+.2f}]" for d in obs.directions_rig],
                          "detectable_mm": obs.detectable_mm, "length_mm_per_mm": obs.length_effect_mm_per_mm,
                          "largest_undetected_length_error_mm": missed})
    notes = []
    for row in table.itertuples():
        if not np.isfinite(row.detectable_mm):
            notes.append(f"An error of the SMR nest calibration along {row.direction_rig} (rig axes) cannot be tested "
                         "by this station design: " + ("it moves no test length (a shift common to every station)."
                                                       if row.length_mm_per_mm < NO_LENGTH_EFFECT else
                                                       f"it moves a test length by up to {row.length_mm_per_mm:.2g} mm "
                                                       "per mm; add stations turned about another axis."))
        else:
            notes.append(f"An error of the SMR nest calibration along {row.direction_rig} (rig axes) below "
                         f"{row.detectable_mm:.2g} mm may pass the registration's test on its fitting stations "
                         f"(found with {obs.power:.0%} "
                         f"probability at alpha = {obs.alpha:g}); it would move a test length by at most "
                         f"{row.largest_undetected_length_error_mm:.2g} mm.")
    return table, notes


def _check_units(session, stations, T_mean, q, lever_arm) -> None:
    """The tracker's distances between stations against the rig's: a ratio near 1000 or 1/1000 (or 25.4) is
    a file in other units, named as such rather than judged as a length error of the rig."""
    p = _smr_points(T_mean, lever_arm)
    i, j = np.triu_indices(len(q), 1)
    d_rig, d_ref = np.linalg.norm(p[i] - p[j], axis=1), np.linalg.norm(q[i] - q[j], axis=1)
    keep = d_rig > 100.0
    if not keep.any():
        return
    ratio = float(np.median(d_ref[keep] / d_rig[keep]))
    for factor, unit in ((1e-3, "metres"), (1 / 25.4, "inches"), (1e3, "micrometres")):
        if abs(ratio / factor - 1.0) < 0.05:
            where = (session.path / "reference" / "laser_tracker.csv") if session.path is not None else "session"
            raise InputError(where, f"the tracker's distances between stations are {ratio:.4g} times the rig's",
                             field="x_mm, y_mm, z_mm", expected="the SMR centres in mm",
                             hint=f"The export looks like {unit}: convert it to mm (docs/formats.md, reference "
                                  "exports: a length_unit)")


def run(spec: ProtocolSpec, session=None, progress=None, executor=None) -> ProtocolResult:
    p = spec.parameters
    session = session if session is not None else synthetic_session(spec)
    if "laser_tracker" not in session.references or "stations" not in session.metadata:
        raise InputError(session.path or "session", "the distance protocol needs reference/laser_tracker.csv "
                         "and the stations in session.yaml", field="stations",
                         expected="station, first_frame, last_frame per station")
    l, C_l, nest_method = smr_nest_calibration(session)
    tracker = _tracker_from_metadata(session)
    stations = check_stations(session)
    ref = session.references["laser_tracker"]
    dup = ref["station"].astype(str).duplicated().to_numpy()
    if dup.any():
        i = int(dup.argmax())
        raise InputError((session.path / "reference" / "laser_tracker.csv") if session.path is not None else "session",
                         f"station {ref['station'].iloc[i]!r} is given twice", line=i + 2, field="station",
                         expected="one tracker point per station (a duplicated row?)")
    ref = ref.set_index("station")
    poses = resect_frames(session.rig, session.control_field, session.detections, sigma_px=p["sigma_px"],
                          progress=progress, loss=p["loss"])
    T_mean, T_frames, C_rig, dp_ds = [], [], [], []
    for _, st in stations.iterrows():
        sel = station_frames(poses, st["station"], st["first_frame"], st["last_frame"], session)
        T_sel = frame_to_poses(sel)
        T_frames.append(T_sel)
        T_mean.append(mean_pose(T_sel))
        obs = _station_observations(session, int(sel["frame"].iloc[0]))
        C_rig.append(_station_covariance(session, obs, T_sel, T_mean[-1], l))
        dp_ds.append(_scale_sensitivity(session, obs, T_mean[-1], l))
    T_mean, C_rig, dp_ds = np.stack(T_mean), np.stack(C_rig), np.stack(dp_ds)
    _check_units(session, stations, T_mean, ref.loc[stations["station"], ["x_mm", "y_mm", "z_mm"]].to_numpy(), l)
    R_st = T_mean[:, :3, :3]
    C_rig = C_rig + np.einsum("nij,jk,nlk->nil", R_st, C_l, R_st)     # the nest calibration, station by station
    q = ref.loc[stations["station"], ["x_mm", "y_mm", "z_mm"]].to_numpy()

    # registration with the stated lever arm: a consistency check, never an input to the lengths
    n_st = len(stations)
    fit = np.arange(n_st)[:: p["fit_every"]] if p["fit_every"] > 1 else np.arange(n_st)
    held = np.setdiff1d(np.arange(n_st), fit)
    R_tw = rigid_fit(_smr_points(T_mean, l), q)[:3, :3]
    C_q = tracker.point_covariance(q) + np.einsum("ij,njk,lk->nil", R_tw, C_rig, R_tw)
    # the scale between the field and the tracker is a parameter of the model (its own verdict judges it), so
    # a scale inside its limit is no inconsistency; it moves each station's SMR point as the resection does
    reg = register_lever_arm(T_mean, q, C_q, fit=fit, lever_arm_rig=l, scale=True, scale_sensitivity=dp_ds)
    r_held = reg.residuals(T_mean[held], q[held], dp_ds[held])
    chi2_held = _held_out_chi2(r_held, C_q[held], reg.prediction_covariance(T_mean[held], True, dp_ds[held]),
                               R_tw @ R_st[held], C_l) if held.size else 0.0
    chi2_fit, dof_fit = fit_residual_chi2(reg, T_mean, C_q, _joint_covariance(C_q[fit], R_tw @ R_st[fit], C_l),
                                          dp_ds) if 3 * fit.size > 7 else (np.nan, 3 * fit.size - 7)
    res_fit = pd.DataFrame(reg.fit_residuals_mm, columns=["dx_mm", "dy_mm", "dz_mm"]).assign(
        station=stations["station"].to_numpy()[fit], set="fit (flatters: these stations chose the transform)")
    res_held = pd.DataFrame(r_held, columns=["dx_mm", "dy_mm", "dz_mm"]).assign(
        station=stations["station"].to_numpy()[held], set="held out")
    residuals = pd.concat([res_fit, res_held], ignore_index=True)
    residuals["d_mm"] = np.linalg.norm(residuals[["dx_mm", "dy_mm", "dz_mm"]].to_numpy(), axis=1)

    rows, verdicts, budgets, g_rows, d_rows, u_indep = [], [], [], [], [], []
    mpe = MPE(spec.limits["mpe_a_mm"] * 1000.0, 1e6 / spec.limits["mpe_k"])   # um and um/m
    paper = paper_table("table2")
    for i in range(0, n_st - 1, 2):
        a, b = i, i + 1
        pa, pb = _smr_points(T_mean[[a, b]], l)
        L_rig = float(np.linalg.norm(pb - pa))
        L_ref = float(np.linalg.norm(q[b] - q[a]))
        e = (pb - pa) / L_rig
        along = [_smr_points(T_frames[k], l) @ e for k in (a, b)]
        u_a = np.sqrt(sum(x.var(ddof=1) / x.size for x in along))
        dof_a = min(x.size for x in along) - 1
        g = e @ (R_st[b] - R_st[a])
        u_tracker = float(tracker.length_uncertainty(q[a], q[b])[0])
        budget = Budget([
            Component("rig repeatability", float(u_a), 1.0, dof_a, "A", f"s / sqrt(n) at both stations, n = {dof_a + 1}"),
            Component("laser tracker", u_tracker, -1.0, np.inf, "B", tracker.statement()),
            type_b_normal(float(np.sqrt(g @ C_l @ g)), "SMR nest calibration (lever arm)",
                          note=f"stated calibration, sensitivity (R_b - R_a)' e; {nest_method}".rstrip("; ")),
        ], confidence=p["confidence"], unit="mm")
        g_rows.append(g)
        d_rows.append(float(e @ (dp_ds[b] - dp_ds[a])))
        u_indep.append(np.hypot(u_a, u_tracker))
        err = L_rig - L_ref
        limit = float(mpe.at(L_ref))
        n = i // 2 + 1
        budgets.append(budget.table().assign(length=n))
        name = f"length {n} ({stations['station'].iloc[a]}-{stations['station'].iloc[b]})"
        v = decide(err, budget.U, lower=-limit, upper=limit, rule=spec.decision_rule, criterion=name, unit="mm",
                   k=budget.k, uncertainty=budget.statement(), dof=budget.dof_eff)
        verdicts.append(v)
        prow = paper[paper["position"] == n]
        rows.append({"length": n, "from": stations["station"].iloc[a], "to": stations["station"].iloc[b],
                     "L_rig_mm": L_rig, "L_tracker_mm": L_ref, "error_mm": err, "u_c_mm": budget.u_c,
                     "dof_eff": budget.dof_eff, "k": budget.k, "U_mm": budget.U, "mpe_mm": limit,
                     "outcome": v.outcome,
                     "paper_error_mm": float(prow["error_mm"].iloc[0]) if len(prow) else np.nan})
    lengths = pd.DataFrame(rows)
    budget_rows = pd.concat(budgets, ignore_index=True)

    # the field's scale against the tracker: E = s D by generalized least squares, D the sensitivity of each
    # rig length to the field's scale (about L, not exactly: the rig itself does not scale); the nest
    # calibration error is common to all lengths (covariance G C_l G')
    G = np.asarray(g_rows)
    V = np.diag(np.square(u_indep)) + G @ C_l @ G.T
    D = np.asarray(d_rows)
    E = lengths["error_mm"].to_numpy()
    Vi_D = np.linalg.solve(V, D)
    u_s = 1.0 / np.sqrt(D @ Vi_D)
    scale = float((Vi_D @ E) * u_s**2)
    r_scale = E - scale * D
    chi2_scale = float(r_scale @ np.linalg.solve(V, r_scale))
    lengths["dL_ds_mm"] = D                      # mm per unit of scale
    k_s = float(stats.norm.ppf(0.5 + p["confidence"] / 2))
    scale_ppm, U_ppm = scale * 1e6, k_s * u_s * 1e6
    verdicts.append(decide(scale_ppm, U_ppm, lower=-spec.limits["scale_ppm"], upper=spec.limits["scale_ppm"],
                           rule=spec.decision_rule, unit="ppm", k=k_s,
                           criterion="scale of the control field against the laser tracker",
                           uncertainty=f"U = k u, k = {k_s:.3g} (normal), {p['confidence']:.0%} two-sided; "
                                       f"generalized least squares over {len(D)} lengths"))
    alpha = p["consistency_alpha"]
    tests = [decide_consistency(chi2_fit, dof_fit, alpha=alpha,
                                criterion=f"registration with the stated lever arm and a fitted scale: variance "
                                          f"factor on {fit.size} fitting stations (joint, with their correlation)")]
    if held.size:
        tests.append(decide_consistency(chi2_held, 3 * held.size, alpha=alpha,
                                        criterion=f"registration: {held.size} held-out stations against their "
                                                  "stated uncertainties (joint, with their correlation)"))
    rejected = [t.criterion for t in tests if t.outcome == DOES_NOT_CONFORM]
    if rejected:
        # the lengths and the scale rest on the model the data reject (the stated lever arm, the stations'
        # uncertainties): no statement about the rig is made from it, neither pass nor fail
        reason = f"the consistency test rejects the model it was computed from ({'; '.join(rejected)})"
        verdicts = [withheld(v, reason) for v in verdicts]
        tests = [withheld(t, "the data reject the model: check the SMR nest calibration and the stated "
                             "uncertainties") if t.outcome == DOES_NOT_CONFORM else t for t in tests]
    verdicts += tests
    nest, nest_notes = _nest_observability(reg, T_mean, C_q, n_st, alpha, fit, dp_ds)
    cameras = check_cameras(session.rig, session.control_field,
                            station_observations(session.detections, session.rig, session.control_field, stations),
                            T_mean, alpha=alpha, sigma_known=all(c.model_sigma_px for c in session.rig.cameras))
    verdicts += camera_verdicts(cameras, spec.limits.get("camera_turn_deg"), spec.limits.get("camera_shift_mm"),
                                spec.decision_rule)
    dark = leds_never_seen(session.rig, session.control_field, T_mean,
                           session.detections["led_id"] if "led_id" in session.detections else [])
    summary = {"lengths": len(rows), "max_abs_error_mm": float(lengths["error_mm"].abs().max()),
               "rms_error_mm": float(np.sqrt(np.mean(lengths["error_mm"] ** 2))),
               "mpe": f"{spec.limits['mpe_a_mm']:g} mm + L/{spec.limits['mpe_k']:g}",
               "scale_ppm": scale_ppm, "scale_U_ppm": U_ppm, "scale_fit_chi2": chi2_scale,
               "scale_fit_dof": len(D) - 1,
               "lever_arm_rig_mm": l.tolist(), "lever_arm_std_mm": np.sqrt(np.diag(C_l)).tolist(),
               "lever_arm_method": nest_method or "stated calibration",
               "registration_sigma0": reg.sigma0, "registration_dof": dof_fit, "registration_chi2": chi2_fit,
               "held_out_chi2": chi2_held, "held_out_dof": 3 * held.size,
               "held_out_rms_mm": _rms(residuals[residuals["set"] == "held out"]["d_mm"]),
               "fit_rms_mm": _rms(residuals[residuals["set"] != "held out"]["d_mm"]),
               "cameras_not_consistent": cameras.moved, "lenses_not_consistent": cameras.lens_changed}
    if session.ground_truth is not None and session.ground_truth.extra:
        summary["true_lever_arm_rig_mm"] = session.ground_truth.extra.get("lever_arm_rig_mm")
    return ProtocolResult(NAME, spec.version, spec.title, spec.to_dict(),
                          {"lengths": lengths, "registration_residuals": residuals, "budgets": budget_rows,
                           "nest_observability": nest, "camera_check": cameras.table,
                           "intrinsic_check": cameras.intrinsics, "leds_never_seen": dark},
                          verdicts, {**summary, "leds_never_seen": sorted(set(dark["led_id"]))},
                          {"session": session_provenance(session), "reference": tracker.identity.to_dict(),
                           "reference_statement": tracker.statement()},
                          nest_notes + check_notes(cameras) + never_seen_notes(dark))


def figure_length_errors(result):
    from ..figures import OURS, PAPER, legend_below, plt
    t = result.tables["lengths"]
    fig, ax = plt.subplots(figsize=(8, 3.4))
    x = t["length"].to_numpy()
    ax.fill_between(x, -t["mpe_mm"], t["mpe_mm"], color="#e8f1e8", label="MPE envelope A + L/K", step="mid")
    ax.errorbar(x - 0.1, t["error_mm"], yerr=t["U_mm"], fmt="o", color=OURS, capsize=3,
                label="rig − tracker, with U (95 %)")
    ax.scatter(x + 0.1, t["paper_error_mm"], marker="s", color=PAPER, label="paper Table 2")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xticks(x)
    ax.set_xlabel("test length (number)")
    ax.set_ylabel("length error (mm)")
    ax.set_title(f"Length measurement error, L about {t['L_tracker_mm'].mean():.0f} mm")
    legend_below(fig, ncol=3)
    return fig


def paper_comparison(lengths: pd.DataFrame) -> tuple[str, pd.DataFrame, list]:
    """The paper's Table 2 beside this run: each length's normalized error E_n = (E - E_paper) / U and
    whether the paper's error is within this plan's MPE, with what follows from them."""
    e, U, paper, mpe = (lengths[c].to_numpy(float) for c in ("error_mm", "U_mm", "paper_error_mm", "mpe_mm"))
    known = np.isfinite(paper)
    en = (e - paper) / U
    table = pd.DataFrame({"length": lengths["length"], "error_mm": e, "U_mm": U, "paper_error_mm": paper,
                          "mpe_mm": mpe, "E_n": en, "paper_within_mpe": np.abs(paper) <= mpe})[known]
    n, over, differ = int(known.sum()), int((np.abs(paper[known]) > mpe[known]).sum()), int((np.abs(en[known]) > 1).sum())
    notes = [f"The paper states no uncertainty for its Table 2, so E_n here uses this run's U alone: |E_n| > 1 "
             f"means the two errors differ by more than this run's uncertainty ({differ} of {n} lengths), and with the "
             f"paper's uncertainty added |E_n| would be smaller.",
             f"{over} of the paper's {n} length errors exceed this plan's MPE: a rig that performs as the paper's "
             f"did would not conform to this plan at those lengths." if over else
             f"All {n} of the paper's length errors are within this plan's MPE.",
             "Agreement or disagreement with the paper does not change this run's statements of conformity, "
             "which rest on the tracker comparison alone."]
    return ("Comparison with the paper's Table 2 (normalized error E_n against this run's expanded uncertainty)",
            table, notes)


class Distance(Protocol):
    """Length measurement error against a laser tracker (paper 5.1.2, Table 2)."""

    name = NAME
    schema = SCHEMA
    tables = (
        ("lengths", "Length measurement error E = L_rig - L_tracker with its uncertainty and the MPE",
         ["length", "from", "to", "L_rig_mm", "L_tracker_mm", "error_mm", "u_c_mm", "dof_eff", "k", "U_mm", "mpe_mm",
          "outcome"]),
        ("registration_residuals", "Registration residuals: fitting stations (these flatter the fit) and "
                                   "held-out stations", None),
        ("nest_observability", "What the station design lets the registration's test find of an error in the stated "
                               "SMR nest calibration, per direction (rig axes), and the largest length error one "
                               "it misses could cause", None),
        ("camera_check", "Each camera's extrinsics tested on the stations against the rig frame its steady "
                         "companions define: rotation (deg, axis in rig axes) and shift of its centre (mm), with U "
                         "(95 %, the largest component's)",
         ["camera", "spots", "rotation_deg", "axis_rig", "U_rotation_deg", "shift_mm", "U_shift_mm", "p_value",
          "outcome"]),
        ("intrinsic_check", "Each camera's focal lengths and principal point tested on the stations against the rig "
                            "file's, adjusted with its extrinsics: change (px) with U (95 %)",
         ["camera", "dfx_px", "U_dfx_px", "dfy_px", "U_dfy_px", "dcx_px", "U_dcx_px", "dcy_px", "U_dcy_px",
          "p_value", "outcome"]))
    figures = (("Length errors with their expanded uncertainty, against the MPE envelope and the paper's Table 2",
                figure_length_errors),)

    run = staticmethod(run)

    def report_tables(self, result):
        """The lengths, the budget in two compact tables (each component once; per length its contributions
        and the combination) and the comparison with the paper's Table 2, interpreted."""
        out = super().report_tables(result)
        t = result.tables
        if "budgets" in t:
            b = t["budgets"]
            first = b[b["length"] == b["length"].min()]
            out.insert(1, ("Uncertainty components of every length (GUM): type, degrees of freedom and basis",
                           first[["component", "kind", "dof", "note"]].rename(columns={"dof": "degrees_of_freedom"}),
                           []))
            per = b.pivot_table(index="length", columns="component", values="contribution", sort=False)
            per.columns = [f"{c}_mm" for c in per.columns]
            comb = b.groupby("length")[["u_c", "dof_eff", "k", "U"]].first()
            per = per.join(comb.rename(columns={"u_c": "u_c_mm", "U": "U_mm"})).reset_index()
            out.insert(2, ("Uncertainty budget per length: contribution |c| u of each component, combined standard "
                           "uncertainty, effective degrees of freedom, coverage factor and expanded uncertainty",
                           per, []))
        if "lengths" in t and "paper_error_mm" in t["lengths"]:
            out.insert(3, paper_comparison(t["lengths"]))
        return out

    def metrics(self, result):
        """The mean length error: a scale drift shows in it before any length leaves the MPE."""
        if "lengths" not in result.tables:
            return []
        e = result.tables["lengths"]
        return [{"name": "mean length error", "value": float(e["error_mm"].mean()),
                 "u": float(np.sqrt(np.sum(e["u_c_mm"] ** 2)) / len(e)), "unit": "mm", "n": len(e),
                 "lower_limit": np.nan, "upper_limit": np.nan}]


PROTOCOL = Distance()
