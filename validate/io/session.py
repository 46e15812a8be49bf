"""The session folder: what a capture (real or synthetic) leaves on disk.

::

    session.yaml              metadata (format: rigval-session, format_version: 1)
    rig.yaml                  rig calibration (rigval.io.rig_file)
    control_field.csv         LED control field
    detections.csv            spot detections (optional when images are given)
    images/<camera>/<frame>.png   8- or 16-bit single-channel frames (optional; or .tif, or one
                              multi-page TIFF stack per camera, images/<camera>.tif: rigval.io.images)
    frames.csv                frame, time_s of the image frames (with images)
    reference/<name>.csv      reference instrument exports (laser_tracker.csv: station, x_mm, y_mm, z_mm;
                              <name>_poses.csv: a pose stream in the pose format, e.g. a 6-DOF probe;
                              <name>_encoder.csv: time_s, angle_deg of a rotary table)
    ground_truth/             synthetic sessions only: poses.csv, detections.csv, rig.yaml, control_field.csv,
                              truth.yaml (true lever arm, instrument placement)

File names inside ``session.yaml``'s ``files`` mapping override the defaults. What ``session.yaml`` may hold,
and its checks, are in :mod:`.session_metadata`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import yaml

from ..geometry.rig import ControlField, Rig
from .errors import InputError, atomic_folder
from .images import ImageSequence, frame_file, read_frame_images
from .point_files import (check_frame_times, read_control_field, read_detections, read_poses,
                          write_control_field, write_detections, write_poses)
from .rig_file import load_yaml, read_rig, write_rig
from .schema import check_mapping
# the metadata's fields and checks, where the suite and its users import them from
from .session_metadata import (DEFAULT_FILES, IMAGES_FIELDS, INSTRUMENT_FIELDS, PRIOR_MAX_DEG,  # noqa: F401
                               PRIOR_MAX_MM, PRIOR_POSE_FIELDS, PROBE_MOUNT_FIELDS, REFERENCE_FIELDS,
                               SESSION_FIELDS, SESSION_FORMAT, SESSION_FORMAT_VERSION, SESSION_SECTIONS,
                               SMR_NEST_FIELDS, STATION_FIELDS, _check_metadata)
from .tables import Column, read_table

FRAME_COLUMNS = [Column("frame", "int", description="frame number"),
                 Column("time_s", unit="s", description="exposure mid-time")]
PRIOR_POSE_KEYS, STATION_KEYS = set(PRIOR_POSE_FIELDS), {"station", "first_frame", "last_frame", "prior_pose"}
SMR_NEST_KEYS, PROBE_MOUNT_KEYS, INSTRUMENT_KEYS = set(SMR_NEST_FIELDS), set(PROBE_MOUNT_FIELDS), set(INSTRUMENT_FIELDS)


@dataclass
class GroundTruth:
    """What a synthetic session knows and a real one cannot: the true poses and geometry."""

    poses: pd.DataFrame                       # rigval.io.point_files.POSE_COLUMNS
    detections: pd.DataFrame | None = None    # detections with true_u_px, true_v_px, true_led_id
    rig: Rig | None = None                    # true rig (differs from the session's when errors injected)
    control_field: ControlField | None = None
    extra: dict = field(default_factory=dict)  # e.g. true lever arm, reference instrument placement
    detections_path: Path | None = None       # the true detections' file, left on disk when streamed


@dataclass
class Session:
    """A capture in memory. ``images`` maps (frame, camera name) to a 2-D array."""

    metadata: dict
    rig: Rig
    control_field: ControlField
    detections: pd.DataFrame | None = None
    frames: pd.DataFrame | None = None
    images: dict = field(default_factory=dict)
    ground_truth: GroundTruth | None = None
    path: Path | None = None
    references: dict = field(default_factory=dict)   # name -> DataFrame of reference/<name>.csv
    files_read: dict = field(default_factory=dict)   # what was read: label -> Path (provenance hashes these)
    image_sequence: object = None                    # rigval.io.images.ImageSequence of images/ (read lazily)
    derived: dict = field(default_factory=dict)      # what was computed from the files (e.g. detections)


def read_prior(p, where, field: str = "prior_pose"):
    """``(T_world_rig or None, tolerance_deg, tolerance_mm)`` of a ``prior_pose`` mapping
    ``{x_mm, y_mm, z_mm, qx, qy, qz, qw, tolerance_mm, tolerance_deg}`` (None or empty: no prior;
    tolerances default to 5 deg and 100 mm). ``where`` and ``field`` name it in errors.

    Parameters
    ----------
    p : dict or None, the mapping read.
    where : the file, for the error.
    field : str, the mapping's name.

    Returns
    -------
    T_world_rig : (4, 4) array (mm) or None.
    tolerance_deg, tolerance_mm : float.
    """
    from ..geometry.transforms import make_transform, quaternion_to_matrix
    p = p or {}
    if not isinstance(p, dict):
        raise InputError(where, "must be a mapping", field=field, expected=f"keys from {sorted(PRIOR_POSE_KEYS)}")
    tolerances = []
    for key, default, most in (("tolerance_deg", 5.0, PRIOR_MAX_DEG), ("tolerance_mm", 100.0, PRIOR_MAX_MM)):
        try:
            value = float(p.get(key, default))
        except (TypeError, ValueError):
            value = np.nan
        if not (np.isfinite(value) and value > 0):
            raise InputError(where, f"{key} {p.get(key)!r} is not a positive number", field=f"{field}.{key}",
                             expected="a positive number (deg or mm)")
        if value > most:       # the search around a prior grows with its tolerance; beyond, it is no prior
            raise InputError(where, f"{key} {value:g} is wider than a prior can narrow the search", field=f"{field}.{key}",
                             expected=f"at most {most:g} {key.rsplit('_', 1)[1]}",
                             hint="Leave prior_pose out: the rig is then found from the control field alone")
        tolerances.append(value)
    if not set(p) - {"tolerance_deg", "tolerance_mm"}:
        return None, tolerances[0], tolerances[1]
    try:
        q = np.array([float(p[k]) for k in ("qx", "qy", "qz", "qw")])
        t = np.array([float(p[k]) for k in ("x_mm", "y_mm", "z_mm")])
    except (KeyError, TypeError, ValueError):
        raise InputError(where, "incomplete or not numeric", field=field,
                         expected="x_mm, y_mm, z_mm, qx, qy, qz, qw") from None
    if not np.all(np.isfinite(np.r_[q, t])) or abs(np.linalg.norm(q) - 1.0) > 1e-3:
        raise InputError(where, "quaternion is not of unit length", field=field,
                         expected="a unit quaternion (qx, qy, qz, qw)")
    return make_transform(quaternion_to_matrix(q), t), tolerances[0], tolerances[1]


def prior_pose(session: Session):
    """The coarse prior ``T_world_rig`` of ``session.yaml``'s ``prior_pose`` (or None); see :func:`read_prior`.

    Parameters
    ----------
    session : Session

    Returns
    -------
    (4, 4) array (mm) or None.
    """
    return read_prior(session.metadata.get("prior_pose"), (session.path or Path(".")) / "session.yaml")[0]


def prior_tolerance(session: Session) -> tuple[float, float]:
    """``(tolerance_deg, tolerance_mm)`` of ``session.yaml``'s ``prior_pose``: how far the rig may
    be from the prior (the tracker's first acquisition searches that far). Defaults 5 deg, 100 mm.

    Parameters
    ----------
    session : Session

    Returns
    -------
    tolerance_deg, tolerance_mm : float.
    """
    return read_prior(session.metadata.get("prior_pose"), (session.path or Path(".")) / "session.yaml")[1:]


def segments(session: Session) -> list[dict]:
    """The parts of a session that are acquired each on its own: its stations (``stations`` in
    session.yaml, a still rig at each), else the whole session.

    Each: ``{"segment": name, "first_frame", "last_frame", "prior": T_world_rig or None, "tolerance_deg",
    "tolerance_mm"}``; a station's own ``prior_pose`` wins over the session's. Frame ranges are read
    as whole numbers here; :func:`rigval.protocols.builtin.distance.check_stations` checks them further.

    Parameters
    ----------
    session : Session

    Returns
    -------
    list of dict, in the order of the file.
    """
    where = (session.path or Path(".")) / "session.yaml"
    default = read_prior(session.metadata.get("prior_pose"), where)
    stations = session.metadata.get("stations")
    if not stations:
        return [{"segment": "session", "first_frame": None, "last_frame": None, "prior": default[0],
                 "tolerance_deg": default[1], "tolerance_mm": default[2]}]
    out = []
    for i, st in enumerate(stations):
        try:
            first, last = int(st["first_frame"]), int(st["last_frame"])
        except (KeyError, TypeError, ValueError):
            raise InputError(where, "incomplete or not whole frame numbers", field=f"stations[{i}]",
                             expected="station, first_frame, last_frame") from None
        own = read_prior(st.get("prior_pose"), where, f"stations[{i}].prior_pose") if st.get("prior_pose") \
            else default
        out.append({"segment": str(st.get("station", i)), "first_frame": first, "last_frame": last,
                    "prior": own[0], "tolerance_deg": own[1], "tolerance_mm": own[2]})
    return out


def write_image(path, img: np.ndarray) -> None:
    """Write one image file (its folder made where needed), by OpenCV.

    Parameters
    ----------
    path : the file; its suffix chooses the format (PNG for a session).
    img : (H, W) uint8 or uint16 array.

    Raises
    ------
    OSError
        When OpenCV cannot write it.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"could not write {path}")


