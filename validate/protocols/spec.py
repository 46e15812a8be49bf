"""A protocol file: its declared keys (:class:`Schema`), how it is read and checked, the checked spec.

A protocol file (YAML, ``protocols/<name>.yaml``) says which protocol it is, its version, its
parameters, its acceptance limits, the decision rule and the synthetic scenario used when no
session is given. Each protocol declares the keys it knows in a :class:`Schema`; loading checks
the file against it (:mod:`rigval.io.schema`) and names any unknown key (with "Did you mean"),
wrong type, value out of range or missing limit. Parameters several protocols take are declared
once, in :mod:`rigval.protocols.parameters`.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from ..io.errors import InputError
from ..io.rig_file import load_yaml
from ..io.schema import Field, check_mapping
from ..metrology.decision import RULES, Rule
from ..resources import protocol_dir

PROTOCOL_FORMAT_VERSION = 1

# the old tuple form of a parameter, (kind, default), as plug-ins written for 0.3 declare it
_KINDS = {"float_or_null": "float", "dict": "mapping"}


@dataclass(frozen=True)
class Schema:
    """Keys a protocol file may hold.

    Attributes
    ----------
    parameters : name -> :class:`~rigval.io.schema.Field`, or the tuple form ``(kind, default)`` with
        kind one of ``int, float, float_or_null, str, bool, list, list_of_float, dict``.
    limits : name -> ``(unit, description)``; each required unless named in ``optional_limits`` (those
        may be absent or null, and are then not judged).
    bounds : parameter -> ``(lowest, highest)``, inclusive, None open (for the tuple form).
    choices : text parameter -> allowed values (for the tuple form).
    positive_limits : limits that must be > 0 (all others >= 0).
    scenario_keys : the keys its ``scenario`` may hold.
    """

    parameters: dict
    limits: dict
    optional_limits: tuple = ()
    bounds: dict = field(default_factory=dict)
    choices: dict = field(default_factory=dict)
    positive_limits: tuple = ()
    scenario_keys: tuple = ("scene", "capture", "render", "motion", "reference", "sweep")

    def parameter_fields(self) -> dict:
        """Every parameter as a :class:`~rigval.io.schema.Field`."""
        out = {}
        for key, decl in self.parameters.items():
            if isinstance(decl, Field):
                out[key] = decl
                continue
            kind, default = decl
            lo, hi = self.bounds.get(key, (None, None))
            out[key] = Field(_KINDS.get(kind, kind), default, lo=lo, hi=hi, nullable=kind == "float_or_null",
                             choices=tuple(self.choices.get(key, ())))
        return out

    def limit_fields(self) -> dict:
        """Every limit as a :class:`~rigval.io.schema.Field`: a number >= 0 (> 0 where positive) in its unit."""
        return {key: Field("float", None, unit, lo=0.0, lo_open=key in self.positive_limits,
                           nullable=key in self.optional_limits, required=key not in self.optional_limits,
                           doc=desc)
                for key, (unit, desc) in self.limits.items()}


FILE_FIELDS = {
    "protocol": Field("str", required=True, doc="the protocol's name"),
    "format_version": Field("int", PROTOCOL_FORMAT_VERSION, choices=(PROTOCOL_FORMAT_VERSION,),
                            doc="the protocol file format's version"),
    "version": Field("any", required=True, doc="the protocol's version, e.g. \"1.0\""),
    "title": Field("str", None, nullable=True, doc="the report's heading"),
    "description": Field("str", "", doc="what the protocol does, for the report"),
    "parameters": Field("mapping", None, nullable=True, doc="the protocol's parameters"),
    "limits": Field("mapping", required=True, doc="the acceptance limits"),
    "decision_rule": Field("str", Rule.GUARDED, choices=tuple(RULES), doc="ISO 14253-1 / ILAC G8 rule"),
    "scenario": Field("mapping", None, nullable=True, doc="the synthetic session used without a session"),
}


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
    """Check a protocol file's content against the protocol's schema.

    Parameters
    ----------
    data : dict, the file's mapping.
    schema : Schema, the protocol's.
    path : the file, for the errors.

    Returns
    -------
    ProtocolSpec

    Raises
    ------
    InputError
        Naming the key or value refused.
    """
    top = check_mapping(path, data, FILE_FIELDS)
    version = top["version"]
    if isinstance(version, bool) or not isinstance(version, (str, int, float)) or not str(version).strip():
        raise InputError(path, f"{version!r} is not a version", field="version", expected='a text such as "1.0"')
    params = check_mapping(path, top["parameters"], schema.parameter_fields(), "parameters.")
    limits = check_mapping(path, top["limits"], schema.limit_fields(), "limits.")
    limits = {k: v for k, v in limits.items() if k in top["limits"] or k not in schema.optional_limits}
    scenario = dict(top["scenario"] or {})
    check_mapping(path, scenario, {k: Field("mapping", None, nullable=True) for k in schema.scenario_keys},
                  "scenario.")
    _check_scenario(path, scenario)
    text = Path(path).read_bytes() if Path(path).is_file() else json.dumps(data, sort_keys=True).encode()
    return ProtocolSpec(str(top["protocol"]), str(version), str(top["title"] or top["protocol"]),
                        str(top["description"]), params, limits, top["decision_rule"], scenario, str(path),
                        hashlib.sha256(text).hexdigest(), text.decode("utf-8", "replace"))


def _check_scenario(path, scenario: dict) -> None:
    """The scenario's parameter sets are checked when the file is read, not when a run reaches them."""
    from ..simulate.capture import CaptureConfig
    from ..simulate.render import RenderConfig
    from ..simulate.scene import SceneConfig
    for key, cls in (("scene", SceneConfig), ("capture", CaptureConfig), ("render", RenderConfig)):
        if scenario.get(key) is not None:
            cls.from_dict(scenario[key], path, f"scenario.{key}.")


