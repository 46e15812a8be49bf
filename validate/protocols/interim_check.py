"""Interim check (periodic recalibration check): a short repeatability burst and a few lengths.

Runs the static-repeatability and distance protocols with the check's shorter
parameters, under their own limits (their protocol files). The comparison with the
accepted baseline, and the recommendation, come from the run history
(:mod:`rigval.history.trend`), since they need earlier runs.
"""

from __future__ import annotations

from . import distance, static_repeatability
from ..io.errors import InputError
from .base import Protocol, ProtocolResult, ProtocolSpec, Schema, derive_spec, read_spec

NAME = "interim_check"
PARTS = (static_repeatability.NAME, distance.NAME)
SCHEMA = Schema(
    parameters={"repeatability_frames": ("int", 100), "n_lengths": ("int", 3), "frames_per_station": ("int", 150),
                "alpha": ("float", 0.01)},
    limits={},
    bounds={"repeatability_frames": (2, None), "n_lengths": (1, None), "frames_per_station": (2, None),
            "alpha": (1e-6, 0.5)},
)


def run(spec: ProtocolSpec, session=None, progress=None) -> ProtocolResult:
    """``session``: None (synthetic), or a dict with the captured 'static_repeatability' and 'distance'
    sessions; a captured check with a part missing is refused (a part is never simulated beside a capture)."""
    p = spec.parameters
    sessions = session or {}
    missing = [name for name in PARTS if sessions and name not in sessions]
    if missing:
        raise InputError("--session", f"the captured check has no session for {', '.join(missing)}",
                         field="--session", expected=f"a captured session for every part: {', '.join(PARTS)}",
                         hint=" ".join(f"--session {name}=FOLDER" for name in missing))
    schemas = {static_repeatability.NAME: static_repeatability.SCHEMA, distance.NAME: distance.SCHEMA}
    rep_spec = derive_spec(read_spec(static_repeatability.NAME, schemas),
                           scenario={**spec.scenario, "capture": {**spec.scenario.get("capture", {}),
                                                                  "n_frames": p["repeatability_frames"]}})
    dist_spec = derive_spec(read_spec(distance.NAME, schemas),
                            parameters={"n_lengths": p["n_lengths"], "frames_per_station": p["frames_per_station"],
                                        "fit_every": 1},
                            scenario=spec.scenario)
    parts = [static_repeatability.run(rep_spec, sessions.get("static_repeatability"), progress),
             distance.run(dist_spec, sessions.get("distance"), progress)]
    tables, verdicts, summary, provenance, limits = {}, [], {}, {}, {}
    for r in parts:
        tables.update(r.tables)
        verdicts += r.verdicts
        summary.update({f"{r.protocol}.{k}": v for k, v in r.summary.items()})
        provenance[r.protocol] = r.provenance
        limits.update(r.spec["limits"])
    spec_doc = spec.to_dict()
    spec_doc["limits"] = limits
    spec_doc["parts"] = {r.protocol: r.spec for r in parts}
    return ProtocolResult(NAME, spec.version, spec.title, spec_doc, tables, verdicts, summary,
                          {"session": provenance["static_repeatability"].get("session", {}), "parts": provenance})


class InterimCheck(Protocol):
    """Interim check: a short repeatability burst and a few lengths, compared with the baseline."""

    name = NAME
    schema = SCHEMA
    session_help = "PART=FOLDER, a captured session for each part"
    session_parts = PARTS

    def run(self, spec, session=None, progress=None, executor=None):
        return run(spec, session, progress)

    def metrics(self, result):
        return static_repeatability.PROTOCOL.metrics(result) + distance.PROTOCOL.metrics(result)


PROTOCOL = InterimCheck()
