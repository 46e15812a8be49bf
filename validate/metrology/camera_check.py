"""Which camera moved: each camera's extrinsics tested against the rig frame its steady companions define.

A periodic check that finds a rig out of its limits must say which camera to recalibrate. From any capture
of the control field at still stations, :func:`check_cameras` frees one camera at a time
(:func:`rigval.estimator.calibration.extrinsics.adjust_extrinsics`: station poses and that camera's extrinsics
adjusted, the others held) and tests its change against zero: ``T = delta' Q^-1 delta``, chi-square with
6 dof when the spot sigmas are absolute, else ``T / 6`` against F(6, redundancy) with the variance factor
estimated. The camera least consistent, when significant at the round's family-wise level (Sidak over the
cameras tested), is freed for good and the others are tested again against the rig frame the remaining
ones define: iterative data snooping, as deformation analysis localises the points of a geodetic network
that moved. It stops when no held camera is significant, or one is left to hold the frame.

A camera the rig file states with a covariance (``extrinsic_covariance``: recalibrated earlier) is not exact: held,
it is adjusted within that covariance; freed, its change is tested against ``Q + Q_file``. Only the cameras
without one can hold the rig frame. Without this, a check on the next capture would take the recalibration's
own error for a movement (about twice the chi-square statistic).

Where the capture determines them, each camera's focal lengths and principal point are tested too
(:func:`check_intrinsics`), adjusted with that camera's extrinsics so that a turned camera is not taken for a
changed lens.

A change is reported as the rotation (deg: magnitude, axis and components about the rig's axes) and the
shift of the camera's centre (mm, rig axes), each component with its expanded uncertainty U (``U_rotation_deg``
and ``U_shift_mm``: the largest of the three components'; 95 %: k from
the normal distribution, or Student's t with the adjustment's redundancy when the variance is estimated).
"""

from __future__ import annotations

from dataclasses import dataclass, field as dataclass_field

import numpy as np
import pandas as pd
from scipy import stats

from ..estimator.calibration.extrinsics import (NotDetermined, adjust_calibration, adjust_extrinsics, intrinsic_names,
                                    stated_covariance, stated_intrinsic_covariance, undetermined)
from ..vocabulary import Vocabulary
from .decision import Rule



class CameraState(Vocabulary):
    """A camera's state against its calibration, from the camera check."""
    CONSISTENT = "consistent with the calibration"
    MOVED = "not consistent with the calibration"
    NOT_CHECKED = "not checked"
    NOT_DETERMINED = "not determined by the capture"


CONSISTENT, MOVED, NOT_CHECKED, NOT_DETERMINED = CameraState
MIN_SPOTS = 8          # spot centres a camera needs over all stations to be tested (6 parameters, redundancy)
CONFIDENCE = 0.95      # of the changes' U: k from the normal (sigmas known) or Student's t (variance estimated)


INTRINSICS_TESTED = ("focal", "principal_point")


@dataclass
class CameraCheck:
    """Result of :func:`check_cameras`: ``table`` one row per camera (changes, U, test, outcome),
    ``moved`` the names of the cameras not consistent with the calibration (most significant first),
    ``adjustment`` the final adjustment (the moved cameras freed), ``alpha`` the family-wise level;
    ``intrinsics`` one row per camera of :func:`check_intrinsics` and ``lens_changed`` the cameras whose
    focal lengths or principal point are not consistent with the rig file's."""

    table: pd.DataFrame
    moved: list
    adjustment: object
    alpha: float
    intrinsics: pd.DataFrame | None = None
    lens_changed: list | None = None
    removed: list = dataclass_field(default_factory=list)      # (station, camera, LED) of the spot centres snooped out


def coverage_factor(sigma_known: bool, dof: int) -> float:
    """k of a 95 % interval: the normal's when the sigmas are known, else Student's t with ``dof``.

    Parameters
    ----------
    sigma_known : bool, whether the observations' sigmas are absolute (the variance factor is not estimated).
    dof : int, the redundancy, for Student's t (read only when ``sigma_known`` is False).

    Returns
    -------
    float, the coverage factor k (1.96 for the normal).
    """
    return float(stats.norm.ppf(0.5 + CONFIDENCE / 2) if sigma_known else stats.t.ppf(0.5 + CONFIDENCE / 2, dof))


