"""The protocols: one module per protocol over the common interface of :mod:`.base`.

Each module has ``NAME``, ``SCHEMA`` and ``run(spec, session=None, progress=None) ->
ProtocolResult``; with no session, ``run`` makes the synthetic session of the spec's scenario.
"""

from __future__ import annotations

from . import distance, dynamic, error_simulation, interim_check, operating_speed, static_repeatability
from .base import ProtocolResult, ProtocolSpec, find_protocol_file, protocol_dirs, read_spec, run_environment

PROTOCOLS = {m.NAME: m for m in (static_repeatability, distance, operating_speed, dynamic, error_simulation,
                                 interim_check)}
SCHEMAS = {name: m.SCHEMA for name, m in PROTOCOLS.items()}


def load_spec(name_or_path: str) -> ProtocolSpec:
    """A validated protocol file, by name or path."""
    return read_spec(name_or_path, SCHEMAS)


def run_protocol(spec: ProtocolSpec, session=None, progress=None, executor=None) -> ProtocolResult:
    """Run the protocol a spec names (on its synthetic scenario when ``session`` is None). Protocols
    with independent trials spread them over ``executor`` (``concurrent.futures`` style; see
    :mod:`rigval.parallel`); their results do not depend on it."""
    import inspect
    run = PROTOCOLS[spec.name].run
    kwargs = {"executor": executor} if "executor" in inspect.signature(run).parameters else {}
    result = run(spec, session, progress, **kwargs)
    result.provenance.setdefault("software", run_environment())
    return result


def available() -> list[str]:
    """Names of the protocol files that can be found (plan files are not protocols)."""
    return sorted({p.stem for d in protocol_dirs() for p in d.glob("*.yaml") if not p.stem.endswith("_plan")})


__all__ = ["PROTOCOLS", "ProtocolResult", "ProtocolSpec", "available", "find_protocol_file",
           "load_spec", "run_protocol"]
