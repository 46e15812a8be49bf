"""Simulated reference instruments beside a synthetic capture: what their exports would hold.

The instruments are described by :mod:`rigval.metrology.instruments` (identity, uncertainty
statement); the protocols pass them in, so simulation does not depend on the metrology layer.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..geometry.transforms import make_transform, rotvec_to_matrix, transform_points
from ..io.point_files import frame_to_poses, poses_to_frame
from ..io.session import Session

#: The default tracker placement: 3.5 m from the room centre, turned, below the rig.
DEFAULT_T_TRACKER_WORLD = make_transform(rotvec_to_matrix(np.radians([0.0, 0.0, 35.0])), [-2500.0, 1800.0, -900.0])
DEFAULT_LEVER_ARM_RIG = np.array([60.0, -35.0, 140.0])


def smr_positions(T_world_rig: np.ndarray, lever_arm_rig: np.ndarray, T_tracker_world: np.ndarray) -> np.ndarray:
    """True SMR centres in the tracker frame.

    Parameters
    ----------
    T_world_rig : (n, 4, 4) array, rig poses, mm.
    lever_arm_rig : (3,) array, the SMR in the rig frame, mm.
    T_tracker_world : (4, 4) array, the tracker's placement, mm.

    Returns
    -------
    (n, 3) array, tracker frame, mm.
    """
    p_world = np.einsum("nij,j->ni", T_world_rig[:, :3, :3], lever_arm_rig) + T_world_rig[:, :3, 3]
    return transform_points(T_tracker_world, p_world)


def laser_tracker_measure(tracker, points_tracker: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Simulated measurements (n, 3) mm of points in the tracker frame by ``tracker`` (a
    :class:`rigval.metrology.instruments.LaserTracker`): each error drawn uniformly within its MPE
    (or normal with the certificate's u), along and across the beam.

    Parameters
    ----------
    tracker : LaserTracker
    points_tracker : (n, 3) array, true points, tracker frame, mm.
    rng : numpy Generator, seeded.

    Returns
    -------
    (n, 3) array, mm.
    """
    p = np.atleast_2d(np.asarray(points_tracker, float))
    if tracker.certificate_u_mm is not None:
        return p + rng.normal(0.0, tracker.certificate_u_mm, p.shape)
    L = np.linalg.norm(p, axis=1)
    d = p / L[:, None]
    a = np.cross(d, [0.0, 0.0, 1.0])
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(d, a)
    er = rng.uniform(-1, 1, L.size) * tracker.ranging.at(L)
    et = rng.uniform(-1, 1, (L.size, 2)) * tracker.transverse.at(L)[:, None]
    return p + er[:, None] * d + et[:, :1] * a + et[:, 1:] * b


def add_laser_tracker_stations(session: Session, stations: pd.DataFrame, tracker,
                               lever_arm_rig=DEFAULT_LEVER_ARM_RIG, T_tracker_world=DEFAULT_T_TRACKER_WORLD,
                               seed: int | np.random.Generator = 11) -> Session:
    """Measure the rig's SMR once per station with a simulated laser tracker.

    ``stations`` has columns ``station, first_frame, last_frame`` (frames of a still rig).
    Adds ``session.references['laser_tracker']`` (columns station, x_mm, y_mm, z_mm in the
    tracker frame), the instrument to the metadata, and the true lever arm and tracker
    placement to the ground truth.

    Parameters
    ----------
    session : Session, a simulated one (its ground truth holds the true poses).
    stations : DataFrame, above.
    tracker : LaserTracker
    lever_arm_rig : (3,) array, the SMR in the rig frame, mm.
    T_tracker_world : (4, 4) array, the tracker's placement, mm.
    seed : int or numpy Generator.
    Returns
    -------
    Session, the same, with it added.
    """
    rng = np.random.default_rng(seed)
    T = frame_to_poses(session.ground_truth.poses)
    frames = session.ground_truth.poses["frame"].to_numpy()
    poses = np.stack([T[np.flatnonzero(frames == f)[0]] for f in stations["first_frame"]])
    q_true = smr_positions(poses, np.asarray(lever_arm_rig, float), T_tracker_world)
    q = laser_tracker_measure(tracker, q_true, rng)
    session.references = dict(getattr(session, "references", {}) or {})
    session.references["laser_tracker"] = pd.DataFrame({"station": stations["station"].astype(str).to_numpy(),
                                                        "x_mm": q[:, 0], "y_mm": q[:, 1], "z_mm": q[:, 2]})
    session.metadata.setdefault("instruments", [])
    session.metadata["instruments"] = [i for i in session.metadata["instruments"] if i.get("role") != "laser tracker"]
    session.metadata["instruments"].append({**tracker.identity.to_dict(), "uncertainty": tracker.statement(),
                                            "ranging_mpe_um": [tracker.ranging.a_um, tracker.ranging.b_um_per_m],
                                            "transverse_mpe_um": [tracker.transverse.a_um,
                                                                  tracker.transverse.b_um_per_m],
                                            "file": "reference/laser_tracker.csv"})
    session.metadata["stations"] = stations.to_dict(orient="records")
    session.ground_truth.extra = {"lever_arm_rig_mm": [float(v) for v in lever_arm_rig],
                                  "T_tracker_world": np.asarray(T_tracker_world).tolist()}
    return session


