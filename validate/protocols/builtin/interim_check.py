"""Interim check (periodic recalibration check): a short repeatability burst and a few lengths.

Runs the static-repeatability and distance protocols with the check's shorter
parameters, under their own limits (their protocol files). The comparison with the
accepted baseline, and the recommendation, come from the run history
(:mod:`rigval.history.trend`), since they need earlier runs.
"""

from __future__ import annotations

from . import distance, static_repeatability
from ...io.errors import InputError
from ..base import Protocol, ProtocolResult, ProtocolSpec, Schema, derive_spec, read_spec

NAME = "interim_check"
PARTS = (static_repeatability.NAME, distance.NAME)
SCHEMA = Schema(
    parameters={"repeatability_frames": ("int", 100), "n_lengths": ("int", 3), "frames_per_station": ("int", 150),
                "alpha": ("float", 0.01)},
    limits={},
    bounds={"repeatability_frames": (2, None), "n_lengths": (1, None), "frames_per_station": (2, None),
            "alpha": (1e-6, 0.5)},
)


def run(spec: ProtocolSpec, session=None, progress=None, executor=None) -> ProtocolResult:
    """``session``: None (synthetic), or a dict with the captured 'static_repeatability' and 'distance'
    sessions; a captured check with a part missing is refused (a part is never simulated beside a capture)."""
    p = spec.parameters
    sessions = session or {}
    missing = [name for name in PARTS if sessions and name not in sessions]
    if missing:
        raise InputError("--session", f"the captured check has no session for {', '.join(missing)}",
                         field="--session", expected=f"a captured session for every part: {', '.join(PARTS)}",
                         hint=" ".join(f"--session {name}=FOLDER" for name in missing))
    protocols = {name: part for name, part in ((static_repeatability.NAME, static_repeatability.PROTOCOL),
                                                (distance.NAME, distance.PROTOCOL))}
    schemas = {name: part.schema for name, part in protocols.items()}
    rep_spec = derive_spec(read_spec(static_repeatability.NAME, schemas),
                           scenario={**spec.scenario, "capture": {**spec.scenario.get("capture", {}),
                                                                  "n_frames": p["repeatability_frames"]}})
    dist_spec = derive_spec(read_spec(distance.NAME, schemas),
                            parameters={"n_lengths": p["n_lengths"], "frames_per_station": p["frames_per_station"],
                                        "fit_every": 1},
                            scenario=spec.scenario)
    parts = [protocols[name].run(part_spec, sessions.get(name), progress, executor=executor)   # the interface
             for name, part_spec in ((static_repeatability.NAME, rep_spec), (distance.NAME, dist_spec))]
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
    # both parts' sessions, each marked with its part: the history hashes and the report lists both
    both = [{**r.provenance["session"], "part": r.protocol} for r in parts if r.provenance.get("session")]
    serials = {s.get("rig_serial") for s in both}
    if len(serials) > 1:
        raise InputError("--session", f"the parts were measured on different rigs: {sorted(map(str, serials))}",
                         field="--session", expected="one rig's sessions for every part of the check")
    return ProtocolResult(NAME, spec.version, spec.title, spec_doc, tables, verdicts, summary,
                          {"sessions": both, "parts": provenance})


class InterimCheck(Protocol):
    """Interim check: a short repeatability burst and a few lengths, compared with the baseline."""

    name = NAME
    schema = SCHEMA
    session_help = "PART=FOLDER, a captured session for each part"
    session_parts = PARTS

    run = staticmethod(run)

    def metrics(self, result):
        return static_repeatability.PROTOCOL.metrics(result) + distance.PROTOCOL.metrics(result)


PROTOCOL = InterimCheck()
