"""What ``session.yaml`` may hold, field by field (docs/formats.md prints these tables), and the checks of
its stations, dates and sections, each refusal naming the file, the field and what was expected."""

from __future__ import annotations

from pathlib import Path

from .errors import InputError
from .schema import Field, check_mapping

SESSION_FORMAT = "rigval-session"
SESSION_FORMAT_VERSION = 1
DEFAULT_FILES = {"rig": "rig.yaml", "control_field": "control_field.csv", "detections": "detections.csv",
                 "images": "images", "frames": "frames.csv", "ground_truth": "ground_truth"}
_TEXT = Field("any", nullable=True)
_U = dict(kind="float", lo=0.0, nullable=True)
PRIOR_MAX_DEG = 30.0     # widest tolerances of a prior pose: the search it bounds stays small
PRIOR_MAX_MM = 2000.0


PRIOR_POSE_FIELDS = {
    **{k: Field("float", unit="mm", nullable=True, doc="the rig's position in the world frame")
       for k in ("x_mm", "y_mm", "z_mm")},
    **{k: Field("float", lo=-1.0, hi=1.0, nullable=True, doc="its orientation, a unit quaternion")
       for k in ("qx", "qy", "qz", "qw")},
    "tolerance_deg": Field("float", 5.0, lo=0.0, lo_open=True, hi=PRIOR_MAX_DEG, unit="deg",
                           doc="how far the rig may be turned from it; wider is no prior: leave prior_pose out"),
    "tolerance_mm": Field("float", 100.0, lo=0.0, lo_open=True, hi=PRIOR_MAX_MM, unit="mm",
                          doc="how far the rig may be from it; wider is no prior: leave prior_pose out")}


SMR_NEST_FIELDS = {
    "lever_arm_rig_mm": Field("list_of_float", length=3, unit="mm", doc="the SMR centre in the rig frame"),
    "u_mm": Field(**_U, unit="mm", doc="standard uncertainty per coordinate"),
    "covariance_mm2": Field("list", nullable=True, unit="mm^2", doc="3 x 3, instead of u_mm"),
    "method": Field("any", nullable=True, doc="how the nest was calibrated")}


PROBE_MOUNT_FIELDS = {
    "T_rig_probe": Field("list", nullable=True, unit="mm", doc="4 x 4 rig_from_probe transform"),
    "method": Field("any", nullable=True, doc="how the mounting was calibrated"),
    "u_rotation_deg": Field(**_U, unit="deg", doc="standard uncertainty per axis"),
    "u_position_mm": Field(**_U, unit="mm", doc="standard uncertainty per axis")}


INSTRUMENT_FIELDS = {
    **{k: _TEXT for k in ("role", "maker", "model", "serial", "certificate", "due_date", "calibration_date",
                          "calibrated_by", "calibration_accreditation", "traceability", "uncertainty", "file")},
    "ranging_mpe_um": Field("list_of_float", length=2, lo=0.0, nullable=True, doc="[A um, B um/m]: A + B L"),
    "transverse_mpe_um": Field("list_of_float", length=2, lo=0.0, nullable=True, doc="[A um, B um/m]: A + B L"),
    "certificate_u_mm": Field("float", lo=0.0, lo_open=True, unit="mm", nullable=True,
                              doc="a certificate's standard uncertainty per coordinate, instead of the MPEs"),
    "u_position_mm": Field(**_U, unit="mm", doc="a probe's standard uncertainty per axis"),
    "u_rotation_deg": Field(**_U, unit="deg", doc="a probe's standard uncertainty per axis"),
    "mpe_deg": Field("float", lo=0.0, lo_open=True, unit="deg", nullable=True, doc="an encoder's MPE")}


FILES_FIELDS = {k: Field("str", nullable=True, doc=f"default {v}") for k, v in DEFAULT_FILES.items()}


IMAGES_FIELDS = {
    "bag": Field("str", required=True, doc="a ROS 1 .bag file or ROS 2 bag folder (sqlite3, mcap) inside the session"),
    "topics": Field("mapping", required=True, doc="camera -> its sensor_msgs/Image or CompressedImage topic"),
    "tolerance_s": Field("float", 0.002, lo=0.0, lo_open=True, hi=1.0, unit="s",
                         doc="the cameras' stamps of one frame lie within it of the frame's first")}


REFERENCE_FIELDS = {
    "file": Field("str", required=True, doc="the export, inside the session folder"),
    "format": Field("str", "rigval", choices=("rigval", "motive", "vicon", "tum", "euroc", "kitti", "points",
                                              "spatial-analyzer"),
                    doc="pose streams: rigval, motive, vicon, tum, euroc, kitti; points: rigval, points, "
                        "spatial-analyzer (docs/formats.md)"),
    "body": Field("name", nullable=True, doc="the rigid body or object of a Motive or Vicon export"),
    "rate_hz": Field("float", lo=0.0, lo_open=True, nullable=True, unit="Hz", doc="the stream's rate (KITTI)"),
    "times": Field("str", nullable=True, doc="a times file beside it (KITTI)"),
    "euler": Field("str", nullable=True, doc="a Vicon export's rotation convention: helical, xyz, XYZ, ..."),
    "unit": Field("str", nullable=True, choices=("mm", "m", "cm", "in"), doc="the length unit where the file "
                                                                           "states none"),
    "columns": Field("list", nullable=True, doc="points: the columns by position, e.g. [name, x, y, z]"),
    "delimiter": Field("str", nullable=True, doc="points: the delimiter (default: found)"),
    "header": Field("bool", nullable=True, doc="points: the file has a header line (default: found)"),
    "mapping": Field("mapping", nullable=True, doc="rigval points: the suite's column -> the file's column")}


