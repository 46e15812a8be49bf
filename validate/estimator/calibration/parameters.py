"""The parameters a calibration adjusts: the extrinsic changes (deg, mm) and the intrinsic groups and their
columns, the covariances a rig file states for them, and a camera with intrinsics set."""

from __future__ import annotations

import dataclasses

import numpy as np

from ...geometry.camera import DISTORTION_NAMES
from ...geometry.rig import Rig
from ...geometry.transforms import rotvec_to_matrix


DEG = np.pi / 180.0


INTRINSIC_GROUPS = {"focal": ("fx", "fy"), "principal_point": ("cx", "cy"), "distortion": ("k1", "k2", "p1", "p2")}


#: The distortion group of each lens model: the first four coefficients (both models are linear in them).
DISTORTION_FREED = {model: names[:4] for model, names in DISTORTION_NAMES.items()}


INTRINSIC_UNITS = {"fx": "px", "fy": "px", "cx": "px", "cy": "px",
                   **{n: "1" for names in DISTORTION_FREED.values() for n in names}}


EXTRINSIC_NAMES = ("rx_deg", "ry_deg", "rz_deg", "dx_mm", "dy_mm", "dz_mm")


_N_FREED = 4


def intrinsic_names(groups, lens_model: str = "radtan") -> tuple:
    """The intrinsic parameters of some groups of a camera's, in a fixed order.

    Parameters
    ----------
    groups : iterable of names of :data:`INTRINSIC_GROUPS`.
    lens_model : str, the camera's lens model (the distortion group: :data:`DISTORTION_FREED` of it).

    Returns
    -------
    tuple of str

    Raises
    ------
    ValueError
        For a group that is not known.
    """
    unknown = [g for g in groups if g not in INTRINSIC_GROUPS]
    if unknown:
        raise ValueError(f"unknown intrinsic group {unknown[0]!r}; expected one of {list(INTRINSIC_GROUPS)}")
    return tuple(n for g, names in INTRINSIC_GROUPS.items() if g in groups
                 for n in (DISTORTION_FREED[lens_model] if g == "distortion" else names))


def intrinsic_column(name: str, lens_model: str = "radtan") -> int:
    """The column of an intrinsic in a camera's (fx, fy, cx, cy, lens vector) row.

    Parameters
    ----------
    name : str, ``fx``, ``fy``, ``cx``, ``cy`` or a distortion coefficient of ``lens_model``.
    lens_model : str

    Returns
    -------
    int
    """
    plain = ("fx", "fy", "cx", "cy")
    return plain.index(name) if name in plain else 4 + DISTORTION_NAMES[lens_model].index(name)


def apply_changes(T_rig_cam: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Extrinsics changed by small rotations and shifts.

    Parameters
    ----------
    T_rig_cam : (C, 4, 4) array, mm.
    delta : (C, 6) array, a rotation vector (deg, rig axes, applied on the left), then the camera centre's
        shift (mm, rig axes).

    Returns
    -------
    (C, 4, 4) array, a new array.
    """
    T = np.array(T_rig_cam, float, copy=True)
    d = np.asarray(delta, float).reshape(-1, 6)
    T[:, :3, :3] = rotvec_to_matrix(d[:, :3] * DEG) @ T[:, :3, :3]
    T[:, :3, 3] += d[:, 3:]
    return T


def stated_covariance(rig: Rig) -> dict:
    """The covariances of the extrinsics the rig file states with an uncertainty (``extrinsic_covariance``:
    cameras of an earlier recalibration); the other cameras' are exact by definition (they define the rig
    frame).

    Parameters
    ----------
    rig : Rig

    Returns
    -------
    dict, camera index -> (6, 6) array (deg, mm).
    """
    stated = rig.metadata.get("extrinsic_covariance") or {}
    return {rig.index(name): np.asarray(Q, float).reshape(6, 6) for name, Q in stated.items() if name in rig.names}


def stated_intrinsic_covariance(rig: Rig, camera: int, names) -> np.ndarray:
    """The covariance of a camera's intrinsics as the rig file states it (``intrinsic_covariance`` of an
    earlier recalibration); zero for those it does not state (exact by convention).

    Parameters
    ----------
    rig : Rig
    camera : int, the camera's index.
    names : sequence of n intrinsic names.

    Returns
    -------
    (n, n) array, px (distortion unitless).
    """
    stated = (rig.metadata.get("intrinsic_covariance") or {}).get(rig.names[camera]) or {}
    listed = list(stated.get("parameters", []))
    Q = np.asarray(stated.get("covariance", []), float).reshape(len(listed), len(listed))
    at = np.array([listed.index(n) if n in listed else -1 for n in names], int)
    out = np.zeros((len(names), len(names)))
    known = np.flatnonzero(at >= 0)
    out[np.ix_(known, known)] = Q[np.ix_(at[known], at[known])]
    return out


def intrinsic_value(camera, name: str) -> float:
    """A camera's intrinsic (a coefficient the camera does not list is 0).

    Parameters
    ----------
    camera : Camera
    name : str, ``fx``, ``fy``, ``cx``, ``cy`` (px) or a distortion coefficient of its lens model.

    Returns
    -------
    float
    """
    coefficients = DISTORTION_NAMES[camera.lens_model]
    if name not in coefficients:
        return float(getattr(camera, name))
    i = coefficients.index(name)
    return float(camera.distortion[i]) if i < camera.distortion.size else 0.0


def camera_with_intrinsics(camera, values: dict):
    """A camera with some intrinsics set, the others as they are.

    Parameters
    ----------
    camera : Camera
    values : dict, name -> value: ``fx``, ``fy``, ``cx``, ``cy`` (px), distortion coefficients of its lens
        model.

    Returns
    -------
    Camera, a new one.
    """
    dist = np.array(camera.distortion, float)
    coefficients = DISTORTION_NAMES[camera.lens_model]
    wanted = [coefficients.index(n) for n in values if n in coefficients]
    if wanted and dist.size <= max(wanted):
        dist = np.r_[dist, np.zeros(max(4, max(wanted) + 1) - dist.size)]
    for n, v in values.items():
        if n in coefficients:
            dist[coefficients.index(n)] = v
    return dataclasses.replace(camera, **{n: v for n, v in values.items() if n not in coefficients}, distortion=dist)
