"""Motion prediction on SE(3) from the previous poses and their timestamps (paper section 3.5).

Models:

* ``"none"``: the previous pose (the paper's baseline without prediction);
* ``"constant_velocity"``: the last world-frame twist ``log(T_k T_{k-1}^-1) / dt`` held constant,
  which is exact for any screw motion at constant speed (a rotary table, a rail);
* ``"constant_acceleration"``: the twist rate extrapolated linearly from the last three poses.

Poses are ``T_world_rig``; increments are left (world-frame) increments, as everywhere.
"""

from __future__ import annotations

import numpy as np

from ...geometry.se3 import screw_extrapolation, se3_exp, se3_log
from ...geometry.transforms import invert_transform

MODELS = ("none", "constant_velocity", "constant_acceleration")


def predict_pose(times, poses, t: float, model: str = "constant_velocity") -> np.ndarray:
    """Predict ``T_world_rig`` at time ``t`` from earlier poses.

    Parameters
    ----------
    times : sequence of float, s, increasing, of the previous poses (oldest first).
    poses : sequence of (4, 4) ``T_world_rig``, the same length (at least 1).
    t : float, s, the time to predict.
    model : one of :data:`MODELS`. With too few poses the next simpler model is used.

    Returns
    -------
    (4, 4) predicted ``T_world_rig``.
    """
    if model not in MODELS:
        raise ValueError(f"unknown motion model {model!r}; expected one of {MODELS}")
    n = len(poses)
    if n == 0:
        raise ValueError("prediction needs at least one previous pose")
    if model == "none" or n == 1:
        return np.array(poses[-1], dtype=float)
    t1, t2 = times[-2], times[-1]
    dt = t2 - t1
    if dt <= 0:
        return np.array(poses[-1], dtype=float)
    if model == "constant_acceleration" and n >= 3 and times[-2] > times[-3]:
        v2 = se3_log(poses[-1] @ invert_transform(poses[-2])) / dt
        v1 = se3_log(poses[-2] @ invert_transform(poses[-3])) / (times[-2] - times[-3])
        accel = (v2 - v1) / (0.5 * (t2 - times[-3]))
        h = t - t2
        return se3_exp((v2 + accel * (0.5 * dt + 0.5 * h)) * h) @ poses[-1]
    return screw_extrapolation(poses[-2], poses[-1], (t - t2) / dt)       # the last twist held
