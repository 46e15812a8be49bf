"""Time synchronization of a reference stream with the rig's poses.

Reference poses are interpolated at the rig's timestamps (linear for positions,
SLERP for rotations), never matched to the nearest timestamp; a constant time offset
between the two clocks is estimated by least squares on the interpolated positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from ..geometry.transforms import make_transform, matrix_to_rotvec, rotvec_to_matrix


def interpolate_positions(t_ref: np.ndarray, p_ref: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Linear interpolation of positions at times ``t``; NaN outside the reference span.

    Parameters
    ----------
    t_ref : (k,) array, s, increasing.
    p_ref : (k, 3) array, mm.
    t : (m,) array, s.

    Returns
    -------
    (m, 3) array, mm.
    """
    t_ref = np.asarray(t_ref, float)
    out = np.stack([np.interp(t, t_ref, p_ref[:, k], left=np.nan, right=np.nan) for k in range(3)], axis=1)
    return out


def interpolate_poses(t_ref: np.ndarray, T_ref: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Poses at times ``t``: positions linear, rotations by SLERP (constant angular rate between
    samples); NaN outside the reference span.

    Parameters
    ----------
    t_ref : (k,) array, s, increasing (k >= 2).
    T_ref : (k, 4, 4) array, mm.
    t : (m,) array, s.

    Returns
    -------
    (m, 4, 4) array, mm.
    """
    t_ref = np.asarray(t_ref, float)
    t = np.asarray(t, float)
    i = np.clip(np.searchsorted(t_ref, t, side="right") - 1, 0, t_ref.size - 2)
    s = (t - t_ref[i]) / (t_ref[i + 1] - t_ref[i])
    R0, R1 = T_ref[i, :3, :3], T_ref[i + 1, :3, :3]
    dR = matrix_to_rotvec(R1 @ np.swapaxes(R0, 1, 2))
    R = rotvec_to_matrix(s[:, None] * dR) @ R0
    p = interpolate_positions(t_ref, T_ref[:, :3, 3], t)
    T = make_transform(R, np.nan_to_num(p))
    outside = (t < t_ref[0]) | (t > t_ref[-1])
    T[outside] = np.nan
    return T


def nearest_positions(t_ref: np.ndarray, p_ref: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Nearest-timestamp association (what evo does), for comparison only.

    Parameters
    ----------
    t_ref : (k,) array, s, increasing (k >= 2).
    p_ref : (k, ...) array, the reference samples.
    t : (m,) array, s.

    Returns
    -------
    (m, ...) array, the sample nearest in time to each of ``t``.
    """
    i = np.clip(np.searchsorted(t_ref, t), 1, len(t_ref) - 1)
    i = np.where(np.abs(t - t_ref[i - 1]) < np.abs(t - t_ref[i]), i - 1, i)
    return p_ref[i]


@dataclass
class TimeOffset:
    """``offset_s`` is added to the rig's clock to read the reference clock: t_ref = t_rig + offset."""

    offset_s: float
    rms_mm: float
    residuals_mm: np.ndarray
    n: int


def estimate_time_offset(t_rig: np.ndarray, p_rig: np.ndarray, t_ref: np.ndarray, p_ref: np.ndarray,
                         max_offset_s: float = 0.5) -> TimeOffset:
    """Constant offset between the clocks minimizing the position residuals.

    Parameters
    ----------
    t_rig, p_rig : rig times (n,) s and positions (n, 3) mm (in the reference frame).
    t_ref, p_ref : reference times (m,) s and positions (m, 3) mm.
    max_offset_s : search range +-.

    Returns
    -------
    TimeOffset
    """
    t_rig, p_rig = np.asarray(t_rig, float), np.asarray(p_rig, float)

    def cost(dt):
        q = interpolate_positions(t_ref, p_ref, t_rig + dt)
        ok = np.isfinite(q[:, 0])
        return np.mean(np.sum((q[ok] - p_rig[ok]) ** 2, axis=1)) if ok.sum() > 3 else np.inf

    # coarse grid to land in the right basin, then a bounded scalar search
    grid = np.linspace(-max_offset_s, max_offset_s, 201)
    c = np.array([cost(g) for g in grid])
    g0 = grid[int(np.argmin(c))]
    step = grid[1] - grid[0]
    res = minimize_scalar(cost, bounds=(g0 - step, g0 + step), method="bounded",
                          options={"xatol": 1e-7})
    q = interpolate_positions(t_ref, p_ref, t_rig + res.x)
    ok = np.isfinite(q[:, 0])
    r = np.linalg.norm(q[ok] - p_rig[ok], axis=1)
    return TimeOffset(float(res.x), float(np.sqrt(np.mean(r**2))), r, int(ok.sum()))
