"""One declaration of what a key of an input file may hold: its type, unit, range, choices and default.

A reader declares the keys of a mapping as :class:`Field` s and calls :func:`check_mapping`, which
refuses, by name and with "Did you mean", an unknown key, a missing required one, a value of the
wrong type (``True`` is not a number, ``'abc'`` is not a count, ``nan`` is not a measurement) or
one out of its range, and returns the values with their defaults filled in. The same declaration
prints the documentation's tables (:func:`schema_table`), so docs and readers cannot disagree.
Parameter dataclasses (the simulator's scene, capture and render settings) declare their ranges
in ``BOUNDS`` and get their fields from their defaults (:func:`dataclass_fields`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .errors import InputError, check_keys

KINDS = ("int", "float", "str", "bool", "list_of_float", "list", "mapping", "name", "any")

# the largest magnitude a number in an input file may have: beyond it squares overflow, and no
# length in mm, angle in deg or count in a rig's files comes near it
MAX_MAGNITUDE = 1e12


@dataclass(frozen=True)
class Field:
    """What one key may hold.

    Attributes
    ----------
    kind : one of :data:`KINDS`. ``float`` takes ints too; ``list_of_float`` a non-empty list of numbers;
        ``name`` a non-empty text or a number written bare (a serial, a station ``12``), read as text.
    default : the value when the key is absent (ignored when ``required``).
    unit : for the messages and docs (``px``, ``mm``, ``deg``, ``s``).
    lo, hi : inclusive bounds of a number (each element of a list); None: open.
    lo_open : ``lo`` itself is refused (``> lo``).
    choices : the allowed values of a text.
    nullable : ``null`` is allowed (it then means what ``doc`` says).
    required : the key must be present.
    length : a list's exact length (0: any non-empty length).
    doc : one line for the docs and for the message's ``expected``.
    """

    kind: str
    default: object = None
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: tuple = ()
    nullable: bool = False
    required: bool = False
    length: int = 0
    doc: str = ""

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown field kind {self.kind!r}; expected one of {KINDS}")

    def expected(self) -> str:
        """What a right value looks like, in words."""
        what = {"int": "a whole number", "float": "a number", "str": "a text", "bool": "true or false",
                "list_of_float": f"a list of {self.length or 'one or more'} numbers", "list": "a list",
                "mapping": "a mapping", "name": "a name (text)", "any": "a value"}[self.kind]
        if self.choices:
            what = f"one of {list(self.choices)}"
        rng = []
        if self.lo is not None:
            rng.append(f"{'>' if self.lo_open else '>='} {self.lo:g}")
        if self.hi is not None:
            rng.append(f"<= {self.hi:g}")
        if rng:
            what += " " + " and ".join(rng)
        if self.unit:
            what += f" ({self.unit})"
        if self.nullable:
            what += ", or null"
        return what


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_value(path, name: str, value, f: Field):
    """``value`` checked against ``f``; an :class:`InputError` naming ``name`` otherwise.

    Parameters
    ----------
    path : the file, for the error.
    name : str, the key's full name (``parameters.n_frames``).
    value : the value read (None for a YAML null).
    f : Field, what the key may hold.

    Returns
    -------
    the value as the field reads it (a name as text; None where ``f.nullable``).
    """
    def refuse(problem):
        raise InputError(path, problem, field=name, expected=f.expected() + (f" ({f.doc})" if f.doc else ""))
    if value is None:
        if f.nullable:
            return None
        refuse("null is not allowed")
    if f.kind == "any":
        return value
    if f.kind == "name":
        if isinstance(value, (bool, list, dict)) or not str(value).strip():
            refuse(f"{_short(value)} is not a name")
        return str(value)
    if f.kind in ("int", "float", "list_of_float"):
        values = value if f.kind == "list_of_float" else [value]
        if f.kind == "list_of_float":
            if not isinstance(value, list) or not value or (f.length and len(value) != f.length):
                refuse(f"{_short(value)} is not {f.expected().split(' (')[0]}")
        for v in values:
            if f.kind == "int" and not (isinstance(v, int) and not isinstance(v, bool)):
                refuse(f"{_short(v)} is not a whole number")
            if not _is_number(v) or not math.isfinite(v):
                refuse(f"{_short(v)} is not a finite number")
            if abs(v) > MAX_MAGNITUDE:
                refuse(f"{v!r} is beyond any plausible value (|x| <= {MAX_MAGNITUDE:g})")
            if f.lo is not None and (v < f.lo or (f.lo_open and v == f.lo)):
                refuse(f"{v!r} is out of range")
            if f.hi is not None and v > f.hi:
                refuse(f"{v!r} is out of range")
        if f.choices and value not in f.choices:
            refuse(f"{value!r} is not known")
        return value
    ok = {"str": isinstance(value, str), "bool": isinstance(value, bool), "list": isinstance(value, list),
          "mapping": isinstance(value, dict)}[f.kind]
    if not ok:
        refuse(f"{_short(value)} is not {f.expected().split(' (')[0]}")
    if f.choices and value not in f.choices:
        import difflib
        close = difflib.get_close_matches(str(value), [str(c) for c in f.choices], n=1, cutoff=0.6)
        raise InputError(path, f"{_short(value)} is not known", field=name, expected=f.expected(),
                         hint=f"Did you mean '{close[0]}'?" if close else None)
    return value


def check_mapping(path, data, fields: dict, where: str = "") -> dict:
    """Check the mapping ``data`` (None: empty) against ``fields`` (key -> :class:`Field`).

    ``where`` names the mapping in messages (``parameters.``, ``scenario.capture.``).

    Parameters
    ----------
    path : the file, for the error.
    data : dict or None, the mapping read.
    fields : dict, key -> :class:`Field`.
    where : str

    Returns
    -------
    dict, a new one: every declared key, the given value or the default.

    Raises
    ------
    InputError
        For an unknown key (with the closest known one), a required key missing, or a value its field refuses.
    """
    name = where.rstrip(".") or None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise InputError(path, f"{_short(data)} is not a mapping", field=name,
                         expected=f"keys among {sorted(fields)}")
    check_keys(path, data, fields, where)
    out = {}
    for key, f in fields.items():
        if key in data:
            out[key] = check_value(path, f"{where}{key}", data[key], f)
        elif f.required:
            raise InputError(path, "missing", field=f"{where}{key}",
                             expected=f.expected() + (f" ({f.doc})" if f.doc else ""))
        else:
            out[key] = f.default
    return out


def dataclass_fields(cls) -> dict:
    """Fields of a parameter dataclass, from its defaults' types and its ``BOUNDS``
    (name -> ``(lo, hi)``, a dict of :class:`Field` arguments, or a :class:`Field`).

    Parameters
    ----------
    cls : a dataclass type whose fields all have defaults.

    Returns
    -------
    dict, field name -> :class:`Field`.
    """
    bounds = getattr(cls, "BOUNDS", {})
    out = {}
    for fld in dataclasses.fields(cls):
        if fld.default is not dataclasses.MISSING:
            default = fld.default
        elif fld.default_factory is not dataclasses.MISSING:
            default = fld.default_factory()
        else:
            default = None
        b = bounds.get(fld.name)
        if isinstance(b, Field):
            out[fld.name] = b
            continue
        extra = dict(b) if isinstance(b, dict) else {}
        lo, hi = (None, None) if isinstance(b, dict) or not b else b
        if isinstance(default, bool):
            kind, length = "bool", 0
        elif isinstance(default, int):
            kind, length = "int", 0
        elif isinstance(default, float):
            kind, length = "float", 0
        elif isinstance(default, tuple) and all(_is_number(v) for v in default):
            kind, length = "list_of_float", len(default)
        elif isinstance(default, dict):
            kind, length = "mapping", 0
        elif isinstance(default, (list, tuple)):
            kind, length = "list", 0
        elif isinstance(default, str):
            kind, length = "str", 0
        else:
            kind, length = "any", 0
        out[fld.name] = Field(kind, default, **{"lo": lo, "hi": hi, "length": length,
                                                "nullable": default is None, **extra})
    return out


def schema_table(fields: dict, where: str = "") -> str:
    """A Markdown table of ``fields``: key, value (type, range, unit), default and, where any field
    has one, meaning (for the docs).

    Parameters
    ----------
    fields : dict, key -> :class:`Field`.
    where : str, a prefix of the keys' names.

    Returns
    -------
    str, Markdown.
    """
    meaning = any(f.doc for f in fields.values())
    rows = ["| key | value | default |" + (" meaning |" if meaning else ""),
            "|---|---|---|" + ("---|" if meaning else "")]
    for key, f in fields.items():
        default = "required" if f.required else ("null" if f.default is None else f"`{f.default!r}`"
                                                 if f.default == "" else f"`{f.default}`")
        rows.append(f"| `{where}{key}` | {f.expected()} | {default} |" + (f" {f.doc} |" if meaning else ""))
    return "\n".join(rows)


def _short(value, limit: int = 60) -> str:
    """``repr`` of a value, cut to ``limit`` characters (a message never echoes a megabyte)."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 5] + " ...'"
