"""Point files of laser-tracker software as it writes them: the reference points of the distance protocol.

================== ==========================================================================================
format             what is read
================== ==========================================================================================
``rigval``         the suite's CSV (``station, [time_s,] x_mm, y_mm, z_mm``), or another header through a
                   column ``mapping`` (:func:`rigval.io.reference_files.read_reference_points`)
``points``         any delimited or whitespace text: ``columns`` chosen by position (``[name, x, y, z]``; ``-``
                   skips a column; ``[x, y, z]`` names the points P1, P2, ... and says so), a header or none
                   (``header``: true, false, or found: a first row whose coordinates are not numbers),
                   ``delimiter`` (default: found from the first row: ``;``, tab, ``,`` or whitespace);
                   trailing empty fields (``name;X;Y;Z;;;;``) ignored
``spatial-analyzer`` Spatial Analyzer's ``Group,Point,X,Y,Z`` (optionally with ``Collection`` first): a point is
                   named by its Point where that name is unique, else ``Group:Point`` for every point of a
                   repeated name (said so)
================== ==========================================================================================

Every format takes ``unit`` (mm, m or in) for its coordinates (default mm); names must be unique.
"""

from __future__ import annotations

import csv
import io
import re
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import InputError
from .reference_files import LENGTH_UNITS, read_reference_points
from .units import length_scale

POINT_FORMATS = ("rigval", "points", "spatial-analyzer")
COLUMN_NAMES = ("name", "x", "y", "z", "-")


def _rows(path: Path, delimiter: str | None):
    if not path.is_file():
        raise InputError(path, "file not found")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(path, f"is not UTF-8 text (byte {exc.start})", expected="a text export") from None
    lines = [(i, ln) for i, ln in enumerate(text.splitlines(), start=1) if ln.strip()]
    if not lines:
        raise InputError(path, "holds no point", expected="one point per line")
    if delimiter is None:
        first = lines[0][1]
        delimiter = next((d for d in (";", "\t", ",") if d in first), " ")
    if delimiter == " ":
        rows = [(i, ln.split()) for i, ln in lines]
    else:
        rows = [(i, next(csv.reader(io.StringIO(ln), delimiter=delimiter))) for i, ln in lines]
    return [(i, [c.strip() for c in r]) for i, r in rows], delimiter


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _table(path, names, xyz, lines, unit) -> pd.DataFrame:
    scale = length_scale(path, unit, LENGTH_UNITS)
    seen = {}
    for n, line in zip(names, lines):
        if n in seen:
            raise InputError(path, f"point name {n!r} is given twice (lines {seen[n]} and {line})", line=line,
                             field="name", expected="unique point names")
        seen[n] = line
    xyz = np.asarray(xyz, float) * scale
    return pd.DataFrame({"station": names, "x_mm": xyz[:, 0], "y_mm": xyz[:, 1], "z_mm": xyz[:, 2]})


def read_points_text(path, columns=("name", "x", "y", "z"), delimiter=None, header=None, unit="mm"):
    """The ``points`` format (module table): a text file of named points, one a line.

    Parameters
    ----------
    path : the file.
    columns : the file's columns in order: ``x``, ``y``, ``z`` and at most one ``name``, from
        :data:`COLUMN_NAMES` (the others are skipped).
    delimiter : str, optional (default: commas, or white space).
    header : bool, optional, whether a first line names the columns (default: when its coordinates are
        not numbers).
    unit : str, the coordinates' length unit.

    Returns
    -------
    points : pandas.DataFrame, ``station, x_mm, y_mm, z_mm``.
    notes : list of str, what was read and how.
    """
    path = Path(path)
    columns = list(columns)
    unknown = [c for c in columns if c not in COLUMN_NAMES]
    if unknown or not {"x", "y", "z"} <= set(columns) or columns.count("name") > 1:
        raise InputError(path, f"columns {columns} are not a point layout", field="columns",
                         expected=f"x, y, z and at most one name, in the file's order, from {list(COLUMN_NAMES)}")
    rows, delim = _rows(path, delimiter)
    where = {c: columns.index(c) for c in ("name", "x", "y", "z") if c in columns}
    first = rows[0][1]
    has_header = header if header is not None else not all(
        len(first) > where[c] and _is_number(first[where[c]]) for c in "xyz")
    data = rows[1:] if has_header else rows
    names, xyz, lines = [], [], []
    for line, r in data:
        while r and r[-1] == "" and len(r) > len(columns):
            r = r[:-1]                                        # name;X;Y;Z;;;; as some trackers write it
        if len(r) < len(columns):
            raise InputError(path, f"has {len(r)} fields", line=line, expected=f"{len(columns)}: {columns}")
        try:
            xyz.append([float(r[where[c]]) for c in "xyz"])
        except ValueError:
            raise InputError(path, f"{[r[where[c]] for c in 'xyz']} are not coordinates", line=line,
                             field="x, y, z", expected=f"numbers in {unit}") from None
        names.append(r[where["name"]] if "name" in where else f"P{len(names) + 1}")
        lines.append(line)
        if "name" in where and not names[-1]:
            raise InputError(path, "the point has no name", line=line, field="name")
    if not names:
        raise InputError(path, "holds no point after its header", expected="one point per line")
    shown = {" ": "whitespace", "\t": "tab"}.get(delim, repr(delim))
    notes = [f"{len(names)} points, columns {columns}, delimited by {shown}, "
             f"{'a header line' if has_header else 'no header'}, in {unit}"]
    if "name" not in where:
        notes.append(f"the file names no point: named P1 to P{len(names)} in the file's order")
    return _table(path, names, xyz, lines, unit), notes


