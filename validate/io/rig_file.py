"""Rig calibration files: the suite's own YAML, OpenCV FileStorage cameras, Kalibr camchains.

The suite's file (``format: rigval-rig``, ``format_version: 1``) is documented in
``docs/formats.md``. Lengths in mm; ``T_rig_cam`` maps camera coordinates into the
rig frame. A camera entry may instead point at an OpenCV FileStorage file for its
intrinsics (``opencv_file: cam0.yml``) and carry only ``T_rig_cam``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import yaml

from ..geometry.camera import Camera, pad_distortion
from ..geometry.rig import Rig
from ..geometry.transforms import invert_transform, is_rotation
from .errors import InputError, atomic_write
from .schema import Field, check_mapping

RIG_FORMAT = "rigval-rig"
RIG_FORMAT_VERSION = 1
_TEXT = dict(kind="any", nullable=True)
RIG_FIELDS = {
    "format": Field("str", required=True, choices=(RIG_FORMAT,), doc="the file's format"),
    "format_version": Field("int", required=True, choices=(1,), doc="the format's version"),
    "serial": Field("name", nullable=True, doc="the rig's serial number"),
    "calibration_id": Field(**_TEXT, doc="the calibration's identifier"),
    "cameras": Field("list", required=True, doc="one mapping per camera (below)"),
    "parent_calibration_id": Field("name", nullable=True, doc="the calibration this one corrects (a recalibration)"),
    "method": Field("any", nullable=True, doc="how the calibration was made"),
    "extrinsic_covariance": Field("mapping", nullable=True, unit="deg, mm",
                                  doc="camera -> 6 x 6 covariance of its recalibrated extrinsics (rotation deg, "
                                      "centre mm, rig axes)"),
    "intrinsic_covariance": Field("mapping", nullable=True, unit="px",
                                  doc="camera -> {parameters: names of its recalibrated intrinsics (fx, fy, cx, cy, "
                                      "k1, k2, p1, p2), covariance: their covariance (px; distortion unitless)}"),
    **{k: Field(**_TEXT, doc=d) for k, d in (("description", "free text"), ("date", "the calibration's date"),
                                             ("calibrated_by", "who calibrated the rig"), ("maker", "the rig's maker"),
                                             ("model", "the rig's model"), ("notes", "free text"))}}
CAMERA_FIELDS = {
    "name": Field("name", required=True, doc="the camera's name, unique in the rig"),
    "serial": Field("name", nullable=True, doc="the camera's serial number"),
    "image_size": Field("list_of_float", lo=1, length=2, unit="px", doc="[width, height], whole numbers"),
    "intrinsics": Field("mapping", doc="fx, fy, cx, cy (below)"),
    "distortion": Field("list", [], doc="OpenCV's coefficients: [k1, k2, p1, p2], with k3 (5) or k3..k6 (8)"),
    "T_rig_cam": Field("list", required=True, unit="mm", doc="4 x 4 rig_from_camera transform"),
    "opencv_file": Field("str", doc="an OpenCV FileStorage file beside the rig file, instead of the "
                                    "intrinsics, distortion and image_size"),
    "sensor": Field("mapping", doc="the sensor's noise model (below)"),
    "model_sigma_px": Field("float", lo=0.0, hi=100.0, unit="px", nullable=True,
                            doc="the calibration's image residual beyond spot noise (its RMS reprojection "
                                "error is an upper bound)"),
}
INTRINSICS_FIELDS = {"fx": Field("float", required=True, lo=0.0, lo_open=True, unit="px", doc="focal length"),
                     "fy": Field("float", required=True, lo=0.0, lo_open=True, unit="px", doc="focal length"),
                     "cx": Field("float", required=True, unit="px", doc="principal point"),
                     "cy": Field("float", required=True, unit="px", doc="principal point")}
SENSOR_FIELDS = {"gain_e_per_dn": Field("float", lo=0.0, lo_open=True, unit="e-/DN", nullable=True),
                 "read_noise_dn": Field("float", lo=0.0, lo_open=True, unit="DN", nullable=True),
                 "bit_depth": Field("int", lo=1, hi=16, nullable=True,
                                    doc="bits of the data (12-bit data in 16-bit files: 12)"),
                 "black_level_dn": Field("float", lo=0.0, unit="DN", nullable=True, doc="the dark offset"),
                 "saturation_dn": Field("float", lo=0.0, lo_open=True, unit="DN", nullable=True)}


# libyaml's safe loader when PyYAML was built with it (about 10 x faster), else the pure-Python one
_BASE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _SAFE_LOADER(_BASE_LOADER):
    """The safe loader, refusing a key given twice in one mapping (YAML keeps the last silently)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=deep)
            try:
                twice = key in seen
            except TypeError:                # an unhashable key: SafeConstructor refuses it
                break
            if twice:
                raise yaml.constructor.ConstructorError(None, None, f"the key {key!r} is given twice",
                                                        key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


def load_yaml(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found")
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except UnicodeDecodeError as exc:
        raise InputError(path, f"is not UTF-8 text (byte {exc.start})", expected="a YAML text file") from None
    try:
        if text.startswith("%YAML:1.0"):          # OpenCV FileStorage header PyYAML rejects
            text = text.split("\n", 1)[1]
        data = yaml.load(text.replace("!!opencv-matrix", ""), Loader=_SAFE_LOADER)
    except yaml.YAMLError as exc:
        line = getattr(getattr(exc, "problem_mark", None), "line", None)
        raise InputError(path, f"not valid YAML ({getattr(exc, 'problem', exc)})",
                         line=None if line is None else line + 1) from None
    if not isinstance(data, dict):
        raise InputError(path, "the file holds no mapping", expected="'key: value' entries")
    if _expanded_size(data, {}) > MAX_YAML_VALUES:
        raise InputError(path, f"its aliases expand to more than {MAX_YAML_VALUES} values",
                         expected="a file whose anchors and aliases (&a, *a) are not nested into an alias bomb")
    return data


MAX_YAML_VALUES = 1_000_000    # values a YAML file may hold once its aliases are expanded


def _expanded_size(value, seen: dict) -> int:
    """How many values ``value`` holds with every alias expanded (a shared list counts each time it
    appears), computed once per distinct object, so an alias bomb is measured without expanding it."""
    if not isinstance(value, (dict, list)):
        return 1
    key = id(value)
    if key not in seen:
        seen[key] = 0                                  # a recursive alias counts as nothing more
        items = value.values() if isinstance(value, dict) else value
        seen[key] = 1 + sum(_expanded_size(v, seen) for v in items)
    return seen[key]


def _matrix(path, value, shape, field):
    try:
        a = np.asarray(value, dtype=float)
        if a.size == int(np.prod(shape)):
            a = a.reshape(shape)
    except (TypeError, ValueError):
        raise InputError(path, "not a numeric matrix", field=field,
                         expected=f"a {shape[0]}x{shape[1] if len(shape) > 1 else ''} list of numbers") from None
    if a.shape != tuple(shape) or not np.all(np.isfinite(a)):
        raise InputError(path, f"has shape {a.shape} or non-finite values", field=field,
                         expected=f"{'x'.join(map(str, shape))} finite numbers")
    return a


ORTHONORMAL_TOLERANCE = 1e-4   # |R'R - I| that written decimals leave (4 decimals: about 5e-5)


def _transform(path, value, field, record: dict | None = None):
    """A rigid transform: its rotation re-orthonormalised (the nearest rotation, by SVD) when it is within
    :data:`ORTHONORMAL_TOLERANCE` of one, refused beyond; ``record[field]`` = how far it was."""
    T = _matrix(path, value, (4, 4), field)
    R = T[:3, :3]
    off = float(np.abs(R.T @ R - np.eye(3)).max())
    if off > ORTHONORMAL_TOLERANCE or np.linalg.det(R) <= 0 or not np.allclose(T[3], [0, 0, 0, 1]):
        raise InputError(path, "is not a rigid transform" + (f" (|R'R - I| = {off:.2g})" if off > 0 else ""),
                         field=field, expected="a 4x4 matrix [[R, t], [0 0 0 1]] with R orthonormal within "
                                               f"{ORTHONORMAL_TOLERANCE:g}, det +1")
    if off > 0:
        if record is not None:
            record[field] = off
        U, _, Vt = np.linalg.svd(R)
        T = T.copy()
        T[:3, :3] = U @ Vt
        T[3] = [0.0, 0.0, 0.0, 1.0]
    return T


def _get(path, d, key, where):
    if key not in d:
        raise InputError(path, "missing", field=f"{where}{key}")
    return d[key]


def read_opencv_camera(path, name: str | None = None) -> Camera:
    """Intrinsics from an OpenCV FileStorage file (YAML/XML/JSON) as written by OpenCV's
    calibration sample: ``camera_matrix``, ``distortion_coefficients``, ``image_width``,
    ``image_height`` (``K``/``D`` and ``cameraMatrix``/``distCoeffs`` are accepted too)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:
        raise InputError(path, f"OpenCV cannot read it as a FileStorage file ({getattr(exc, 'err', exc)})",
                         expected="a camera file written by OpenCV (YAML, XML or JSON)") from None
    if not fs.isOpened():
        raise InputError(path, "OpenCV cannot read it as a FileStorage file",
                         expected="a camera file written by OpenCV (YAML, XML or JSON)")
    try:
        def mat(*keys):
            for k in keys:
                node = fs.getNode(k)
                if not node.empty():
                    return node.mat(), k
            return None, keys[0]
        K, kname = mat("camera_matrix", "K", "cameraMatrix")
        D, dname = mat("distortion_coefficients", "D", "distCoeffs", "dist_coeffs")
        if K is None:
            raise InputError(path, "missing", field="camera_matrix", expected="a 3x3 opencv-matrix")
        K = _matrix(path, K, (3, 3), kname)
        if abs(K[0, 1]) > 1e-9:
            raise InputError(path, "has a non-zero skew K[0][1]", field=kname,
                             expected="skew 0, as OpenCV's calibration produces")
        D = np.zeros(5) if D is None else np.asarray(D, dtype=float).ravel()
        try:
            pad_distortion(D)
        except ValueError as exc:
            raise InputError(path, str(exc), field=dname) from None
        w, h = fs.getNode("image_width").real(), fs.getNode("image_height").real()
        if not (w > 0 and h > 0):
            raise InputError(path, "missing or not positive", field="image_width/image_height",
                             expected="the image size in px")
    finally:
        fs.release()
    try:
        return Camera(name or path.stem, int(w), int(h), K[0, 0], K[1, 1], K[0, 2], K[1, 2], D)
    except ValueError as exc:
        raise InputError(path, str(exc), field=kname, expected="fx, fy > 0 px, as OpenCV's calibration gives") from None


def write_opencv_camera(path, camera: Camera) -> None:
    """Write a camera's intrinsics as OpenCV FileStorage YAML (round-trips with the reader)."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", camera.width)
    fs.write("image_height", camera.height)
    fs.write("camera_matrix", camera.K)
    fs.write("distortion_coefficients", camera.distortion.reshape(1, -1))
    fs.release()


def read_kalibr_camchain(path) -> Rig:
    """A rig from a Kalibr ``camchain.yaml`` (pinhole + radtan cameras).

    The rig frame is cam0's frame; ``T_cn_cnm1`` chains are composed and Kalibr's
    metres are converted to mm.
    """
    data = load_yaml(path)
    keys = sorted((k for k in data if str(k).startswith("cam")), key=lambda k: int(str(k)[3:]))
    if not keys:
        raise InputError(path, "no 'cam0', 'cam1', ... entries", expected="a Kalibr camchain")
    cams, T_rig_cam = [], []
    T_c_c0 = np.eye(4)
    for i, k in enumerate(keys):
        c = data[k]
        where = f"{k}."
        model = _get(path, c, "camera_model", where)
        if model != "pinhole":
            raise InputError(path, f"camera model {model!r} is not supported", field=f"{k}.camera_model",
                             expected="'pinhole'")
        dmodel = c.get("distortion_model", "radtan")
        if dmodel not in ("radtan", "none"):
            raise InputError(path, f"distortion model {dmodel!r} is not supported",
                             field=f"{k}.distortion_model", expected="'radtan' (OpenCV's k1, k2, p1, p2)")
        fu, fv, pu, pv = _matrix(path, _get(path, c, "intrinsics", where), (4,), f"{k}.intrinsics")
        D = _matrix(path, c.get("distortion_coeffs", [0, 0, 0, 0]), (4,), f"{k}.distortion_coeffs")
        w, h = _matrix(path, _get(path, c, "resolution", where), (2,), f"{k}.resolution")
        if i > 0:
            T = _transform(path, _get(path, c, "T_cn_cnm1", where), f"{k}.T_cn_cnm1")
            T[:3, 3] *= 1000.0
            T_c_c0 = T @ T_c_c0
        cams.append(Camera(str(k), int(w), int(h), fu, fv, pu, pv, D))
        T_rig_cam.append(invert_transform(T_c_c0))
    return Rig(cams, np.stack(T_rig_cam), serial="", calibration_id=f"kalibr:{Path(path).name}")


def read_rig(path) -> Rig:
    """Read the suite's rig calibration file (see ``docs/formats.md``)."""
    path = Path(path)
    data = load_yaml(path)
    fmt = data.get("format")
    if fmt != RIG_FORMAT:
        raise InputError(path, f"format is {fmt!r}", field="format", expected=f"'{RIG_FORMAT}'",
                         hint="Kalibr camchains are read with the 'kalibr' importer")
    version = data.get("format_version")
    if type(version) is not int or version not in (1,):
        raise InputError(path, f"format_version {version!r} is not known", field="format_version",
                         expected="1", hint="a newer rigval may read it")
    data = check_mapping(path, data, RIG_FIELDS)
    cams_raw = data["cameras"]
    if not cams_raw:
        raise InputError(path, "must be a non-empty list", field="cameras", expected="one mapping per camera")
    cams, T, orthonormalised, opencv_files = [], [], {}, {}
    for i, raw_camera in enumerate(cams_raw):
        where = f"cameras[{i}]."
        c = check_mapping(path, raw_camera, CAMERA_FIELDS, where)
        name = str(c["name"])
        if c["opencv_file"] is not None:
            if not c["opencv_file"].strip():
                raise InputError(path, f"{c['opencv_file']!r} is not a file name", field=where + "opencv_file",
                                 expected="an OpenCV FileStorage file beside the rig file")
            cam = read_opencv_camera(path.parent / c["opencv_file"], name)
            opencv_files[name] = str(path.parent / c["opencv_file"])
        else:
            for key in ("image_size", "intrinsics"):
                if c[key] is None:
                    raise InputError(path, "missing", field=where + key,
                                     expected=CAMERA_FIELDS[key].expected() + f" ({CAMERA_FIELDS[key].doc}), "
                                              "or an opencv_file")
            size = np.asarray(c["image_size"], float)
            if not np.all(size == np.round(size)):
                raise InputError(path, f"{size.tolist()} is not an image size", field=where + "image_size",
                                 expected="[width, height], whole numbers of px >= 1")
            w, h = size
            intr = check_mapping(path, c["intrinsics"], INTRINSICS_FIELDS, where + "intrinsics.")
            vals = [float(intr[k]) for k in ("fx", "fy", "cx", "cy")]
            raw = c["distortion"]
            if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in raw):
                raise InputError(path, f"{raw!r} is not a list of numbers", field=where + "distortion",
                                 expected="OpenCV's coefficients as a list: [k1, k2, p1, p2] with k3 (5) or "
                                          "k3..k6 (8)")
            dist = np.asarray(raw, dtype=float)
            try:
                cam = Camera(name, int(w), int(h), *vals, dist)
            except ValueError as exc:
                raise InputError(path, str(exc), field=where + "distortion") from None
        if c["sensor"] is not None:
            cam = dataclasses.replace(cam, sensor=_sensor(path, c["sensor"], where + "sensor"))
        if c["serial"] is not None:
            cam = dataclasses.replace(cam, serial=c["serial"])
        if c["model_sigma_px"] is not None:
            cam = dataclasses.replace(cam, model_sigma_px=float(c["model_sigma_px"]))
        cams.append(cam)
        T.append(_transform(path, c["T_rig_cam"], where + "T_rig_cam", orthonormalised))
    names = [c.name for c in cams]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise InputError(path, f"camera name(s) {dupes} appear more than once", field="cameras[].name",
                         expected="unique camera names")
    meta = {k: v for k, v in data.items() if k not in ("format", "format_version", "cameras") and v is not None}
    if orthonormalised:         # recorded: the report's provenance says which rotations were rounded
        meta["orthonormalised"] = orthonormalised
    if opencv_files:            # read too: the session hashes them with the rig file
        meta["opencv_files"] = opencv_files
    return Rig(cams, np.stack(T), serial=data["serial"] or "",
               calibration_id="" if data["calibration_id"] is None else str(data["calibration_id"]), metadata=meta)


def _sensor(path, raw, where: str) -> dict:
    """A camera's ``sensor`` mapping (the names of spot extraction's sensor settings), checked."""
    given = check_mapping(path, raw, SENSOR_FIELDS, where + ".")
    return {k: (int(v) if k == "bit_depth" else float(v)) for k, v in given.items() if k in raw and v is not None}


#: What reading a rig file notes in its metadata (rotations rounded to orthonormal, OpenCV files read): not keys
#: of the file, so never written back.
READ_NOTES = ("orthonormalised", "opencv_files")


def rig_to_dict(rig: Rig) -> dict:
    cams = []
    for cam, T in zip(rig.cameras, rig.T_rig_cam):
        cams.append({
            "name": cam.name,
            **({"serial": cam.serial} if cam.serial else {}),
            "image_size": [cam.width, cam.height],
            "intrinsics": {"fx": float(cam.fx), "fy": float(cam.fy), "cx": float(cam.cx), "cy": float(cam.cy)},
            "distortion": [float(x) for x in cam.distortion],
            "T_rig_cam": [[float(x) for x in row] for row in T],
            **({"sensor": dict(cam.sensor)} if cam.sensor else {}),
            **({"model_sigma_px": cam.model_sigma_px} if cam.model_sigma_px is not None else {}),
        })
    out = {"format": RIG_FORMAT, "format_version": RIG_FORMAT_VERSION, "serial": rig.serial or None,
           "calibration_id": rig.calibration_id}
    out.update({k: v for k, v in rig.metadata.items() if k not in out and k not in READ_NOTES})
    out["cameras"] = cams
    return out


def write_rig(path, rig: Rig, overwrite: bool = False) -> None:
    with atomic_write(path, overwrite=overwrite, encoding="utf-8") as fh:
        fh.write("# rigval rig calibration: lengths in mm, pixels with (0, 0) at the centre of the\n"
                 "# top-left pixel, distortion in OpenCV order (k1, k2, p1, p2, k3[, k4, k5, k6]),\n"
                 "# T_rig_cam maps camera coordinates into the rig frame.\n")
        yaml.safe_dump(rig_to_dict(rig), fh, sort_keys=False, default_flow_style=None, width=120)
