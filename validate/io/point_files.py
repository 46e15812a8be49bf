"""CSV formats of the session: LED control field, spot detections, poses.

Column lists here are the single definition of each format; ``docs/formats.md``
is written from them.
"""

from __future__ import annotations


import numpy as np
import pandas as pd

from ..geometry.rig import ControlField, Rig
from ..geometry.transforms import POSE_PARAMETERS, make_transform, matrix_to_quaternion, quaternion_to_matrix
from .errors import InputError, atomic_write
from .tables import row_line, Column, iter_table, read_table

CONTROL_FIELD_COLUMNS = [
    Column("led_id", "str", description="unique LED identifier"),
    Column("x_mm", unit="mm", description="world X"),
    Column("y_mm", unit="mm", description="world Y"),
    Column("z_mm", unit="mm", description="world Z"),
    Column("sigma_mm", required=False, unit="mm",
           description="standard uncertainty of each coordinate (or give sigma_x_mm, sigma_y_mm, sigma_z_mm)"),
    Column("sigma_x_mm", required=False, unit="mm", description="standard uncertainty of X"),
    Column("sigma_y_mm", required=False, unit="mm", description="standard uncertainty of Y"),
    Column("sigma_z_mm", required=False, unit="mm", description="standard uncertainty of Z"),
    Column("nx", required=False, description="the LED's emission direction, world X (give nx, ny, nz for every LED "
                                            "or leave them out): an LED facing away from a camera is not expected "
                                            "in its image"),
    Column("ny", required=False, description="emission direction, world Y"),
    Column("nz", required=False, description="emission direction, world Z"),
]
NORMAL_COLUMNS = ("nx", "ny", "nz")

#: LED coordinates farther than this from the site origin (10 km) are typing errors.
MAX_COORDINATE_MM = 1e7
MIN_FIELD_EXTENT_MM = 100.0    # a field smaller than this is no work site's (coordinates in metres?)
#: The largest frame number accepted (a camera at 1 kHz for 11 days); larger ones are typing errors.
MAX_FRAME = 1_000_000_000
MAX_FRAME_INTERVAL_S = 10.0  # consecutive frames further apart (median) are times in ms, not s

DETECTION_COLUMNS = [
    Column("frame", "int", description="frame number, increasing"),
    Column("time_s", unit="s", description="exposure mid-time"),
    Column("camera", "str", description="camera name as in the rig file"),
    Column("u_px", unit="px", description="spot centre, column (0 = centre of the first pixel)"),
    Column("v_px", unit="px", description="spot centre, row"),
    Column("led_id", "str", required=False, description="LED id when the spot is labelled"),
    Column("intensity", required=False, unit="DN", description="background-removed integrated intensity"),
    Column("area_px", required=False, unit="px", description="spot area"),
    Column("sigma_u_px", required=False, unit="px", positive=True, complete=True,
           description="standard uncertainty of `u_px` (`rigval detect`: from the spot fit)"),
    Column("sigma_v_px", required=False, unit="px", positive=True, complete=True,
           description="standard uncertainty of `v_px`"),
    Column("flags", "int", required=False,
           description="informational spot flags (512: a few clipped pixels, left out of the fit)"),
]

POSE_COLUMNS = [
    Column("frame", "int", description="frame number"),
    Column("time_s", unit="s", description="time"),
    Column("x_mm", unit="mm", description="rig origin in the world, X"),
    Column("y_mm", unit="mm", description="rig origin in the world, Y"),
    Column("z_mm", unit="mm", description="rig origin in the world, Z"),
    Column("qx", description="rotation R_world_rig as a unit quaternion, x"),
    Column("qy", description="quaternion y"),
    Column("qz", description="quaternion z"),
    Column("qw", description="quaternion w (scalar)"),
]
# One pose row for every pose table the suite writes (resection, tracking, references): the columns
# above, then what a table adds (status, ...), the standard uncertainties and the upper triangle of the
# covariance in the order of POSE_PARAMETERS (deg, mm).
POSE_ROW = [c.name for c in POSE_COLUMNS]
POSE_STD_COLUMNS = [f"std_{p}" for p in POSE_PARAMETERS]
POSE_COV_COLUMNS = [f"cov_{i}{j}" for i in range(6) for j in range(i, 6)]
POSE_COV_INDEX = np.triu_indices(6)            # (rows, cols) of POSE_COV_COLUMNS in a (6, 6) covariance


