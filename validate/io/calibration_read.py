"""What reading another tool's calibration file gives (:class:`CalibrationRead`), and the pieces every reader
of :mod:`.calibrations` builds it from: a camera from a matrix or focal lengths, vectors and entries refused by
name, the extrinsics in millimetres."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..geometry.camera import Camera
from .errors import InputError
from .yaml_io import numeric_matrix


#: the calibration formats read (:mod:`.calibrations`), and what each is called in messages
FORMATS = ("kalibr", "ros", "euroc", "mc-calib", "opencv")
FORMAT_TITLES = {"kalibr": "a Kalibr camera chain", "ros": "a ROS camera_info calibration",
                 "euroc": "an EuRoC/ASL camera sensor.yaml", "mc-calib": "an MC-Calib camera calibration",
                 "opencv": "an OpenCV FileStorage calibration"}


@dataclass
class CalibrationRead:
    """What one calibration file holds.

    Attributes
    ----------
    path : the file; format : a name of :data:`FORMATS`; sha256 : of the bytes read.
    cameras : the cameras whose intrinsics it holds (may be empty: a stereo extrinsics file).
    T_ref_cam : (k, 4, 4) mm, each camera into the file's reference frame (``reference``), or None when the
        file states no extrinsics. For an extrinsics-only file ``k`` is the number of cameras it relates.
    reference : the name of that frame (``cam0``, ``EuRoC body``), files of one reference frame combine.
    notes : what was read, and what was not used and why, one line each.
    """

    path: Path
    format: str
    sha256: str
    cameras: list
    T_ref_cam: np.ndarray | None
    reference: str = ""
    notes: list = field(default_factory=list)


def in_mm(T: np.ndarray, unit_mm: float) -> np.ndarray:
    """A rigid transform of the file's length unit in mm.

    Parameters
    ----------
    T : (4, 4) array, translation in the file's unit.
    unit_mm : float, mm per that unit.

    Returns
    -------
    (4, 4) array, a copy, translation in mm.
    """
    T = np.array(T, float)
    T[:3, 3] *= unit_mm
    return T


def number_vector(path, value, field_name) -> np.ndarray:
    """A file's list of numbers (or an OpenCV/ROS matrix node's ``data``) as a flat float array.

    Parameters
    ----------
    path : the file, for the error.
    value : the entry read.
    field_name : str, the entry's name.

    Returns
    -------
    (n,) array, finite.
    """
    if isinstance(value, dict):
        value = value.get("data", [])
    try:
        out = np.asarray(value if value is not None else [], dtype=float).ravel()
    except (TypeError, ValueError):
        raise InputError(path, f"{str(value)[:60]!r} is not a list of numbers", field=field_name) from None
    if not np.all(np.isfinite(out)):
        raise InputError(path, "holds a value that is not a finite number", field=field_name)
    return out


def mapping_entry(path, data, key) -> dict:
    """The mapping under ``key`` of a file's mapping, refused by name when it is none.

    Parameters
    ----------
    path : the file, for the error.
    data : dict, the file's mapping.
    key : str

    Returns
    -------
    dict
    """
    value = data.get(key)
    if not isinstance(value, dict):
        raise InputError(path, "is not a mapping", field=key, expected="a camera's entry of key: value lines")
    return value


def read_camera(path, name, size, K_or_f, distortion, lens_model, field_name, distortion_field=None) -> Camera:
    """A Camera from a file's numbers, any ValueError of the model said as the file's fault: named by
    ``distortion_field`` when it is the distortion's, else by ``field_name`` (the intrinsics).

    Parameters
    ----------
    path : the file, for the error.
    name : the camera's name.
    size : the entry of its image size (width, height), px.
    K_or_f : (fx, fy, cx, cy), px.
    distortion : the coefficients, in the order of ``lens_model``.
    lens_model : str, ``radtan`` or ``equidistant``.
    field_name : str, the camera's entry.
    distortion_field : str, optional, the distortion's entry.

    Returns
    -------
    Camera
    """
    try:
        fx, fy, cx, cy = K_or_f
        w, h = numeric_matrix(path, size, (2,), field_name + " (image size)")
        if not (w > 0 and h > 0 and w == int(w) and h == int(h)):
            raise InputError(path, f"image size {w} x {h} is not a positive whole number of px",
                             field=field_name, expected="the image width and height in px")
        return Camera(str(name), int(w), int(h), float(fx), float(fy), float(cx), float(cy),
                      np.asarray(distortion, float), lens_model=lens_model)
    except ValueError as exc:
        where = distortion_field if distortion_field and "distortion" in str(exc) else field_name
        raise InputError(path, str(exc), field=where) from None


def intrinsic_matrix(path, K, field_name, notes: list) -> tuple:
    """fx, fy, cx, cy of a 3 x 3 camera matrix, skew refused, ``K[2][2]`` of 0 (MC-Calib) read as 1.

    Parameters
    ----------
    path : the file, for the error.
    K : the matrix entry read.
    field_name : str, its name.
    notes : list, where a K[2][2] of 0 is noted.

    Returns
    -------
    fx, fy, cx, cy : float, px.
    """
    K = numeric_matrix(path, K, (3, 3), field_name)
    if abs(K[0, 1]) > 1e-9:
        raise InputError(path, f"has a skew K[0][1] = {K[0, 1]:g}", field=field_name,
                         expected="skew 0 (the suite's camera model has none)")
    if K[2, 2] == 0.0:
        notes.append(f"{field_name}: K[2][2] written as 0, read as 1")
    elif abs(K[2, 2] - 1.0) > 1e-12 or np.any(K[2, :2] != 0) or np.any(K[1, 0] != 0):
        raise InputError(path, "is not a camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]", field=field_name)
    return K[0, 0], K[1, 1], K[0, 2], K[1, 2]
