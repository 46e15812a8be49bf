"""Dynamic 6-DOF measurement (paper 5.2.2, Table 4).

The rig moves; it is tracked frame by frame. A 6-DOF reference (a tracker probe's pose
stream, in the world frame) is synchronized with the rig: a constant clock offset is
estimated from the positions, and the reference is interpolated at the rig's times
(linear positions, SLERP rotations), never taken at the nearest timestamp. Reported:
per-DOF errors in world axes with std, RMS and max |e| and their intervals (the
paper's Table 4 beside), absolute pose errors (position length, rotation angle) and
relative pose errors over ``rpe_delta_s``. Without a 6-DOF reference, the motion of the
mechanism (``parameters.reference``: ``rotary_table``'s fixed axis or ``linear_rail``'s straight line,
``auto`` from the session) is fitted to the rig's poses and its residuals are the errors. Verdicts: the std of each DOF against its
limit, U = upper confidence bound - s. Modelled after ASTM E3064's relative pose error
of a moving rigid body; no compliance with it is claimed.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ...estimator.tracking.tracker import STATUS_LOST, TrackerConfig, frames_from_detections, group_frames, track
from ...geometry.transforms import POSE_PARAMETERS, POSE_UNITS, invert_transform, matrix_to_rotvec
from ...io.errors import InputError
from ...io.point_files import frame_to_poses
from ...metrology.decision import decide_std
from ...metrology.instruments import RotaryEncoder, SixDofProbe
from ...metrology.motion_fit import FITS
from ...metrology.statistics import POSE_ERROR_UNITS, describe_table, pose_errors
from ...metrology.timesync import estimate_time_offset, interpolate_poses
from ...simulate.motion import make_motion
from ...simulate.reference import add_encoder_stream, add_probe_stream
from ...simulate.scene import default_pose
from ...io.units import split_unit
from ..parameters import CONFIDENCE, RESECTION
from ..base import Protocol, ProtocolResult, ProtocolSpec, Schema, session_provenance
from ..paper import paper_table
from ..scenario import motion_session

NAME = "dynamic"
SCHEMA = Schema(
    parameters={"duration_s": ("float", 20.0), "motion_model": ("str", "constant_velocity"),
                **RESECTION, "rpe_delta_s": ("float", 1.0),
                "confidence": CONFIDENCE,
                "max_offset_s": ("float", 0.5), "probe_rate_hz": ("float", 100.0),
                "probe_clock_offset_s": ("float", 0.02), "reference": ("str", "auto")},
    limits={f"std_{p}": (POSE_UNITS[p], f"maximum std of the {p[:2]} error in motion") for p in POSE_PARAMETERS},
    bounds={"duration_s": (1e-9, None), "rpe_delta_s": (1e-9, None),
            "max_offset_s": (0, None), "probe_rate_hz": (1e-9, None)},
    choices={"motion_model": ("constant_velocity", "constant_acceleration", "none"),
             "reference": ("auto", "probe", "rotary_table", "linear_rail")},
    positive_limits=tuple(f"std_{p}" for p in POSE_PARAMETERS),
)


def synthetic_session(spec: ProtocolSpec):
    """The scenario's moving rig with its reference: a 6-DOF probe's stream, or a rotary table's encoder
    where the fitted motion is the reference."""
    p = spec.parameters
    session = motion_session(spec.scenario, p["duration_s"])
    m = dict(spec.scenario.get("motion") or {"kind": "free_hand"})
    motion = make_motion(m.pop("kind", "free_hand"), default_pose(), **m)
    if p["reference"] in FITS:                 # a mechanism's fitted motion is the reference: no probe
        return add_encoder_stream(session, motion, RotaryEncoder()) if p["reference"] == "rotary_table" else session
    return add_probe_stream(session, motion, SixDofProbe(), rate_hz=p["probe_rate_hz"],
                            clock_offset_s=p["probe_clock_offset_s"])


def _reference_kind(spec, session) -> str:
    kind = spec.parameters["reference"]
    if kind == "auto":
        if "probe_poses" in session.references:
            return "probe"
        motion = (session.metadata.get("motion") or {}).get("kind", "")
        kind = {"RotaryTable": "rotary_table", "LinearRail": "linear_rail"}.get(motion, motion)
    if kind not in ("probe", *FITS):
        raise InputError(session.path or "session", "the dynamic protocol needs a 6-DOF reference stream or a "
                         "mechanism whose motion can be fitted", field="reference/probe_poses.csv",
                         expected="the probe's poses, or parameters.reference: rotary_table | linear_rail")
    return kind


def relative_pose_errors(t: np.ndarray, T_est: np.ndarray, T_ref: np.ndarray, delta_s: float) -> pd.DataFrame:
    """RPE between each frame and the frame ``delta_s`` later: translation (mm) and angle (deg).

    A pair is made only where a frame lies within a quarter of the median frame interval of
    ``t + delta_s`` (so round-off in the timestamps never picks the neighbour, and frames lost
    in between leave no false partner). The error of a pair is ``inv(inv(Q_i) Q_j) inv(P_i) P_j``
    (P estimated, Q reference), as evo's RPE computes it.

    Parameters
    ----------
    t : (n,) array, s, the frames' times.
    T_est, T_ref : (n, 4, 4) arrays, mm, the estimated and the reference poses.
    delta_s : float, s.

    Returns
    -------
    pandas.DataFrame, one row per pair: ``time_s``, ``rpe_translation_mm``, ``rpe_angle_deg``.
    """
    t = np.asarray(t, float)
    tol = 0.25 * float(np.median(np.diff(t))) if t.size > 1 else 0.0
    target = t + delta_s
    j = np.clip(np.searchsorted(t, target - tol), 0, max(t.size - 1, 0))
    ok = (np.abs(t[j] - target) <= tol) & (j > np.arange(t.size))
    i, j = np.flatnonzero(ok), j[ok]
    d_est = invert_transform(T_est[i]) @ T_est[j]
    d_ref = invert_transform(T_ref[i]) @ T_ref[j]
    E = invert_transform(d_ref) @ d_est
    return pd.DataFrame({"time_s": t[i], "rpe_translation_mm": np.linalg.norm(E[:, :3, 3], axis=1),
                         "rpe_angle_deg": np.degrees(np.linalg.norm(matrix_to_rotvec(E[:, :3, :3]), axis=1))})


MIN_TRACKED_FRAMES = 10       # fewer tracked frames give no standard deviation worth a verdict


def run(spec: ProtocolSpec, session=None, progress=None, executor=None) -> ProtocolResult:
    p = spec.parameters
    session = session if session is not None else synthetic_session(spec)
    kind = _reference_kind(spec, session)
    det = session.detections
    frames = list(frames_from_detections(group_frames(det), session.rig))
    for fi in frames[1:]:
        fi.led_id = None                       # labels, if any, only start the track
    cfg = TrackerConfig(p["motion_model"], sigma_px=p["sigma_px"], loss=p["loss"])
    res = track(session.rig, session.control_field, frames, cfg, progress=progress)
    tracked = res.frames[res.frames["status"] != STATUS_LOST].reset_index(drop=True)
    if len(tracked) < MIN_TRACKED_FRAMES:
        raise InputError(session.path or "session", f"only {len(tracked)} of {len(res.frames)} frames were tracked "
                         f"({res.lost_frames} lost)", field="detections",
                         expected=f"at least {MIN_TRACKED_FRAMES} tracked frames for the dynamic statistics",
                         hint="Check the spots (rigval detect --label prints what each frame identified) and the "
                              "rig file's calibration")
    T_est = frame_to_poses(tracked)
    t = tracked["time_s"].to_numpy()
    notes, sync, fit_info = [], None, {}
    if kind == "probe":
        ref = session.references["probe_poses"]
        T_ref_stream = frame_to_poses(ref)
        t_ref = ref["time_s"].to_numpy()
        sync = estimate_time_offset(t, T_est[:, :3, 3], t_ref, T_ref_stream[:, :3, 3], p["max_offset_s"])
        T_ref = interpolate_poses(t_ref, T_ref_stream, t + sync.offset_s)
    elif kind == "rotary_table" and "rotary_encoder" in session.references:
        enc = session.references["rotary_encoder"]
        angles = np.interp(t, enc["time_s"].to_numpy(), enc["angle_deg"].to_numpy())
        T_ref, fit_info = FITS[kind](T_est, angles)
        notes.append(f"Reference: the rotary table's axis fitted to the rig's poses, its angle from the table's "
                     f"encoder ({fit_info}); the errors are residuals from that fit and flatter the rig slightly.")
    else:
        T_ref, fit_info = FITS[kind](T_est)
        notes.append(f"Reference: a {kind.replace('_', ' ')} motion fitted to the rig's own poses ({fit_info}); "
                     "the errors are residuals from that fit and flatter the rig slightly; the motion along the "
                     "mechanism's free direction is absorbed by the fit.")
    inside = np.isfinite(T_ref[:, 0, 0])
    if inside.sum() < MIN_TRACKED_FRAMES:
        raise InputError(session.path or "session", f"only {int(inside.sum())} of {len(tracked)} tracked frames "
                         "fall inside the reference's time span", field="references",
                         expected=f"at least {MIN_TRACKED_FRAMES} frames with a reference pose",
                         hint="Check the reference stream's times and the clock offset (max_offset_s)")
    errors = pose_errors(T_est[inside], T_ref[inside], "world").assign(time_s=t[inside])
    stats = describe_table(errors, POSE_ERROR_UNITS, p["confidence"])
    paper = paper_table("table4").set_index("dof")
    stats["paper_std"] = stats["quantity"].map(paper["std"])
    rpe = relative_pose_errors(t[inside], T_est[inside], T_ref[inside], p["rpe_delta_s"])
    rpe_stats = describe_table(rpe, {"rpe_translation_mm": "mm", "rpe_angle_deg": "deg"}, p["confidence"])
    verdicts = []
    s = stats.set_index("quantity")
    for name in POSE_PARAMETERS:
        verdicts.append(decide_std(float(s.loc[name, "std"]), int(s.loc[name, "n"]), upper=spec.limits[f"std_{name}"],
                                   confidence=p["confidence"], rule=spec.decision_rule, unit=POSE_UNITS[name],
                                   criterion=f"dynamic error, std of {name}"))
    summary = {"frames": len(res.frames), "lost_frames": res.lost_frames, "compared_frames": int(inside.sum()),
               "reference": kind, "clock_offset_s": sync.offset_s if sync else None,
               "sync_rms_mm": sync.rms_mm if sync else None, "motion_fit": fit_info,
               "ape_position_rms_mm": float(np.sqrt(np.mean(errors["position_mm"] ** 2))),
               "ape_angle_rms_deg": float(np.sqrt(np.mean(errors["angle_deg"] ** 2)))}
    if session.ground_truth is not None and session.ground_truth.extra:
        summary["true_clock_offset_s"] = session.ground_truth.extra.get("probe_clock_offset_s")
    track_table = res.frames[["frame", "time_s", "status", "n_matches", "rms_px"]].copy()
    track_table["status"] = track_table["status"].astype(str)
    return ProtocolResult(NAME, spec.version, spec.title, spec.to_dict(),
                          {"dof_errors": stats, "rpe": rpe_stats, "errors": errors, "track": track_table},
                          verdicts, summary, {"session": session_provenance(session)}, notes)


def figure_error_series(result):
    from ..figures import OURS, plt
    e = result.tables["errors"]
    fig, axes = plt.subplots(2, 3, figsize=(10, 4.4), sharex=True)
    for ax, dof in zip(axes.ravel(), ("rx_deg", "ry_deg", "rz_deg", "x_mm", "y_mm", "z_mm")):
        ax.plot(e["time_s"], e[dof], lw=0.7, color=OURS)
        lim = 3 * result.spec["limits"][f"std_{dof}"]
        ax.axhline(lim, color="#b22222", lw=0.8, ls="--")
        ax.axhline(-lim, color="#b22222", lw=0.8, ls="--")
        ax.set_title(split_unit(dof)[0], fontsize=8)
        ax.set_ylabel(f"error ({split_unit(dof)[1]})", fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    fig.suptitle("Dynamic errors against the reference (dashed: 3 × the std limit)")
    fig.tight_layout()
    return fig


def figure_error_histograms(result):
    from ..figures import OURS, plt
    e = result.tables["errors"]
    s = result.tables["dof_errors"].set_index("quantity")
    fig, axes = plt.subplots(2, 3, figsize=(10, 4.2))
    for ax, dof in zip(axes.ravel(), ("rx_deg", "ry_deg", "rz_deg", "x_mm", "y_mm", "z_mm")):
        ax.hist(e[dof], bins=30, color=OURS, alpha=0.8)
        stem, unit = split_unit(dof)
        ax.set_title(f"{stem}: s = {s.loc[dof, 'std']:.3g} {unit} (paper {s.loc[dof, 'paper_std']:.3g} {unit})",
                     fontsize=8)
        ax.set_xlabel(f"error ({unit})", fontsize=8)
        ax.set_ylabel("frames", fontsize=8)
    fig.suptitle(f"Error histograms, n = {len(e)} frames")
    fig.tight_layout()
    return fig


class Dynamic(Protocol):
    """Dynamic 6-DOF measurement against a synchronized reference (paper 5.2.2, Table 4)."""

    name = NAME
    schema = SCHEMA
    tables = (("dof_errors", "Errors in motion per DOF (world axes) with 95 % intervals, with the paper's Table 4",
               ["quantity", "unit", "n", "mean", "mean_low", "mean_high", "std", "std_low", "std_high", "rms",
                "max_abs", "p95_abs", "paper_std"]),
              ("rpe", "Relative pose error", ["quantity", "unit", "n", "mean", "std", "rms", "max_abs", "p95_abs"]))
    figures = (("Per-DOF errors in motion over time", figure_error_series),
               ("Error histograms per DOF, with the paper's Table 4 std", figure_error_histograms))

    run = staticmethod(run)


PROTOCOL = Dynamic()
