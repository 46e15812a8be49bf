"""What a layout can measure: the pose uncertainty predicted over a grid of rig positions and orientations.

Before a lab measures, it wants to know where in its work volume the rig is measured well, where too few LEDs
are seen, and where the rig cannot be identified without a prior; so that it adds LEDs and places its
stations there. :func:`map_work_volume` predicts, at every pose of a grid (positions over the volume, and
``orientations`` turns about the world's vertical at each):

* the LEDs each camera sees (:func:`rigval.geometry.visibility.visible_points`: in front, in the image, within
  range, and within the LEDs' emission cones where they are known);
* the pose's covariance, first-order (the analytic counterpart of the error simulation's Monte Carlo): with
  ``J`` the pose Jacobian of the image points, ``W`` their weights and ``N = J' W J``, image noise gives ``N^-1``;
  an error source ``s`` that moves the image points by ``B s`` moves the weighted least-squares pose by
  ``-N^-1 J' W B s``, so its covariance ``Q_s`` gives ``H Q_s H'``, ``H = N^-1 J' W B``, per control point, per
  camera's extrinsics and per camera's intrinsics (:mod:`.error_sources`, as stated or assumed). The sources are
  independent; an LED seen by two cameras at once is treated as two independent points (non-overlapping views
  make that rare);
* whether acquisition with no prior can identify the rig there: a necessary condition, that some camera sees a
  base of three LEDs and ``min_check_support`` check LEDs, and that the false-acceptance bound of every LED seen,
  matched, over as many hypotheses as a full search may try, is below ``max_false_acceptance``
  (:func:`rigval.estimator.tracking.acquisition.false_acceptance_bound`). A symmetric layout may still be ambiguous.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..estimator.tracking.acquisition import AcquisitionConfig, false_acceptance_bound
from ..estimator.calibration.extrinsics import DISTORTION_FREED, observation_jacobians
from ..estimator.pose.pose_covariance import TO_REPORTED
from ..geometry.transforms import POSE_PARAMETERS, rotvec_to_matrix
from ..geometry.visibility import visible_points

#: fewest observations (image points) a pose needs for a covariance: six parameters and some redundancy
MIN_OBSERVATIONS = 6
#: a normal matrix worse conditioned than this (column-equilibrated) determines no pose
MAX_CONDITION = 1e12
_INTRINSIC_COLUMNS = ("fx", "fy", "cx", "cy")


@dataclass(frozen=True)
class WorkVolume:
    """A box of rig positions in the world frame: corners ``low``, ``high`` (3,) mm and ``shape`` (nx, ny, nz)
    grid points (a single point along an axis sits at the box's middle)."""

    low: tuple
    high: tuple
    shape: tuple

    def __post_init__(self):
        low, high = np.asarray(self.low, float), np.asarray(self.high, float)
        if low.shape != (3,) or high.shape != (3,) or not np.all(np.isfinite(low) & np.isfinite(high)):
            raise ValueError("a work volume needs 3 finite lower and 3 finite upper coordinates (mm)")
        if np.any(high < low):
            raise ValueError(f"a work volume's upper corner {high.tolist()} is below its lower {low.tolist()}")
        if len(self.shape) != 3 or any(int(n) < 1 for n in self.shape):
            raise ValueError(f"a grid needs at least one point per axis, got {self.shape}")

    def axes(self) -> list:
        """The grid coordinates along x, y, z (mm), each (n,)."""
        return [np.array([(lo + hi) / 2]) if n == 1 else np.linspace(lo, hi, int(n))
                for lo, hi, n in zip(self.low, self.high, self.shape)]

    def positions(self) -> tuple[np.ndarray, np.ndarray]:
        """``(xyz (n, 3) mm, index (n, 3) int)``: every grid point, x fastest."""
        ax = self.axes()
        iz, iy, ix = np.meshgrid(*(np.arange(a.size) for a in ax[::-1]), indexing="ij")
        index = np.stack([ix.ravel(), iy.ravel(), iz.ravel()], axis=1)
        return np.stack([ax[k][index[:, k]] for k in range(3)], axis=1), index


def central_volume(points_world: np.ndarray, shape=(20, 20, 5), fraction: float = 0.5) -> WorkVolume:
    """The middle ``fraction`` of the points' bounding box along each axis: where a rig inside a field of LEDs
    on the walls and ceiling of a hall stands.

    Parameters
    ----------
    points_world : (N, 3) array, mm, the LEDs, world frame.
    shape : (3,) ints, the grid points along x, y and z.
    fraction : float, the part of the box's extent kept along each axis, about its middle.

    Returns
    -------
    WorkVolume
    """
    lo, hi = np.min(points_world, axis=0), np.max(points_world, axis=0)
    mid, half = (lo + hi) / 2, (hi - lo) * fraction / 2
    return WorkVolume(tuple(mid - half), tuple(mid + half), tuple(shape))


def grid_poses(volume: WorkVolume, orientations: int = 8, R_world_rig0: np.ndarray | None = None):
    """Every pose of the grid: each position with ``orientations`` turns about the world's z axis, evenly over
    360 deg, applied on the left of ``R_world_rig0`` (default: the rig's axes along the world's).

    Parameters
    ----------
    volume : WorkVolume, the grid of positions.
    orientations : int, at least 1, the turns at each position.
    R_world_rig0 : (3, 3) array, optional, the rig's orientation before the turn.

    Returns
    -------
    T_world_rig : (P, 4, 4) array, mm, the poses.
    position : (P,) int array, each pose's index into :meth:`WorkVolume.positions`.
    yaw_deg : (P,) array, deg, each pose's turn about the world's z axis.
    """
    if int(orientations) < 1:
        raise ValueError(f"orientations must be at least 1, got {orientations}")
    xyz, _ = volume.positions()
    R0 = np.eye(3) if R_world_rig0 is None else np.asarray(R_world_rig0, float)
    yaw = 360.0 * np.arange(int(orientations)) / int(orientations)
    R = np.stack([rotvec_to_matrix(np.radians([0.0, 0.0, a])) @ R0 for a in yaw])
    position = np.repeat(np.arange(len(xyz)), yaw.size)
    which = np.tile(np.arange(yaw.size), len(xyz))
    T = np.zeros((len(position), 4, 4))
    T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = R[which], xyz[position], 1.0
    return T, position, yaw[which]


@dataclass
class WorkVolumeMap:
    """Result of :func:`map_work_volume`.

    ``poses``: one row per pose of the grid (``x_mm, y_mm, z_mm, ix, iy, iz, yaw_deg``, ``leds_<camera>`` and
    ``leds``, ``identifiable``, ``false_acceptance``, the standard deviation of each DOF from all sources,
    ``std_rotation_deg`` and ``std_position_mm`` their worst, ``image_std_rotation_deg`` and
    ``image_std_position_mm`` of image noise alone; NaN where the pose is not determined). ``positions``: one
    row per grid position, the worst over its orientations (largest stds, fewest LEDs) and how many
    orientations are identifiable. ``statements``: the error sources with their basis.
    """

    poses: pd.DataFrame
    positions: pd.DataFrame
    statements: pd.DataFrame
    volume: WorkVolume
    orientations: int
    camera_names: list


def _segment_sum(index: np.ndarray, values: np.ndarray, size: int) -> np.ndarray:
    """(size, ...) sums of ``values`` (m, ...) grouped by ``index`` (m,), in one bincount."""
    shape = values.shape[1:]
    k = int(np.prod(shape)) if shape else 1
    flat = (index[:, None] * k + np.arange(k)).ravel()
    return np.bincount(flat, weights=values.reshape(len(index), k).ravel(), minlength=size * k).reshape(size, *shape)


class _Observations:
    """The station/camera/led arrays :func:`observation_jacobians` reads."""

    def __init__(self, station, camera, led):
        self.station, self.camera, self.led = station, camera, led


def pose_covariances(rig, points_world: np.ndarray, T_world_rig: np.ndarray, station, camera, led, sources):
    """First-order pose covariances of many poses from their observations (see the module text).

    Parameters
    ----------
    rig : the rig; points_world : (N, 3) mm.
    T_world_rig : (P, 4, 4) the poses.
    station, camera, led : (m,) int, each observation's pose, camera and point, sorted by pose.
    sources : :class:`rigval.metrology.error_sources.ErrorSources` sized per point: ``pixel_sigma`` and
        ``control_sigma`` (N,) and (N, 3) (indexed by ``led``), ``extrinsic`` and ``intrinsic`` per camera.

    Returns
    -------
    total, image : (P, 6, 6) covariances in the reported units (deg, mm; rotation about world axes), all
    sources and image noise alone; NaN for a pose with fewer than :data:`MIN_OBSERVATIONS` points or an
    ill-conditioned normal matrix.
    """
    P = len(T_world_rig)
    f, c, d = rig.per_camera_arrays()
    obs = _Observations(station, camera, led)
    _, Js, Jc, Jx, Ji = observation_jacobians(np.asarray(points_world, float), obs, T_world_rig, rig.T_rig_cam,
                                              f, c, d)
    w = 1.0 / np.asarray(sources.pixel_sigma, float)[led] ** 2                       # (m,)
    JsT = np.swapaxes(Js, 1, 2)                                                    # (m, 6, 2)
    N = _segment_sum(station, (JsT * w[:, None, None]) @ Js, P)
    n_obs = np.bincount(station, minlength=P)
    s = np.sqrt(np.maximum(np.einsum("pii->pi", N), 0.0))
    ok = (2 * n_obs >= MIN_OBSERVATIONS) & np.all(s > 0, axis=1)
    scaled = N[ok] / s[ok][:, :, None] / s[ok][:, None, :]                          # column-equilibrated
    ok[ok] = np.linalg.cond(scaled) < MAX_CONDITION
    N_inv = np.full((P, 6, 6), np.nan)
    N_inv[ok] = np.linalg.inv(N[ok])
    G = (N_inv[station] @ JsT) * w[:, None, None]                                  # (m, 6, 2): N^-1 J' W
    total = N_inv.copy()
    GX = G @ Jx                                                                     # (m, 6, 3)
    sx2 = np.asarray(sources.control_sigma, float)[led] ** 2
    total += _segment_sum(station, (GX * sx2[:, None, :]) @ np.swapaxes(GX, 1, 2), P)
    for k, cam in enumerate(rig.cameras):
        mine = camera == k
        if not mine.any():
            continue
        Gk = G[mine]
        H = _segment_sum(station[mine], Gk @ Jc[mine], P)                           # (P, 6, 6)
        Q = np.asarray(sources.extrinsic[k].covariance, float)
        total += H @ Q @ np.swapaxes(H, 1, 2)
        columns = _INTRINSIC_COLUMNS + DISTORTION_FREED[cam.lens_model]
        for block in sources.intrinsic[k]:
            at = [columns.index(n) for n in block.names if n in columns]
            names = [n for n in block.names if n in columns]
            if not at:
                continue
            Hi = _segment_sum(station[mine], Gk @ Ji[mine][:, :, at], P)
            Qi = np.asarray(block.covariance, float)[np.ix_([block.names.index(n) for n in names],
                                                            [block.names.index(n) for n in names])]
            total += Hi @ Qi @ np.swapaxes(Hi, 1, 2)
    scale = np.outer(TO_REPORTED, TO_REPORTED)
    return total * scale, N_inv * scale


def _map_chunk(task):
    """LEDs per camera (p, C), std of each DOF (p, 6) from all sources and from image noise alone, of a chunk
    of poses."""
    rig, X, T, sources, seen = task
    frame, cam, led, _ = visible_points(rig, X, T, **seen)
    C = rig.n_cameras
    counts = _segment_sum(frame * C + cam, np.ones(len(frame)), len(T) * C).reshape(-1, C).astype(int)
    total, image = pose_covariances(rig, X, T, frame, cam, led, sources)
    return counts, np.sqrt(np.einsum("pii->pi", total)), np.sqrt(np.einsum("pii->pi", image))


def map_work_volume(rig, field, volume: WorkVolume, sources, orientations: int = 8, *,
                    R_world_rig0: np.ndarray | None = None, normals: np.ndarray | None = None,
                    max_view_angle_deg: float = 90.0, max_range_mm: float = 15000.0, margin_px: float = 4.0,
                    acquisition: AcquisitionConfig | None = None, chunk: int = 512, progress=None,
                    executor=None) -> WorkVolumeMap:
    """The predicted pose uncertainty, LEDs seen and identifiability over a grid of rig poses.

    Parameters
    ----------
    rig, field : the rig as calibrated and the control field (world frame, mm).
    volume : the rig positions; orientations : turns about the world's vertical at each (see :func:`grid_poses`).
    sources : :class:`rigval.metrology.error_sources.ErrorSources` sized per LED of ``field`` (see
        :func:`pose_covariances`), with its ``statements``.
    R_world_rig0 : the rig's orientation at yaw 0 (default: its axes along the world's).
    normals, max_view_angle_deg, max_range_mm, margin_px : what a camera sees (:func:`visible_points`).
    acquisition : the acquisition's parameters the identifiability is judged by (default: its defaults).
    chunk : poses per vectorised pass (memory); progress : optional ``progress(n)`` after each pass.
    executor : where the passes run (``concurrent.futures`` style, :mod:`rigval.parallel`; default this
        process); the result does not depend on it.

    Returns
    -------
    WorkVolumeMap
    """
    from ..parallel import SerialExecutor, ordered_map
    cfg = acquisition or AcquisitionConfig()
    T, position, yaw = grid_poses(volume, orientations, R_world_rig0)
    xyz, index = volume.positions()
    seen = dict(normals=normals, max_view_angle_deg=max_view_angle_deg, max_range_mm=max_range_mm, margin_px=margin_px)
    tasks = [(rig, field.xyz, T[lo:lo + chunk], sources, seen) for lo in range(0, len(T), chunk)]
    parts = []
    for part in ordered_map(executor or SerialExecutor(), _map_chunk, tasks):
        parts.append(part)
        if progress is not None:
            progress(len(part[0]))
    counts, std, image = (np.concatenate([p[i] for p in parts]) if parts else np.zeros((0, k))
                          for i, k in enumerate((rig.n_cameras, 6, 6)))
    n = counts.sum(axis=1)
    hypotheses = cfg.max_bases * len(field) * cfg.neighbours ** 2
    fa = false_acceptance_bound(rig, counts, n, n, cfg.check_gate_px, hypotheses)
    base = 3 + cfg.min_check_support
    identifiable = (counts.max(axis=1) >= base) & (fa <= cfg.max_false_acceptance) & np.isfinite(std[:, 0])
    names = list(rig.names)
    poses = pd.DataFrame({"x_mm": xyz[position, 0], "y_mm": xyz[position, 1], "z_mm": xyz[position, 2],
                          "ix": index[position, 0], "iy": index[position, 1], "iz": index[position, 2],
                          "yaw_deg": yaw, **{f"leds_{nm}": counts[:, k] for k, nm in enumerate(names)}, "leds": n,
                          "identifiable": identifiable, "false_acceptance": fa,
                          **{f"std_{p}": std[:, i] for i, p in enumerate(POSE_PARAMETERS)},
                          "std_rotation_deg": std[:, :3].max(axis=1), "std_position_mm": std[:, 3:].max(axis=1),
                          "image_std_rotation_deg": image[:, :3].max(axis=1),
                          "image_std_position_mm": image[:, 3:].max(axis=1)})
    # the poses are position-major (grid_poses): one row of orientations per position. The worst orientation
    # of each position; a pose that is not determined counts as infinitely uncertain
    O = int(orientations)
    worst = lambda col: np.nan_to_num(poses[col].to_numpy().reshape(-1, O), nan=np.inf).max(axis=1)  # noqa: E731
    positions = pd.DataFrame({"ix": index[:, 0], "iy": index[:, 1], "iz": index[:, 2], "x_mm": xyz[:, 0],
                              "y_mm": xyz[:, 1], "z_mm": xyz[:, 2], "min_leds": n.reshape(-1, O).min(axis=1),
                              "identifiable_orientations": identifiable.reshape(-1, O).sum(axis=1),
                              "orientations": O, "worst_std_rotation_deg": worst("std_rotation_deg"),
                              "worst_std_position_mm": worst("std_position_mm")})
    return WorkVolumeMap(poses, positions, sources.statements, volume, int(orientations), names)
