"""Simulated reference instruments beside a synthetic capture: what their exports would hold."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..geometry.transforms import make_transform, rotvec_to_matrix
from ..io.point_files import frame_to_poses
from ..io.session import Session
from ..metrology.instruments import LaserTracker, smr_positions

#: The default tracker placement: 3.5 m from the room centre, turned, below the rig.
DEFAULT_T_TRACKER_WORLD = make_transform(rotvec_to_matrix(np.radians([0.0, 0.0, 35.0])), [-2500.0, 1800.0, -900.0])
DEFAULT_LEVER_ARM_RIG = np.array([60.0, -35.0, 140.0])


def add_laser_tracker_stations(session: Session, stations: pd.DataFrame, tracker: LaserTracker | None = None,
                               lever_arm_rig=DEFAULT_LEVER_ARM_RIG, T_tracker_world=DEFAULT_T_TRACKER_WORLD,
                               seed: int = 11) -> Session:
    """Measure the rig's SMR once per station with a simulated laser tracker.

    ``stations`` has columns ``station, first_frame, last_frame`` (frames of a still rig).
    Adds ``session.references['laser_tracker']`` (columns station, x_mm, y_mm, z_mm in the
    tracker frame), the instrument to the metadata, and the true lever arm and tracker
    placement to the ground truth.
    """
    tracker = tracker or LaserTracker()
    rng = np.random.default_rng(seed)
    T = frame_to_poses(session.ground_truth.poses)
    frames = session.ground_truth.poses["frame"].to_numpy()
    poses = np.stack([T[np.flatnonzero(frames == f)[0]] for f in stations["first_frame"]])
    q_true = smr_positions(poses, np.asarray(lever_arm_rig, float), T_tracker_world)
    q = tracker.measure(q_true, rng)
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