SESSION_FIELDS = {
    "format": Field("str", required=True, choices=(SESSION_FORMAT,), doc="the folder's format"),
    "format_version": Field("int", required=True, choices=(1,), doc="the format's version"),
    "files": Field("mapping", nullable=True, doc="file names other than the defaults (below)"),
    "allow_files_outside": Field("bool", False, doc="read files from outside the session folder"),
    "session_id": Field("name", nullable=True, doc="the session's identifier"),
    "rig_serial": Field("name", nullable=True, doc="the serial of the rig measured: the rig file's"),
    **{k: Field("any", nullable=True, doc=d) for k, d in (
        ("site", "where it was captured"), ("operator", "who captured it"), ("customer", "for whom"),
        ("date", "the date of capture (ISO)"), ("description", "free text"),
        ("synthetic", "what the simulator made it from (synthetic sessions)"),
        ("motion", "the motion simulated (synthetic sessions)"))},
    "instruments": Field("list", nullable=True, doc="the reference instruments (below)"),
    "environment": Field("mapping", nullable=True, doc="e.g. temperature_C, humidity_percent"),
    "prior_pose": Field("mapping", nullable=True, doc="a pose near the rig's (below)"),
    "stations": Field("list", nullable=True, doc="the still stations (below)"),
    "smr_nest": Field("mapping", nullable=True, doc="the SMR nest's calibration (distance protocol)"),
    "probe_mount": Field("mapping", nullable=True, doc="the 6-DOF probe's mounting (static relative pose)"),
    "angular_velocity_deg_s": Field("float", nullable=True, unit="deg/s", doc="a rotary table's rate"),
    "references": Field("mapping", nullable=True, doc="name -> an instrument's export as its tool writes it (below)"),
    "images": Field("mapping", nullable=True, doc="the images in a ROS bag instead of images/ (below)")}


DATE_KEYS = {"due_date", "calibration_date"}


STATION_FIELDS = {"station": Field("name", required=True, doc="the station's name, e.g. A1"),
                  "first_frame": Field("int", required=True, lo=0, doc="its first frame"),
                  "last_frame": Field("int", required=True, lo=0, doc="its last frame"),
                  "prior_pose": Field("mapping", None, nullable=True, doc="a pose near the station's")}


# session.yaml's declared sections, as the docs print them: (fields, the key prefix)
SESSION_SECTIONS = ((SESSION_FIELDS, ""), (PRIOR_POSE_FIELDS, "prior_pose."), (STATION_FIELDS, "stations[]."),
                    (INSTRUMENT_FIELDS, "instruments[]."), (SMR_NEST_FIELDS, "smr_nest."),
                    (PROBE_MOUNT_FIELDS, "probe_mount."), (FILES_FIELDS, "files."), (REFERENCE_FIELDS, "references.*."),
                    (IMAGES_FIELDS, "images."))


def _check_station(meta_path: Path, entry: dict, i: int) -> None:
    st = check_mapping(meta_path, entry, STATION_FIELDS, f"stations[{i}].")
    if st["last_frame"] < st["first_frame"]:
        raise InputError(meta_path, f"last_frame {st['last_frame']} is before first_frame {st['first_frame']}",
                         field=f"stations[{i}].last_frame", expected="first_frame <= last_frame")


def _check_date(meta_path: Path, value, field: str) -> None:
    """A date in session.yaml: a YAML date or an ISO text that is one (2026-13-45 is not)."""
    import datetime as dt
    if isinstance(value, (dt.date, dt.datetime)):
        return
    from .dates import parse_when
    try:
        parse_when(str(value), meta_path)
    except InputError:
        raise InputError(meta_path, f"{value!r} is not a date", field=field,
                         expected="an ISO date, e.g. 2027-01-15") from None


def _check_metadata(meta_path: Path, meta: dict) -> None:
    """Every key of session.yaml and of its structured entries is declared and its value of its declared
    type and range (a misspelling is named, with "Did you mean"); dates are dates."""
    check_mapping(meta_path, meta, SESSION_FIELDS)
    if meta.get("date") is not None:
        _check_date(meta_path, meta["date"], "date")
    for key, fields in (("prior_pose", PRIOR_POSE_FIELDS), ("smr_nest", SMR_NEST_FIELDS),
                        ("probe_mount", PROBE_MOUNT_FIELDS), ("files", FILES_FIELDS), ("images", IMAGES_FIELDS)):
        if meta.get(key) is not None:
            check_mapping(meta_path, meta[key], fields, f"{key}.")
    for name, entry in (meta.get("references") or {}).items():
        check_mapping(meta_path, entry, REFERENCE_FIELDS, f"references.{str(name)[:60]}.")
    for key, fields in (("stations", STATION_FIELDS), ("instruments", INSTRUMENT_FIELDS)):
        for i, entry in enumerate(meta.get(key) or []):
            if not isinstance(entry, dict):
                raise InputError(meta_path, "must be a mapping", field=f"{key}[{i}]",
                                 expected=f"keys from {sorted(fields)}")
            if key == "stations":
                _check_station(meta_path, entry, i)
                if entry.get("prior_pose") is not None:
                    check_mapping(meta_path, entry["prior_pose"], PRIOR_POSE_FIELDS, f"stations[{i}].prior_pose.")
            else:
                check_mapping(meta_path, entry, fields, f"{key}[{i}].")
                for k in DATE_KEYS & set(entry):
                    if entry[k] is not None:
                        _check_date(meta_path, entry[k], f"instruments[{i}].{k}")