def pose_fields(T_world_rig: np.ndarray | None) -> dict:
    """``x_mm .. qw`` of one pose row (NaN for a pose that was not solved).

    Parameters
    ----------
    T_world_rig : (4, 4) array (mm) or None.

    Returns
    -------
    dict, column -> float: the position, mm, and the unit quaternion (x, y, z, w).
    """
    if T_world_rig is None:
        return {k: np.nan for k in POSE_ROW[2:]}
    q = matrix_to_quaternion(T_world_rig[:3, :3])
    t = T_world_rig[:3, 3]
    return {"x_mm": t[0], "y_mm": t[1], "z_mm": t[2], "qx": q[0], "qy": q[1], "qz": q[2], "qw": q[3]}


def uncertainty_fields(std: np.ndarray) -> dict:
    """``std_*`` of one pose row from a pose's std (6,).

    Parameters
    ----------
    std : (6,) array, the standard deviations in the order of :data:`POSE_STD_COLUMNS` (deg, then mm).

    Returns
    -------
    dict, column -> float.
    """
    return dict(zip(POSE_STD_COLUMNS, np.asarray(std, dtype=float).tolist()))


def read_control_field(path) -> ControlField:
    """Read a control-field file: each LED's id, position and standard uncertainty (mm), optionally its
    emission direction.

    Parameters
    ----------
    path : the CSV file.

    Returns
    -------
    ControlField, world frame, mm.

    Raises
    ------
    InputError
        For a repeated id, missing or negative uncertainties, no LEDs, implausible coordinates or extent, or
        emission directions missing or zero (naming the line and column).
    """
    df = read_table(path, CONTROL_FIELD_COLUMNS)
    ids = df["led_id"].to_numpy()
    seen = {}
    for i, k in enumerate(ids):
        if k in seen:
            raise InputError(path, f"LED id {k!r} repeats line {seen[k]}", line=i + 2, field="led_id",
                             expected="unique LED ids")
        seen[k] = i + 2
    if "sigma_mm" in df:
        sigma = np.repeat(df["sigma_mm"].to_numpy()[:, None], 3, axis=1)
    elif all(c in df for c in ("sigma_x_mm", "sigma_y_mm", "sigma_z_mm")):
        sigma = df[["sigma_x_mm", "sigma_y_mm", "sigma_z_mm"]].to_numpy()
    else:
        raise InputError(path, "no uncertainty columns", line=1, field="sigma_mm",
                         expected="'sigma_mm' or all of 'sigma_x_mm', 'sigma_y_mm', 'sigma_z_mm'")
    cols = ["sigma_mm"] * 3 if "sigma_mm" in df else ["sigma_x_mm", "sigma_y_mm", "sigma_z_mm"]
    bad = np.isnan(sigma) | (sigma < 0)
    if bad.any():
        i, j = (int(k[0]) for k in np.nonzero(bad))
        raise InputError(path, "uncertainty missing or negative", line=i + 2, field=cols[j],
                         expected="a standard uncertainty >= 0 in mm")
    if not len(df):
        raise InputError(path, "holds no LEDs", expected="one row per LED: led_id, x_mm, y_mm, z_mm, sigma")
    xyz = df[["x_mm", "y_mm", "z_mm"]].to_numpy()
    far = np.abs(xyz) > MAX_COORDINATE_MM
    if far.any():
        i, j = (int(k[0]) for k in np.nonzero(far))
        raise InputError(path, f"coordinate {xyz[i, j]:g} mm is implausible", line=i + 2, field="xyz"[j] + "_mm",
                         expected=f"within +-{MAX_COORDINATE_MM:g} mm of the site origin")
    extent = float(np.ptp(xyz, axis=0).max()) if len(xyz) > 1 else np.inf
    if extent < MIN_FIELD_EXTENT_MM:
        raise InputError(path, f"the LEDs span only {extent:.4g} mm", field="x_mm, y_mm, z_mm",
                         expected=f"a field around a work site, at least {MIN_FIELD_EXTENT_MM:g} mm across, in mm",
                         hint="Coordinates in metres? control_field.csv is in mm: multiply them by 1000")
    normals = _normals(path, df)
    return ControlField(ids, xyz, sigma, normals=normals,
                        metadata={"source": str(path)})


