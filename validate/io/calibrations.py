"""Calibration files other tools write, read as each tool writes it.

=============  ==========================================================================================
format         what writes it, and what is read
=============  ==========================================================================================
``kalibr``     Kalibr ``camchain.yaml`` and ``camchain-imucam.yaml``: ``pinhole`` cameras with ``radtan``,
               ``equidistant`` (``pinhole-equi``) or ``none`` distortion; the chain from ``T_cn_cnm1``,
               else from ``T_cam_imu`` / ``T_imu_cam``; metres. The rig frame is cam0's.
``ros``        ROS ``camera_calibration`` / ``camera_info`` YAML: ``camera_matrix: {rows, cols, data}``,
               ``distortion_model`` ``plumb_bob``, ``rational_polynomial`` or ``equidistant``.
``euroc``      EuRoC / ASL ``sensor.yaml`` (``sensor_type: camera``): ``T_BS`` (body from sensor), metres;
               several files of one body make one rig, in the first camera's frame.
``mc-calib``   MC-Calib ``calibrated_cameras_data.yml``: ``camera_<i>`` with ``camera_pose_matrix``
               (reference camera from camera, in the board's unit, metres by default), ``distortion_type``
               0 (Brown, OpenCV's radtan) or 1 (Kannala-Brandt, OpenCV's fisheye).
``opencv``     OpenCV FileStorage YAML, XML or JSON, read by OpenCV itself: the calibration sample's
               ``camera_matrix``, ``distortion_coefficients``, ``image_width``, ``image_height`` (the
               older ``Camera_Matrix``, ``Distortion_Coefficients``, ``image_Width``, ``image_Height``;
               ``fisheye_model: 1`` for its fisheye lenses), and stereo_calib's ``intrinsics.yml``
               (``M1 D1 M2 D2``) with its ``extrinsics.yml`` (``R T``: camera 2 from camera 1).
=============  ==========================================================================================

Each reader returns a :class:`CalibrationRead`: the cameras, their extrinsics where the file has them,
and notes of what was read and what was not used and why. :func:`rigval.io.calibration_rig.rig_from_calibrations`
makes one rig of several files (importable from here too). Every refusal is an :class:`~rigval.io.errors.InputError` that says what the file looks like.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np

from ..geometry.transforms import invert_transform
from .calibration_read import (FORMAT_TITLES, FORMATS, CalibrationRead, in_mm, intrinsic_matrix, mapping_entry,
                               number_vector, read_camera)
from .calibration_rig import describe, rig_from_calibrations  # noqa: F401  (rigval.io.calibrations' API)
from .errors import InputError
from .hashing import file_sha256
from .units import MM_PER_UNIT
from .yaml_io import load_yaml, numeric_matrix, rigid_transform

READ_LIST = ("Kalibr camchain / camchain-imucam, ROS camera_info, EuRoC/ASL sensor.yaml, MC-Calib "
             "calibrated_cameras_data.yml, OpenCV FileStorage (calibration sample, stereo_calib)")
LENGTH_UNITS = {k: MM_PER_UNIT[k] for k in ("mm", "m")}


# --- Kalibr -----------------------------------------------------------------------------------------------

_KALIBR_LENS = {"radtan": "radtan", "equidistant": "equidistant", "none": "radtan"}
_KALIBR_CAMERA_KEYS = {"camera_model", "intrinsics", "distortion_model", "distortion_coeffs", "resolution",
                       "T_cn_cnm1", "T_cam_imu", "T_imu_cam", "timeshift_cam_imu", "rostopic", "cam_overlaps",
                       "line_delay"}


def _kalibr_cameras(data) -> list:
    return sorted((k for k in data if re.fullmatch(r"cam\d+", str(k))), key=lambda k: int(str(k)[3:]))


def read_kalibr(path) -> CalibrationRead:
    """A Kalibr ``camchain.yaml`` or ``camchain-imucam.yaml`` (see the module's table).

    Parameters
    ----------
    path : the file.

    Returns
    -------
    CalibrationRead, its cameras and their extrinsics in cam0's frame (mm).
    """
    path = Path(path)
    data = load_yaml(path)
    keys = _kalibr_cameras(data)
    if not keys:
        raise InputError(path, "has no 'cam0', 'cam1', ... entries", expected="a Kalibr camchain")
    notes, cams, T_c_c0 = [], [], []
    imu = {}
    for i, k in enumerate(keys):
        c = mapping_entry(path, data, k)
        model = c.get("camera_model")
        if model != "pinhole":
            hint = {"omni": "the omnidirectional (Mei) model, with its xi", "ds": "the double-sphere model",
                    "eucm": "the extended unified model"}.get(model, "") if isinstance(model, str) else ""
            raise InputError(path, f"camera model {model!r}{' (' + hint + ')' if hint else ''} is not read",
                             field=f"{k}.camera_model",
                             expected="'pinhole' with distortion 'radtan', 'equidistant' (pinhole-equi) or 'none'",
                             hint="Recalibrate the camera with Kalibr's pinhole-radtan or pinhole-equi model")
        dmodel = c.get("distortion_model", "none")
        if not isinstance(dmodel, str) or dmodel not in _KALIBR_LENS:
            raise InputError(path, f"distortion model {dmodel!r} is not read", field=f"{k}.distortion_model",
                             expected="'radtan' (OpenCV's k1, k2, p1, p2), 'equidistant' (OpenCV's fisheye "
                                      "k1..k4) or 'none'",
                             hint="Kalibr's 'fov' model has no OpenCV counterpart: recalibrate with pinhole-equi")
        for key in ("intrinsics", "resolution"):
            if key not in c:
                raise InputError(path, "missing", field=f"{k}.{key}")
        fu, fv, pu, pv = numeric_matrix(path, c["intrinsics"], (4,), f"{k}.intrinsics")
        D = (np.zeros(0) if dmodel == "none" else
             numeric_matrix(path, c.get("distortion_coeffs", [0, 0, 0, 0]), (4,), f"{k}.distortion_coeffs"))
        size = numeric_matrix(path, c["resolution"], (2,), f"{k}.resolution")
        cams.append(read_camera(path, k, size, (fu, fv, pu, pv), D, _KALIBR_LENS[dmodel], f"{k}.intrinsics",
                            f"{k}.distortion_coeffs"))
        for key in ("T_cam_imu", "T_imu_cam"):
            if key in c:
                T = in_mm(rigid_transform(path, c[key], f"{k}.{key}"), 1000.0)
                imu[k] = T if key == "T_cam_imu" else invert_transform(T)
        if i > 0 and "T_cn_cnm1" in c:
            T_c_c0.append(in_mm(rigid_transform(path, c["T_cn_cnm1"], f"{k}.T_cn_cnm1"), 1000.0) @ T_c_c0[-1])
        elif i > 0 and k in imu and keys[0] in imu:
            T_c_c0.append(imu[k] @ invert_transform(imu[keys[0]]))
            notes.append(f"{k}: extrinsics from T_cam_imu (no T_cn_cnm1)")
        elif i > 0:
            raise InputError(path, f"{k} has no T_cn_cnm1 and no T_cam_imu / T_imu_cam beside cam0's",
                             field=f"{k}.T_cn_cnm1", expected="the camera's pose in the chain",
                             hint="Give the camchain Kalibr wrote for all cameras together")
        else:
            T_c_c0.append(np.eye(4))
        unknown = sorted(set(c) - _KALIBR_CAMERA_KEYS)
        if unknown:
            notes.append(f"{k}: not used: {', '.join(map(str, unknown))} (not a key Kalibr writes)")
        if "rostopic" in c:
            notes.append(f"{k}: recorded on {c['rostopic']}")
        if "timeshift_cam_imu" in c:
            notes.append(f"{k}: not used: timeshift_cam_imu = {c['timeshift_cam_imu']} s (the rig's cameras are "
                         "timed by the session's frames; the IMU is not part of the rig)")
    used_imu = [k for k in keys[1:] if k in imu and "T_cn_cnm1" in data[k]]
    if imu and used_imu:
        worst = max(np.abs((imu[k] @ invert_transform(imu[keys[0]]))[:3, 3]
                           - T_c_c0[keys.index(k)][:3, 3]).max() for k in used_imu)
        notes.append(f"not used: T_cam_imu (the chain is T_cn_cnm1's; the two agree within {worst:.3f} mm)")
    elif imu:
        notes.append("not used: the IMU's pose (T_cam_imu); the rig frame is cam0's")
    T_rig_cam = np.stack([invert_transform(T) for T in T_c_c0])
    return CalibrationRead(path, "kalibr", file_sha256(path), cams, T_rig_cam, "cam0", notes)


# --- ROS camera_info ---------------------------------------------------------------------------------------

_ROS_LENS = {"plumb_bob": ("radtan", (4, 5)), "rational_polynomial": ("radtan", (8,)),
             "equidistant": ("equidistant", (4,)), "fisheye": ("equidistant", (4,))}


def _ros_matrix(path, data, key, shape):
    node = data.get(key)
    if not isinstance(node, dict) or "data" not in node:
        raise InputError(path, "missing or not {rows, cols, data}", field=key,
                         expected="a ROS camera_info matrix {rows, cols, data}")
    return numeric_matrix(path, node["data"], shape, f"{key}.data")


def read_ros(path) -> CalibrationRead:
    """A ROS camera_info YAML as ``camera_calibration`` writes it (see the module's table).

    Parameters
    ----------
    path : the file.

    Returns
    -------
    CalibrationRead, one camera, no extrinsics.
    """
    path = Path(path)
    data = load_yaml(path)
    notes = []
    model = data.get("distortion_model", "plumb_bob")
    if not isinstance(model, str) or model not in _ROS_LENS:
        raise InputError(path, f"distortion model {model!r} is not read", field="distortion_model",
                         expected=f"one of {sorted(_ROS_LENS)}")
    lens, counts = _ROS_LENS[model]
    f = intrinsic_matrix(path, _ros_matrix(path, data, "camera_matrix", (3, 3)), "camera_matrix.data", notes)
    D = number_vector(path, data.get("distortion_coefficients"), "distortion_coefficients.data")
    if D.size not in counts and not (D.size == 5 and lens == "radtan" and model == "plumb_bob"):
        raise InputError(path, f"has {D.size} coefficients for a {model} lens", field="distortion_coefficients.data",
                         expected=" or ".join(map(str, counts)))
    for key in ("image_width", "image_height"):
        if key not in data:
            raise InputError(path, "missing", field=key, expected="the image size in px")
    name = str(data.get("camera_name") or path.stem)
    cam = read_camera(path, name, (data["image_width"], data["image_height"]), f, D, lens, "camera_matrix",
                  "distortion_coefficients")
    for key in ("rectification_matrix", "projection_matrix"):
        if key in data:
            notes.append(f"not used: {key} (stereo rectification; the suite measures in the raw images)")
    return CalibrationRead(path, "ros", file_sha256(path), [cam], None, "", notes)


# --- EuRoC / ASL sensor.yaml -------------------------------------------------------------------------------

_EUROC_LENS = {"radial-tangential": "radtan", "radtan": "radtan", "equidistant": "equidistant"}


def read_euroc(path) -> CalibrationRead:
    """An EuRoC/ASL camera ``sensor.yaml`` (see the module's table).

    Parameters
    ----------
    path : the file.

    Returns
    -------
    CalibrationRead, one camera and its pose in the EuRoC body frame (``T_BS``, mm).
    """
    path = Path(path)
    data = load_yaml(path)
    kind = data.get("sensor_type", "camera")
    if kind != "camera":
        kind = kind if isinstance(kind, str) else str(kind)[:40]
        raise InputError(path, f"is an EuRoC/ASL sensor.yaml of sensor_type {kind!r}, not of a camera",
                         field="sensor_type", expected="'camera'", hint="Give the cam0/, cam1/ ... sensor.yaml files")
    model = data.get("camera_model", "pinhole")
    if model != "pinhole":
        raise InputError(path, f"camera model {model!r} is not read", field="camera_model", expected="'pinhole'")
    dmodel = data.get("distortion_model", "radial-tangential")
    if not isinstance(dmodel, str) or dmodel not in _EUROC_LENS:
        raise InputError(path, f"distortion model {dmodel!r} is not read", field="distortion_model",
                         expected=f"one of {sorted(_EUROC_LENS)}")
    for key in ("T_BS", "intrinsics", "resolution"):
        if key not in data:
            raise InputError(path, "missing", field=key)
    T = data["T_BS"]
    T = T.get("data") if isinstance(T, dict) else T
    T_body_cam = in_mm(rigid_transform(path, T, "T_BS"), 1000.0)
    f = numeric_matrix(path, data["intrinsics"], (4,), "intrinsics")
    D = numeric_matrix(path, data.get("distortion_coefficients", [0, 0, 0, 0]), (4,), "distortion_coefficients")
    size = numeric_matrix(path, data["resolution"], (2,), "resolution")
    name = path.parent.name if re.fullmatch(r"cam\d+", path.parent.name) else path.stem
    cam = read_camera(path, name, size, f, D, _EUROC_LENS[dmodel], "intrinsics", "distortion_coefficients")
    notes = [f"{name}: {data['comment']}"] if data.get("comment") else []
    if "rate_hz" in data:
        notes.append(f"{name}: not used: rate_hz = {data['rate_hz']} (the session's frames give the times)")
    return CalibrationRead(path, "euroc", file_sha256(path), [cam], T_body_cam[None], "EuRoC body (T_BS)", notes)


# --- MC-Calib ----------------------------------------------------------------------------------------------

_MC_CALIB_LENS = {0: ("radtan", "Brown"), 1: ("equidistant", "Kannala-Brandt")}


def read_mc_calib(path, unit: str = "m") -> CalibrationRead:
    """MC-Calib's ``calibrated_cameras_data.yml`` (see the module's table).

    Parameters
    ----------
    path : the file.
    unit : str, the length unit of its poses (the board's, as MC-Calib was given it).

    Returns
    -------
    CalibrationRead, its cameras and their extrinsics in camera_0's frame (mm).
    """
    path = Path(path)
    data = load_yaml(path)
    keys = sorted((k for k in data if re.fullmatch(r"camera_\d+", str(k))), key=lambda k: int(str(k)[7:]))
    if not keys:
        raise InputError(path, "has no camera_0, camera_1, ... entries", expected="an MC-Calib camera calibration")
    notes, cams, T = [], [], []
    groups = set()
    for k in keys:
        c = mapping_entry(path, data, k)
        dtype = c.get("distortion_type", 0)
        if type(dtype) is not int or dtype not in _MC_CALIB_LENS:
            raise InputError(path, f"distortion_type {dtype!r} is not read", field=f"{k}.distortion_type",
                             expected="0 (Brown: OpenCV's radtan) or 1 (Kannala-Brandt: OpenCV's fisheye)")
        lens = _MC_CALIB_LENS[dtype][0]
        for key in ("camera_matrix", "camera_pose_matrix", "img_width", "img_height"):
            if key not in c:
                raise InputError(path, "missing", field=f"{k}.{key}")
        K = c["camera_matrix"]
        f = intrinsic_matrix(path, K.get("data") if isinstance(K, dict) else K, f"{k}.camera_matrix", notes)
        D = number_vector(path, c.get("distortion_vector"), f"{k}.distortion_vector")
        cams.append(read_camera(path, k, (c["img_width"], c["img_height"]), f, D, lens, f"{k}.camera_matrix",
                            f"{k}.distortion_vector"))
        P = c["camera_pose_matrix"]
        T.append(in_mm(rigid_transform(path, P.get("data") if isinstance(P, dict) else P, f"{k}.camera_pose_matrix"),
                        LENGTH_UNITS[unit]))
        groups.add(str(c.get("camera_group", 0)))
    if len(groups) > 1:
        raise InputError(path, f"its cameras are in {len(groups)} camera groups {sorted(groups)}",
                         field="camera_group", expected="one group: the poses of different groups are not in one frame",
                         hint="Calibrate the cameras as one group (their views linked by the boards)")
    notes.append(f"camera poses read in {unit} (the unit of the boards' square size in MC-Calib's configuration)")
    T = np.stack(T)
    T = np.einsum("ij,njk->nik", invert_transform(T[0]), T)          # the rig frame: the first camera's
    return CalibrationRead(path, "mc-calib", file_sha256(path), cams, T, "camera_0", notes)


# --- OpenCV FileStorage ------------------------------------------------------------------------------------

_OPENCV_SINGLE = (("camera_matrix", "distortion_coefficients"), ("Camera_Matrix", "Distortion_Coefficients"),
                  ("K", "D"), ("cameraMatrix", "distCoeffs"), ("cameraMatrix", "dist_coeffs"))


def _open_storage(path: Path):
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:
        raise InputError(path, f"OpenCV cannot read it as a FileStorage file ({getattr(exc, 'err', exc)})",
                         expected="a calibration written by OpenCV (YAML, XML or JSON)") from None
    if not fs.isOpened():
        raise InputError(path, "OpenCV cannot read it as a FileStorage file",
                         expected="a calibration written by OpenCV (YAML, XML or JSON)")
    return fs


def _node_matrix(fs, key):
    node = fs.getNode(key)
    if node.empty():
        return None
    m = node.mat()
    if m is None:                      # a plain sequence rather than an opencv-matrix
        try:
            m = np.array([node.at(i).real() for i in range(node.size())], float)
        except cv2.error:
            return None
    return np.asarray(m, float)


def _node_number(fs, *keys):
    """The first of ``keys`` that holds a number: (value, key), else (None, the first key)."""
    for key in keys:
        node = fs.getNode(key)
        if not node.empty() and (node.isReal() or node.isInt()):
            return node.real(), key
    return None, keys[0]


def read_opencv(path, image_size=None, unit: str | None = None) -> CalibrationRead:
    """An OpenCV FileStorage calibration, read by OpenCV itself (see the module's table).

    Parameters
    ----------
    path : the file (YAML, XML or JSON).
    image_size : (width, height) px, optional, where the file gives none (stereo_calib writes none).
    unit : str, 'mm' or 'm', the unit of a stereo calibration's ``T`` (the board's square size unit).

    Returns
    -------
    CalibrationRead, the camera(s) of its intrinsics, or a stereo pair's extrinsics alone.
    """
    path = Path(path)
    fs = _open_storage(path)
    notes = []
    try:
        if not fs.getNode("M1").empty():
            pairs = [("M1", "D1"), ("M2", "D2")]
            names = ["cam1", "cam2"]
        elif not fs.getNode("R").empty() and not fs.getNode("T").empty():
            return _opencv_extrinsics(path, fs, unit)
        else:
            pairs = [next(((k, d) for k, d in _OPENCV_SINGLE if not fs.getNode(k).empty()), (None, None))]
            names = [path.stem]
        if pairs[0][0] is None:
            raise InputError(path, "is an OpenCV FileStorage file with no camera matrix", field="camera_matrix",
                             expected="camera_matrix (or Camera_Matrix, K, cameraMatrix; M1/M2 of stereo_calib)")
        w, wkey = _node_number(fs, "image_width", "image_Width", "imageWidth")
        h, _ = _node_number(fs, "image_height", "image_Height", "imageHeight")
        if w is None or h is None:
            if image_size is None:
                raise InputError(path, "no image size", field=wkey,
                                 expected="image_width and image_height in px", hint="Give --image-size W H")
            w, h = image_size
            notes.append(f"image size {int(w)} x {int(h)} px from the command line (not in the file)")
        fisheye, _ = _node_number(fs, "fisheye_model")
        lens = "equidistant" if fisheye else "radtan"
        cams = []
        for (kkey, dkey), name in zip(pairs, names):
            K = _node_matrix(fs, kkey)
            f = intrinsic_matrix(path, K, kkey, notes)
            D = _node_matrix(fs, dkey)
            D = np.zeros(0) if D is None else D.ravel()
            cams.append(read_camera(path, name, (w, h), f, D, lens, kkey, dkey))
        extra = [k for k in ("avg_reprojection_error", "Avg_Reprojection_Error", "nr_of_frames", "nrOfFrames",
                             "calibration_time", "calibration_Time")
                 if not fs.getNode(k).empty()]
        for k in extra:
            node = fs.getNode(k)
            notes.append(f"{k}: {node.real() if node.isReal() or node.isInt() else node.string()}")
    finally:
        fs.release()
    return CalibrationRead(path, "opencv", file_sha256(path), cams, None, "", notes)


def _opencv_extrinsics(path: Path, fs, unit: str | None) -> CalibrationRead:
    """stereo_calib's ``extrinsics.yml``: ``R``, ``T`` map camera 1's coordinates into camera 2's."""
    R = numeric_matrix(path, _node_matrix(fs, "R"), (3, 3), "R")
    t = numeric_matrix(path, _node_matrix(fs, "T").ravel(), (3,), "T")
    if unit is None:
        raise InputError(path, "is a stereo calibration's extrinsics: its T is in the unit of the board's "
                               "square size, which the file does not state", field="T",
                         expected="the unit given", hint="Give --unit mm or --unit m")
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    T = in_mm(rigid_transform(path, T.tolist(), "R"), LENGTH_UNITS[unit])
    notes = [f"extrinsics R, T read in {unit}"] + [f"not used: {k} (stereo rectification)" for k in
                                                    ("R1", "R2", "P1", "P2", "Q") if not fs.getNode(k).empty()]
    return CalibrationRead(path, "opencv", file_sha256(path), [], np.stack([np.eye(4), invert_transform(T)]),
                           "stereo cam1", notes)


# --- recognising a file ------------------------------------------------------------------------------------

def _looks(path: Path, data: dict) -> str:
    """The format of a YAML calibration by its keys, or an InputError saying what the file is."""
    keys = {str(k) for k in data}
    if "target_type" in keys:
        raise InputError(path, f"is a Kalibr calibration target ({data['target_type']}), not a camera chain",
                         expected=f"a calibration of cameras: {READ_LIST}",
                         hint="Give the camchain.yaml Kalibr wrote after calibrating with this target")
    if any(re.fullmatch(r"imu\d+", k) for k in keys) and not _kalibr_cameras(data):
        raise InputError(path, "is a Kalibr IMU file, not a camera chain", expected=f"one of: {READ_LIST}",
                         hint="Give the camchain-imucam.yaml of the same calibration")
    if _kalibr_cameras(data) and all(isinstance(data[k], dict) and "intrinsics" in data[k]
                                     for k in _kalibr_cameras(data)):
        return "kalibr"
    if any(re.fullmatch(r"camera_\d+", k) for k in keys) and ("nb_camera" in keys or any(
            isinstance(v, dict) and "camera_pose_matrix" in v for v in data.values())):
        return "mc-calib"
    if "T_BS" in keys or data.get("sensor_type") is not None:
        return "euroc"
    cm = data.get("camera_matrix")
    if isinstance(cm, dict) and "data" in cm and "dt" not in cm:
        return "ros"
    if keys & {"camera_matrix", "Camera_Matrix", "M1", "K", "cameraMatrix", "R"}:
        return "opencv"
    if "cameras" in keys and data.get("format") == "rigval-rig":
        raise InputError(path, "is already a rigval rig file", expected="another tool's calibration",
                         hint="Use it as it is (--rig)")
    shown = ", ".join(sorted(keys)[:8]) + (" ..." if len(keys) > 8 else "")
    raise InputError(path, f"is not a calibration the suite recognises (its keys: {shown})",
                     expected=f"one of: {READ_LIST}", hint="Name the format with --format if it is one of them")


def detect_format(path) -> str:
    """The name (:data:`FORMATS`) of a calibration file's format, from its content.

    Parameters
    ----------
    path : the file.

    Returns
    -------
    str

    Raises
    ------
    InputError
        For a file of no format the suite reads.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found")
    head = path.read_bytes()[:4096].lstrip()
    if head.startswith(b"<"):
        return "opencv"
    if head.startswith(b"{"):
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(path, f"is not valid JSON ({exc})", expected="an OpenCV FileStorage JSON file") from None
        if isinstance(data, dict) and any(isinstance(v, dict) and v.get("type_id") == "opencv-matrix"
                                          for v in data.values()):
            return "opencv"
        raise InputError(path, "is JSON but not an OpenCV FileStorage file", expected=f"one of: {READ_LIST}")
    return _looks(path, load_yaml(path))


def read_calibration(path, format: str | None = None, image_size=None, unit: str | None = None) -> CalibrationRead:
    """Read one calibration file of any :data:`FORMATS` (recognised from its content unless ``format``).

    Parameters
    ----------
    path : the file.
    format : str, optional, a name of :data:`FORMATS`.
    image_size, unit : as :func:`read_opencv` (and :func:`read_mc_calib`'s ``unit``) take them.

    Returns
    -------
    CalibrationRead
    """
    fmt = format or detect_format(path)
    if fmt not in FORMATS:
        raise InputError(path, f"format {fmt!r} is not known", expected=f"one of {list(FORMATS)}")
    try:
        if fmt == "opencv":
            return read_opencv(path, image_size, unit)
        if fmt == "mc-calib":
            return read_mc_calib(path, unit or "m")
        return {"kalibr": read_kalibr, "ros": read_ros, "euroc": read_euroc}[fmt](path)
    except (TypeError, ValueError, KeyError, AttributeError, IndexError, cv2.error) as exc:
        # a value of a type no key of the format holds, where no check above names it: still the file's fault
        what = re.sub(r"^an? ", "", FORMAT_TITLES[fmt])
        raise InputError(path, f"is not a readable {what} ({type(exc).__name__}: {str(exc)[:80]})",
                         expected=f"the file as {fmt} writes it") from None


__all__ = ["FORMATS", "CalibrationRead", "describe", "detect_format", "read_calibration", "read_euroc",
           "read_kalibr", "read_mc_calib", "read_opencv", "read_ros", "rig_from_calibrations"]
