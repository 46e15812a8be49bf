"""The protocols and their registry.

Each protocol is a :class:`~.base.Protocol` (name, schema, session loading, ``run``, its report
tables and figures, its history metrics). The built-in ones are the modules of :mod:`.builtin` that
define ``PROTOCOL`` (found by walking it: a new one is its module and its file, nothing else); the
modules beside it are what every protocol shares (the interface, files, results, parameters,
scenarios, stations, figures, the paper's tables, the acceptance plan); a lab's own ship in their own distributions and register under the entry-point group
``rigval.protocols`` (see ``docs/plugins.md``). Nothing outside a protocol's module and its file
knows a protocol by name: the command line, the report and the history go through
:func:`protocol_for`.
"""

from __future__ import annotations

import functools
import importlib
import pkgutil
import warnings
from importlib.metadata import entry_points
from pathlib import Path

from .builtin import interim_check
from .base import (Protocol, ProtocolResult, ProtocolSpec, add_protocol_dir, find_protocol_file, protocol_dirs,
                   read_spec, run_environment)

from ..resources import PROTOCOL_ENTRY_POINTS as ENTRY_POINT_GROUP
#: The protocol ``rigval check`` runs by default.
DEFAULT_CHECK = interim_check.NAME


@functools.lru_cache(maxsize=1)
def registry() -> dict:
    """``{name: Protocol}``: the built-in protocols, then those of installed plug-ins (a plug-in may not
    replace a built-in one). A plug-in's protocol file folder joins the protocol file search.

    Returns
    -------
    dict, protocol name -> :class:`Protocol`.
    """
    found = {}
    from . import builtin
    for info in sorted(pkgutil.iter_modules(builtin.__path__), key=lambda m: m.name):
        protocol = getattr(importlib.import_module(f"{builtin.__name__}.{info.name}"), "PROTOCOL", None)
        if isinstance(protocol, Protocol):
            found[protocol.name] = protocol
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            obj = ep.load()
            obj = obj() if isinstance(obj, type) else obj
        except Exception as exc:          # a broken plug-in must not take the suite down with it
            warnings.warn(f"protocol plug-in {ep.name!r} ({ep.value}) failed to load: {exc}", stacklevel=2)
            continue
        if not isinstance(obj, Protocol) or not obj.name or obj.schema is None:
            warnings.warn(f"protocol plug-in {ep.name!r} ({ep.value}) is not a rigval Protocol with a name and a "
                          "schema; left out", stacklevel=2)
            continue
        if obj.name in found:
            warnings.warn(f"protocol plug-in {ep.name!r} names {obj.name!r}, which exists; left out", stacklevel=2)
            continue
        found[obj.name] = obj
        if obj.protocol_file is not None:
            add_protocol_dir(Path(obj.protocol_file).parent)
    return found


def protocol_for(name: str) -> Protocol | None:
    """The protocol of that name, or None when it is not installed (an old result of a removed plug-in).

    Parameters
    ----------
    name : str

    Returns
    -------
    Protocol or None
    """
    return registry().get(name)


def schemas() -> dict:
    """Every installed protocol's parameter schema, for reading protocol files.

    Returns
    -------
    dict, protocol name -> its schema (key -> :class:`rigval.io.schema.Field`).
    """
    return {name: p.schema for name, p in registry().items()}


def load_spec(name_or_path: str) -> ProtocolSpec:
    """A validated protocol file, by name or path.

    Parameters
    ----------
    name_or_path : str, a protocol file's name (found in the protocol folders) or its path.

    Returns
    -------
    ProtocolSpec

    Raises
    ------
    InputError
        For a file not found, or a key or value its protocol's schema refuses.
    """
    registry()                                   # plug-ins' protocol files are found too
    return read_spec(name_or_path, schemas())


def prediction_defaults() -> dict:
    """The parameters of the built-in prediction protocol's file (the error simulation): the sizes of the error
    sources a prediction assumes where the lab states nothing.

    Returns
    -------
    dict, parameter -> value.
    """
    name = next(n for n, p in registry().items() if getattr(p, "prediction", False) and n in available())
    return dict(load_spec(name).parameters)


def run_protocol(spec: ProtocolSpec, session=None, progress=None, executor=None) -> ProtocolResult:
    """Run the protocol a spec names (on its synthetic scenario when ``session`` is None). Protocols
    with independent trials spread them over ``executor`` (``concurrent.futures`` style; see
    :mod:`rigval.parallel`); their results do not depend on it.

    Parameters
    ----------
    spec : ProtocolSpec
    session : the session(s) the protocol loads, or None.
    progress : callable, optional, called with the steps done.
    executor : optional, a ``concurrent.futures`` executor.

    Returns
    -------
    ProtocolResult
    """
    result = registry()[spec.name].run(spec, session, progress, executor=executor)
    result.provenance.setdefault("software", run_environment())
    return result


def available() -> list[str]:
    """Names of the protocol files that can be found (plan files are not protocols).

    Returns
    -------
    list of str, sorted.
    """
    registry()
    return sorted({p.stem for d in protocol_dirs() for p in d.glob("*.yaml") if not p.stem.endswith("_plan")})


__all__ = ["DEFAULT_CHECK", "ENTRY_POINT_GROUP", "Protocol", "ProtocolResult", "ProtocolSpec", "available",
           "find_protocol_file", "load_spec", "prediction_defaults", "protocol_for", "registry", "run_protocol",
           "schemas"]
