"""What a protocol run gives: :class:`ProtocolResult` (tables, verdicts, provenance), saved and loaded
as ``result.json`` plus one CSV per table, and the provenance of sessions and of the computer."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..io.hashing import file_sha256
from ..io.schema import Field, check_mapping, check_value
from ..metrology.decision import CONFORMS, DOES_NOT_CONFORM, INCONCLUSIVE, RULE_TEXT, Verdict, overall

RESULT_FORMAT = "rigval-result"
RESULT_FORMAT_VERSION = 1
OUTCOMES = (CONFORMS, DOES_NOT_CONFORM, INCONCLUSIVE)

#: ``result.json``'s keys (docs/formats.md prints them from here; :meth:`ProtocolResult.load` checks them)
RESULT_FIELDS = {
    "format": Field("str", required=True, choices=(RESULT_FORMAT,), doc="what the file is"),
    "format_version": Field("int", required=True, choices=(RESULT_FORMAT_VERSION,), doc="of this layout"),
    "protocol": Field("name", required=True, doc="the protocol's name"),
    "version": Field("name", required=True, doc="the protocol file's version"),
    "title": Field("str", default="", doc="the protocol's title"),
    "spec": Field("mapping", required=True, doc="the protocol file as run, its path and SHA-256"),
    "tables": Field("list", default=[], doc="names of the tables, each a CSV beside result.json"),
    "text_columns": Field("mapping", default={}, doc="per table, the columns read as text (from 0.2.0)"),
    "verdicts": Field("list", required=True, doc="statements of conformity, each as below"),
    "outcome": Field("str", required=True, choices=OUTCOMES, doc="the verdicts' overall outcome"),
    "summary": Field("mapping", default={}, doc="headline figures"),
    "provenance": Field("mapping", default={}, doc="sessions, files and their SHA-256, seeds, software"),
    "notes": Field("list", default=[], doc="what the report says besides the verdicts (from 0.2.0)"),
}
_NUMBER = dict(nullable=True, doc="null: not a number")
VERDICT_FIELDS = {
    "criterion": Field("str", required=True, doc="what is judged"),
    "value": Field("float", required=True, **_NUMBER),
    "U": Field("float", required=True, lo=0.0, nullable=True, doc="expanded uncertainty above the value"),
    "U_low": Field("float", lo=0.0, nullable=True, doc="below the value; null: U"),
    "unit": Field("str", required=True, doc="of value, U and the limits"),
    "lower_limit": Field("float", required=True, nullable=True, doc="null: none"),
    "upper_limit": Field("float", required=True, nullable=True, doc="null: none"),
    "rule": Field("str", required=True, choices=tuple(RULE_TEXT), doc="the decision rule"),
    "rule_text": Field("str", nullable=True, doc="the rule in words (written, not read back)"),
    "guard_band": Field("float", required=True, **_NUMBER),
    "margin": Field("float", required=True, **_NUMBER),
    "outcome": Field("str", required=True, choices=OUTCOMES, doc="of this criterion"),
    "risk": Field("float", required=True, lo=0.0, hi=1.0, nullable=True, doc="specific risk; null: none stated"),
    "k": Field("float", default=2.0, nullable=True, doc="coverage factor; null: U is no multiple of a u"),
    "uncertainty": Field("str", default="", doc="what U is"),
}
_FLOATS = ("value", "U", "margin", "risk", "k", "U_low", "guard_band")


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (np.floating, float)):
        return None if not np.isfinite(v) else float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


@dataclass
class ProtocolResult:
    """The outcome of one protocol run.

    tables : name -> tidy DataFrame (units in the column names or a ``unit`` column);
    verdicts : statements of conformity; summary : headline numbers; provenance : the
    protocol file and its hash, the session and its hashes, seeds, software version.
    drawn_figures : the report's figures as ``(caption, svg_text)``, when they were drawn as soon as the
        result was made (:func:`rigval.protocols.acceptance.run_acceptance`), from the result as saved
        (:meth:`as_saved`); never saved: a report of a saved run draws them from its tables.
    """

    protocol: str
    version: str
    title: str
    spec: dict
    tables: dict = field(default_factory=dict)
    verdicts: list = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    drawn_figures: list | None = field(default=None, repr=False, compare=False)

    @property
    def sessions(self) -> list[dict]:
        """The provenance of each session the result was run on (one, or a composite protocol's several)."""
        p = self.provenance
        return [p["session"]] if p.get("session") else list(p.get("sessions", []))

    @property
    def outcome(self) -> str:
        from ..metrology.decision import overall
        return overall(self.verdicts)

    def save(self, folder, overwrite: bool = False) -> Path:
        """``result.json`` and ``<table>.csv`` in ``folder`` (written atomically as a whole)."""
        from ..io.errors import atomic_folder
        folder = Path(folder)
        with atomic_folder(folder, overwrite=overwrite) as tmp:
            for name, df in self.tables.items():
                df.to_csv(tmp / f"{name}.csv", index=False, float_format="%.10g")
            doc = {"format": RESULT_FORMAT, "format_version": RESULT_FORMAT_VERSION, "protocol": self.protocol,
                   "version": self.version, "title": self.title, "spec": self.spec,
                   "tables": sorted(self.tables), "verdicts": [v.to_dict() for v in self.verdicts],
                   "text_columns": {n: [c for c in df.columns if df[c].dtype == object or
                                        pd.api.types.is_string_dtype(df[c].dtype)]
                                    for n, df in self.tables.items()},
                   "outcome": self.outcome, "summary": self.summary, "provenance": self.provenance,
                   "notes": self.notes}
            (tmp / "result.json").write_text(json.dumps(_jsonable(doc), indent=2, sort_keys=True))
        return folder

    def as_saved(self) -> "ProtocolResult":
        """This result as its saved files read it back (:meth:`save`, then :meth:`load`): what a report of
        the saved run shows (its tables' numbers to 10 significant digits)."""
        import tempfile
        with tempfile.TemporaryDirectory(prefix="rigval-result-") as tmp:
            return ProtocolResult.load(self.save(Path(tmp) / "result"))

    @classmethod
    def load(cls, folder) -> "ProtocolResult":
        """Read a result folder, every key of ``result.json`` checked against :data:`RESULT_FIELDS` and
        :data:`VERDICT_FIELDS`, each table's CSV present, the stated outcome the one its verdicts give:
        else an :class:`InputError` naming the file and the key (a damaged or edited result)."""
        from ..io.errors import InputError, read_json_document
        folder = Path(folder)
        path = folder / "result.json"
        doc = check_mapping(path, read_json_document(path, RESULT_FORMAT, (RESULT_FORMAT_VERSION,)), RESULT_FIELDS)
        verdicts = []
        for i, v in enumerate(doc["verdicts"]):
            v = check_mapping(path, v, VERDICT_FIELDS, f"verdicts[{i}].")
            v.pop("rule_text")
            verdicts.append(Verdict(**{k: (np.nan if x is None and k in _FLOATS else x) for k, x in v.items()}))
        if overall(verdicts) != doc["outcome"]:
            raise InputError(path, f"the outcome {doc['outcome']!r} is not what its verdicts give "
                                   f"({overall(verdicts)!r})", field="outcome",
                             expected="the result as rigval wrote it: was it edited? Run the protocol again")
        # identifiers stay text ("007" is not 7, "NA" is a camera name); only empty cells are missing
        text = doc["text_columns"]
        tables = {}
        for i, name in enumerate(doc["tables"]):
            name = check_value(path, f"tables[{i}]", name, Field("name"))
            csv = folder / f"{name}.csv"
            if not csv.is_file():
                raise InputError(csv, "not found", expected=f"the table {name!r} that result.json lists, beside it")
            tables[name] = pd.read_csv(csv, dtype={c: str for c in text.get(name, [])}, keep_default_na=False,
                                       na_values=[""])
        return cls(doc["protocol"], doc["version"], doc["title"], doc["spec"], tables, verdicts, doc["summary"],
                   doc["provenance"], list(doc["notes"]))


def session_provenance(session) -> dict:
    """Identification of a session for the report: id, rig serial, files and their SHA-256.

    Parameters
    ----------
    session : Session

    Returns
    -------
    dict, ``session_id``, ``rig_serial``, ``calibration_id``, ``synthetic``, ``rig`` (maker, model, the
    cameras' serials and lenses) and ``files_sha256``: the files read (a synthetic session's generated
    files and its seeds).
    """
    out = {"session_id": session.metadata.get("session_id", ""), "rig_serial": session.rig.serial,
           "calibration_id": session.rig.calibration_id, "synthetic": "synthetic" in session.metadata,
           # the item as its calibration file describes it, for the report
           "rig": {**{k: str(session.rig.metadata[k]) for k in ("maker", "model", "description")
                      if session.rig.metadata.get(k)},
                   "cameras": {c.name: c.serial for c in session.rig.cameras},
                   **({"lenses": {c.name: c.lens_model for c in session.rig.cameras}}
                      if any(c.lens_model != "radtan" for c in session.rig.cameras) else {})}}
    if session.path is None:              # an in-memory (synthetic) session: hash what was generated
        import yaml
        from ..io.rig_file import rig_to_dict
        f = session.control_field
        field_csv = pd.DataFrame({"led_id": f.ids, "x": f.xyz[:, 0], "y": f.xyz[:, 1], "z": f.xyz[:, 2]}).to_csv(
            index=False, float_format="%.6f").encode()
        out["files_sha256"] = {"rig.yaml (generated)": hashlib.sha256(
                                   yaml.safe_dump(rig_to_dict(session.rig), sort_keys=False).encode()).hexdigest(),
                               "control_field.csv (generated)": hashlib.sha256(field_csv).hexdigest(),
                               "detections (generated)": table_sha256(session.detections)}
        out["seeds"] = {k: (session.metadata.get("synthetic", {}).get(k) or {}).get("seed")
                        for k in ("scene", "capture")}
    else:                                 # exactly the files that were read, under the names they were read by
        files = {}
        for label, p in session.files_read.items():
            p = Path(p)
            name = str(p.relative_to(session.path)) if p.resolve().is_relative_to(Path(session.path).resolve()) \
                else f"{label} ({p.resolve()})"
            files[name] = file_sha256(p)
        out["path"] = str(session.path)
        out["files_sha256"] = files
    for key in ("site", "operator", "customer", "date", "environment", "instruments"):
        if key in session.metadata:
            out[key] = session.metadata[key]
    times = session.frames if getattr(session, "frames", None) is not None else session.detections
    if times is not None and "time_s" in times and len(times):
        out["capture_span_s"] = float(times["time_s"].max() - times["time_s"].min())
    if getattr(session, "derived", None):       # e.g. detections extracted from the images: how, and from what
        out["derived"] = session.derived
    return out


def table_sha256(df: pd.DataFrame | None) -> str:
    """SHA-256 of a table in memory: its column names and each column's values (numbers as their
    little-endian bytes, text joined by a unit separator with missing cells empty); None: of nothing.
    Identifies generated data without writing it as text first.

    Parameters
    ----------
    df : pandas.DataFrame or None

    Returns
    -------
    str, 64 hex digits.
    """
    h = hashlib.sha256()
    for name in ([] if df is None else df.columns):
        col = df[name]
        h.update(f"\x1e{name}\x1e".encode())
        if isinstance(col.dtype, np.dtype) and col.dtype.kind in "iuf":
            h.update(np.ascontiguousarray(col.to_numpy(), dtype=col.dtype.newbyteorder("<")).tobytes())
        else:
            h.update("\x1f".join("" if pd.isna(v) else str(v) for v in col.to_numpy(object)).encode())
    return h.hexdigest()


def run_environment() -> dict:
    """What a result was computed with: the suite's version (package metadata), its main libraries,
    Python and the computer (a processing rate is a property of the computer as much as of the rig).

    Returns
    -------
    dict
    """
    import platform
    from importlib.metadata import PackageNotFoundError, version
    from .. import __version__
    libs = {}
    for dist in ("numpy", "scipy", "numba", "opencv-python-headless", "pandas", "weasyprint"):
        try:
            libs[dist] = version(dist)
        except PackageNotFoundError:
            libs[dist] = "not installed"
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            cpu = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), cpu)
    except OSError:
        pass
    import os
    import sys
    return {"rigval": __version__, "python": platform.python_version(), "libraries": libs,
            "platform": platform.platform(), "computer": f"{platform.node()}: {cpu}, {os.cpu_count()} logical cores",
            "command_line": [Path(sys.argv[0]).name] + sys.argv[1:] if sys.argv else []}
