"""What every protocol shares: its declared interface, its declarative file, its result object.

:class:`Protocol` is the interface the command line, the report and the history use; a protocol
(built in, or a lab's own in its own distribution, see ``docs/plugins.md``) subclasses it.

A protocol file (YAML, ``protocols/<name>.yaml``) says which protocol it is, its version,
its parameters, its acceptance limits, the decision rule and the synthetic scenario used
when no session is given. Each protocol module declares the keys it knows
(:class:`Schema`); loading checks the file against it and names any wrong key, wrong
type or missing limit. A :class:`ProtocolResult` holds tidy tables, verdicts and
provenance; it is saved as ``result.json`` plus one CSV per table and loads back
without rerunning anything.
"""

from __future__ import annotations

import abc
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..io.errors import InputError
from ..io.rig_file import load_yaml
from ..metrology.decision import RULES, Verdict
from ..resources import protocol_dir

RESULT_FORMAT = "rigval-result"
RESULT_FORMAT_VERSION = 1
PROTOCOL_FORMAT_VERSION = 1

_TYPES = {"int": (int,), "float": (int, float), "str": (str,), "bool": (bool,), "list": (list,),
          "dict": (dict,), "float_or_null": (int, float, type(None)), "list_of_float": (list,)}


@dataclass(frozen=True)
class Schema:
    """Keys a protocol file may hold: ``parameters`` name -> (type, default) and the limits
    (required, unless named in ``optional_limits``: those may be absent or null, and are then not judged)."""

    parameters: dict
    limits: dict                    # name -> (unit, description)
    optional_limits: tuple = ()
    bounds: dict = field(default_factory=dict)      # parameter -> (lowest, highest), inclusive; None: open
    choices: dict = field(default_factory=dict)     # text parameter -> allowed values
    positive_limits: tuple = ()                     # limits that must be > 0 (all others >= 0)
    scenario_keys: tuple = ("scene", "capture", "render", "motion", "reference", "sweep")


def _type_ok(value, kind: str) -> bool:
    if kind == "int":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind in ("float", "float_or_null"):
        if value is None:
            return kind == "float_or_null"
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if kind == "list_of_float":
        return isinstance(value, list) and all(_type_ok(v, "float") for v in value) and len(value) > 0
    return isinstance(value, _TYPES[kind])


@dataclass
class ProtocolSpec:
    """A validated protocol file."""

    name: str
    version: str
    title: str
    description: str
    parameters: dict
    limits: dict
    decision_rule: str
    scenario: dict
    path: str
    sha256: str
    text: str = ""

    def to_dict(self) -> dict:
        return {"protocol": self.name, "version": self.version, "title": self.title,
                "description": self.description, "parameters": self.parameters, "limits": self.limits,
                "decision_rule": self.decision_rule, "scenario": self.scenario, "path": self.path,
                "sha256": self.sha256, "text": self.text}