def _normals(path, df: pd.DataFrame) -> np.ndarray | None:
    """The LEDs' emission directions (N, 3), normalised, or None where the file gives none."""
    given = [c for c in NORMAL_COLUMNS if c in df]
    if not given:
        return None
    if len(given) < 3:
        raise InputError(path, f"gives {', '.join(given)} but not {', '.join(c for c in NORMAL_COLUMNS if c not in df)}",
                         line=1, field=", ".join(NORMAL_COLUMNS),
                         expected="all three of nx, ny, nz (an LED's emission direction) or none of them")
    n = df[list(NORMAL_COLUMNS)].to_numpy(float)
    length = np.linalg.norm(n, axis=1)
    bad = np.flatnonzero(~np.isfinite(length) | (length < 1e-6))
    if bad.size:
        raise InputError(path, "an LED's emission direction is missing or zero", line=int(bad[0]) + 2, field="nx, ny, nz",
                         expected="a direction (nx, ny, nz) for every LED, e.g. 0, 1, 0 for an LED facing +Y")
    return n / length[:, None]


def write_control_field(path, field: ControlField, overwrite: bool = False) -> None:
    """Write a control-field file as :func:`read_control_field` reads it (atomically).

    Parameters
    ----------
    path : the CSV file.
    field : ControlField
    overwrite : bool, replace an existing file.
    """
    df = pd.DataFrame({"led_id": field.ids, "x_mm": field.xyz[:, 0], "y_mm": field.xyz[:, 1],
                       "z_mm": field.xyz[:, 2], "sigma_x_mm": field.sigma[:, 0],
                       "sigma_y_mm": field.sigma[:, 1], "sigma_z_mm": field.sigma[:, 2]})
    if field.normals is not None:
        df[list(NORMAL_COLUMNS)] = field.normals
    with atomic_write(path, overwrite=overwrite, newline="") as fh:
        df.to_csv(fh, index=False, float_format="%.6f")


def check_frame_times(path, f: np.ndarray, t: np.ndarray, first_line: int = 2) -> None:
    """Frame numbers ``f`` and times ``t`` (s), one per row (several rows may share a frame), checked:
    sorted, one time per frame, times increasing, frame numbers advancing with the time, and a camera
    rate (consecutive frames at most :data:`MAX_FRAME_INTERVAL_S` apart, median) that is not times
    written in milliseconds. An error names the file and the line (``first_line`` is the first row's).

    Parameters
    ----------
    path : the file, for the error.
    f : (n,) int array, frame numbers.
    t : (n,) array, s.
    first_line : int, the file line of the first row.

    Raises
    ------
    InputError
    """
    big = np.flatnonzero((f < 0) | (f > MAX_FRAME))
    if big.size:
        raise InputError(path, f"frame number {f[big[0]]} is implausible", line=row_line(first_line, big[0]), field="frame",
                         expected=f"a frame number from 0 to {MAX_FRAME}")
    back = np.flatnonzero(np.diff(f) < 0)
    if back.size:
        raise InputError(path, f"frame {f[back[0] + 1]} follows frame {f[back[0]]}",
                         line=row_line(first_line, back[0] + 1), field="frame",
                         expected="rows sorted by frame (sort the file by frame)")
    new_frame = np.flatnonzero(np.diff(f) > 0) + 1           # first row of each later frame
    same = np.flatnonzero((np.diff(f) == 0) & (np.diff(t) != 0)) + 1
    if same.size:
        raise InputError(path, f"frame {f[same[0]]} has two times, {t[same[0] - 1]} and {t[same[0]]} s",
                         line=row_line(first_line, same[0]), field="time_s", expected="one time per frame")
    back_t = new_frame[t[new_frame] <= t[new_frame - 1]]
    if back_t.size:
        i = int(back_t[0])
        raise InputError(path, f"time goes backwards or stands still: frame {f[i]} at {t[i]} s after frame "
                         f"{f[i - 1]} at {t[i - 1]} s", line=row_line(first_line, i), field="time_s",
                         expected="times increasing with the frame number")
    if new_frame.size >= 3:                  # a frame number that jumps far ahead of its time (a typing error)
        starts = np.r_[0, new_frame]
        df_frames, dt = np.diff(f[starts]), np.diff(t[starts])
        rate = float(np.median(df_frames / dt))
        jump = np.flatnonzero((df_frames >= 3) & (np.abs(df_frames / (dt * rate) - 1.0) > 0.5))
        if jump.size:
            i = int(starts[jump[0] + 1])
            raise InputError(path, f"frame {f[i]} follows frame {f[starts[jump[0]]]}: the frame number jumps by "
                             f"{df_frames[jump[0]]} while time advances {dt[jump[0]]:.6g} s (the file's rate is "
                             f"{rate:.4g} frames/s)", line=row_line(first_line, i), field="frame",
                             expected="frame numbers that advance with the time")
    consecutive = new_frame[f[new_frame] - f[new_frame - 1] == 1]
    if consecutive.size >= 2:
        dt = float(np.median(t[consecutive] - t[consecutive - 1]))
        if dt > MAX_FRAME_INTERVAL_S:
            raise InputError(path, f"consecutive frames are {dt:.6g} s apart (median of {consecutive.size})",
                             line=row_line(first_line, int(consecutive[0])), field="time_s",
                             expected=f"times in seconds: a camera's frames at most {MAX_FRAME_INTERVAL_S:g} s "
                                      "apart",
                             hint="Times in milliseconds? time_s is in seconds: divide them by 1000")