def read_session(folder, load_images: bool = True, load_detections: bool = True) -> Session:
    """Read a session folder; every problem is an :class:`InputError` naming its file.

    ``load_images=False`` leaves the images on disk (``session.image_sequence`` reads them frame by
    frame); ``load_detections=False`` leaves the detection file on disk for a streamed reader
    (``session.files_read["detections"]`` names it), and the ground truth's beside it
    (``session.ground_truth.detections_path``).

    Parameters
    ----------
    folder : the session folder (its ``session.yaml``).
    load_images : bool
    load_detections : bool

    Returns
    -------
    Session
    """
    folder = Path(folder)
    meta_path = folder / "session.yaml"
    if not folder.is_dir():
        raise InputError(folder, "session folder not found")
    meta = load_yaml(meta_path)
    if meta.get("format") != SESSION_FORMAT:
        raise InputError(meta_path, f"format is {meta.get('format')!r}", field="format",
                         expected=f"'{SESSION_FORMAT}'")
    if type(meta.get("format_version")) is not int or meta.get("format_version") not in (1,):
        raise InputError(meta_path, f"format_version {meta.get('format_version')!r} is not known",
                         field="format_version", expected="1")
    _check_metadata(meta_path, meta)
    files = _session_files(folder, meta_path, meta)
    read = {"session.yaml": meta_path}
    rig = read_rig(files["rig"])
    field_ = read_control_field(files["control_field"])
    read.update(rig=files["rig"], control_field=files["control_field"])
    for cam, p in (rig.metadata.get("opencv_files") or {}).items():
        read[f"rig: {cam}'s OpenCV file"] = _inside(folder, meta_path, meta, Path(p), f"rig.yaml, camera {cam}")
    _check_rig_serial(meta_path, meta, rig)
    det_path = files["detections"]
    detections = read_detections(det_path, rig, field_) if det_path.is_file() and load_detections else None
    if det_path.is_file():
        read["detections"] = det_path
    frames = None
    images = {}
    sequence = None
    img_root = files["images"]
    if meta.get("images") is not None:
        from .bags import BagSequence
        spec = check_mapping(meta_path, meta["images"], IMAGES_FIELDS, "images.")
        bag = _inside(folder, meta_path, meta, folder / spec["bag"], "images.bag")
        sequence = BagSequence(bag, spec["topics"], rig.names, [(c.width, c.height) for c in rig.cameras],
                               spec["tolerance_s"])
        frames = sequence.frames
        if load_images:
            for frame, _, where in sequence.tasks():
                for k, img in read_frame_images(where).items():
                    images[(frame, rig.names[k])] = img
    elif img_root.is_dir():
        frames = read_table(files["frames"], FRAME_COLUMNS)
        f = frames["frame"].to_numpy()
        twice = np.flatnonzero(np.diff(f) == 0)
        if twice.size:
            raise InputError(files["frames"], f"frame {f[twice[0]]} is listed twice", line=int(twice[0]) + 3,
                             field="frame", expected="one row per frame")
        check_frame_times(files["frames"], f, frames["time_s"].to_numpy(dtype=float))
        read["frames"] = files["frames"]
        sequence = ImageSequence(img_root, frames, rig.names, [(c.width, c.height) for c in rig.cameras])
        if load_images:
            for frame, _, where in sequence.tasks():
                for k, img in read_frame_images(where).items():
                    images[(frame, rig.names[k])] = img
    if "detections" not in read and sequence is None:
        raise InputError(folder, "the session has neither a detections file nor images",
                         expected=f"{files['detections']} or an {files['images']}/ folder")
    references, notes = _references(folder, meta_path, meta, read)
    gt = None
    gt_root = files["ground_truth"]
    if (gt_root / "poses.csv").is_file():
        gt_det, gt_det_path = None, gt_root / "detections.csv"
        if gt_det_path.is_file() and load_detections:      # else streamed beside the detections
            gt_det = pd.read_csv(gt_det_path, dtype={"led_id": str, "true_led_id": str})
        gt = GroundTruth(read_poses(gt_root / "poses.csv"), gt_det,
                         read_rig(gt_root / "rig.yaml") if (gt_root / "rig.yaml").is_file() else None,
                         read_control_field(gt_root / "control_field.csv")
                         if (gt_root / "control_field.csv").is_file() else None,
                         load_yaml(gt_root / "truth.yaml") if (gt_root / "truth.yaml").is_file() else {},
                         gt_det_path if gt_det_path.is_file() else None)
    session = Session(meta, rig, field_, detections, frames, images, gt, folder, references, read, sequence)
    if any(notes.values()):
        session.derived["references"] = {k: v for k, v in notes.items() if v}
    return session