def _test(adj, camera: int, stated: dict):
    """The change of a freed camera against its rig file's extrinsics; their stated covariance (a camera of
    an earlier recalibration) adds to the change's."""
    d = adj.delta[camera]
    Q = adj.camera_covariance(camera) + stated.get(camera, 0.0)
    T = float(d @ np.linalg.solve(Q, d))
    p = stats.chi2.sf(T, 6) if adj.sigma_known else stats.f.sf(T / 6.0, 6, adj.dof)
    return T, float(p), d, Q, adj.dof


def check_cameras(rig, field, obs, T_world_rig0: np.ndarray, alpha: float = 0.01,
                  sigma_known: bool = False, robust: bool = True, outlier_alpha: float = 1e-3) -> CameraCheck:
    """Test every camera's extrinsics (and lens) on a capture of the control field.

    Parameters
    ----------
    rig, field : the rig as calibrated and the control field (world frame, mm).
    obs : the stations' mean spot centres (:func:`rigval.estimator.calibration.extrinsics.station_observations`).
    T_world_rig0 : (S, 4, 4) the stations' poses resected with the rig as calibrated (start values).
    alpha : family-wise false-alarm probability of one round of tests.
    sigma_known : the spot sigmas are absolute (the rig file states each camera's model residual).
    robust : a spot centre with a wrong label inflates the variance factor and would hide a moved camera:
        after a first check, the adjustment with the cameras it found moved is snooped (each spot centre's
        test at ``outlier_alpha``) and, where it removes any, the check is made again without them
        (``removed`` names them). A moved camera held in that adjustment is not mistaken for outliers: its
        spot centres fail together, while the snooping removes one at a time, the worst first.
    outlier_alpha : false-alarm probability of each spot centre's test in that snooping.

    Returns
    -------
    CameraCheck
    """
    first = _check(rig, field, obs, T_world_rig0, alpha, sigma_known)
    if not robust or not len(obs.uv):
        return first
    try:
        adj = adjust_calibration(rig, field, obs, T_world_rig0, [rig.index(c) for c in first.moved],
                                 sigma_known=sigma_known, robust=True, outlier_alpha=outlier_alpha)
    except np.linalg.LinAlgError:          # the stations do not determine the adjustment: nothing to snoop
        return first
    if not adj.outliers.any():
        return first
    keep = ~adj.outliers
    check = _check(rig, field, obs.subset(keep), T_world_rig0, alpha, sigma_known)
    check.removed = [(obs.stations[obs.station[i]], rig.names[obs.camera[i]], str(field.ids[obs.led[i]]))
                     for i in np.flatnonzero(adj.outliers)]
    return check