def read_spatial_analyzer(path, unit="mm", delimiter=None):
    """Spatial Analyzer's ``[Collection,] Group, Point, X, Y, Z`` export (module table).

    Parameters
    ----------
    path : the file.
    unit : str, the coordinates' length unit.
    delimiter : str, optional.

    Returns
    -------
    points : pandas.DataFrame, ``station, x_mm, y_mm, z_mm``.
    notes : list of str.
    """
    path = Path(path)
    rows, _ = _rows(path, delimiter)
    head = [c.lower() for c in rows[0][1]]
    if "point" in head and "group" in head:
        idx = {k: head.index(k) for k in ("group", "point", "x", "y", "z") if k in head}
        if len(idx) < 5:
            raise InputError(path, f"its header {rows[0][1]} lacks X, Y or Z", line=rows[0][0])
        data = rows[1:]
    else:
        n = len(rows[0][1])
        off = 1 if n >= 6 else 0                               # Collection, Group, Point, X, Y, Z
        idx = {"group": off, "point": off + 1, "x": off + 2, "y": off + 3, "z": off + 4}
        data = rows
    groups, points, xyz, lines = [], [], [], []
    for line, r in data:
        try:
            xyz.append([float(r[idx[c]]) for c in "xyz"])
            groups.append(r[idx["group"]])
            points.append(r[idx["point"]])
        except (IndexError, ValueError):
            raise InputError(path, f"{r} is not Group, Point, X, Y, Z", line=line) from None
        lines.append(line)
    counts = pd.Series(points).value_counts()
    repeated = set(counts[counts > 1].index)
    names = [f"{g}:{p}" if p in repeated else p for g, p in zip(groups, points)]
    notes = [f"{len(names)} points of {len(set(groups))} groups, in {unit}"]
    if repeated:
        notes.append(f"point names repeated across groups ({', '.join(sorted(repeated)[:5])}"
                     f"{' ...' if len(repeated) > 5 else ''}) are named Group:Point; the others keep their name")
    return _table(path, names, xyz, lines, unit), notes


def read_point_export(path, format="rigval", *, columns=None, delimiter=None, header=None, unit="mm",
                      mapping=None) -> tuple[pd.DataFrame, list]:
    """Reference points of any :data:`POINT_FORMATS`.

    Parameters
    ----------
    path : the file.
    format : str, a key of :data:`POINT_FORMATS`.
    columns, delimiter, header : the ``points`` format's (:func:`read_points_text`).
    unit : str, the length unit.
    mapping : dict, optional, the ``rigval`` format's column mapping (:func:`read_reference_points`).

    Returns
    -------
    points : pandas.DataFrame, ``station, x_mm, y_mm, z_mm`` [, ``time_s``].
    notes : list of str.
    """
    path = Path(path)
    if format == "rigval":
        return read_reference_points(path, mapping, unit), []
    if format == "points":
        return read_points_text(path, columns or ("name", "x", "y", "z"), delimiter, header, unit)
    if format == "spatial-analyzer":
        return read_spatial_analyzer(path, unit, delimiter)
    raise InputError(path, f"point format {format!r} is not known", field="format",
                     expected=f"one of {list(POINT_FORMATS)}")


def parse_columns(text: str) -> list:
    """``name,x,y,z`` (or with spaces) as a list of column names.

    Parameters
    ----------
    text : str

    Returns
    -------
    list of str
    """
    return [c for c in re.split(r"[,\s]+", text.strip()) if c]