def _references(folder: Path, meta_path: Path, meta: dict, read: dict) -> tuple[dict, dict]:
    """The reference streams and exports: ``reference/<name>.csv`` in the suite's formats (``<name>_poses``,
    ``<name>_encoder``, else points) and those session.yaml's ``references`` names with their format. Returns
    ({name: DataFrame}, {name: notes of reading it})."""
    from .point_exports import POINT_FORMATS, read_point_export
    from .pose_streams import POSE_FORMATS, read_pose_stream
    from .reference_files import read_encoder
    entries = {}
    ref_root = folder / "reference"
    if ref_root.is_dir():
        for p in sorted(ref_root.glob("*.csv")):
            entries[p.stem] = (p, {"format": "rigval"}, f"reference/{p.name}")
    for name, entry in (meta.get("references") or {}).items():
        name = str(name)
        if name in entries:
            raise InputError(meta_path, f"reference {name!r} is named here and is also {entries[name][2]}",
                             field=f"references.{name}", expected="one file per reference")
        entry = check_mapping(meta_path, entry, REFERENCE_FIELDS, f"references.{name}.")
        entries[name] = (folder / entry["file"], entry, f"references.{name}.file")
    references, notes = {}, {}
    for name, (p, entry, what) in entries.items():
        _inside(folder, meta_path, meta, p, what)
        fmt = entry["format"]
        kind = "encoder" if name.endswith("_encoder") else "poses" if name.endswith("_poses") or (
            fmt in POSE_FORMATS and fmt not in POINT_FORMATS) else "points"
        allowed = POSE_FORMATS if kind == "poses" else POINT_FORMATS if kind == "points" else ("rigval",)
        if fmt not in allowed:
            raise InputError(meta_path, f"format {fmt!r} is not one of a {kind} reference's", field=f"references.{name}.format",
                             expected=f"one of {list(allowed)}")
        if kind == "poses":
            times = entry.get("times")
            if times is not None:
                times = _inside(folder, meta_path, meta, folder / times, f"references.{name}.times")
                read[f"references.{name}.times"] = times
            references[name], notes[name] = read_pose_stream(
                p, fmt, body=entry.get("body"), rate_hz=entry.get("rate_hz"), times=times, euler=entry.get("euler"),
                unit=entry.get("unit"), stations="station" in name)
        elif kind == "encoder":
            references[name], notes[name] = read_encoder(p), []
        else:
            references[name], notes[name] = read_point_export(
                p, fmt, columns=entry.get("columns"), delimiter=entry.get("delimiter"), header=entry.get("header"),
                unit=entry.get("unit") or "mm", mapping=entry.get("mapping"))
        read[what if what.startswith("reference/") else f"reference {name}: {p.name}"] = p
    return references, notes