def _check(rig, field, obs, T_world_rig0, alpha, sigma_known) -> CameraCheck:
    """One pass of :func:`check_cameras` on the given spot centres."""
    counts = np.bincount(obs.camera, minlength=rig.n_cameras)
    testable = [c for c in range(rig.n_cameras) if counts[c] >= MIN_SPOTS]
    stated = stated_covariance(rig)
    exact = [c for c in range(rig.n_cameras) if c not in stated]          # the cameras that can hold the frame
    free, last = [], {}
    while True:
        held = [c for c in testable if c not in free]
        if len(held) < 2 or len(held) + len(free) < 2:
            break
        level = 1.0 - (1.0 - alpha) ** (1.0 / len(held))
        round_ = {}
        for c in held:
            if not [e for e in exact if e not in free and e != c]:
                continue                           # freeing it would leave no camera to hold the rig frame
            try:
                round_[c] = (_test(adjust_extrinsics(rig, field, obs, T_world_rig0, free + [c], sigma_known), c,
                                   stated), level)
            except np.linalg.LinAlgError:          # the capture does not determine this camera's extrinsics
                testable.remove(c)
        if not round_:
            break
        last.update(round_)
        worst = min(round_, key=lambda c: round_[c][0][1])
        if round_[worst][0][1] >= level:
            break
        free.append(worst)
    final = adjust_extrinsics(rig, field, obs, T_world_rig0, free, sigma_known) if free else None
    rows = []
    for c, name in enumerate(rig.names):
        if c not in testable:
            rows.append({"camera": name, "spots": int(counts[c]), "outcome": NOT_CHECKED})
            continue
        if c in free:
            (T, p, d, Q, dof), level = _test(final, c, stated), last[c][1]
        elif c in last:
            (T, p, d, Q, dof), level = last[c]
        else:                                   # the only camera left to hold the rig frame: nothing to test
            rows.append({"camera": name, "spots": int(counts[c]), "outcome": NOT_CHECKED})
            continue
        k = coverage_factor(sigma_known, dof)
        U = k * np.sqrt(np.diag(Q))
        angle = float(np.linalg.norm(d[:3]))
        axis = d[:3] / angle if angle > 0 else np.zeros(3)
        shift = float(np.linalg.norm(d[3:]))
        along = d[3:] / shift if shift > 0 else np.zeros(3)
        rows.append({"camera": name, "spots": int(counts[c]), "rotation_deg": angle,
                     "axis_rig": f"[{axis[0]:+.2f}, {axis[1]:+.2f}, {axis[2]:+.2f}]",
                     **{f"r{a}_deg": float(d[i]) for i, a in enumerate("xyz")},
                     **{f"U_r{a}_deg": float(U[i]) for i, a in enumerate("xyz")},
                     "shift_mm": float(np.linalg.norm(d[3:])),
                     **{f"d{a}_mm": float(d[3 + i]) for i, a in enumerate("xyz")},
                     **{f"U_d{a}_mm": float(U[3 + i]) for i, a in enumerate("xyz")},
                     "U_rotation_deg": float(U[:3].max()), "U_shift_mm": float(U[3:].max()),
                     # of the magnitudes, linearised along their own direction (GUM), for the verdicts
                     "U_turn_deg": _magnitude_U(k, Q[:3, :3], axis, U[:3]),
                     "U_displacement_mm": _magnitude_U(k, Q[3:, 3:], along, U[3:]),
                     "k": k,
                     "statistic": T, "test": "chi-square, 6 dof" if sigma_known else "F(6, redundancy)",
                     "p_value": p, "level": level,
                     "outcome": MOVED if c in free else CONSISTENT})
    lenses = check_intrinsics(rig, field, obs, T_world_rig0, [rig.names[c] for c in free], alpha, sigma_known)
    return CameraCheck(pd.DataFrame(rows), [rig.names[c] for c in free], final, float(alpha), lenses,
                       lenses.loc[lenses["outcome"] == MOVED, "camera"].tolist())


def _magnitude_U(k: float, Q: np.ndarray, direction: np.ndarray, U_components: np.ndarray) -> float:
    """U of a vector's magnitude: ``k sqrt(a' Q a)`` along its unit direction ``a``; the largest component's U
    where the vector is zero (no direction)."""
    if not np.any(direction):
        return float(U_components.max())
    return float(k * np.sqrt(direction @ Q @ direction))