_EXTRA_DIRS: list[Path] = []


def add_protocol_dir(folder) -> None:
    """Look up protocol files in ``folder`` too (the registry adds each plug-in's).

    Parameters
    ----------
    folder : path.
    """
    folder = Path(folder)
    if folder.is_dir() and folder not in _EXTRA_DIRS:
        _EXTRA_DIRS.append(folder)


def protocol_dirs() -> list[Path]:
    """Where protocol files are looked up: the folder installed with the package (the working
    copy's ``protocols/`` in an editable install), then the folders of plug-ins' protocol files.

    Returns
    -------
    list of Path
    """
    d = protocol_dir()
    return ([d] if d.is_dir() else []) + [p for p in _EXTRA_DIRS if p != d]


def find_protocol_file(name_or_path: str) -> Path:
    """A protocol file by path, or by name (``static_repeatability`` -> ``.../static_repeatability.yaml``).

    Parameters
    ----------
    name_or_path : str

    Returns
    -------
    Path

    Raises
    ------
    InputError
        When no such file is found (naming those that can be).
    """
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
    """Load and validate a protocol file.

    Parameters
    ----------
    name_or_path : str, as :func:`find_protocol_file` takes it.
    schemas : dict, protocol name -> its Schema.

    Returns
    -------
    ProtocolSpec
    """
    path = find_protocol_file(name_or_path)
    data = load_yaml(path)
    name = data.get("protocol")
    if name not in schemas:
        raise InputError(path, f"unknown protocol {name!r}", field="protocol", expected=f"one of {sorted(schemas)}")
    return validate_spec(data, schemas[name], path)


def derive_spec(spec: ProtocolSpec, parameters: dict | None = None, scenario: dict | None = None) -> ProtocolSpec:
    """A copy of ``spec`` with some parameters and scenario entries replaced (one level deep).

    Parameters
    ----------
    spec : ProtocolSpec
    parameters : dict, optional, parameter -> value.
    scenario : dict, optional, section -> its entries to replace.

    Returns
    -------
    ProtocolSpec
    """
    import copy
    from dataclasses import replace
    params = {**spec.parameters, **(parameters or {})}
    scen = copy.deepcopy(spec.scenario)
    for k, v in (scenario or {}).items():
        scen[k] = {**scen.get(k, {}), **v} if isinstance(v, dict) and isinstance(scen.get(k), dict) else v
    return replace(spec, parameters=params, scenario=scen)


