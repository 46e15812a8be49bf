"""Operating speed (paper 5.2.1, Table 3).

The rig turns on a rotary table at each angular velocity of a sweep; the session of each
speed is tracked with motion prediction and without (the previous pose as prediction).
Reported per speed: frames with a wrong correspondence (the paper's count), frames whose
accepted pose used a wrong pair, lost frames, and the tracker's processing rate on the
same data, beside the paper's Table 3. Wrong correspondences are known only on synthetic
data (its ground truth); on a captured sweep the table keeps lost frames and rates.
Verdicts: mismatched frames with prediction up to the rated speed (a count: U = 0), and the
processing rate only where the protocol file sets its limit. On a captured sweep, whose wrong
correspondences nobody knows, the count is of *wrong poses*: frames with prediction whose pose
departs from the rotary table's motion (its axis fitted to the tracked poses, its angle from the
table's encoder, ``reference/rotary_encoder.csv``, where the session has one) by more than
``wrong_pose_deg`` or ``wrong_pose_mm``; a wrong correspondence moves a pose by far more than that,
the rig's noise by far less. Lost frames are counted beside it. A rate is a property of the
computer as much as of the rig: it is measured after a warm-up run (so that compiling the
kernels is not timed), as the median of repeated runs with their spread, and reported with
the computer named.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd

from ...estimator.statuses import TrackStatus
from ...estimator.tracking.tracker import TrackerConfig, frames_from_detections, group_frames, track
from ...io.errors import InputError
from ...metrology.decision import decide
from ...simulate.motion import RotaryTable
from ...simulate.scene import default_pose
from ..base import Protocol, ProtocolResult, ProtocolSpec, Schema, run_environment, session_provenance
from ..paper import paper_table
from ..scenario import configs

NAME = "operating_speed"
SCHEMA = Schema(
    parameters={"angular_velocities_deg_s": ("list_of_float", [5.0, 10.0, 20.0, 30.0, 40.0, 50.0]),
                "duration_s": ("float", 6.0), "acceleration_deg_s2": ("float", 100.0),
                "axis_offset_mm": ("float", 300.0), "ratio": ("float", 0.5),
                "rated_speed_deg_s": ("float", 20.0), "timing_repeats": ("int", 5),
                "wrong_pose_deg": ("float", 0.5), "wrong_pose_mm": ("float", 10.0)},
    limits={"max_mismatched_frames": ("frames", "frames with a wrong correspondence, with prediction, "
                                                "at speeds up to the rated speed"),
            "min_frames_per_second": ("frames/s", "processing rate of the tracker (median of the repeats); "
                                                  "null: reported, not judged")},
    optional_limits=("min_frames_per_second",),
    bounds={"angular_velocities_deg_s": (0, None), "duration_s": (1e-9, None), "acceleration_deg_s2": (1e-9, None),
            "ratio": (1e-9, 1.0), "rated_speed_deg_s": (0, None), "timing_repeats": (1, None),
            "wrong_pose_deg": (1e-9, None), "wrong_pose_mm": (1e-9, None)},
)


def sweep_sessions(spec: ProtocolSpec):
    """One synthetic rotary-table session per angular velocity.

    Parameters
    ----------
    spec : ProtocolSpec

    Yields
    ------
    omega : float, deg/s.
    session : Session
    """
    from ...simulate.capture import simulate_motion
    p = spec.parameters
    scene, capture, render = configs(spec.scenario)
    T0 = default_pose()
    for omega in p["angular_velocities_deg_s"]:
        motion = RotaryTable(T0, omega_deg_s=omega, acceleration_deg_s2=p["acceleration_deg_s2"],
                             axis_point_mm=(T0[0, 3] + p["axis_offset_mm"], T0[1, 3], 0.0))
        yield omega, simulate_motion(motion, p["duration_s"], scene, capture, render)


def _frames(session):
    det = session.detections
    if session.ground_truth is not None and session.ground_truth.detections is not None:
        det = det.assign(true_led_id=session.ground_truth.detections["true_led_id"].to_numpy())
    return list(frames_from_detections(group_frames(det), session.rig))


def off_table_frames(frames: pd.DataFrame, session, max_deg: float, max_mm: float) -> float:
    """Tracked frames (rows of a track) whose pose departs from the rotary table's motion fitted to them by
    more than ``max_deg`` or ``max_mm`` (the table's angle from its encoder where the session has one); NaN
    with fewer than 10 tracked frames (no motion to fit).

    Parameters
    ----------
    frames : pandas.DataFrame, the track's rows.
    session : Session, its encoder stream where it has one.
    max_deg, max_mm : float, deg and mm.

    Returns
    -------
    float, a count, or NaN.
    """
    from ...geometry.transforms import pose_difference
    from ...io.point_files import frame_to_poses
    from ...metrology.motion_fit import fit_rotary_table
    tracked = frames[frames["status"] != TrackStatus.LOST]
    if len(tracked) < 10:
        return np.nan
    T = frame_to_poses(tracked)
    enc = (session.references or {}).get("rotary_encoder")
    angles = None if enc is None else np.interp(tracked["time_s"].to_numpy(), enc["time_s"].to_numpy(),
                                                  enc["angle_deg"].to_numpy())
    model, _ = fit_rotary_table(T, angles)
    d = pose_difference(T, model)
    off = (np.linalg.norm(d[:, :3], axis=1) > max_deg) | (np.linalg.norm(d[:, 3:], axis=1) > max_mm)
    return float(off.sum())


def run(spec: ProtocolSpec, sessions=None, progress=None, executor=None) -> ProtocolResult:
    """``sessions``: iterable of (angular velocity deg/s, Session); synthetic when None."""
    p = spec.parameters
    sessions = sessions if sessions is not None else sweep_sessions(spec)
    rows, prov = [], []
    for omega, session in sessions:
        frames = _frames(session)
        row = {"angular_velocity_deg_s": omega, "frames": len(frames)}
        for label, model in (("with_prediction", "constant_velocity"), ("without_prediction", "none")):
            config = TrackerConfig(model, ratio=p["ratio"])
            res = track(session.rig, session.control_field, frames, config)     # also the warm-up
            rates = []
            for _ in range(p["timing_repeats"]):
                t0 = time.perf_counter()
                track(session.rig, session.control_field, frames, config)
                rates.append(len(frames) / (time.perf_counter() - t0))
            has_truth = res.frames["n_wrong"].notna().all()
            row[f"mismatched_{label}"] = res.mismatched_frames if has_truth else np.nan
            row[f"wrong_pose_{label}"] = res.wrong_pose_frames if has_truth else np.nan
            row[f"off_table_{label}"] = off_table_frames(res.frames, session, p["wrong_pose_deg"],
                                                         p["wrong_pose_mm"])
            row[f"lost_{label}"] = res.lost_frames
            row[f"fps_{label}"] = float(np.median(rates))
            row[f"fps_{label}_min"], row[f"fps_{label}_max"] = float(np.min(rates)), float(np.max(rates))
        rows.append(row)
        prov.append(session_provenance(session))
        if progress is not None:
            progress(1)
    table = pd.DataFrame(rows)
    paper = paper_table("table3").set_index("angular_velocity_deg_s")
    table["paper_mismatched_with_prediction"] = table["angular_velocity_deg_s"].map(
        paper["mismatched_with_prediction"])
    table["paper_mismatched_without_prediction"] = table["angular_velocity_deg_s"].map(
        paper["mismatched_without_prediction"])
    verdicts = []
    rated = table[table["angular_velocity_deg_s"] <= p["rated_speed_deg_s"]]
    up_to = f"up to {p['rated_speed_deg_s']:g} deg/s"
    if rated["mismatched_with_prediction"].notna().all() and len(rated):
        worst = rated.loc[rated["mismatched_with_prediction"].idxmax()]
        verdicts.append(decide(float(worst["mismatched_with_prediction"]), 0.0,
                               upper=spec.limits["max_mismatched_frames"], rule=spec.decision_rule, unit="frames",
                               uncertainty="a count of frames: no uncertainty",
                               criterion=f"mismatched frames with prediction {up_to} "
                                         f"(worst at {worst['angular_velocity_deg_s']:g} deg/s)"))
    elif len(rated) and rated["off_table_with_prediction"].notna().all():     # a captured sweep
        worst = rated.loc[rated["off_table_with_prediction"].idxmax()]
        verdicts.append(decide(float(worst["off_table_with_prediction"]), 0.0,
                               upper=spec.limits["max_mismatched_frames"], rule=spec.decision_rule, unit="frames",
                               uncertainty="a count of frames: no uncertainty",
                               criterion=f"frames with prediction whose pose departs from the rotary table's motion "
                                         f"by more than {p['wrong_pose_deg']:g} deg or {p['wrong_pose_mm']:g} mm "
                                         f"(wrong correspondences), {up_to} (worst at "
                                         f"{worst['angular_velocity_deg_s']:g} deg/s)"))
    fps = float(table["fps_with_prediction"].min())
    if spec.limits.get("min_frames_per_second") is not None:
        verdicts.append(decide(fps, 0.0, lower=spec.limits["min_frames_per_second"], rule=spec.decision_rule,
                               unit="frames/s", uncertainty="not evaluated: the median of the timed runs",
                               criterion="tracker processing rate on this computer (median of "
                                                          f"{p['timing_repeats']} runs, slowest speed of the sweep)"))
    summary = {"speeds": len(table), "frames_per_speed": int(table["frames"].max()),
               "min_fps_with_prediction": fps, "timing_repeats": p["timing_repeats"],
               "computer": run_environment()["computer"]}
    return ProtocolResult(NAME, spec.version, spec.title, spec.to_dict(), {"speed_sweep": table}, verdicts,
                          summary, {"sessions": prov})


def figure_mismatches(result):
    from ..figures import OTHER, OURS, legend_below, plt
    t = result.tables["speed_sweep"]
    fig, ax = plt.subplots(figsize=(7, 3.2))
    w = t["angular_velocity_deg_s"]
    ax.plot(w, t["mismatched_without_prediction"], "o-", color=OTHER, label="without prediction")
    ax.plot(w, t["mismatched_with_prediction"], "o-", color=OURS, label="with prediction")
    ax.plot(w, t["paper_mismatched_without_prediction"], "s--", color=OTHER, alpha=0.5,
            label="paper, without prediction")
    ax.plot(w, t["paper_mismatched_with_prediction"], "s--", color=OURS, alpha=0.5, label="paper, with prediction")
    ax.set_xlabel("angular velocity (°/s)")
    ax.set_ylabel(f"mismatched frames (of {int(t['frames'].max())})")
    ax.set_title("Feature correspondence at speed")
    legend_below(fig)
    return fig


class OperatingSpeed(Protocol):
    """Operating speed (paper 5.2.1, Table 3): correspondence errors against the table's angular velocity."""

    name = NAME
    measures_time = True                  # the processing rate: run alone in an acceptance
    schema = SCHEMA
    session_help = "a folder of session folders, one per angular velocity"
    tables = (("speed_sweep", "Frames with a wrong correspondence, lost frames and processing rate per "
                              "angular velocity, with the paper's Table 3", None),)
    figures = (("Mismatched frames against angular velocity, with and without motion prediction, "
                "beside the paper's Table 3", figure_mismatches),)

    def load_session(self, path, open_session):
        """``(angular velocity deg/s, Session)`` pairs, one per session folder inside ``path``, by speed."""
        folders = sorted(p.parent for p in Path(path).glob("*/session.yaml"))
        if not folders:
            raise InputError(path, "no session folders inside", expected="one session folder per angular velocity")
        out = []
        for f in folders:
            s = open_session(f)
            omega = (s.metadata.get("motion") or {}).get("omega_deg_s", s.metadata.get("angular_velocity_deg_s"))
            if omega is None:
                raise InputError(f / "session.yaml", "missing", field="angular_velocity_deg_s",
                                 expected="the table's angular velocity in deg/s")
            out.append((float(omega), s))
        return sorted(out, key=lambda x: x[0])

    run = staticmethod(run)


PROTOCOL = OperatingSpeed()