def validate_spec(data: dict, schema: Schema, path) -> ProtocolSpec:
    """Check a protocol file's content against the protocol's schema."""
    allowed = {"protocol", "format_version", "version", "title", "description", "parameters", "limits",
               "decision_rule", "scenario"}
    for key in data:
        if key not in allowed:
            raise InputError(path, f"unknown key '{key}'", field=key, expected=f"one of {sorted(allowed)}")
    for key in ("protocol", "version", "limits"):
        if key not in data:
            raise InputError(path, "missing", field=key)
    version = data.get("format_version", 1)
    if type(version) is not int or version != PROTOCOL_FORMAT_VERSION:
        raise InputError(path, f"format_version {data.get('format_version')!r} is not known",
                         field="format_version", expected=str(PROTOCOL_FORMAT_VERSION))
    params = dict(data.get("parameters") or {})
    for key, value in params.items():
        if key not in schema.parameters:
            raise InputError(path, f"unknown parameter '{key}'", field=f"parameters.{key}",
                             expected=f"one of {sorted(schema.parameters)}")
        kind, _ = schema.parameters[key]
        if not _type_ok(value, kind):
            raise InputError(path, f"value {value!r} has the wrong type", field=f"parameters.{key}",
                             expected=f"a {kind.replace('_', ' ')}")
        lo, hi = schema.bounds.get(key, (None, None))
        values = value if isinstance(value, list) else [value]
        if any(v is not None and ((lo is not None and v < lo) or (hi is not None and v > hi)) for v in values):
            raise InputError(path, f"value {value!r} is out of range", field=f"parameters.{key}",
                             expected=" and ".join(t for t in (f">= {lo:g}" if lo is not None else "",
                                                               f"<= {hi:g}" if hi is not None else "") if t))
        if key in schema.choices and value not in schema.choices[key]:
            raise InputError(path, f"value {value!r} is not known", field=f"parameters.{key}",
                             expected=f"one of {list(schema.choices[key])}")
    merged = {k: default for k, (_, default) in schema.parameters.items()}
    merged.update(params)
    limits = data.get("limits")
    if not isinstance(limits, dict):
        raise InputError(path, "must be a mapping of limit names to numbers", field="limits")
    for key, value in limits.items():
        if key not in schema.limits:
            raise InputError(path, f"unknown limit '{key}'", field=f"limits.{key}",
                             expected=f"one of {sorted(schema.limits)}")
        if value is None and key in schema.optional_limits:
            continue
        if not _type_ok(value, "float"):
            raise InputError(path, f"value {value!r} is not a number", field=f"limits.{key}",
                             expected=f"a number in {schema.limits[key][0]}")
        if value < 0 or (key in schema.positive_limits and value == 0):
            raise InputError(path, f"limit {value!r} is not possible", field=f"limits.{key}",
                             expected=f"a number {'>' if key in schema.positive_limits else '>='} 0 in "
                                      f"{schema.limits[key][0]}")
    for key in schema.limits:
        if key not in limits and key not in schema.optional_limits:
            raise InputError(path, "missing limit", field=f"limits.{key}",
                             expected=f"a number in {schema.limits[key][0]} ({schema.limits[key][1]})")
    rule = data.get("decision_rule", "guarded")
    if rule not in RULES:
        raise InputError(path, f"unknown decision rule {rule!r}", field="decision_rule", expected=f"one of {RULES}")
    scenario = dict(data.get("scenario") or {})
    for key in scenario:
        if key not in schema.scenario_keys:
            raise InputError(path, f"unknown scenario key '{key}'", field=f"scenario.{key}",
                             expected=f"one of {sorted(schema.scenario_keys)}")
    _check_scenario(path, scenario)
    text = Path(path).read_bytes() if Path(path).is_file() else json.dumps(data, sort_keys=True).encode()
    return ProtocolSpec(str(data["protocol"]), str(data["version"]), str(data.get("title", data["protocol"])),
                        str(data.get("description", "")), merged, dict(limits), rule, scenario, str(path),
                        hashlib.sha256(text).hexdigest(), text.decode("utf-8", "replace"))


def _check_scenario(path, scenario: dict) -> None:
    """The scenario's parameter sets are checked when the file is read, not when a run reaches them."""
    from ..simulate.capture import CaptureConfig
    from ..simulate.render import RenderConfig
    from ..simulate.scene import SceneConfig
    for key, cls in (("scene", SceneConfig), ("capture", CaptureConfig), ("render", RenderConfig)):
        value = scenario.get(key)
        if value is None:
            continue
        if not isinstance(value, dict):
            raise InputError(path, "must be a mapping", field=f"scenario.{key}", expected=f"{cls.__name__} parameters")
        try:
            cls.from_dict(value)
        except (ValueError, TypeError) as exc:
            raise InputError(path, str(exc), field=f"scenario.{key}") from None


_EXTRA_DIRS: list[Path] = []


def add_protocol_dir(folder) -> None:
    """Look up protocol files in ``folder`` too (the registry adds each plug-in's)."""
    folder = Path(folder)
    if folder.is_dir() and folder not in _EXTRA_DIRS:
        _EXTRA_DIRS.append(folder)


def protocol_dirs() -> list[Path]:
    """Where protocol files are looked up: the folder installed with the package (the working
    copy's ``protocols/`` in an editable install), then the folders of plug-ins' protocol files."""
    d = protocol_dir()
    return ([d] if d.is_dir() else []) + [p for p in _EXTRA_DIRS if p != d]