def add_probe_stream(session: Session, motion, probe, rate_hz: float = 100.0, clock_offset_s: float = 0.02,
                     seed: int = 12) -> Session:
    """A 6-DOF probe's pose stream of the true motion, at its own rate and on its own clock.

    The stream (``session.references['probe_poses']``, pose format, world frame) samples
    ``motion`` at ``t_probe - clock_offset_s``, with normal errors of the probe's stated
    uncertainties (``probe``: a :class:`rigval.metrology.instruments.SixDofProbe`); the true offset
    goes to the ground truth.

    Parameters
    ----------
    session : Session, a simulated one.
    motion : callable, ``times -> (n, 4, 4)`` true ``T_world_rig``.
    probe : SixDofProbe
    rate_hz : float, Hz.
    clock_offset_s : float, s, the probe's clock against the rig's.
    seed : int.
    Returns
    -------
    Session, the same, with it added.
    """
    rng = np.random.default_rng(seed)
    t_end = float(session.ground_truth.poses["time_s"].max())
    t_probe = np.arange(-0.1, t_end + 0.1, 1.0 / rate_hz) + clock_offset_s
    T = motion(t_probe - clock_offset_s)
    dR = rotvec_to_matrix(np.radians(rng.normal(0, probe.u_rotation_deg, (t_probe.size, 3))))
    T = make_transform(dR @ T[:, :3, :3], T[:, :3, 3] + rng.normal(0, probe.u_position_mm, (t_probe.size, 3)))
    session.references = dict(getattr(session, "references", {}) or {})
    session.references["probe_poses"] = poses_to_frame(np.arange(t_probe.size), t_probe, T)
    session.metadata.setdefault("instruments", [])
    session.metadata["instruments"].append({**probe.identity.to_dict(), "uncertainty": probe.statement(),
                                            "u_position_mm": probe.u_position_mm,
                                            "u_rotation_deg": probe.u_rotation_deg,
                                            "file": "reference/probe_poses.csv"})
    session.ground_truth.extra = {**(session.ground_truth.extra or {}), "probe_clock_offset_s": clock_offset_s}
    return session


def add_encoder_stream(session: Session, motion, encoder, rate_hz: float = 200.0, seed: int = 13) -> Session:
    """A rotary table encoder's angle stream (``reference/rotary_encoder.csv``: time_s, angle_deg), on
    the rig's clock, each reading off by an error drawn within the MPE of ``encoder`` (a
    :class:`rigval.metrology.instruments.RotaryEncoder`).

    Parameters
    ----------
    session : Session, a simulated one.
    motion : a rotary-table motion (its ``angle_deg(times)``).
    encoder : RotaryEncoder
    rate_hz : float, Hz.
    seed : int.
    Returns
    -------
    Session, the same, with it added.
    """
    rng = np.random.default_rng(seed)
    t_end = float(session.ground_truth.poses["time_s"].max())
    t = np.arange(-0.05, t_end + 0.05, 1.0 / rate_hz)
    angle = motion.angle_deg(np.clip(t, 0.0, None)) + rng.uniform(-encoder.mpe_deg, encoder.mpe_deg, t.size)
    session.references = dict(getattr(session, "references", {}) or {})
    session.references["rotary_encoder"] = pd.DataFrame({"time_s": t, "angle_deg": angle})
    session.metadata.setdefault("instruments", [])
    session.metadata["instruments"].append({**encoder.identity.to_dict(), "uncertainty": encoder.statement(),
                                            "mpe_deg": encoder.mpe_deg, "file": "reference/rotary_encoder.csv"})
    return session