def _inside(folder: Path, meta_path: Path, meta: dict, p: Path, what: str) -> Path:
    """``p``, when it (a link: its target) is inside the session folder or session.yaml allows files
    outside; an :class:`InputError` naming ``what`` otherwise."""
    try:
        target = p.resolve()
    except (RuntimeError, OSError):          # Python < 3.13 raises RuntimeError for a symlink loop
        raise InputError(p, "is a symbolic link that loops (it points to itself, directly or not)",
                         field=what, expected="a file, or a link to one") from None
    if meta.get("allow_files_outside", False) is not True and not target.is_relative_to(folder.resolve()):
        raise InputError(meta_path, f"{what} is read from {target}, outside the session folder", field=what,
                         expected="a file inside the session folder",
                         hint="Set 'allow_files_outside: true' in session.yaml to read it anyway; the "
                              "provenance records the file that was read")
    return p


def _check_rig_serial(meta_path: Path, meta: dict, rig) -> None:
    """session.yaml's ``rig_serial``, where stated, is the rig file's (a session measured with another
    rig's calibration gives that rig's verdicts)."""
    stated = meta.get("rig_serial")
    if stated not in (None, "") and rig.serial and str(stated) != rig.serial:
        raise InputError(meta_path, f"rig_serial {str(stated)!r} is not the rig file's serial {rig.serial!r}",
                         field="rig_serial", expected="the serial of the rig whose calibration the session uses",
                         hint="Check that rig.yaml is the calibration of the rig that was measured")