def _check_detections(df: pd.DataFrame, path, rig: Rig | None, field: ControlField | None, first_line=2):
    """``df`` checked against the rig and field (an error names the line); an empty ``led_id`` (an
    unlabelled spot, as ``rigval detect`` writes it) becomes NaN."""
    if not len(df):
        raise InputError(path, "has no rows", line=2,
                         expected="one row per spot: frame, time_s, camera, u_px, v_px (see docs/formats.md)")
    if "led_id" in df:
        df["led_id"] = df["led_id"].replace("", np.nan)
    if rig is not None:
        known = set(rig.names)
        bad = ~df["camera"].isin(known).to_numpy()
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(path, f"unknown camera {df['camera'].iloc[i]!r}", line=row_line(first_line, i),
                             field="camera", expected=f"one of the rig's cameras {sorted(known)}")
    if field is not None and "led_id" in df:
        lab = df["led_id"].fillna("").astype(str)
        bad = (lab != "").to_numpy() & ~lab.isin(set(field.ids.tolist())).to_numpy()
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(path, f"LED id {lab.iloc[i]!r} is not in the control field", line=row_line(first_line, i),
                             field="led_id", expected="an id of the control field file, or empty")
    f = df["frame"].to_numpy()
    check_frame_times(path, f, df["time_s"].to_numpy(dtype=float), first_line)
    if rig is not None:
        cam_idx = df["camera"].map({n: i for i, n in enumerate(rig.names)}).to_numpy()
        w = np.array([c.width for c in rig.cameras], float)[cam_idx]
        h = np.array([c.height for c in rig.cameras], float)[cam_idx]
        for col, size in (("u_px", w), ("v_px", h)):
            x = df[col].to_numpy(dtype=float)
            off = np.flatnonzero((x < -0.5) | (x > size - 0.5))
            if off.size:
                i = int(off[0])
                raise InputError(path, f"spot at {col} = {x[i]:g} is outside camera {df['camera'].iloc[i]!r}'s "
                                 f"image", line=row_line(first_line, i), field=col,
                                 expected=f"-0.5 to {size[i] - 0.5:g} px (image size in the rig file)")
    key = ["frame", "camera", "led_id"] if "led_id" in df else None
    if key is not None:
        labelled = df["led_id"].notna().to_numpy()
        dup = np.flatnonzero(labelled & df.duplicated(key, keep="first").to_numpy())
        if dup.size:
            i = int(dup[0])
            raise InputError(path, f"LED {df['led_id'].iloc[i]!r} is observed twice by {df['camera'].iloc[i]!r} in "
                             f"frame {f[i]}", line=row_line(first_line, i), field="led_id",
                             expected="each LED at most once per camera and frame (a duplicated row or frame block?)")
    dup = np.flatnonzero(df.duplicated(["frame", "camera", "u_px", "v_px"], keep="first").to_numpy())
    if dup.size:
        i = int(dup[0])
        raise InputError(path, f"the same spot appears twice in frame {f[i]} of {df['camera'].iloc[i]!r}",
                         line=row_line(first_line, i), field="u_px", expected="each spot once (a duplicated row?)")
    return df


def read_detections(path, rig: Rig | None = None, field: ControlField | None = None) -> pd.DataFrame:
    """All detections as a DataFrame with the columns of :data:`DETECTION_COLUMNS`.

    Parameters
    ----------
    path : the CSV file.
    rig : Rig, optional: the cameras the rows may name (checked when given).
    field : ControlField, optional: the LEDs the labels may name (checked when given).

    Returns
    -------
    pandas.DataFrame, one row per spot, px.
    """
    df = read_table(path, DETECTION_COLUMNS)
    return _check_detections(df, path, rig, field, df.attrs.get("first_line", 2))


