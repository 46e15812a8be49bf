"""Reading CSV tables with checked columns, reporting bad cells by file and line."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import InputError


@dataclass(frozen=True)
class Column:
    """One column of a table format.

    ``kind`` is 'float' (finite number), 'int' (integer) or 'str' (non-empty text). ``positive``:
    a number > 0. ``complete``: an optional column that, once present, has a value on every row (a
    blank would silently change what the row means, e.g. a spot's weight).
    """

    name: str
    kind: str = "float"
    required: bool = True
    unit: str = ""
    description: str = ""
    positive: bool = False
    complete: bool = False


def row_line(first_line, i: int) -> int:
    """The file line of data row ``i``: ``first_line + i``, or, where a quoted field holds a line break (so a
    row spans several lines), ``first_line[i]`` of the rows' lines (:func:`row_lines`).

    Parameters
    ----------
    first_line : int or (n,) int array.
    i : int, the data row (0-based).

    Returns
    -------
    int, 1-based.
    """
    return int(first_line[i]) if isinstance(first_line, np.ndarray) else first_line + int(i)


def row_lines(text: str):
    """The file line of each data row of a CSV ``text`` whose quoted fields may hold line breaks (header on
    line 1), or 2 (rows are lines, from line 2) when no field is quoted.

    Parameters
    ----------
    text : str, the CSV file's text.

    Returns
    -------
    (n,) int array, or the int 2.
    """
    if '"' not in text:
        return 2
    import csv
    import io
    reader = csv.reader(io.StringIO(text))
    next(reader, None)
    starts, last = [], reader.line_num
    for _ in reader:
        starts.append(last + 1)
        last = reader.line_num
    return np.array(starts, int)


def check_table(df: pd.DataFrame, path, columns: list[Column], first_line=2) -> pd.DataFrame:
    """Validate and convert a raw string table in place of the given format.

    Parameters
    ----------
    df : pandas.DataFrame of str (or None for an empty cell), as read.
    path : the file, for the error.
    columns : list of :class:`Column`, the format.
    first_line : the file line of the first data row (the header is line 1), or the line of each row
        (:func:`row_lines`).

    Returns
    -------
    pandas.DataFrame, the format's columns present, converted (float, int, str).

    Raises
    ------
    InputError
        At the first missing column or bad cell, naming its line and column.
    """
    required = [c.name for c in columns if c.required]
    for c in columns:
        if c.required and c.name not in df.columns:
            raise InputError(path, f"missing column '{c.name}'", line=1, field=c.name,
                             expected=f"a header with at least the columns {', '.join(required)}")
    out = {}
    for c in columns:
        if c.name not in df.columns:
            continue
        raw = df[c.name]
        if c.kind == "str":
            vals = raw.fillna("").astype(str).str.strip()
            bad = vals == ""
            if c.required and bad.any():
                i = int(np.flatnonzero(bad.to_numpy())[0])
                raise InputError(path, "empty value", line=row_line(first_line, i), field=c.name,
                                 expected="a non-empty text")
            out[c.name] = vals
            continue
        num = pd.to_numeric(raw, errors="coerce")
        blank = raw.isna() | (raw.astype(str).str.strip() == "")
        bad = ~np.isfinite(num.to_numpy(dtype=float))
        if not (c.required or c.complete):
            bad &= ~blank.to_numpy()
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(path, f"value {raw.iloc[i]!r} is not a finite number", line=row_line(first_line, i),
                             field=c.name, expected=f"a number{' in ' + c.unit if c.unit else ''}")
        if c.positive:
            low = np.flatnonzero(~blank.to_numpy() & ~(num.to_numpy(dtype=float) > 0))
            if low.size:
                i = int(low[0])
                raise InputError(path, f"value {raw.iloc[i]!r} is not positive", line=row_line(first_line, i),
                                 field=c.name, expected=f"a number > 0{' in ' + c.unit if c.unit else ''}")
        if c.kind == "int":
            v = num.to_numpy(dtype=float)
            frac = np.isfinite(v) & (v != np.round(v))
            if frac.any():
                i = int(np.flatnonzero(frac)[0])
                raise InputError(path, f"value {raw.iloc[i]!r} is not an integer", line=row_line(first_line, i),
                                 field=c.name, expected="an integer")
            out[c.name] = num.astype("Int64") if not c.required else num.astype(np.int64)
        else:
            out[c.name] = num.astype(float)
    return pd.DataFrame(out, index=df.index)


def read_table(path, columns: list[Column]) -> pd.DataFrame:
    """Read a whole CSV file and check it against ``columns``.

    Parameters
    ----------
    path : the file.
    columns : list of :class:`Column`.

    Returns
    -------
    pandas.DataFrame, as :func:`check_table` gives it.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found")
    try:
        df = pd.read_csv(path, dtype=str, skip_blank_lines=False, keep_default_na=False,
                         skipinitialspace=True)
        lines = row_lines(path.read_text(encoding="utf-8", errors="replace"))
    except (pd.errors.ParserError, UnicodeDecodeError, pd.errors.EmptyDataError) as exc:
        raise InputError(path, f"not a readable CSV table ({exc})") from None
    df.columns = [str(c).strip() for c in df.columns]
    df = _without_trailing_blank_rows(df.replace("", np.nan))
    if isinstance(lines, np.ndarray):
        lines = lines[:len(df)]
    out = check_table(df, path, columns, lines)
    out.attrs["first_line"] = lines                 # for the checks of a format's reader after the table's
    return out


def _without_trailing_blank_rows(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` without the empty rows at its end (blank lines an editor leaves after the last row)."""
    filled = np.flatnonzero(df.notna().any(axis=1).to_numpy())
    return df.iloc[:filled[-1] + 1 if filled.size else 0]


def iter_table(path, columns: list[Column], chunksize: int = 50_000):
    """Read a large CSV file in checked chunks (bounded memory).

    Parameters
    ----------
    path : the file.
    columns : list of :class:`Column`.
    chunksize : int, rows a chunk.

    Yields
    ------
    pandas.DataFrame, each chunk as :func:`check_table` gives it (errors name the file's line).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found")
    line = 2
    try:
        reader = pd.read_csv(path, dtype=str, skip_blank_lines=False, keep_default_na=False,
                             skipinitialspace=True, chunksize=chunksize)
        for df in reader:
            df.columns = [str(c).strip() for c in df.columns]
            n = len(df)
            df = _without_trailing_blank_rows(df.replace("", np.nan))
            yield check_table(df, path, columns, first_line=line)
            line += n
    except (pd.errors.ParserError, UnicodeDecodeError, pd.errors.EmptyDataError) as exc:
        raise InputError(path, f"not a readable CSV table ({exc})") from None


def describe_columns(columns: list[Column]) -> str:
    """Markdown table of a format's columns (for the format documentation).

    Parameters
    ----------
    columns : list of :class:`Column`.

    Returns
    -------
    str, Markdown.
    """
    rows = ["| column | type | unit | required | meaning |", "|---|---|---|---|---|"]
    for c in columns:
        kind = c.kind + (" > 0" if c.positive else "")
        need = "yes" if c.required else ("no (on every row when present)" if c.complete else "no")
        rows.append(f"| `{c.name}` | {kind} | {c.unit or '-'} | {need} | {c.description} |")
    return "\n".join(rows)


class ColumnStream:
    """One column of a large CSV file, read in chunks and handed out by row number in file order, so
    that it can follow another table streamed row-aligned with it (a synthetic session's ground truth
    beside its detections) in bounded memory.

    ``rows(index)``: the values at 0-based data rows ``index`` (increasing, none before an earlier call's
    first); missing cells are ``""``.
    """

    def __init__(self, path, column: str, chunksize: int = 50_000):
        self.path, self.column = Path(path), column
        self._chunks = pd.read_csv(self.path, usecols=[column], dtype=str, keep_default_na=False,
                                   chunksize=chunksize)
        self._values, self._start = np.zeros(0, object), 0

    def rows(self, index) -> np.ndarray:
        index = np.asarray(index, dtype=np.int64)
        if not index.size:
            return np.zeros(0, object)
        if index[0] < self._start:
            raise ValueError(f"row {index[0]} of {self.path} was handed out already")
        drop = int(index[0] - self._start)                # rows no later call needs
        self._values, self._start = self._values[drop:], self._start + drop
        while self._start + self._values.size <= index[-1]:
            chunk = next(self._chunks, None)
            if chunk is None:
                raise InputError(self.path, f"has {self._start + self._values.size} rows, fewer than the table it "
                                            "accompanies", field=self.column)
            self._values = np.concatenate([self._values, chunk[self.column].to_numpy(object)])
        return self._values[index - self._start]

