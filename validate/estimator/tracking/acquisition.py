"""Acquisition with no prior: pose hypotheses from the control field's geometry alone.

A frame of unlabelled spots is identified the way a star tracker identifies a star field: a few
spots of one camera are hypothesised to be a few LEDs, a minimal solver (:func:`.p3p.p3p`) gives
the camera poses that would show them there, and each pose is checked against the rest.

* **Bases.** In a camera with four or more spots, a *base* is a spot and its two nearest
  neighbours in the image (by ray angle, a non-degenerate triangle); the camera's next-nearest
  spots are its *check spots*.
* **Hypotheses, pruned by what a camera can see.** The base spot is any LED ``a``; its neighbours
  are LEDs that can appear among ``a``'s nearest neighbours in some camera placed in the work
  volume (:func:`field_index`: the angular neighbours of every LED seen from a grid of positions
  over the volume, within the range a camera sees an LED at). Every ordered triple goes through
  P3P; a solution survives only if the camera centre lies in the volume, every base LED is within
  range, and enough check spots have an LED projected within the check gate.
* **Verification** of the survivors (by the caller, :class:`.tracker.Tracker`): matching every
  camera's spots from the hypothesis, a robust resection and the tracker's own self-check, then a
  false-acceptance bound (:func:`false_acceptance`): the chance that a wrong pose matches as many
  predicted LEDs as the accepted pose does if spots fell at random over the images, multiplied by
  the number of hypotheses tried.

Everything is deterministic: no random sampling, so the same frame gives the same labels.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from ...compiled import kernel, kernel_array
from scipy.stats import binom

from ...config import ConfigMixin
from ...geometry.rig import ControlField, Rig
from ..pose.absolute_pose import camera_rays
from ..pose.p3p import WORK_SIZE, p3p


@dataclass
class AcquisitionConfig(ConfigMixin):
    """Parameters of acquisition with no prior (mm, px)."""

    volume_margin_mm: float = 0.0          # the rig is inside the field's bounding box grown by this
    volume_mm: tuple | None = None         # or inside this box: (x_min, y_min, z_min, x_max, y_max, z_max)
    min_range_mm: float = 300.0            # nearest and farthest an LED is seen
    max_range_mm: float = 15000.0
    neighbours: int = 8                    # angular neighbours of an LED kept per position of the grid
    grid_step_mm: float = 500.0            # spacing of the positions over the volume (at most 12 per axis)
    check_spots: int = 10                  # next-nearest spots of the camera a hypothesis is checked on
    near_checks: int = 3                   # of which the nearest, one must be a neighbour of the base LED
    angle_slack: float = 1.3               # neighbour angle ranges seen from the grid, widened by this factor
    check_gate_px: float = 12.0            # a check spot supports a hypothesis within this of a projected LED
    min_check_support: int = 2             # check spots a hypothesis must explain
    early_support: int = 6                 # a hypothesis explaining this many ends the base's search
    max_bases: int = 6                     # bases tried per frame, over all cameras
    keep: int = 8                          # best-supported hypotheses of a base handed to verification
    max_false_acceptance: float = 1e-6     # bound on the chance that an accepted pose is wrong


@dataclass(frozen=True)
class FieldIndex:
    """What acquisition precomputes for a control field: the volume and each LED's neighbours.

    The neighbours of LED ``a`` are ``nb[indptr[a]:indptr[a + 1]]``, each with the range of
    angles (rad) at which it is seen from ``a`` by a camera in the volume that has it among ``a``'s
    nearest neighbours (``angle_low``, ``angle_high``, widened by ``AcquisitionConfig.angle_slack``).
    """

    low: np.ndarray          # (3,) mm, the volume's corner
    high: np.ndarray         # (3,) mm
    indptr: np.ndarray       # (N + 1,) int
    nb: np.ndarray           # (E,) int
    angle_low: np.ndarray    # (E,) rad
    angle_high: np.ndarray   # (E,) rad
    xyz: np.ndarray          # (N, 3) mm, the field's points, world frame, C-ordered as the kernel reads them

    @property
    def n_pairs(self) -> int:
        return int(self.nb.size)


def field_index(field: ControlField, cfg: AcquisitionConfig) -> FieldIndex:
    """The work volume and each LED's neighbours (see the module text).

    Cached per field and configuration: a session's frames share it.

    Parameters
    ----------
    field : ControlField, the N LEDs, world frame, mm.
    cfg : AcquisitionConfig

    Returns
    -------
    FieldIndex
    """
    return _field_index(field.xyz.tobytes(), len(field), _key(cfg))


def _key(cfg):
    return tuple(sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in cfg.to_dict().items()))


@lru_cache(maxsize=8)
def _field_index(xyz_bytes: bytes, n: int, key) -> FieldIndex:
    cfg = AcquisitionConfig.from_dict(dict(key))
    X = np.frombuffer(xyz_bytes).reshape(n, 3)
    if cfg.volume_mm is not None:
        low, high = np.asarray(cfg.volume_mm[:3], float), np.asarray(cfg.volume_mm[3:], float)
    else:
        low, high = X.min(axis=0) - cfg.volume_margin_mm, X.max(axis=0) + cfg.volume_margin_mm
    axes = [np.linspace(lo, hi, int(np.clip(np.ceil((hi - lo) / cfg.grid_step_mm), 1, 11)) + 1)
            for lo, hi in zip(low, high)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    k = min(cfg.neighbours, n - 1)
    lo_ang, hi_ang = np.full((n, n), np.inf), np.full((n, n), -np.inf)
    for C in grid:
        d = X - C
        r = np.linalg.norm(d, axis=1)
        seen = (r >= cfg.min_range_mm) & (r <= cfg.max_range_mm)
        if seen.sum() < 3:
            continue
        u = d / np.maximum(r, 1e-9)[:, None]
        cos = u @ u.T
        cos[~seen, :] = -2.0
        cos[:, ~seen] = -2.0
        np.fill_diagonal(cos, -2.0)
        rows = np.flatnonzero(seen)
        nb = np.argpartition(-cos[rows], k - 1, axis=1)[:, :k]
        a = np.repeat(rows, k)
        ang = np.arccos(np.clip(cos[a, nb.ravel()], -1.0, 1.0))
        np.minimum.at(lo_ang, (a, nb.ravel()), ang)
        np.maximum.at(hi_ang, (a, nb.ravel()), ang)
    a, b = np.nonzero(np.isfinite(lo_ang))
    indptr = np.searchsorted(a, np.arange(n + 1))
    return FieldIndex(low, high, indptr.astype(np.int64), b.astype(np.int64),
                      lo_ang[a, b] / cfg.angle_slack, hi_ang[a, b] * cfg.angle_slack, kernel_array(X))


@kernel(inline="always")
def _copy_pose(R, t, R_to, t_to):
    for r in range(3):
        t_to[r] = t[r]
        for c in range(3):
            R_to[r, c] = R[r, c]


@kernel
def _hypotheses(base_rays, check_rays, X, indptr, nb, angle_low, angle_high, low, high, min_range, max_range,
                gate, min_support, near_checks, early_support):
    """P3P over every LED triple the base can be; returns (R (h, 3, 3), t (h, 3), support (h,)) of the
    survivors (camera from world; ``gate`` in normalized image units) and the P3P calls made.

    Stage 1 (cheap): one of the ``near_checks`` nearest check spots has a neighbour of the base LED
    projected within the gate. Stage 2: support over every check spot and every LED. The search stops
    at the first hypothesis that explains ``early_support`` check spots.

    Written as loops over elements: array expressions would each bring numba's shape checks and their error
    messages to compile (2.5 s of this kernel's 10 s)."""
    cos_ij, cos_ik = 0.0, 0.0
    for ax in range(3):
        cos_ij += base_rays[0, ax] * base_rays[1, ax]
        cos_ik += base_rays[0, ax] * base_rays[2, ax]
    th_ij = np.arccos(min(1.0, max(-1.0, cos_ij)))
    th_ik = np.arccos(min(1.0, max(-1.0, cos_ik)))
    nx = check_rays.shape[0]
    xq = np.empty(nx)
    yq = np.empty(nx)
    for q in range(nx):
        xq[q], yq[q] = check_rays[q, 0] / check_rays[q, 2], check_rays[q, 1] / check_rays[q, 2]
    n = X.shape[0]
    cap = 1024
    R_all = np.empty((cap, 3, 3))
    t_all = np.empty((cap, 3))
    sup = np.empty(cap, np.int64)
    Rs = np.empty((4, 3, 3))
    ts = np.empty((4, 3))
    P = np.empty((3, 3))
    C = np.empty(3)
    work = np.empty(WORK_SIZE)
    g2 = gate * gate
    h = 0
    calls = 0
    for a in range(n):
        lo, hi = indptr[a], indptr[a + 1]
        for eb in range(lo, hi):
            if th_ij < angle_low[eb] or th_ij > angle_high[eb]:
                continue
            for ec in range(lo, hi):
                if ec == eb or th_ik < angle_low[ec] or th_ik > angle_high[ec]:
                    continue
                b, c = nb[eb], nb[ec]
                for ax in range(3):
                    P[0, ax], P[1, ax], P[2, ax] = X[a, ax], X[b, ax], X[c, ax]
                ns = p3p(base_rays, P, Rs, ts, work)
                calls += 1
                for s in range(ns):
                    R, t = Rs[s], ts[s]
                    ok = True
                    for ax in range(3):                 # the camera centre, world: -R^T t
                        C[ax] = -(R[0, ax] * t[0] + R[1, ax] * t[1] + R[2, ax] * t[2])
                        if C[ax] < low[ax] or C[ax] > high[ax]:
                            ok = False
                    for k in range(3):
                        dx, dy, dz = P[k, 0] - C[0], P[k, 1] - C[1], P[k, 2] - C[2]
                        r = np.sqrt(dx * dx + dy * dy + dz * dz)
                        if r < min_range or r > max_range:
                            ok = False
                    if not ok:
                        continue
                    # stage 1: a near check spot on a neighbour of a
                    hit = min_support == 0
                    nq = min(near_checks, nx)
                    for e in range(lo, hi):
                        m = nb[e]
                        if hit:
                            break
                        if m == b or m == c:
                            continue
                        Z = R[2, 0] * X[m, 0] + R[2, 1] * X[m, 1] + R[2, 2] * X[m, 2] + t[2]
                        if Z < min_range:
                            continue
                        x = (R[0, 0] * X[m, 0] + R[0, 1] * X[m, 1] + R[0, 2] * X[m, 2] + t[0]) / Z
                        y = (R[1, 0] * X[m, 0] + R[1, 1] * X[m, 1] + R[1, 2] * X[m, 2] + t[1]) / Z
                        for q in range(nq):
                            if (x - xq[q]) ** 2 + (y - yq[q]) ** 2 < g2:
                                hit = True
                                break
                    if not hit:
                        continue
                    # stage 2: check spots with an LED (not a base LED) projected within the gate
                    count = 0
                    for q in range(nx):
                        for m in range(n):
                            if m == a or m == b or m == c:
                                continue
                            Z = R[2, 0] * X[m, 0] + R[2, 1] * X[m, 1] + R[2, 2] * X[m, 2] + t[2]
                            if Z < min_range or Z > max_range:
                                continue
                            x = (R[0, 0] * X[m, 0] + R[0, 1] * X[m, 1] + R[0, 2] * X[m, 2] + t[0]) / Z - xq[q]
                            y = (R[1, 0] * X[m, 0] + R[1, 1] * X[m, 1] + R[1, 2] * X[m, 2] + t[1]) / Z - yq[q]
                            if x * x + y * y < g2:
                                count += 1
                                break
                    if count < min_support:
                        continue
                    if h == cap:
                        cap *= 2
                        R_new, t_new, s_new = np.empty((cap, 3, 3)), np.empty((cap, 3)), np.empty(cap, np.int64)
                        for i in range(h):
                            _copy_pose(R_all[i], t_all[i], R_new[i], t_new[i])
                            s_new[i] = sup[i]
                        R_all, t_all, sup = R_new, t_new, s_new
                    _copy_pose(R, t, R_all[h], t_all[h])
                    sup[h] = count
                    h += 1
                    if count >= early_support:      # no wrong pose explains that many: stop here
                        return R_all[:h], t_all[:h], sup[:h], calls
    return R_all[:h], t_all[:h], sup[:h], calls


def bases(rig: Rig, camera_index, uv, cfg: AcquisitionConfig):
    """The bases of a frame, most promising first: ``(camera, base rows (3,), check rows)``.

    Cameras with more spots come first; in a camera, base spots are taken in turn from the one
    nearest the image centre outwards, each with its two nearest neighbours (a triangle whose
    smallest angle is at least 10 degrees), round-robin over the cameras.

    Parameters
    ----------
    rig : Rig
    camera_index : (m,) int array, each spot's camera.
    uv : (m, 2) array, the spots, px (distorted, as measured).
    cfg : AcquisitionConfig, ``check_spots``, ``min_check_support`` and ``max_bases``.

    Returns
    -------
    list of ``(camera, base, check)``: the camera's index, (3,) rows of ``uv`` of the base, and the rows of
    its nearest other spots that check a hypothesis; at most ``cfg.max_bases``.
    """
    idx = np.asarray(camera_index, int)
    per_camera = []
    for k in np.argsort(-np.bincount(idx, minlength=rig.n_cameras), kind="stable"):
        rows = np.flatnonzero(idx == k)
        if rows.size < 3 + min(1, cfg.min_check_support):
            continue
        cam = rig.cameras[k]
        rays = camera_rays(cam, uv[rows])
        ang = np.arccos(np.clip(rays @ rays.T, -1.0, 1.0))
        np.fill_diagonal(ang, np.inf)
        centre = np.hypot(uv[rows, 0] - cam.cx, uv[rows, 1] - cam.cy)
        found = []
        for i in np.argsort(centre, kind="stable"):
            order = np.argsort(ang[i], kind="stable")
            for jj in range(1, min(4, order.size - 1)):
                j, c = order[0], order[jj]
                if _smallest_angle(uv[rows[[i, j, c]]]) >= 10.0:
                    check = [r for r in order[: cfg.check_spots + 3] if r not in (i, j, c)][: cfg.check_spots]
                    found.append((int(k), rows[[i, j, c]], rows[check]))
                    break
        per_camera.append(found)
    out = []
    for level in range(max((len(f) for f in per_camera), default=0)):
        out += [f[level] for f in per_camera if level < len(f)]
    return out[: cfg.max_bases]


def _smallest_angle(p) -> float:
    a, b, c = p
    angles = []
    for x, y, z in ((a, b, c), (b, c, a), (c, a, b)):
        u, v = y - x, z - x
        nu, nv = np.linalg.norm(u), np.linalg.norm(v)
        if not (nu > 0 and nv > 0):
            return 0.0
        angles.append(np.degrees(np.arccos(np.clip(u @ v / (nu * nv), -1, 1))))
    return min(angles)


def base_hypotheses(rig: Rig, field: ControlField, camera: int, uv_base, uv_check, cfg: AcquisitionConfig,
                    index: FieldIndex | None = None):
    """Rig poses that put three LEDs on the base spots of ``camera`` and explain its check spots.

    Parameters
    ----------
    uv_base : (3, 2) px; uv_check : (q, 2) px, distorted image coordinates of ``camera``.

    Returns
    -------
    T_world_rig : (h, 4, 4), best-supported first (at most ``cfg.keep``); n_tried : int, the P3P
    solutions that were checked (for the false-acceptance bound).
    """
    index = index or field_index(field, cfg)
    cam = rig.cameras[camera]
    base_rays = camera_rays(cam, uv_base)
    check_rays = camera_rays(cam, uv_check) if len(uv_check) else np.zeros((0, 3))
    gate = cfg.check_gate_px / max(cam.fx, cam.fy)
    R, t, support, calls = _hypotheses(np.ascontiguousarray(base_rays), np.ascontiguousarray(check_rays),
                                       index.xyz, index.indptr, index.nb, index.angle_low, index.angle_high,
                                       index.low, index.high, cfg.min_range_mm, cfg.max_range_mm, gate,
                                       min(cfg.min_check_support, len(check_rays)), cfg.near_checks,
                                       min(cfg.early_support, max(len(check_rays), 1)))
    order = np.argsort(-support, kind="stable")[: cfg.keep]
    T_cam_world = np.tile(np.eye(4), (order.size, 1, 1))
    T_cam_world[:, :3, :3], T_cam_world[:, :3, 3] = R[order], t[order]
    T_world_rig = np.linalg.inv(T_cam_world) @ rig.T_cam_rig[camera]
    return T_world_rig, 4 * int(calls)


def false_acceptance(rig: Rig, camera_index, n_predicted: int, n_matched: int, gate_px: float,
                     n_hypotheses: int) -> float:
    """Bound on the chance that a wrong pose is accepted with ``n_matched`` of ``n_predicted`` LEDs.

    Under a wrong pose the projected LEDs fall on the images independently of the spots: each lands
    within ``gate_px`` of some spot with probability at most ``p = n_k pi gate^2 / (W H)`` (the
    largest over the cameras, ``n_k`` a camera's spot count). The binomial tail
    ``P(X >= n_matched; n_predicted, p)``, times the hypotheses tried (Bonferroni), bounds the chance
    that any of them reaches the accepted pose's support by chance.

    Parameters
    ----------
    rig : Rig, the cameras' image sizes.
    camera_index : (m,) int array, each spot's camera.
    n_predicted, n_matched : int, the LEDs the pose predicts in the images and those matched to a spot.
    gate_px : float, the matching gate, px.
    n_hypotheses : int, the poses tried.

    Returns
    -------
    float, a probability (at most 1).
    """
    counts = np.bincount(np.asarray(camera_index, int), minlength=rig.n_cameras)
    return float(false_acceptance_bound(rig, counts, n_predicted, n_matched, gate_px, n_hypotheses))


def false_acceptance_bound(rig: Rig, counts, n_predicted, n_matched, gate_px: float, n_hypotheses):
    """:func:`false_acceptance` of many frames at once.

    Parameters
    ----------
    rig : Rig, the cameras' image sizes.
    counts : (..., C) int array, the spots of each camera.
    n_predicted, n_matched : (...) int arrays, the LEDs predicted and matched.
    gate_px : float, the matching gate, px.
    n_hypotheses : int or (...) array, the poses tried.

    Returns
    -------
    (...) array, the bounds (probabilities, at most 1).
    """
    area = np.array([c.width * c.height for c in rig.cameras], float)
    p = np.clip(np.max(np.asarray(counts) * np.pi * gate_px**2 / area, axis=-1), 0.0, 1.0)
    return np.minimum(1.0, n_hypotheses * binom.sf(np.asarray(n_matched) - 1, n_predicted, p))
