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

from ..geometry.camera import LENS_MODELS, Camera
from ..geometry.rig import Rig
from .calibration_rig import rig_from_calibrations
from .calibrations import read_calibration, read_kalibr, read_opencv
from .errors import InputError, atomic_write
from .schema import Field, check_mapping
from .yaml_io import MAX_YAML_VALUES, ORTHONORMAL_TOLERANCE, load_yaml, rigid_transform  # noqa: F401 (re-exported)

RIG_FORMAT = "rigval-rig"
RIG_FORMAT_VERSION = 2          # 2: a camera's lens_model and calibration_file, the rig's source
READ_VERSIONS = (1, 2)
_TEXT = dict(kind="any", nullable=True)
RIG_FIELDS = {
    "format": Field("str", required=True, choices=(RIG_FORMAT,), doc="the file's format"),
    "format_version": Field("int", required=True, choices=READ_VERSIONS, doc="the format's version"),
    "serial": Field("name", nullable=True, doc="the rig's serial number"),
    "calibration_id": Field(**_TEXT, doc="the calibration's identifier"),
    "cameras": Field("list", required=True, doc="one mapping per camera (below)"),
    "parent_calibration_id": Field("name", nullable=True, doc="the calibration this one corrects (a recalibration)"),
    "method": Field("any", nullable=True, doc="how the calibration was made"),
    "source": Field("list", nullable=True, doc="the files an imported calibration was read from: {file, format, "
                                               "sha256} each (rigval import rig)"),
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
    "lens_model": Field("str", "radtan", choices=tuple(LENS_MODELS),
                        doc="radtan: OpenCV's pinhole model; equidistant: OpenCV's fisheye (Kalibr's pinhole-equi)"),
    "distortion": Field("list", [], doc="the lens's coefficients: radtan [k1, k2, p1, p2], with k3 (5) or k3..k6 (8), "
                                        "in OpenCV's order; equidistant [k1, k2, k3, k4]"),
    "T_rig_cam": Field("list", required=True, unit="mm", doc="4 x 4 rig_from_camera transform"),
    "opencv_file": Field("str", doc="an OpenCV FileStorage file beside the rig file, instead of the "
                                    "intrinsics, distortion and image_size"),
    "calibration_file": Field("str", doc="another tool's calibration beside the rig file (any format rigval import "
                                         "rig reads), instead of the intrinsics, distortion and image_size"),
    "calibration_camera": Field("name", nullable=True,
                                doc="which camera of a calibration_file that holds several (default: this name)"),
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


def read_opencv_camera(path, name: str | None = None) -> Camera:
    """One camera's intrinsics from an OpenCV FileStorage file (YAML/XML/JSON), as
    :func:`rigval.io.calibrations.read_opencv` reads it, named ``name`` (default: the file's stem).

    Parameters
    ----------
    path : the file.
    name : str, optional.

    Returns
    -------
    Camera
    """
    read = read_opencv(path)
    if len(read.cameras) != 1:
        raise InputError(path, f"holds {len(read.cameras)} cameras", expected="one camera's calibration")
    return dataclasses.replace(read.cameras[0], name=name or Path(path).stem)


def write_opencv_camera(path, camera: Camera) -> None:
    """Write a camera's intrinsics as OpenCV FileStorage YAML (round-trips with the reader).

    Parameters
    ----------
    path : the file.
    camera : Camera
    """
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", camera.width)
    fs.write("image_height", camera.height)
    fs.write("camera_matrix", camera.K)
    fs.write("distortion_coefficients", camera.distortion.reshape(1, -1))
    if camera.lens_model == "equidistant":
        fs.write("fisheye_model", 1)
    fs.release()


def read_kalibr_camchain(path) -> Rig:
    """A rig from a Kalibr ``camchain.yaml`` (:func:`rigval.io.calibrations.read_kalibr`): the rig frame is
    cam0's, Kalibr's metres converted to mm.

    Parameters
    ----------
    path : the ``camchain.yaml``.

    Returns
    -------
    Rig
    """
    return rig_from_calibrations([read_kalibr(path)])


def read_rig(path) -> Rig:
    """Read the suite's rig calibration file (see ``docs/formats.md``).

    Parameters
    ----------
    path : the rig file (YAML, format versions 1 and 2).

    Returns
    -------
    Rig

    Raises
    ------
    InputError
        Naming the field that is missing or wrong.
    """
    path = Path(path)
    data = load_yaml(path)
    fmt = data.get("format")
    if fmt != RIG_FORMAT:
        raise InputError(path, f"format is {fmt!r}", field="format", expected=f"'{RIG_FORMAT}'",
                         hint="another tool's calibration is made a rig file by 'rigval import rig FILE --out rig.yaml'")
    version = data.get("format_version")
    if type(version) is not int or version not in READ_VERSIONS:
        raise InputError(path, f"format_version {version!r} is not known", field="format_version",
                         expected=" or ".join(map(str, READ_VERSIONS)), hint="a newer rigval may read it")
    data = check_mapping(path, data, RIG_FIELDS)
    cams_raw = data["cameras"]
    if not cams_raw:
        raise InputError(path, "must be a non-empty list", field="cameras", expected="one mapping per camera")
    cams, T, orthonormalised, opencv_files = [], [], {}, {}
    for i, raw_camera in enumerate(cams_raw):
        where = f"cameras[{i}]."
        c = check_mapping(path, raw_camera, CAMERA_FIELDS, where)
        name = str(c["name"])
        if c["opencv_file"] is not None and c["calibration_file"] is not None:
            raise InputError(path, "names both an opencv_file and a calibration_file", field=where + "calibration_file",
                             expected="one of them")
        key = "calibration_file" if c["calibration_file"] is not None else "opencv_file"
        if c[key] is not None:
            if not c[key].strip():
                raise InputError(path, f"{c[key]!r} is not a file name", field=where + key,
                                 expected="a calibration file beside the rig file")
            cam = _camera_from_file(path, c, where, key)
            opencv_files[name] = str(path.parent / c[key])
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
                cam = Camera(name, int(w), int(h), *vals, dist, lens_model=c["lens_model"])
            except ValueError as exc:
                raise InputError(path, str(exc), field=where + "distortion") from None
        folded = cam.folded_fraction()
        if folded < 1.0:
            raise InputError(path, f"distortion {[float(x) for x in cam.distortion]} folds the image: the distorted "
                                   f"radius stops growing {100 * folded:.0f} % of the way to the image's corner",
                             field=where + "distortion",
                             expected="coefficients of a real lens (the image maps one to one onto the rays)",
                             hint="A coefficient typed with a wrong exponent or decimal point? Compare with the "
                                  "calibration's own output")
        if c["sensor"] is not None:
            cam = dataclasses.replace(cam, sensor=_sensor(path, c["sensor"], where + "sensor"))
        if c["serial"] is not None:
            cam = dataclasses.replace(cam, serial=c["serial"])
        if c["model_sigma_px"] is not None:
            cam = dataclasses.replace(cam, model_sigma_px=float(c["model_sigma_px"]))
        cams.append(cam)
        T.append(rigid_transform(path, c["T_rig_cam"], where + "T_rig_cam", orthonormalised))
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


def _camera_from_file(path: Path, c: dict, where: str, key: str) -> Camera:
    """A camera entry's intrinsics from the calibration file it names, of any format ``rigval import rig`` reads
    (``opencv_file`` is the older name of ``calibration_file``)."""
    target = path.parent / c[key]
    try:
        inside = target.resolve().is_relative_to(path.parent.resolve())
    except (RuntimeError, OSError):
        inside = False
    if not inside:
        raise InputError(path, f"names {c[key]!r}, which is outside the rig file's folder", field=where + key,
                         expected="a calibration file beside the rig file (or in a folder below it)",
                         hint="Copy the calibration file next to the rig file; nothing outside is read")
    if not target.is_file():
        raise InputError(path, f"names {c[key]!r}, which is not a file beside the rig file", field=where + key)
    try:
        read = read_calibration(target)
    except InputError as exc:
        raise InputError(exc.path, exc.problem, line=exc.line, field=exc.field, expected=exc.expected,
                         hint=f"named by {path.name}, field '{where}{key}'" + (f". {exc.hint}" if exc.hint else "")) from None
    want = str(c["calibration_camera"] or c["name"])
    if len(read.cameras) == 1 and c["calibration_camera"] is None:
        return dataclasses.replace(read.cameras[0], name=str(c["name"]))
    found = [cam for cam in read.cameras if cam.name == want]
    if not found:
        raise InputError(path, f"{c[key]} holds no camera {want!r} (it holds {[x.name for x in read.cameras]})",
                         field=where + ("calibration_camera" if c["calibration_camera"] else "name"),
                         expected="the name of one of its cameras in calibration_camera")
    return dataclasses.replace(found[0], name=str(c["name"]))


def _sensor(path, raw, where: str) -> dict:
    """A camera's ``sensor`` mapping (the names of spot extraction's sensor settings), checked."""
    given = check_mapping(path, raw, SENSOR_FIELDS, where + ".")
    return {k: (int(v) if k == "bit_depth" else float(v)) for k, v in given.items() if k in raw and v is not None}


#: What reading a rig file notes in its metadata (rotations rounded to orthonormal, OpenCV files read): not keys
#: of the file, so never written back.
READ_NOTES = ("orthonormalised", "opencv_files")


def rig_to_dict(rig: Rig) -> dict:
    """A rig as the mapping its file holds (:func:`write_rig`): format version 1 where a version-1 reader
    reads it, 2 for a fisheye lens or an import's source.

    Parameters
    ----------
    rig : Rig

    Returns
    -------
    dict
    """
    cams = []
    for cam, T in zip(rig.cameras, rig.T_rig_cam):
        cams.append({
            "name": cam.name,
            **({"serial": cam.serial} if cam.serial else {}),
            "image_size": [cam.width, cam.height],
            "intrinsics": {"fx": float(cam.fx), "fy": float(cam.fy), "cx": float(cam.cx), "cy": float(cam.cy)},
            **({"lens_model": cam.lens_model} if cam.lens_model != "radtan" else {}),
            "distortion": [float(x) for x in cam.distortion],
            "T_rig_cam": [[float(x) for x in row] for row in T],
            **({"sensor": dict(cam.sensor)} if cam.sensor else {}),
            **({"model_sigma_px": cam.model_sigma_px} if cam.model_sigma_px is not None else {}),
        })
    # a file a version-1 reader reads is written as version 1: only a fisheye lens or an import's source needs 2
    version = 2 if any(c.lens_model != "radtan" for c in rig.cameras) or rig.metadata.get("source") else 1
    out = {"format": RIG_FORMAT, "format_version": version, "serial": rig.serial or None,
           "calibration_id": rig.calibration_id}
    out.update({k: v for k, v in rig.metadata.items() if k not in out and k not in READ_NOTES})
    out["cameras"] = cams
    return out


def write_rig(path, rig: Rig, overwrite: bool = False) -> None:
    """Write a rig file (atomically), with a header that states its conventions.

    Parameters
    ----------
    path : the file.
    rig : Rig
    overwrite : bool, replace an existing file.
    """
    with atomic_write(path, overwrite=overwrite, encoding="utf-8") as fh:
        fh.write("# rigval rig calibration: lengths in mm, pixels with (0, 0) at the centre of the\n"
                 "# top-left pixel, distortion in OpenCV order (k1, k2, p1, p2, k3[, k4, k5, k6]; a fisheye's\n"
                 "# lens_model equidistant: k1..k4, as cv2.fisheye),\n"
                 "# T_rig_cam maps camera coordinates into the rig frame.\n")
        yaml.safe_dump(rig_to_dict(rig), fh, sort_keys=False, default_flow_style=None, width=120)
