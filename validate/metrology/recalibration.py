"""A rig recalibrated from captures of the control field at still stations, and what its report shows.

:func:`recalibrate` frees the extrinsics of the cameras the camera check finds moved (or those named) and,
on request, cameras' intrinsics; adjusts them with the station poses while the other cameras hold the rig
frame (the gauge: the held cameras' extrinsics as calibrated) and the control field's coordinates are
observations with the survey's sigmas; removes spot centres that fail their test (data snooping, as the
resection does); and refuses, naming them, the parameters the capture does not determine: a normal matrix
singular or nearly so (column-equilibrated condition beyond 1e12) or a standard uncertainty beyond
``DETERMINATION_LIMITS`` (:func:`rigval.estimator.calibration.extrinsics.undetermined`). The result carries the new rig
(a new ``calibration_id``, its parent, the method, the date, the covariance of every parameter adjusted) and
the calibration report's tables.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..estimator.calibration.extrinsics import (EXTRINSIC_NAMES, INTRINSIC_UNITS, CalibrationAdjustment,
                                    NotDetermined, adjust_calibration, recalibrated, resect_stations,
                                    station_observations, undetermined)
from ..geometry.camera import DISTORTION_NAMES
from ..geometry.rig import ControlField, Rig
from .camera_check import MIN_SPOTS, check_cameras, coverage_factor

CORRELATION_SHOWN = 0.9


class RecalibrationRefused(ValueError):
    """The capture cannot give the recalibration asked for: ``parameter`` names what (a camera's
    parameter, a station, an option), ``expected`` what would."""

    def __init__(self, message: str, parameter: str, expected: str):
        super().__init__(message)
        self.parameter, self.expected = parameter, expected


@dataclass
class Recalibration:
    """Result of :func:`recalibrate`.

    rig : the new calibration; stated : the rig as it was; adjustment : the bundle adjustment; stations :
    the station names; free : the cameras whose extrinsics were recalibrated; intrinsics : {camera: groups}
    of the intrinsics recalibrated; parameters, residuals, correlations : the calibration report's tables
    (:func:`parameter_table`, :func:`residual_table`, :func:`correlation_table`).
    """

    rig: Rig
    stated: Rig
    adjustment: CalibrationAdjustment
    stations: list
    free: list
    intrinsics: dict
    parameters: pd.DataFrame
    residuals: pd.DataFrame
    correlations: pd.DataFrame


def _stated_value(rig: Rig, camera: int, name: str) -> float:
    cam = rig.cameras[camera]
    if name in EXTRINSIC_NAMES:
        return 0.0
    if name in ("fx", "fy", "cx", "cy"):
        return float(getattr(cam, name))
    return float(cam.lens[DISTORTION_NAMES[cam.lens_model].index(name)])


def parameter_table(rig: Rig, adjustment: CalibrationAdjustment) -> pd.DataFrame:
    """One row per parameter adjusted: camera, parameter, unit, stated, adjusted, change, u (standard
    uncertainty) and U (95 %: k from the normal, or Student's t with the redundancy when the variance is
    estimated). An extrinsic's stated value is 0: its change is against the rig file's ``T_rig_cam``.

    Parameters
    ----------
    rig : Rig, the rig file's calibration (the stated values).
    adjustment : CalibrationAdjustment, the bundle adjustment.

    Returns
    -------
    pandas.DataFrame, columns ``camera``, ``parameter``, ``unit`` (deg and mm for the extrinsics, px or 1 for
    the intrinsics), ``stated``, ``adjusted``, ``change``, ``u``, ``U``, ``k``.
    """
    k = coverage_factor(adjustment.sigma_known, adjustment.dof)
    sd = adjustment.standard_uncertainty()
    rows = []
    for (c, name), s in zip(adjustment.parameters, sd):
        stated = _stated_value(rig, c, name)
        after = float(adjustment.delta[c, EXTRINSIC_NAMES.index(name)]) if name in EXTRINSIC_NAMES \
            else adjustment.intrinsics[c][name]
        unit = name.rsplit("_", 1)[1] if name in EXTRINSIC_NAMES else INTRINSIC_UNITS[name]
        rows.append({"camera": rig.names[c], "parameter": name.rsplit("_", 1)[0] if name in EXTRINSIC_NAMES else name,
                     "unit": unit, "stated": stated, "adjusted": after, "change": after - stated,
                     "u": float(s), "U": float(k * s), "k": float(k)})
    return pd.DataFrame(rows, columns=["camera", "parameter", "unit", "stated", "adjusted", "change", "u", "U", "k"])


def residual_table(rig: Rig, adjustment: CalibrationAdjustment, obs) -> pd.DataFrame:
    """One row per camera: the spot centres adjusted and removed by snooping, and the RMS of the residuals
    (px, over the spot centres kept) and of the normalised residuals (residual / its sigma).

    Parameters
    ----------
    rig : Rig
    adjustment : CalibrationAdjustment, its ``residuals_px`` (N, 2) and ``outliers`` (N,).
    obs : the N spot centres adjusted (their ``camera`` and ``sigma``, px).

    Returns
    -------
    pandas.DataFrame, columns ``camera``, ``spot_centres``, ``removed``, ``rms_px``, ``rms_normalised``
    (NaN for a camera with no spot centre kept).
    """
    res = adjustment.residuals_px
    out = adjustment.outliers if adjustment.outliers is not None else np.zeros(len(res), bool)
    rows = []
    for c, name in enumerate(rig.names):
        sel = (obs.camera == c) & ~out
        r2 = np.sum(res[sel] ** 2, axis=1)
        rows.append({"camera": name, "spot_centres": int(sel.sum()), "removed": int(((obs.camera == c) & out).sum()),
                     "rms_px": float(np.sqrt(r2.mean() / 2)) if sel.any() else np.nan,
                     "rms_normalised": float(np.sqrt(np.mean(r2 / obs.sigma[sel] ** 2) / 2)) if sel.any() else np.nan})
    return pd.DataFrame(rows)


def correlation_table(rig: Rig, adjustment: CalibrationAdjustment, threshold: float = CORRELATION_SHOWN) -> pd.DataFrame:
    """The pairs of adjusted parameters correlated beyond ``threshold`` in magnitude.

    Parameters
    ----------
    rig : Rig
    adjustment : CalibrationAdjustment
    threshold : float, the least magnitude of a correlation listed.

    Returns
    -------
    pandas.DataFrame, columns ``parameter_a``, ``parameter_b`` ("camera parameter") and ``correlation``.
    """
    rows = [{"parameter_a": f"{rig.names[a[0]]} {a[1]}", "parameter_b": f"{rig.names[b[0]]} {b[1]}",
             "correlation": rho} for a, b, rho in adjustment.correlations(threshold)]
    return pd.DataFrame(rows, columns=["parameter_a", "parameter_b", "correlation"])


def recalibrate(rig: Rig, field: ControlField, detections: pd.DataFrame, stations: pd.DataFrame, *, free=None,
                intrinsics=None, field_observed: bool = True, robust: bool = True, alpha: float = 0.01,
                outlier_alpha: float = 1e-3, calibration_id: str, method: str, date: str) -> Recalibration | None:
    """Recalibrate ``rig`` from labelled spots of the control field at still stations.

    Parameters
    ----------
    rig, field : the rig as calibrated and the control field (world frame, mm, with its survey's sigmas).
    detections : labelled spots (``frame, camera, u_px, v_px, led_id``).
    stations : ``station, first_frame, last_frame`` per still station.
    free : names of the cameras whose extrinsics to recalibrate; None: those the camera check finds moved
        (at family-wise ``alpha``) and, unless ``intrinsics`` are named, the focal lengths and principal
        point of the cameras whose lenses it finds changed.
    intrinsics : {camera name: groups of ``INTRINSIC_GROUPS``} to recalibrate too (any camera).
    field_observed : the control points are observations with their stated sigmas (else known exactly).
    robust : data snooping of the spot centres at ``outlier_alpha`` each.
    calibration_id, method, date : of the new calibration.

    Returns
    -------
    Recalibration, or None when nothing is to be recalibrated (every camera consistent, no intrinsics asked).

    Raises
    ------
    RecalibrationRefused : a station not resected, an unknown camera (``parameter`` 'free' or 'intrinsics':
        the option that named it), every camera freed ('free'), a camera with too few spots, or parameters
        the capture does not determine (named).
    """
    obs = station_observations(detections, rig, field, stations)
    names = list(stations["station"].astype(str))
    T0 = resect_stations(rig, field, obs)
    for i, name in enumerate(names):
        if not np.all(np.isfinite(T0[i])):
            raise RecalibrationRefused(f"station {name!r} could not be resected with the rig as calibrated",
                                       f"stations[{i}]", "a still station whose spots are labelled")
    sigma_known = all(c.model_sigma_px for c in rig.cameras)
    intrinsics = dict(intrinsics or {})
    for what, cams in (("free", free or []), ("intrinsics", intrinsics)):
        for cam in cams:
            if cam not in rig.names:
                raise RecalibrationRefused(f"unknown camera {cam!r}", what, f"one of the rig's cameras {rig.names}")
    if free is None:
        check = check_cameras(rig, field, obs, T0, alpha=alpha, sigma_known=sigma_known)
        free = check.moved
        if not intrinsics:                  # the lenses the check finds changed, unless intrinsics are named
            intrinsics = {c: ("focal", "principal_point") for c in check.lens_changed}
    free = list(dict.fromkeys(free))
    if not free and not intrinsics:
        return None
    if len(free) >= rig.n_cameras:
        raise RecalibrationRefused("every camera would be freed", "free",
                                   "at least one camera held: the held cameras define the rig frame")
    counts = np.bincount(obs.camera, minlength=rig.n_cameras)
    for cam in dict.fromkeys(free + list(intrinsics)):
        c = rig.index(cam)
        if counts[c] < MIN_SPOTS:
            raise RecalibrationRefused(f"camera {cam!r} saw {counts[c]} spot centres over the stations", cam,
                                       f"at least {MIN_SPOTS} to determine its parameters")
    idx = [rig.index(c) for c in free]
    try:
        adj = adjust_calibration(rig, field, obs, T0, idx, {rig.index(c): g for c, g in intrinsics.items()},
                                 field_observed=field_observed, sigma_known=sigma_known, robust=robust,
                                 outlier_alpha=outlier_alpha)
    except NotDetermined as exc:
        named = [f"{rig.names[a]}'s {b}" if isinstance(a, (int, np.integer)) else f"{a} {b}" for a, b in exc.parameters
                 if a != "point"] or ["the control points' coordinates"]
        raise RecalibrationRefused(f"the capture does not determine {', '.join(named)} (the normal matrix is "
                                   "singular)", named[0],
                                   "stations at different orientations that show each camera the field") from None
    weak = undetermined(rig, adj)
    if weak:
        listed = ", ".join(f"{c}'s {n} (standard uncertainty {s:.3g}, limit {lim:.3g})" for c, n, s, lim in weak)
        raise RecalibrationRefused(f"the capture does not determine {listed}", f"{weak[0][0]} {weak[0][1]}",
                                   "stations at different orientations that show each camera the field")
    new = recalibrated(rig, adj, calibration_id, method, date)
    return Recalibration(new, rig, adj, names, free, intrinsics, parameter_table(rig, adj),
                         residual_table(rig, adj, obs), correlation_table(rig, adj))


def merged_stations(captures) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The labelled spots and still stations of several captures of one rig and field as one capture.

    Frames are renumbered after the previous capture's and, with more than one capture, stations named
    ``<capture>/<station>``.

    Parameters
    ----------
    captures : sequence of ``(name, detections, stations)``: each capture's name, its labelled spots (a
        DataFrame with a ``frame`` column) and its still stations (``station``, ``first_frame``,
        ``last_frame``).

    Returns
    -------
    detections, stations : pandas.DataFrame, the captures' rows one after another.
    """
    dets, stats, offset = [], [], 0
    many = len(captures) > 1
    for name, det, st in captures:
        st = st[["station", "first_frame", "last_frame"]].copy()
        dets.append(det.assign(frame=det["frame"].to_numpy() + offset))
        st["first_frame"] += offset
        st["last_frame"] += offset
        if many:
            st["station"] = [f"{name}/{s}" for s in st["station"].astype(str)]
        stats.append(st)
        last = max(int(det["frame"].max()) if len(det) else -1, int(st["last_frame"].max() - offset) if len(st) else -1)
        offset += last + 1
    return pd.concat(dets, ignore_index=True), pd.concat(stats, ignore_index=True)


def station_captures(sessions) -> list:
    """The captures of still stations that one recalibration may combine, checked.

    Parameters
    ----------
    sessions : list of ``(folder, Session)``: each session's folder and the session read from it.

    Returns
    -------
    list of ``(name, detections, stations)``, as :func:`merged_stations` takes them: the session id (else the
    folder's name), the labelled detections, and the stations of session.yaml (``station, first_frame,
    last_frame``).

    Raises
    ------
    InputError : naming the session.yaml of a session without stations, or of one whose rig calibration
        (id and cameras) or control field (LED ids) differs from the first session's.
    """
    from ..io.errors import InputError
    captures, first = [], None
    for folder, session in sessions:
        where = Path(folder) / "session.yaml"
        if not session.metadata.get("stations"):
            raise InputError(where, "no stations", field="stations",
                             expected="the still stations of the capture: station, first_frame, last_frame each")
        if first is None:
            first = (session, where)
        elif (session.rig.calibration_id, session.rig.names) != (first[0].rig.calibration_id, first[0].rig.names) or \
                list(session.control_field.ids) != list(first[0].control_field.ids):
            raise InputError(where, "its rig calibration or control field differs from that of "
                             f"{first[1].parent}", field="rig",
                             expected="captures of one rig calibration and one control field")
        captures.append((str(session.metadata.get("session_id", Path(folder).name)), session.detections,
                         pd.DataFrame(session.metadata["stations"])[["station", "first_frame", "last_frame"]]))
    return captures


def intrinsic_groups(focal_and_principal_point=(), distortion=()) -> dict:
    """``{camera: (group, ...)}`` of the intrinsic groups to adjust: ``focal`` and ``principal_point`` for the
    cameras of the first list, ``distortion`` for those of the second, each group once.

    Parameters
    ----------
    focal_and_principal_point : iterable of camera names.
    distortion : iterable of camera names.

    Returns
    -------
    dict, camera name -> tuple of group names.
    """
    groups = {}
    for cam in focal_and_principal_point:
        groups.setdefault(cam, []).extend(["focal", "principal_point"])
    for cam in distortion:
        groups.setdefault(cam, []).append("distortion")
    return {c: tuple(dict.fromkeys(g)) for c, g in groups.items()}


def method_text(version: str, n_stations: int, sessions, *, field_observed: bool, outlier_alpha: float) -> str:
    """The method a recalibrated rig file records: the software, the stations and sessions, what holds the rig
    frame, how the control field entered and the outlier test.

    Parameters
    ----------
    version : str, the suite's version.
    n_stations : int, the station poses adjusted.
    sessions : iterable of str, the sessions' names.
    field_observed : bool, whether the control field's coordinates were observations (with their sigmas).
    outlier_alpha : float, the false-alarm probability of each spot centre's test.

    Returns
    -------
    str, one sentence.
    """
    sessions = list(sessions)
    return (f"rigval {version} recalibrate: bundle adjustment of {n_stations} station poses on "
            f"session{'s' if len(sessions) > 1 else ''} {', '.join(sessions)}; the held cameras' extrinsics define "
            f"the rig frame; control field {'observed with its stated sigmas' if field_observed else 'as surveyed'}; "
            f"data snooping at alpha = {outlier_alpha:g} per spot centre")
