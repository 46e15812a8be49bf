"""Feature correspondence through a predicted image (paper section 3.4).

The known LEDs are projected with the predicted pose. For each real spot, its
nearest predicted point is kept only if nearest / second-nearest distance is below
the ratio threshold; then the other way, the real spot must be the nearest to that
predicted point with the same ratio test. Only mutual pairs that pass both tests
are matches. One addition to the paper's rule, off by default: ``max_distance_px``
drops pairs farther apart than a gate (useful when a lone LED's spot is missing and
a spurious spot sits near its prediction).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ...compiled import kernel

from ...geometry.camera import is_equidistant, project_point
from ...geometry.se3 import times_inverse

#: Default ratio threshold for the bundled LED layout: image spacing of neighbouring LEDs
#: is several hundred px, so a correct spot is far nearer to its own prediction than to
#: any other; 0.5 also rejects spots half-way between two predictions.
DEFAULT_RATIO = 0.5


@dataclass
class Matches:
    """Matched pairs of one camera (or of all cameras, concatenated).

    observed : (k,) int, row of each matched real spot.
    predicted : (k,) int, row of each matched predicted point.
    distance_px : (k,) float.
    """

    observed: np.ndarray
    predicted: np.ndarray
    distance_px: np.ndarray

    def __len__(self) -> int:
        return self.observed.size


@kernel
def _nearest_two(P, i, Q, qsel):
    """Index (into qsel) of the point of Q[qsel] nearest to P[i], its squared distance, the second's."""
    best, d1, d2 = -1, np.inf, np.inf
    for a in range(qsel.size):
        j = qsel[a]
        dx, dy = P[i, 0] - Q[j, 0], P[i, 1] - Q[j, 1]
        d = dx * dx + dy * dy
        if d < d1:
            best, d1, d2 = a, d, d1
        elif d < d2:
            d2 = d
    return best, d1, d2


@kernel(inline="always")
def _members(group, g):
    """The rows of ``group`` equal to ``g``, in order (``np.flatnonzero(group == g)``, whose array expression
    and overload would add a second to compile)."""
    n = 0
    for i in range(group.size):
        n += group[i] == g
    rows = np.empty(n, np.int64)
    k = 0
    for i in range(group.size):
        if group[i] == g:
            rows[k] = i
            k += 1
    return rows


@kernel
def match_by_group(obs, obs_group, pred, pred_group, n_groups, ratio, gate):
    """The mutual ratio-test matching inside each group (camera), compiled.

    Parameters
    ----------
    obs : (m, 2) array, observed spots, px.
    obs_group : (m,) int64 array, each spot's group (camera), 0 .. ``n_groups`` - 1.
    pred : (q, 2) array, predicted LED images, px.
    pred_group : (q,) int64 array, each prediction's group.
    n_groups : int
    ratio : float, a pair is kept when its distance is below ``ratio`` times the second nearest, both ways.
    gate : float, px, the largest distance of a pair (``inf``: none).

    Returns
    -------
    rows, cols : (k,) int64 arrays, the matched rows of ``obs`` and of ``pred``, group by group.
    distances : (k,) array, px.
    """
    out_r = np.empty(obs.shape[0], np.int64)
    out_c = np.empty(obs.shape[0], np.int64)
    out_d = np.empty(obs.shape[0])
    k = 0
    r2, gate2 = ratio * ratio, gate * gate              # squared distances: the same tests, no roots
    for g in range(n_groups):
        so = _members(obs_group, g)
        sp = _members(pred_group, g)
        if so.size == 0 or sp.size == 0:
            continue
        for a in range(so.size):
            i = so[a]
            b, d1, d2 = _nearest_two(obs, i, pred, sp)          # real -> predicted
            if not d1 < r2 * d2 or d1 > gate2:
                continue
            j = sp[b]
            back, e1, e2 = _nearest_two(pred, j, obs, so)      # predicted -> real
            if so[back] != i or not e1 < r2 * e2:
                continue
            out_r[k], out_c[k], out_d[k] = i, j, np.sqrt(d1)
            k += 1
    return out_r[:k], out_c[:k], out_d[:k]


