"""Result tables as a reader sees them: readable headers with units, one notation per column,
numbers rounded so that a row can be recomputed from what is printed, and no table wider than
its page.

A result's tables keep code names (``angular_velocity_deg_s``) and full precision in their CSV
files; :func:`presented` turns one into what the report prints:

- a column named ``<stem>_<unit>`` is labelled "stem (unit)"; a column without a unit suffix in a
  table with a ``unit`` column takes each row's unit;
- ``x``, ``x_low``, ``x_high`` become one column "x [95 % interval]" (``x_min``, ``x_max``: "[min,
  max]");
- all columns of one unit share one number of decimals. Where the unit has an uncertainty column
  (``U``, ``u``, ``u_c``) it is the GUM's (JCGM 100:2008, 7.2.6): the uncertainty to two significant
  digits, rounded up, the values to the same decimal place; otherwise three significant digits of
  the smallest typical value. A column needing more than six decimals is printed in scientific
  notation as a whole;
- a table wider than the page is split into parts that each repeat the key column.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pandas as pd

from ..io.units import split_unit, unit_text, units_in_text
from .numbers import round_up, uncertainty_decimals

_WORDS = {"rms": "RMS", "std": "std", "p95": "95th percentile", "abs": "|…|", "fps": "frames/s", "dof": "DOF",
          "eff": "eff.", "rpe": "RPE", "led": "LED", "id": "id", "sigma": "σ", "mpe": "MPE"}
_STEMS = {"L_rig": "L rig", "L_tracker": "L tracker", "u_c": "u_c", "U": "U", "u": "u", "z": "z", "k": "k", "n": "n",
          "dof_eff": "ν_eff", "max_abs": "max |…|", "p95_abs": "95th percentile |…|", "cramer_rao_std":
          "Cramér-Rao std", "dL_ds": "dL/ds", "mpe": "MPE", "variance_share": "share of variance", "E_n": "E_n",
          "paper_within_mpe": "paper's error within MPE"}
_DIMENSIONLESS = {"n", "z", "k", "dof_eff", "frames", "confidence", "variance_share", "sensitivity", "length",
                  "station", "spots_per_frame", "min_spots", "clipped_spots"}
_UNCERTAINTY_STEMS = ("U", "u", "u_c")
MAX_DECIMALS = 6
# the printable width of an A4 page at the report's table font, in characters (a little to spare)
PAGE_CHARACTERS = 112


def readable(stem: str) -> str:
    """A code name in words: ``mismatched_with_prediction`` -> "mismatched with prediction".

    Parameters
    ----------
    stem : str, a column's or quantity's code name without its unit.

    Returns
    -------
    str
    """
    if stem in _STEMS:
        return _STEMS[stem]
    words = [_WORDS.get(w, w) for w in stem.split("_") if w]
    return " ".join(words)


def column_label(name: str) -> str:
    """A column's heading: its code name in words, then its unit (``rms_px`` -> "rms (px)").

    Parameters
    ----------
    name : str, the column's name in the result table.

    Returns
    -------
    str
    """
    stem, unit = split_unit(name)
    return readable(stem) + (f" ({unit})" if unit else "")


def quantity_text(value: str) -> str:
    """A quantity code in a cell (``rx_deg``, ``rpe_translation_mm``) in words, its unit left to the unit column.

    Parameters
    ----------
    value : str, the cell.

    Returns
    -------
    str
    """
    stem, unit = split_unit(value)
    return readable(stem) if unit and re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", value) else value


def readable_text(text: str) -> str:
    """Quantity codes inside a sentence (``std of rx_deg``) in words (``std of rx``).

    Parameters
    ----------
    text : str

    Returns
    -------
    str
    """
    return units_in_text(re.sub(r"\b[a-z][a-z0-9]*(?:_[a-z0-9]+)*\b", lambda m: quantity_text(m.group(0)), str(text)))


def _is_float_column(s: pd.Series) -> bool:
    return pd.api.types.is_float_dtype(s) and not pd.api.types.is_bool_dtype(s)


def _integral(s: pd.Series) -> bool:
    v = s.dropna().to_numpy(float)
    v = v[np.isfinite(v)]
    return v.size > 0 and bool(np.all(v == np.round(v))) and bool(np.all(np.abs(v) < 1e9))


class _Column:
    """One printed column: the source columns it shows and how."""

    def __init__(self, name, sources, label, kind):
        self.name, self.sources, self.label, self.kind = name, sources, label, kind


def _columns(df: pd.DataFrame) -> list[_Column]:
    """Merge value / low / high triples and min / max pairs into one printed column each."""
    out, used = [], set()
    confidence = df["confidence"].dropna().iloc[0] if "confidence" in df and df["confidence"].notna().any() else 0.95
    for c in df.columns:
        if c in used or c == "confidence":
            continue
        stem, unit = split_unit(c)
        for lo, hi, what in (("_low", "_high", f"{100 * confidence:g} % interval"), ("_min", "_max", "min, max")):
            lo_c = f"{stem}{lo}" + (c[len(stem):] if unit else "")
            hi_c = f"{stem}{hi}" + (c[len(stem):] if unit else "")
            if lo_c in df and hi_c in df:
                out.append(_Column(c, (c, lo_c, hi_c), f"{column_label(c)} [{what}]", "interval"))
                used |= {c, lo_c, hi_c}
                break
        else:
            out.append(_Column(c, (c,), column_label(c), "single"))
            used.add(c)
    return out


def _unit_of(df: pd.DataFrame, column: str) -> pd.Series:
    """Each row's unit of a numeric column: its suffix, else the table's ``unit`` column, else its own name."""
    stem, unit = split_unit(column)
    if unit:
        return pd.Series(unit, index=df.index)
    if "unit" in df and stem not in _DIMENSIONLESS:
        return df["unit"].map(unit_text)
    return pd.Series(f"[{column}]", index=df.index)


def _gum_decimals(U: float) -> int:
    """Places that leave ``U`` two significant digits once rounded up (0.0995 -> 0.10: two places)."""
    d = uncertainty_decimals(U)
    return min(d, uncertainty_decimals(round_up(U, d)))


def _decimals(df: pd.DataFrame, numeric: list[str]) -> tuple[dict, dict]:
    """Decimals per unit, and per row and unit where the row states an uncertainty in that unit.

    A row with an uncertainty in a unit prints its values in that unit at the GUM's place of its smallest
    uncertainty; otherwise a unit's values get three significant digits of their typical (median) magnitude,
    or ``None`` (scientific notation, for the whole column) where that needs more than six decimals."""
    values: dict = {}
    rows: dict = {}
    for c in numeric:
        units = _unit_of(df, c)
        a = np.abs(df[c].to_numpy(float))
        ok = np.isfinite(a) & (a > 0)
        for unit in set(units[ok]):
            values.setdefault(unit, []).extend(a[ok & (units == unit).to_numpy()])
        if split_unit(c)[0] in _UNCERTAINTY_STEMS:
            for i in np.flatnonzero(ok):
                key = (df.index[i], units.iloc[i])
                rows[key] = min(rows.get(key, np.inf), a[i])
    group = {}
    for unit, v in values.items():
        d = 2 - math.floor(math.log10(float(np.median(v))))
        group[unit] = max(d, 0) if d <= MAX_DECIMALS and max(v) < 1e7 else None
    per_row = {key: max(_gum_decimals(U), 0) for key, U in rows.items()}
    return group, {k: (d if d <= MAX_DECIMALS else None) for k, d in per_row.items()}


def _number(v, decimals, up: bool = False) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if math.isinf(v):
        return "∞" if v > 0 else "−∞"
    if decimals is None:
        return f"{v:.2e}"
    v = round_up(v, decimals) if up else v
    text = f"{v:.{decimals}f}"
    return text if not re.fullmatch(r"-0\.?0*", text) else text[1:]


def _cell(df, row, col: _Column, decimals: tuple, units: dict, integer: set):
    vals = [df.at[row, s] for s in col.sources]
    first = vals[0]
    if isinstance(first, (bool, np.bool_)):
        return "yes" if first else "no", ""
    if col.sources[0] in integer:
        return ("–" if pd.isna(first) else str(int(first))), "num"
    if isinstance(first, (int, float, np.number)):
        unit = units[col.sources[0]].at[row]
        group, per_row = decimals
        d = per_row[(row, unit)] if (row, unit) in per_row else group.get(unit)
        up = split_unit(col.sources[0])[0] in _UNCERTAINTY_STEMS
        text = _number(float(first), d, up)
        if col.kind == "interval":
            text += f" [{_number(float(vals[1]), d)}, {_number(float(vals[2]), d)}]"
        return text, "num"
    if pd.isna(first):
        return "", ""
    if col.sources[0] == "unit":
        return unit_text(first), ""
    return quantity_text(str(first)), ""


def _width(texts) -> int:
    """Characters a column needs: its longest number (numbers do not wrap), else its longest word or up to 20
    characters of a text (text wraps at spaces)."""
    def one(t):
        if re.fullmatch(r"[-−–+0-9.,\[\] e∞]*", t):
            return len(t)
        return max(max((len(w) for w in t.split()), default=0), min(len(t), 20))
    return max(one(t) for t in texts)


def presented(df: pd.DataFrame, caption: str, columns=None, page_characters: int = PAGE_CHARACTERS) -> list[dict]:
    """The printed form of a result table: a list of parts, each ``{"caption", "columns", "rows"}`` with
    ``rows`` of ``{"text", "cls"}`` cells; more than one part when the table is wider than the page.

    Parameters
    ----------
    df : pandas.DataFrame, the result table.
    caption : str
    columns : list of str, optional, the columns shown (default all).
    page_characters : int, the characters a printed row holds.

    Returns
    -------
    list of dict
    """
    cols = [c for c in (columns or list(df.columns)) if c in df.columns]
    df = df[cols].reset_index(drop=True)
    integer = {c for c in cols if pd.api.types.is_integer_dtype(df[c]) or (_is_float_column(df[c]) and
                                                                         _integral(df[c]) and
                                                                         split_unit(c)[0] in _DIMENSIONLESS)}
    numeric = [c for c in cols if c not in integer and pd.api.types.is_numeric_dtype(df[c])
               and not pd.api.types.is_bool_dtype(df[c])]
    decimals = _decimals(df, numeric)
    units = {c: _unit_of(df, c) for c in numeric}
    printed = _columns(df)
    cells = [[_cell(df, i, c, decimals, units, integer) for c in printed] for i in df.index]
    # header words are bold: about 15 % wider than the same characters in a cell
    widths = [max(math.ceil(1.15 * max(len(w) for w in c.label.split())), _width([r[j][0] for r in cells] or [""])) + 2
              for j, c in enumerate(printed)]
    parts, key = [], 0
    groups, current, used = [], [], widths[key]
    for j in range(1, len(printed)):
        if current and used + widths[j] > page_characters:
            groups.append(current)
            current, used = [], widths[key]
        current.append(j)
        used += widths[j]
    groups.append(current)
    for g, members in enumerate(groups):
        idx = [key] + members if len(printed) > 1 else [key]
        parts.append({"caption": caption + (f" (part {g + 1} of {len(groups)})" if len(groups) > 1 else ""),
                      "columns": [printed[j].label for j in idx],
                      "rows": [[{"text": r[j][0], "cls": r[j][1]} for j in idx] for r in cells]})
    return parts
