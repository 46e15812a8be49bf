"""The interface every protocol implements: :class:`Protocol`, all that the command line, the report and
the history know of a protocol.

A protocol (built in, or a lab's own in its own distribution, see ``docs/plugins.md``) subclasses it.
Its file's keys are declared in a :class:`~rigval.protocols.spec.Schema` (:mod:`.spec`); a run gives a
:class:`~rigval.protocols.result.ProtocolResult` (:mod:`.result`). Both are importable from here too,
as plug-ins written for 0.3 import them.
"""

from __future__ import annotations

import abc
from pathlib import Path

import pandas as pd

from .result import (RESULT_FORMAT, RESULT_FORMAT_VERSION, ProtocolResult, _jsonable,  # noqa: F401
                     run_environment, session_provenance)
from .spec import (PROTOCOL_FORMAT_VERSION, ProtocolSpec, Schema, add_protocol_dir, derive_spec,  # noqa: F401
                   find_protocol_file, protocol_dirs, read_spec, validate_spec)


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
    measures_time : it times the computer (a processing rate): an acceptance runs it alone, after the
        protocols that run side by side, so that none shares the processor with it.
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
    measures_time: bool = False

    def load_session(self, path, open_session):
        """The session(s) the protocol runs on, from the folder ``path``; ``open_session(folder)``
        reads one session folder as the command line was asked to (detections or images)."""
        return open_session(path)

    @abc.abstractmethod
    def run(self, spec: ProtocolSpec, session=None, progress=None, executor=None) -> ProtocolResult:
        """Run on ``session`` (None: the synthetic session of the spec's scenario). Independent trials
        may spread over ``executor`` (``concurrent.futures`` style); results never depend on it, and a
        protocol without such trials ignores it. A built-in protocol's class sets ``run =
        staticmethod(run)``, its module's function of the same signature.

        Parameters
        ----------
        spec : ProtocolSpec, the protocol file read.
        session : what :meth:`load_session` gave (a Session, or the protocol's own collection of them), or
            None.
        progress : callable, optional, called with the number of steps done since its last call.
        executor : a ``concurrent.futures`` executor, optional (:mod:`rigval.parallel`).

        Returns
        -------
        ProtocolResult, its tables, verdicts, summary and provenance.
        """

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