def match_mutual_nearest(observed: np.ndarray, predicted: np.ndarray, ratio: float = DEFAULT_RATIO,
                         max_distance_px: float | None = None) -> Matches:
    """The paper's mutual nearest-neighbour matching with the ratio test, both ways.

    Parameters
    ----------
    observed : (n, 2) px, real spots of one camera.
    predicted : (m, 2) px, projections of the LEDs with the predicted pose.
    ratio : float, nearest / second-nearest must be below this (the paper's threshold).
    max_distance_px : float, optional gate on the pair distance.

    Returns
    -------
    Matches
    """
    observed = np.ascontiguousarray(observed, dtype=float).reshape(-1, 2)
    predicted = np.ascontiguousarray(predicted, dtype=float).reshape(-1, 2)
    gate = np.inf if max_distance_px is None else float(max_distance_px)
    r, c, d = match_by_group(observed, np.zeros(len(observed), np.int64), predicted,
                             np.zeros(len(predicted), np.int64), 1, float(ratio), gate)
    return Matches(r, c, d)


@kernel
def _project_field(T_cam_rig, T_world_rig, f, c, d, any_equidistant, size, X, margin, min_depth):
    n_cam, n = T_cam_rig.shape[0], X.shape[0]
    cams = np.empty(n_cam * n, np.int64)
    leds = np.empty(n_cam * n, np.int64)
    uv = np.empty((n_cam * n, 2))
    T_cw = np.empty((3, 4))
    T_cr = np.empty((4, 4))                     # writable, as the other callers' (read-only compiles it again)
    q = 0
    for k in range(n_cam):
        for i in range(4):                      # loops: an array assignment brings numba's shape errors to compile
            for j in range(4):
                T_cr[i, j] = T_cam_rig[k, i, j]
        times_inverse(T_cr, T_world_rig, T_cw)                  # T_cam_world
        if any_equidistant is not None and is_equidistant(d[k]):   # each model's code alone in its loop
            q = _project_camera(True, k, T_cw, f, c, d, size, X, margin, min_depth, cams, leds, uv, q)
        else:
            q = _project_camera(False, k, T_cw, f, c, d, size, X, margin, min_depth, cams, leds, uv, q)
    return cams[:q], leds[:q], uv[:q]


@kernel(inline="always")
def _project_camera(equidistant, k, T_cw, f, c, d, size, X, margin, min_depth, cams, leds, uv, q):
    """:func:`_project_field` for camera ``k`` (``T_cw``: its ``T_cam_world``), rows from ``q``; the next row."""
    for i in range(X.shape[0]):
        P0 = T_cw[0, 0] * X[i, 0] + T_cw[0, 1] * X[i, 1] + T_cw[0, 2] * X[i, 2] + T_cw[0, 3]
        P1 = T_cw[1, 0] * X[i, 0] + T_cw[1, 1] * X[i, 1] + T_cw[1, 2] * X[i, 2] + T_cw[1, 3]
        P2 = T_cw[2, 0] * X[i, 0] + T_cw[2, 1] * X[i, 1] + T_cw[2, 2] * X[i, 2] + T_cw[2, 3]
        if P2 <= min_depth:
            continue
        r = project_point(P0, P1, P2, f[k, 0], f[k, 1], c[k, 0], c[k, 1], d[k], equidistant)
        if (r[0] >= -0.5 + margin and r[0] <= size[k, 0] - 0.5 - margin and r[1] >= -0.5 + margin
                and r[1] <= size[k, 1] - 0.5 - margin):
            cams[q], leds[q], uv[q, 0], uv[q, 1] = k, i, r[0], r[1]
            q += 1
    return q


def predicted_image(rig, points_world: np.ndarray, T_world_rig: np.ndarray, margin_px: float = -20.0,
                    min_depth_mm: float = 100.0):
    """The predicted image: every LED projected into every camera with the pose ``T_world_rig``.

    Parameters
    ----------
    rig : Rig
    points_world : (N, 3) array, the LEDs, world frame, mm.
    T_world_rig : (4, 4) array, the rig pose, mm.
    margin_px : float, px, how far inside its image's edge a projection must fall (negative: also a little
        outside, for spots entering the view).
    min_depth_mm : float, mm, the least depth in front of the camera.

    Returns
    -------
    camera : (q,) int64 array, the camera of each projection, camera by camera.
    led : (q,) int64 array, its row of ``points_world``.
    uv : (q, 2) array, its pixel, px.
    """
    f, c, d = rig.per_camera_arrays()
    return _project_field(rig.T_cam_rig, np.ascontiguousarray(T_world_rig, dtype=float), f, c, d,
                          rig.any_equidistant, rig.image_sizes,
                          np.ascontiguousarray(points_world, dtype=float), float(margin_px), float(min_depth_mm))