def find_protocol_file(name_or_path: str) -> Path:
    """A protocol file by path, or by name (``static_repeatability`` -> ``.../static_repeatability.yaml``)."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") and p.is_file():
        return p
    for d in protocol_dirs():
        cand = d / f"{name_or_path}.yaml"
        if cand.is_file():
            return cand
    known = sorted({q.stem for d in protocol_dirs() for q in d.glob("*.yaml") if not q.stem.endswith("_plan")})
    raise InputError(name_or_path, "no such protocol file", expected=f"a path or one of {known}")


def read_spec(name_or_path: str, schemas: dict) -> ProtocolSpec:
    """Load and validate a protocol file; ``schemas`` maps protocol names to their Schema."""
    path = find_protocol_file(name_or_path)
    data = load_yaml(path)
    name = data.get("protocol")
    if name not in schemas:
        raise InputError(path, f"unknown protocol {name!r}", field="protocol", expected=f"one of {sorted(schemas)}")
    return validate_spec(data, schemas[name], path)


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


def derive_spec(spec: ProtocolSpec, parameters: dict | None = None, scenario: dict | None = None) -> ProtocolSpec:
    """A copy of ``spec`` with some parameters and scenario entries replaced (one level deep)."""
    import copy
    from dataclasses import replace
    params = {**spec.parameters, **(parameters or {})}
    scen = copy.deepcopy(spec.scenario)
    for k, v in (scenario or {}).items():
        scen[k] = {**scen.get(k, {}), **v} if isinstance(v, dict) and isinstance(scen.get(k), dict) else v
    return replace(spec, parameters=params, scenario=scen)


class Protocol(abc.ABC):
    """The declared interface of a protocol: all that the command line, the report and the history
    know of it.

    Built-in protocols and plug-ins subclass it and set the class attributes; a plug-in registers
    its class (or an instance) under the entry-point group ``rigval.protocols``.

    Attributes
    ----------
    name : the ``protocol:`` value of its files.
    schema : the keys its files may hold (:class:`Schema`).
    protocol_file : its default protocol file; a plug-in's folder is searched for protocol files.
    session_help : what ``--session`` takes, for ``--help``.
    session_parts : a protocol made of others (the interim check): the names ``--session PART=FOLDER`` takes.
    tables : ``(table, caption, columns or None)`` of the result shown in the report, in order
        (what :meth:`report_tables` prints unless a protocol overrides it).
    prediction : its verdicts predict conformity (a simulation) rather than state a measured one;
        the report labels them as predictions.
    figures : ``(caption, function(result) -> matplotlib Figure)`` for the report.
    """

    name: str = ""
    schema: Schema = None
    protocol_file: Path | None = None
    session_help: str = "a session folder"
    session_parts: tuple = ()
    tables: tuple = ()
    figures: tuple = ()
    prediction: bool = False

    def load_session(self, path, open_session):
        """The session(s) the protocol runs on, from the folder ``path``; ``open_session(folder)``
        reads one session folder as the command line was asked to (detections or images)."""
        return open_session(path)

    @abc.abstractmethod
    def run(self, spec: ProtocolSpec, session=None, progress=None, executor=None) -> ProtocolResult:
        """Run on ``session`` (None: the synthetic session of the spec's scenario). Independent trials
        may spread over ``executor`` (``concurrent.futures`` style); results never depend on it."""

    def report_tables(self, result: ProtocolResult) -> list[tuple[str, pd.DataFrame, list]]:
        """``(caption, table, notes)`` the report prints, in order: by default the declared :attr:`tables`
        with their columns, as saved (the report gives them readable headers and rounds them)."""
        out = []
        for name, caption, columns in self.tables:
            if name in result.tables:
                t = result.tables[name]
                out.append((caption, t[[c for c in columns if c in t]] if columns else t, []))
        return out

    def metrics(self, result: ProtocolResult) -> list[dict]:
        """Metrics beyond the verdicts that the history keeps and the trends follow: dicts with
        ``name, value, u, unit, n, lower_limit, upper_limit``."""
        return []
