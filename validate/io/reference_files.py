"""Reference instrument exports (laser tracker points, 6-DOF probe poses) as CSV.

The suite's own column names are below; an export with other names is read with a
``mapping`` from the suite's name to the export's name, and ``length_unit`` ('mm',
'm' or 'in') converts lengths to mm. For example a tracker export
``Point,Time,X [m],Y [m],Z [m]`` is read with
``mapping={"station": "Point", "time_s": "Time", "x_mm": "X [m]", "y_mm": "Y [m]", "z_mm": "Z [m]"}``
and ``length_unit="m"``.
"""

from __future__ import annotations

import pandas as pd

from .errors import InputError, atomic_write
from .tables import Column, check_table
from .units import length_scale

REFERENCE_POINT_COLUMNS = [
    Column("station", "str", description="station or point name"),
    Column("time_s", required=False, unit="s", description="measurement time (streams)"),
    Column("x_mm", unit="mm", description="SMR centre X, tracker frame"),
    Column("y_mm", unit="mm", description="SMR centre Y, tracker frame"),
    Column("z_mm", unit="mm", description="SMR centre Z, tracker frame"),
]
LENGTH_UNITS = ("mm", "m", "in")


def read_reference_points(path, mapping: dict | None = None, length_unit: str = "mm") -> pd.DataFrame:
    """Laser-tracker points in the suite's columns (mm).

    Parameters
    ----------
    path : the CSV file.
    mapping : dict, optional, the suite's column name -> the file's.
    length_unit : str, the file's length unit (:data:`LENGTH_UNITS`).

    Returns
    -------
    pandas.DataFrame, :data:`REFERENCE_POINT_COLUMNS` present in the file, coordinates in mm.

    Raises
    ------
    InputError
        For a missing or unreadable file, a mapped column not in it, or a bad cell (its line).
    """
    scale = length_scale(path, length_unit, LENGTH_UNITS, "length_unit")
    try:
        raw = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True)
    except FileNotFoundError:
        raise InputError(path, "file not found") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise InputError(path, f"not a readable CSV table ({exc})") from None
    raw.columns = [str(c).strip() for c in raw.columns]
    if mapping:
        missing = [v for v in mapping.values() if v not in raw.columns]
        if missing:
            raise InputError(path, f"column '{missing[0]}' named in the column mapping is not in the file",
                             line=1, expected=f"one of {list(raw.columns)}")
        raw = raw.rename(columns={v: k for k, v in mapping.items()})
    df = check_table(raw.replace("", None), path, REFERENCE_POINT_COLUMNS)
    for c in ("x_mm", "y_mm", "z_mm"):
        df[c] = df[c] * scale
    return df


def write_reference_points(path, df: pd.DataFrame, overwrite: bool = False) -> None:
    """Write laser-tracker points as the suite reads them (atomically).

    Parameters
    ----------
    path : the CSV file.
    df : pandas.DataFrame, with columns of :data:`REFERENCE_POINT_COLUMNS` (mm).
    overwrite : bool, replace an existing file.
    """
    cols = [c.name for c in REFERENCE_POINT_COLUMNS if c.name in df.columns]
    with atomic_write(path, overwrite=overwrite, newline="") as fh:
        df[cols].to_csv(fh, index=False, float_format="%.6f")


ENCODER_COLUMNS = [
    Column("time_s", unit="s", description="reading time, on the rig's clock"),
    Column("angle_deg", unit="deg", description="table angle"),
]


def read_encoder(path) -> pd.DataFrame:
    """A rotary-table encoder stream (time_s, angle_deg).

    Parameters
    ----------
    path : the CSV file.

    Returns
    -------
    pandas.DataFrame, columns ``time_s`` (s, on the rig's clock) and ``angle_deg``.

    Raises
    ------
    InputError
        For a bad cell or times that are not increasing seconds (their line).
    """
    import numpy as np
    from .pose_streams import check_times
    from .tables import read_table
    df = read_table(path, ENCODER_COLUMNS)
    check_times(path, df["time_s"].to_numpy(float), np.arange(len(df)) + 2)
    return df
