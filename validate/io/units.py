"""How units are written for a reader: the code names of columns and quantities (``x_mm``,
``rx_deg``, ``angular_velocity_deg_s``) end in a unit suffix; :func:`split_unit` parts them,
:func:`unit_text` gives the symbol (° for deg, µm for um) and :func:`units_in_text` does the same
inside a sentence.
"""

from __future__ import annotations

import re

#: Millimetres in one of each length unit an input file may state; a reader names the ones it takes.
MM_PER_UNIT = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}


def length_scale(path, unit: str, allowed=tuple(MM_PER_UNIT), field: str = "unit") -> float:
    """Millimetres per ``unit``, one of ``allowed``; an InputError naming ``path`` and ``field`` otherwise.

    Parameters
    ----------
    path : the file that states the unit, for the error.
    unit : str, a key of :data:`MM_PER_UNIT` (``mm``, ``m``, ``in`` ...).
    allowed : iterable of str, the units the file's format may state.
    field : str, the unit's field, for the error.

    Returns
    -------
    float, mm per unit.
    """
    if unit not in allowed:
        from .errors import InputError
        raise InputError(path, f"length unit {unit!r} is not known", field=field, expected=f"one of {list(allowed)}")
    return MM_PER_UNIT[unit]

UNITS = {"deg_s": "°/s", "mm_s": "mm/s", "mm": "mm", "um": "µm", "deg": "°", "px": "px", "ms": "ms", "s": "s",
         "hz": "Hz", "pct": "%", "m": "m"}
# longest first, so that "_deg_s" is not read as "_s"
_SUFFIXES = sorted(UNITS, key=len, reverse=True)


def unit_text(unit) -> str:
    """A unit as printed (``deg`` -> °, ``um`` -> µm; dimensionless ``1`` -> nothing).

    Parameters
    ----------
    unit : a unit's code (str, or anything whose ``str`` is one).

    Returns
    -------
    str
    """
    return "" if str(unit) in ("1", "") else UNITS.get(str(unit), str(unit))


def split_unit(name: str) -> tuple[str, str | None]:
    """``(stem, unit)`` of a code name: ``angular_velocity_deg_s`` -> ``("angular_velocity", "°/s")``.

    Parameters
    ----------
    name : str, a column's or quantity's code name.

    Returns
    -------
    stem : str, the name without its unit.
    unit : str or None, the unit as printed (None: the name ends in no known unit).
    """
    for suffix in _SUFFIXES:
        if name.endswith("_" + suffix) and len(name) > len(suffix) + 1:
            return name[: -len(suffix) - 1], UNITS[suffix]
    return name, None


def units_in_text(text: str) -> str:
    """ASCII unit spellings in a sentence as symbols: ``10 um``, ``0.5 deg``, ``20 deg/s``.

    Parameters
    ----------
    text : str

    Returns
    -------
    str
    """
    text = re.sub(r"\bdeg/s\b", "°/s", str(text))
    text = re.sub(r"(?<=[\d)\s])deg\b", "°", text)
    text = re.sub(r"\bdeg\b", "°", text)
    return re.sub(r"\bum\b", "µm", text)