def iter_detection_frames(path, rig: Rig | None = None, field: ControlField | None = None,
                          chunksize: int = 50_000):
    """Yield ``(frame, time_s, DataFrame)`` one frame at a time, reading in chunks (bounded memory).

    Parameters
    ----------
    path, rig, field : as :func:`read_detections` takes them.
    chunksize : int, rows read at a time.

    Yields
    ------
    frame : int
    time_s : float, s.
    spots : pandas.DataFrame, the frame's rows.
    """
    pending, line = None, 2
    for chunk in iter_table(path, DETECTION_COLUMNS, chunksize):
        if pending is not None:            # the last frame of the chunk before: checked with what follows it
            chunk = pd.concat([pending, chunk])
        _check_detections(chunk, path, rig, field, first_line=line - (0 if pending is None else len(pending)))
        line += len(chunk) - (0 if pending is None else len(pending))
        frames = chunk["frame"].to_numpy()
        keep = frames == frames[-1]
        for fr, g in chunk[~keep].groupby("frame", sort=False):
            yield int(fr), float(g["time_s"].iloc[0]), g
        pending = chunk[keep]
    if pending is None:
        raise InputError(path, "has no rows", line=2,
                         expected="one row per spot: frame, time_s, camera, u_px, v_px (see docs/formats.md)")
    yield int(pending["frame"].iloc[0]), float(pending["time_s"].iloc[0]), pending


def write_detections(path, df: pd.DataFrame, overwrite: bool = False) -> None:
    """Write detections as :func:`read_detections` reads them (atomically).

    Parameters
    ----------
    path : the CSV file.
    df : pandas.DataFrame, with the columns of :data:`DETECTION_COLUMNS`.
    overwrite : bool, replace an existing file.
    """
    cols = [c.name for c in DETECTION_COLUMNS if c.name in df.columns]
    with atomic_write(path, overwrite=overwrite, newline="") as fh:
        df[cols].to_csv(fh, index=False, float_format="%.4f")


def poses_to_frame(frames, times, T_world_rig: np.ndarray) -> pd.DataFrame:
    """A pose table of poses.

    Parameters
    ----------
    frames : (n,) int, frame numbers.
    times : (n,) array, s.
    T_world_rig : (n, 4, 4) array, mm.

    Returns
    -------
    pandas.DataFrame, ``frame, time_s, x_mm, y_mm, z_mm, qx, qy, qz, qw``.
    """
    q = matrix_to_quaternion(T_world_rig[:, :3, :3])
    t = T_world_rig[:, :3, 3]
    return pd.DataFrame({"frame": np.asarray(frames, dtype=np.int64), "time_s": times, "x_mm": t[:, 0],
                         "y_mm": t[:, 1], "z_mm": t[:, 2], "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2],
                         "qw": q[:, 3]})


def frame_to_poses(df: pd.DataFrame) -> np.ndarray:
    """(n, 4, 4) ``T_world_rig`` from a pose table.

    Parameters
    ----------
    df : pandas.DataFrame, with ``x_mm, y_mm, z_mm, qx, qy, qz, qw``.

    Returns
    -------
    (n, 4, 4) array, mm.
    """
    R = quaternion_to_matrix(df[["qx", "qy", "qz", "qw"]].to_numpy(dtype=float))
    return make_transform(R, df[["x_mm", "y_mm", "z_mm"]].to_numpy(dtype=float))


QUATERNION_NORM_TOLERANCE = 1e-4


def read_poses(path) -> pd.DataFrame:
    """Read a pose file, its quaternions normalised (the written decimals' rounding removed).

    Parameters
    ----------
    path : the CSV file.

    Returns
    -------
    pandas.DataFrame, the columns of :data:`POSE_COLUMNS` present.

    Raises
    ------
    InputError
        For a bad cell or a quaternion whose norm is off 1 (naming its line).
    """
    df = read_table(path, POSE_COLUMNS)
    q = df[["qx", "qy", "qz", "qw"]].to_numpy(dtype=float)
    n = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(~(np.abs(n - 1.0) <= QUATERNION_NORM_TOLERANCE))
    if bad.size:
        raise InputError(path, f"quaternion has norm {n[bad[0]]:.8f}", line=int(bad[0]) + 2, field="qx..qw",
                         expected=f"a unit quaternion (norm 1 within {QUATERNION_NORM_TOLERANCE:g}, what "
                                  "4 written decimals give)")
    df[["qx", "qy", "qz", "qw"]] = q / n[:, None]          # the rounding of the written decimals removed
    return df


def write_poses(path, df: pd.DataFrame, overwrite: bool = False) -> None:
    """Write a pose table as :func:`read_poses` reads it (atomically).

    Parameters
    ----------
    path : the CSV file.
    df : pandas.DataFrame, with the columns of :data:`POSE_COLUMNS`.
    overwrite : bool, replace an existing file.
    """
    with atomic_write(path, overwrite=overwrite, newline="") as fh:
        df.to_csv(fh, index=False, float_format="%.9g")