def camera_verdicts(check: CameraCheck, turn_limit_deg: float | None, shift_limit_mm: float | None,
                    rule: str = Rule.GUARDED) -> list:
    """Statements of conformity of each checked camera's extrinsics with its calibration: the turn (deg) and
    the shift of its centre (mm) found by the camera check, each with its U, against the limits (None: not
    judged). A camera that turned or moved beyond its limit is a non-conformity of the rig: the report names
    it, and ``rigval recalibrate`` corrects it. Cameras not checked get no statement (:func:`check_notes`
    names them).

    Parameters
    ----------
    check : CameraCheck, the camera check's result (its ``table``: one row per camera).
    turn_limit_deg : float or None, deg, the largest turn of a camera's extrinsics that conforms.
    shift_limit_mm : float or None, mm, the largest shift of a camera's centre that conforms.
    rule : str, the decision rule (:class:`rigval.metrology.decision.Rule`).

    Returns
    -------
    list of :class:`rigval.metrology.decision.Verdict`, the turn's then the shift's of each camera checked.
    """
    from .decision import decide
    verdicts = []
    for r in check.table.itertuples():
        if r.outcome == NOT_CHECKED:
            continue
        what = "; not consistent with the calibration: recalibrate it" if r.outcome == MOVED else ""
        for value, U, limit, unit, noun in ((r.rotation_deg, r.U_turn_deg, turn_limit_deg, "deg", "turn"),
                                            (r.shift_mm, r.U_displacement_mm, shift_limit_mm, "mm", "shift")):
            if limit is None:
                continue
            verdicts.append(decide(float(value), float(U), upper=float(limit), rule=rule, unit=unit, k=float(r.k),
                                   criterion=f"camera {r.camera}: {noun} of its extrinsics against the rig file "
                                             f"(camera check, {r.spots} spot centres{what})",
                                   uncertainty=f"U = k u of the magnitude, k = {r.k:.3g}, 95 %, from the camera "
                                               f"check's adjustment ({r.test})"))
    return verdicts


def check_intrinsics(rig, field, obs, T_world_rig0: np.ndarray, moved=(), alpha: float = 0.01,
                     sigma_known: bool = False) -> pd.DataFrame:
    """Each camera's focal lengths and principal point tested against the rig file's, where the capture
    determines them.

    A camera's ``fx, fy, cx, cy`` are adjusted with its extrinsics (a change of its pose is not taken for one
    of its lens) and with those of the cameras ``moved`` (the extrinsic check's), the others holding the rig
    frame; their change is tested against zero: ``T = d' Q^-1 d``, chi-square with 4 dof when the sigmas are
    known, else ``T / 4`` against F(4, redundancy), at the Sidak level of ``alpha`` over the cameras tested.
    A camera whose four the capture does not determine (a singular adjustment, or a standard uncertainty
    beyond ``DETERMINATION_LIMITS``) is "not determined by the capture", as is one without a camera left to
    hold the frame.

    Parameters
    ----------
    rig : Rig, the rig file's calibration.
    field : ControlField, the LEDs, world frame, mm.
    obs : the capture's spot centres per station (``camera``, ``sigma``, ...), as
        :func:`rigval.estimator.calibration.extrinsics.adjust_calibration` takes them.
    T_world_rig0 : (S, 4, 4) array, mm, the stations' starting poses.
    moved : camera names freed with each camera tested (the extrinsic check's moved cameras).
    alpha : float, the family-wise false-alarm probability over the cameras tested.
    sigma_known : bool, whether the spot sigmas are absolute (chi-square) or relative (F).

    Returns
    -------
    pandas.DataFrame, one row per camera: ``camera``, ``spots``; where tested the changes ``dfx_px`` ...
    ``dcy_px`` (px) and their ``U_d*_px`` (95 %), ``statistic``, ``test``, ``p_value``, ``level`` (Sidak);
    and ``outcome``.
    """
    names = intrinsic_names(INTRINSICS_TESTED)
    counts = np.bincount(obs.camera, minlength=rig.n_cameras)
    stated = stated_covariance(rig)
    moved_idx = [rig.index(c) for c in moved]
    tested = [c for c in range(rig.n_cameras) if counts[c] >= MIN_SPOTS]
    level = 1.0 - (1.0 - alpha) ** (1.0 / max(len(tested), 1))
    rows = []
    for c, name in enumerate(rig.names):
        row = {"camera": name, "spots": int(counts[c])}
        free = list(dict.fromkeys(moved_idx + [c]))
        if c not in tested or not [e for e in range(rig.n_cameras) if e not in free and e not in stated]:
            rows.append({**row, "outcome": NOT_CHECKED})
            continue
        try:
            adj = adjust_calibration(rig, field, obs, T_world_rig0, free, {c: INTRINSICS_TESTED},
                                     sigma_known=sigma_known)
        except NotDetermined:
            rows.append({**row, "outcome": NOT_DETERMINED})
            continue
        if any(cam == name and p in names for cam, p, _, _ in undetermined(rig, adj)):
            rows.append({**row, "outcome": NOT_DETERMINED})
            continue
        cam = rig.cameras[c]
        d = np.array([adj.intrinsics[c][n] - getattr(cam, n) for n in names])
        Q = adj.parameter_covariance(c, names) + stated_intrinsic_covariance(rig, c, names)
        T = float(d @ np.linalg.solve(Q, d))
        p = float(stats.chi2.sf(T, 4) if sigma_known else stats.f.sf(T / 4.0, 4, adj.dof))
        U = coverage_factor(sigma_known, adj.dof) * np.sqrt(np.diag(Q))
        rows.append({**row, **{f"d{n}_px": float(v) for n, v in zip(names, d)},
                     **{f"U_d{n}_px": float(u) for n, u in zip(names, U)},
                     "statistic": T, "test": "chi-square, 4 dof" if sigma_known else "F(4, redundancy)",
                     "p_value": p, "level": level, "outcome": MOVED if p < level else CONSISTENT})
    return pd.DataFrame(rows)