def _session_files(folder: Path, meta_path: Path, meta: dict) -> dict:
    """The session's files (defaults overridden by ``files``), refused outside the session folder unless
    ``allow_files_outside: true`` says so."""
    files = dict(DEFAULT_FILES)
    files.update(meta.get("files") or {})
    outside_ok = meta.get("allow_files_outside", False)
    if not isinstance(outside_ok, bool):
        raise InputError(meta_path, f"{outside_ok!r} is not true or false", field="allow_files_outside")
    out = {}
    for key, name in files.items():
        if not isinstance(name, str) or not name.strip():
            raise InputError(meta_path, f"{name!r} is not a file name", field=f"files.{key}",
                             expected="a path relative to the session folder")
        out[key] = _inside(folder, meta_path, meta, folder / name, f"files.{key}")
    return out


def write_session(folder, session: Session, overwrite: bool = False) -> Path:
    """Write a session folder atomically (built in a temporary folder, then renamed).

    Parameters
    ----------
    folder : the session folder.
    session : Session
    overwrite : bool, replace an existing folder (else it is kept: ``FileExistsError``).

    Returns
    -------
    Path, the folder.
    """
    folder = Path(folder)
    with atomic_folder(folder, overwrite=overwrite) as tmp:
        meta = {"format": SESSION_FORMAT, "format_version": SESSION_FORMAT_VERSION}
        meta.update({k: v for k, v in session.metadata.items() if k not in meta})
        meta["files"] = dict(DEFAULT_FILES)
        with open(tmp / "session.yaml", "w", encoding="utf-8") as fh:
            yaml.safe_dump(meta, fh, sort_keys=False)
        write_rig(tmp / "rig.yaml", session.rig)
        write_control_field(tmp / "control_field.csv", session.control_field)
        if session.detections is not None:
            write_detections(tmp / "detections.csv", session.detections)
        if session.images:
            for (fr, cam), img in session.images.items():
                write_image(frame_file(tmp / "images", cam, fr), img)
            session.frames.to_csv(tmp / "frames.csv", index=False, float_format="%.6f")
        if session.references:
            from .reference_files import write_reference_points
            for name, df in session.references.items():
                if name.endswith("_poses") or name.endswith("_encoder"):
                    (tmp / "reference").mkdir(exist_ok=True)
                    df.to_csv(tmp / "reference" / f"{name}.csv", index=False, float_format="%.9g")
                else:
                    write_reference_points(tmp / "reference" / f"{name}.csv", df)
        gt = session.ground_truth
        if gt is not None:
            g = tmp / "ground_truth"
            g.mkdir()
            write_poses(g / "poses.csv", gt.poses)
            if gt.detections is not None:
                gt.detections.to_csv(g / "detections.csv", index=False, float_format="%.6f")
            if gt.rig is not None:
                write_rig(g / "rig.yaml", gt.rig)
            if gt.control_field is not None:
                write_control_field(g / "control_field.csv", gt.control_field)
            if gt.extra:
                with open(g / "truth.yaml", "w", encoding="utf-8") as fh:
                    yaml.safe_dump(gt.extra, fh, sort_keys=False)
    return folder
