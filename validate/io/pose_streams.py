"""Pose and time streams as their instruments' software writes them, checked for what conversions get wrong.

=========  ================================================================================================
format     what is read
=========  ================================================================================================
``rigval`` the suite's pose CSV (``frame, time_s, x_mm .. qw``; docs/formats.md)
``motive`` OptiTrack Motive CSV export (Format Version 1.2x): the first line's ``Length Units``, ``Rotation
           Type`` (Quaternion) and ``Export Frame Rate``; one ``Rigid Body`` by its name; frames where the
           body was not tracked (empty cells) are left out and counted
``vicon``  Vicon CSV export of objects (``Objects``, the rate, the object's name, ``Frame, Sub Frame, RX, RY,
           RZ, TX, TY, TZ``, the units row); the rotation's convention is not in the file: ``euler`` must be
           given (``helical``: a rotation vector; or SciPy's sequence, ``xyz`` extrinsic, ``XYZ`` intrinsic)
``tum``    TUM RGB-D ground truth (``timestamp tx ty tz qx qy qz qw``, seconds, metres, ``#`` comments)
``euroc``  EuRoC / ASL ground truth (``#timestamp [ns], p_RS_R_x [m] .. q_RS_w [], q_RS_x .. q_RS_z``)
``kitti``  KITTI odometry poses (12 numbers a line, a 3 x 4 matrix row by row, metres); no times: ``rate_hz``
           or a ``times`` file (one time in s a line) is required
=========  ================================================================================================

Every stream is checked at the door (:func:`check_stream`): no missing or non-finite value; times strictly
increasing (refused by line); times that are nanoseconds, microseconds or milliseconds where seconds are
expected (from the spacing, at most 2 s between samples, an hour for a stream of station poses, and the
stated rate); positions that are metres in mm columns (a stream whose every
coordinate is within :data:`METRE_LIKE_MM` of the origin, in a work volume of metres: state ``unit: mm`` if the
rig truly never leaves it); unit quaternions within :data:`QUATERNION_NORM_TOLERANCE`.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from ..geometry.transforms import matrix_to_quaternion
from .errors import InputError
from .point_files import POSE_COLUMNS, QUATERNION_NORM_TOLERANCE
from .tables import read_table
from .units import length_scale

POSE_FORMATS = ("rigval", "motive", "vicon", "tum", "euroc", "kitti")
MAX_STREAM_INTERVAL_S = 2.0       # a reference stream's samples further apart (median) are not seconds
MAX_STATION_INTERVAL_S = 3600.0   # ... unless it holds one pose per still station (minutes apart)
METRE_LIKE_MM = 20.0              # every coordinate within this of the origin: metres written as mm
TIME_UNITS = (("ms", 1e3), ("us", 1e6), ("ns", 1e9))


def _text(path: Path) -> str:
    if not path.is_file():
        raise InputError(path, "file not found")
    try:
        return path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(path, f"is not UTF-8 text (byte {exc.start})", expected="a text export") from None


def _numbers(path, rows, lines, what) -> np.ndarray:
    """(n, k) floats of the text cells ``rows``; a cell that is not a number refused by its line."""
    out = np.empty((len(rows), len(rows[0]) if rows else 0))
    for i, row in enumerate(rows):
        try:
            out[i] = [float(x) for x in row]
        except ValueError:
            raise InputError(path, f"{row!r} are not numbers", line=lines[i], field=what) from None
    return out


# --- the checks every stream passes ------------------------------------------------------------------------

def check_times(path, t: np.ndarray, lines, rate_hz: float | None = None, field: str = "time_s",
                max_interval_s: float = MAX_STREAM_INTERVAL_S) -> None:
    """Times (s) strictly increasing and plausibly in seconds (samples at most ``max_interval_s`` apart, median;
    at the stated rate): an error names the line.

    Parameters
    ----------
    path : the file, for the error.
    t : (n,) array, the times, s.
    lines : (n,) the file line of each sample.
    rate_hz : float, optional, the rate the file states.
    field : str, the times' column, for the error.
    max_interval_s : float, s, the largest median spacing taken for seconds.

    Raises
    ------
    InputError
        For a time that is not finite or not after the one before (its line), or times whose spacing says
        they are not seconds.
    """
    t = np.asarray(t, float)
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise InputError(path, "time is missing or not a finite number", line=lines[bad[0]], field=field)
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        i = int(back[0]) + 1
        what = "repeats" if t[i] == t[i - 1] else "goes backwards"
        raise InputError(path, f"time {what}: {t[i]!r} after {t[i - 1]!r}", line=lines[i], field=field,
                         expected="times strictly increasing (sort the export by time; remove repeated rows)")
    if t.size < 3:
        return
    dt = float(np.median(np.diff(t)))
    stated = f" (the stated rate is {rate_hz:g} Hz)" if rate_hz else ""
    implausible = dt > max_interval_s or (rate_hz and not 0.5 < dt * rate_hz < 2.0)
    if implausible:
        guess = next((u for u, f in TIME_UNITS if (rate_hz and 0.5 < dt / f * rate_hz < 2.0)
                      or (not rate_hz and 1e-4 <= dt / f <= 1.0)), None)
        raise InputError(path, f"samples are {dt:.6g} apart (median of {t.size - 1}){stated}", line=lines[1],
                         field=field, expected="times in seconds",
                         hint=f"Times in {guess}? Divide them by {dict(TIME_UNITS)[guess]:g} (or name the "
                              "format that writes them)" if guess else "Check the time column's unit")


def check_positions(path, p_mm: np.ndarray, lines, unit_stated: bool) -> None:
    """Positions finite, and not metres read as mm (every coordinate within :data:`METRE_LIKE_MM` of the
    origin) unless the file states its unit.

    Parameters
    ----------
    path : the file, for the error.
    p_mm : (n, 3) array, mm.
    lines : (n,) the file line of each sample.
    unit_stated : bool, whether the file (or the user) stated the length unit.

    Raises
    ------
    InputError
        Naming the line of the first non-finite position, or saying the positions look like metres.
    """
    bad = np.flatnonzero(~np.all(np.isfinite(p_mm), axis=1))
    if bad.size:
        raise InputError(path, "a position is missing or not a finite number", line=lines[bad[0]], field="x_mm..z_mm")
    if not unit_stated and p_mm.size and np.abs(p_mm).max() < METRE_LIKE_MM:
        raise InputError(path, f"every position is within {METRE_LIKE_MM:g} mm of the origin (the largest "
                               f"coordinate is {np.abs(p_mm).max():.6g})", line=lines[0], field="x_mm..z_mm",
                         expected="positions in mm of a rig in a work volume of metres",
                         hint="Positions in metres? Give unit: m (or --unit m); if the rig truly stays that "
                              "close to the origin, give unit: mm")


def check_quaternions(path, q: np.ndarray, lines) -> np.ndarray:
    """The unit quaternions ``q`` (n, 4) normalised (the written decimals' rounding removed).

    Parameters
    ----------
    path : the file, for the error.
    q : (n, 4) array, (x, y, z, w).
    lines : (n,) the file line of each sample.

    Returns
    -------
    (n, 4) array, of unit norm.

    Raises
    ------
    InputError
        For a quaternion not finite or whose norm is off 1 by more than :data:`QUATERNION_NORM_TOLERANCE`.
    """
    n = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(~(np.abs(n - 1.0) <= QUATERNION_NORM_TOLERANCE))
    if bad.size:
        raise InputError(path, f"quaternion has norm {n[bad[0]]:.8g}", line=lines[bad[0]], field="quaternion",
                         expected=f"a unit quaternion (norm 1 within {QUATERNION_NORM_TOLERANCE:g})")
    return q / n[:, None]


def check_stream(path, t, p_mm, q_xyzw, lines, rate_hz=None, unit_stated=False, stations=False) -> pd.DataFrame:
    """The checks of the module's docstring (``stations``: one pose per still station, which may be minutes
    apart).

    Parameters
    ----------
    path : the file, for the errors.
    t : (n,) array, s.
    p_mm : (n, 3) array, mm.
    q_xyzw : (n, 4) array.
    lines : (n,) the file line of each sample.
    rate_hz : float, optional, the stated rate.
    unit_stated : bool, whether the length unit was stated.
    stations : bool, one pose per still station.

    Returns
    -------
    pandas.DataFrame, the stream in the suite's pose columns (``frame, time_s, x_mm .. z_mm, qx .. qw``).
    """
    lines = np.asarray(lines, int)
    if len(t) == 0:
        raise InputError(path, "holds no pose", expected="one pose per line")
    check_times(path, t, lines, rate_hz, max_interval_s=MAX_STATION_INTERVAL_S if stations else MAX_STREAM_INTERVAL_S)
    check_positions(path, np.asarray(p_mm, float), lines, unit_stated)
    q = check_quaternions(path, np.asarray(q_xyzw, float), lines)
    return pd.DataFrame({"frame": np.arange(len(t)), "time_s": np.asarray(t, float),
                         "x_mm": p_mm[:, 0], "y_mm": p_mm[:, 1], "z_mm": p_mm[:, 2],
                         "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3]})


# --- the formats -------------------------------------------------------------------------------------------

def _unit(path, unit, default):
    return length_scale(path, unit or default)


def _rigval(path, unit=None, **_):
    df = read_table(path, POSE_COLUMNS)
    lines = np.arange(len(df)) + 2
    p = df[["x_mm", "y_mm", "z_mm"]].to_numpy(float) * _unit(path, unit, "mm")
    return df["time_s"].to_numpy(float), p, df[["qx", "qy", "qz", "qw"]].to_numpy(float), lines, [], None


_MOTIVE_UNITS = {"Millimeters": 1.0, "Centimeters": 10.0, "Meters": 1000.0}


def _motive(path, body=None, unit=None, **_):
    rows = list(csv.reader(io.StringIO(_text(path))))
    if not rows or rows[0][:1] != ["Format Version"]:
        raise InputError(path, "is not a Motive CSV export (its first line does not start with 'Format Version')",
                         line=1, expected="the CSV Motive exports with its header")
    head = dict(zip(rows[0][0::2], rows[0][1::2]))
    try:
        axis_row = next(i for i, r in enumerate(rows) if r[:1] == ["Frame"])
    except StopIteration:
        raise InputError(path, "has no 'Frame, Time (Seconds), ...' row", expected="a Motive CSV export") from None
    header = [r for r in rows[1:axis_row] if any(c.strip() for c in r)]
    if len(header) < 3:
        raise InputError(path, "has not the type, name and measurement rows above its 'Frame' row", line=axis_row + 1)
    types, names, measure, axes = header[0], header[1], header[-1], rows[axis_row]
    width = len(axes)
    col = lambda r, j: r[j].strip() if j < len(r) else ""
    bodies = sorted({col(names, j) for j in range(2, width) if col(types, j) == "Rigid Body"})
    if not bodies:
        raise InputError(path, "holds no rigid body", line=2, expected="a Motive export of rigid bodies")
    if body is None:
        if len(bodies) > 1:
            raise InputError(path, f"holds {len(bodies)} rigid bodies {bodies}", field="body",
                             expected="the name of one", hint="Give body: NAME (--body NAME)")
        body = bodies[0]
    if body not in bodies:
        raise InputError(path, f"holds no rigid body {body!r}", field="body", expected=f"one of {bodies}")
    rot_type = head.get("Rotation Type", "Quaternion")
    if rot_type != "Quaternion":
        raise InputError(path, f"its rotations are {rot_type!r} angles", line=1, field="Rotation Type",
                         expected="Quaternion", hint="Export the take again with Rotation Type Quaternion")
    length = head.get("Length Units")
    if length not in _MOTIVE_UNITS:
        raise InputError(path, f"length units {length!r}", line=1, field="Length Units",
                         expected=f"one of {list(_MOTIVE_UNITS)}")
    pick = {}
    for j in range(2, width):
        if col(types, j) == "Rigid Body" and col(names, j) == body and col(measure, j) in ("Rotation", "Position"):
            pick[(col(measure, j), col(axes, j))] = j
    need = [("Rotation", a) for a in "XYZW"] + [("Position", a) for a in "XYZ"]
    missing = [f"{m} {a}" for m, a in need if (m, a) not in pick]
    if missing:
        raise InputError(path, f"rigid body {body!r} has no {missing[0]} column", line=axis_row + 1)
    data = [(i + 1, r) for i, r in enumerate(rows[axis_row + 1:], start=axis_row) if any(c.strip() for c in r)]
    cells = [(line, [col(r, 1)] + [col(r, pick[k]) for k in need]) for line, r in data]
    full = [(line, c) for line, c in cells if all(c)]
    notes = [f"rigid body {body!r} of {bodies}; {head.get('Export Frame Rate', '?')} Hz export, lengths in {length}"]
    if len(full) < len(cells):
        notes.append(f"{len(cells) - len(full)} of {len(cells)} frames without the body (not tracked), left out")
    if not full:
        raise InputError(path, f"rigid body {body!r} is tracked in no frame", field="body")
    v = _numbers(path, [c for _, c in full], [line for line, _ in full], "Time, Rotation, Position")
    scale = _MOTIVE_UNITS[length]
    try:
        rate = float(head.get("Export Frame Rate", "nan"))
    except ValueError:
        rate = None
    return v[:, 0], v[:, 5:8] * scale, v[:, 1:5], [line for line, _ in full], notes, rate if rate and rate > 0 else None


def _vicon(path, body=None, euler=None, **_):
    text = _text(path)
    lines = text.splitlines()
    if not lines or lines[0].strip().strip(",") not in ("Objects", "Segments"):
        raise InputError(path, "is not a Vicon CSV export (its first line is not 'Objects')", line=1)
    if not euler:
        raise InputError(path, "is a Vicon export: its RX, RY, RZ convention is not in the file", field="euler",
                         expected="euler: helical (a rotation vector) or a SciPy sequence (xyz extrinsic, XYZ "
                                  "intrinsic), as the export was set", hint="Give euler: ... (--euler ...)")
    rows = list(csv.reader(io.StringIO(text)))
    try:
        rate = float(rows[1][0])
    except (IndexError, ValueError):
        raise InputError(path, "has no frame rate on its second line", line=2) from None
    objects = [c.strip() for c in rows[2]]
    named = [(j, c) for j, c in enumerate(objects) if c]
    short = {c.split(":")[0]: j for j, c in named}
    if body is None and len(named) == 1:
        start = named[0][0]
    elif body in {c for _, c in named} or body in short:
        start = dict((c, j) for j, c in named).get(body, short.get(body))
    else:
        raise InputError(path, f"holds no object {body!r}" if body else f"holds {len(named)} objects", field="body",
                         expected=f"one of {[c for _, c in named]}")
    names = [c.strip() for c in rows[3]]
    units = [c.strip() for c in rows[4]]
    want = ["RX", "RY", "RZ", "TX", "TY", "TZ"]
    cols = {}
    for j in range(start, min(start + 6, len(names))):
        cols[names[j]] = j
    if any(w not in cols for w in want) or "Frame" not in names:
        raise InputError(path, "has not the columns Frame, RX, RY, RZ, TX, TY, TZ for the object", line=4)
    ang = {"deg": True, "rad": False}.get(units[cols["RX"]])
    length = {"mm": 1.0, "m": 1000.0}.get(units[cols["TX"]])
    if ang is None or length is None:
        raise InputError(path, f"units {units[cols['RX']]!r}, {units[cols['TX']]!r}", line=5,
                         expected="deg or rad, and mm or m")
    data = [(i + 1, r) for i, r in enumerate(rows[5:], start=5) if any(c.strip() for c in r)]
    full = [(line, [r[names.index("Frame")]] + [r[cols[w]] for w in want]) for line, r in data
            if all(r[cols[w]].strip() for w in want)]
    notes = [f"object {objects[start]!r}, {rate:g} Hz, rotation as {euler}"]
    if len(full) < len(data):
        notes.append(f"{len(data) - len(full)} of {len(data)} frames without the object, left out")
    if not full:
        raise InputError(path, "the object is tracked in no frame", field="body")
    v = _numbers(path, [c for _, c in full], [line for line, _ in full], "Frame, RX..TZ")
    r = v[:, 1:4]
    try:
        rot = (Rotation.from_rotvec(np.radians(r) if ang else r) if euler == "helical"
               else Rotation.from_euler(euler, r, degrees=ang))
    except ValueError as exc:
        raise InputError(path, f"rotation convention {euler!r}: {exc}", field="euler") from None
    t = (v[:, 0] - v[0, 0]) / rate
    return t, v[:, 4:7] * length, rot.as_quat(), [line for line, _ in full], notes, rate


def _whitespace(path, width_ok, comment="#"):
    rows, lines = [], []
    for i, raw in enumerate(_text(path).splitlines(), start=1):
        s = raw.split(comment, 1)[0].strip() if comment else raw.strip()
        if not s:
            continue
        cells = s.replace(",", " ").split()
        if len(cells) not in width_ok:
            raise InputError(path, f"has {len(cells)} values", line=i,
                             expected=" or ".join(map(str, width_ok)) + " values a line")
        rows.append(cells)
        lines.append(i)
    if not rows:
        raise InputError(path, "holds no pose", expected="one pose per line")
    return rows, lines


def _tum(path, unit=None, **_):
    rows, lines = _whitespace(path, (8,))
    v = _numbers(path, rows, lines, "timestamp tx ty tz qx qy qz qw")
    return v[:, 0], v[:, 1:4] * _unit(path, unit, "m"), v[:, 4:8], lines, ["TUM: seconds, metres"], None


def _euroc(path, unit=None, **_):
    rows, lines = _whitespace(path, tuple(range(8, 18)))
    v = _numbers(path, [r[:8] for r in rows], lines, "timestamp, p_RS_R, q_RS")
    q = v[:, [5, 6, 7, 4]]                                 # q_w first in the file
    return v[:, 0] / 1e9, v[:, 1:4] * _unit(path, unit, "m"), q, lines, ["EuRoC: ns, metres, q_w first"], None


def _kitti(path, unit=None, rate_hz=None, times=None, **_):
    rows, lines = _whitespace(path, (12,), comment=None)
    v = _numbers(path, rows, lines, "3 x 4 pose")
    if times is not None:
        trows, tlines = _whitespace(Path(times), (1,), comment=None)
        t = _numbers(Path(times), trows, tlines, "time")[:, 0]
        if len(t) != len(v):
            raise InputError(times, f"holds {len(t)} times for {len(v)} poses of {Path(path).name}",
                             expected="one time a pose")
        note = f"times from {Path(times).name}"
    elif rate_hz:
        t = np.arange(len(v)) / float(rate_hz)
        note = f"times from the rate, {rate_hz:g} Hz"
    else:
        raise InputError(path, "is a KITTI pose file: it has no times", field="rate_hz",
                         expected="the stream's rate or a times file", hint="Give rate_hz: ... or times: FILE")
    M = v.reshape(-1, 3, 4)
    dev = np.abs(np.einsum("nji,njk->nik", M[:, :, :3], M[:, :, :3]) - np.eye(3)).max(axis=(1, 2))
    bad = np.flatnonzero(dev > 1e-4)
    if bad.size:
        raise InputError(path, f"its rotation is not orthonormal (|R'R - I| = {dev[bad[0]]:.2g})", line=lines[bad[0]])
    q = matrix_to_quaternion(M[:, :, :3])
    return t, M[:, :, 3] * _unit(path, unit, "m"), q, lines, [f"KITTI: metres; {note}"], rate_hz


_READERS = {"rigval": _rigval, "motive": _motive, "vicon": _vicon, "tum": _tum, "euroc": _euroc, "kitti": _kitti}


def read_pose_stream(path, format: str = "rigval", *, body=None, rate_hz=None, times=None, euler=None,
                     unit=None, stations: bool = False) -> tuple[pd.DataFrame, list]:
    """A pose stream of any :data:`POSE_FORMATS`, checked (:func:`check_stream`), in the suite's pose columns.

    Parameters
    ----------
    path : the export; format : its format; body : the rigid body or object (Motive, Vicon); rate_hz : the
    stream's rate (KITTI; checked against the times otherwise); times : a times file (KITTI); euler : the
    rotation convention (Vicon); unit : the positions' unit where the file does not state it ('mm', 'm',
    'cm', 'in'; a stated unit also skips the metres-in-mm check); stations : one pose per still station (its
    samples may be up to :data:`MAX_STATION_INTERVAL_S` apart).

    Returns
    -------
    poses : DataFrame of ``frame, time_s (s), x_mm, y_mm, z_mm (mm), qx, qy, qz, qw`` (T_world_body, the
        instrument's world frame); notes : what was read and left out, one line each.
    """
    path = Path(path)
    if format not in _READERS:
        raise InputError(path, f"pose format {format!r} is not known", field="format",
                         expected=f"one of {list(POSE_FORMATS)}")
    t, p, q, lines, notes, file_rate = _READERS[format](path, body=body, rate_hz=rate_hz, times=times,
                                                         euler=euler, unit=unit)
    stated_unit = unit is not None or format == "motive" or format == "vicon"
    return check_stream(path, t, p, q, lines, rate_hz or file_rate, stated_unit, stations), notes