def check_notes(check: CameraCheck) -> list[str]:
    """What the camera check found, in words for the report and the command line.

    Parameters
    ----------
    check : CameraCheck

    Returns
    -------
    list of str, sentences: the cameras moved (or none), those not checked, the spot centres snooped out, and
    the lenses' check.
    """
    moved = check.table[check.table["outcome"] == MOVED]
    skipped = check.table[check.table["outcome"] == NOT_CHECKED]["camera"].tolist()
    test = (f"each camera's change against zero, chi-square or F with 6 dof, family-wise alpha = {check.alpha:g} per "
            "round (Sidak), the cameras not consistent freed in turn")
    out = []
    if len(moved):
        what = "; ".join(f"{r.camera} turned {r.rotation_deg:.3g} deg about {r.axis_rig} (rig axes, U "
                         f"{r.U_rotation_deg:.2g}) and moved {r.shift_mm:.3g} mm (U {r.U_shift_mm:.2g})"
                         for r in moved.itertuples())
        out.append(f"Not consistent with the rig file's calibration: {what}. Recalibrate "
                   f"{', '.join(moved['camera'])} ({test}).")
    else:
        out.append(f"Every camera checked is consistent with the rig file's calibration ({test}).")
    if skipped:
        out.append(f"Not checked (fewer than {MIN_SPOTS} spots over the capture, or the only camera left to hold "
                   f"the rig frame): {', '.join(skipped)}.")
    if check.removed:
        listed = "; ".join(f"{c} LED {led} at station {st}" for st, c, led in check.removed[:10])
        more = f" and {len(check.removed) - 10} more" if len(check.removed) > 10 else ""
        out.append(f"{len(check.removed)} station-mean spot centre(s) failed their test (chi-square, 2 dof; a wrong "
                   f"label or a reflection) and were left out of the camera check: {listed}{more}.")
    lenses = check.intrinsics
    if lenses is not None and len(lenses):
        changed = lenses[lenses["outcome"] == MOVED]
        test = (f"focal lengths and principal point adjusted with the camera's extrinsics, their change against "
                f"zero, chi-square or F with 4 dof, family-wise alpha = {check.alpha:g} (Sidak)")
        if len(changed):
            what = "; ".join(f"{r.camera}: fx {r.dfx_px:+.3g} px, fy {r.dfy_px:+.3g} px, cx {r.dcx_px:+.3g} px, "
                             f"cy {r.dcy_px:+.3g} px (U {max(r.U_dfx_px, r.U_dfy_px):.2g}, "
                             f"{max(r.U_dcx_px, r.U_dcy_px):.2g})" for r in changed.itertuples())
            out.append(f"Intrinsics not consistent with the rig file's: {what}. Recalibrate "
                       f"{', '.join(changed['camera'])} with --intrinsics ({test}).")
        elif (lenses["outcome"] == CONSISTENT).any():
            out.append(f"Every lens checked is consistent with the rig file's intrinsics ({test}).")
        undet = lenses[lenses["outcome"] == NOT_DETERMINED]["camera"].tolist()
        if undet:
            out.append(f"The capture does not determine the intrinsics of {', '.join(undet)}: not checked.")
    return out
