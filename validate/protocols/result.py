"""What a protocol run gives: :class:`ProtocolResult` (tables, verdicts, provenance), saved and loaded
as ``result.json`` plus one CSV per table, and the provenance of sessions and of the computer."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..metrology.decision import Verdict

RESULT_FORMAT = "rigval-result"
RESULT_FORMAT_VERSION = 1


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

    @classmethod
    def load(cls, folder) -> "ProtocolResult":
        from ..io.errors import read_json_document
        folder = Path(folder)
        doc = read_json_document(folder / "result.json", RESULT_FORMAT, (RESULT_FORMAT_VERSION,))
        # identifiers stay text ("007" is not 7, "NA" is a camera name); only empty cells are missing
        text = doc.get("text_columns", {})
        tables = {n: pd.read_csv(folder / f"{n}.csv", dtype={c: str for c in text.get(n, [])},
                                 keep_default_na=False, na_values=[""]) for n in doc["tables"]}
        verdicts = []
        for v in doc["verdicts"]:
            v = {k: (np.nan if x is None and k in ("value", "U", "margin", "risk", "k", "U_low") else x)
                 for k, x in v.items() if k != "rule_text"}
            verdicts.append(Verdict(**v))
        return cls(doc["protocol"], doc["version"], doc["title"], doc["spec"], tables, verdicts, doc["summary"],
                   doc["provenance"], doc.get("notes", []))


def session_provenance(session) -> dict:
    """Identification of a session for the report: id, rig serial, files and their SHA-256."""
    out = {"session_id": session.metadata.get("session_id", ""), "rig_serial": session.rig.serial,
           "calibration_id": session.rig.calibration_id, "synthetic": "synthetic" in session.metadata,
           # the item as its calibration file describes it, for the report
           "rig": {**{k: str(session.rig.metadata[k]) for k in ("maker", "model", "description")
                      if session.rig.metadata.get(k)},
                   "cameras": {c.name: c.serial for c in session.rig.cameras}}}
    if session.path is None:              # an in-memory (synthetic) session: hash what was generated
        det = session.detections.to_csv(index=False, float_format="%.6f").encode() if session.detections is not None \
            else b""
        import yaml
        from ..io.rig_file import rig_to_dict
        f = session.control_field
        field_csv = pd.DataFrame({"led_id": f.ids, "x": f.xyz[:, 0], "y": f.xyz[:, 1], "z": f.xyz[:, 2]}).to_csv(
            index=False, float_format="%.6f").encode()
        out["files_sha256"] = {"rig.yaml (generated)": hashlib.sha256(
                                   yaml.safe_dump(rig_to_dict(session.rig), sort_keys=False).encode()).hexdigest(),
                               "control_field.csv (generated)": hashlib.sha256(field_csv).hexdigest(),
                               "detections.csv (generated)": hashlib.sha256(det).hexdigest()}
        out["seeds"] = {k: (session.metadata.get("synthetic", {}).get(k) or {}).get("seed")
                        for k in ("scene", "capture")}
    else:                                 # exactly the files that were read, under the names they were read by
        files = {}
        for label, p in session.files_read.items():
            p = Path(p)
            name = str(p.relative_to(session.path)) if p.resolve().is_relative_to(Path(session.path).resolve()) \
                else f"{label} ({p.resolve()})"
            files[name] = hashlib.sha256(p.read_bytes()).hexdigest()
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


def run_environment() -> dict:
    """What a result was computed with: the suite's version (package metadata), its main libraries,
    Python and the computer (a processing rate is a property of the computer as much as of the rig)."""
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
