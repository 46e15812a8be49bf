"""The run history: every run recorded in a local SQLite database, append-only (the store: records and queries,
behind one transaction context manager; the database's schema in :mod:`.schema`, its chains in :mod:`.chain`).

A run row holds the rig serial, the protocol and its version, dates, operator, the
input files' SHA-256, the outcome and the report's path and hash; its metrics (value,
standard uncertainty, unit, sample count, limits) and verdicts sit in their own
tables. Triggers refuse any UPDATE or DELETE (also the delete hidden in ``INSERT OR
REPLACE``: recursive triggers are on): a recorded run is never changed, a correction is a
new run whose ``corrects`` names the old one. Each run is chained to the one before by a
SHA-256 over its row, metrics and verdicts (table ``run_chain``), so a change made behind
the suite's back, with another SQLite client, is found by :meth:`History.verify` (unless the
forger recomputes every later link: keep the last link, which ``rigval history verify``
prints, outside the database). Writers take an immediate transaction with a busy timeout, so
two processes writing at once both land; a new database is built under a temporary name and
linked into place, so simultaneous first uses all open the same whole file. A damaged or
foreign file is inspected read-only, reported, and left byte for byte as it was.

Every row is on a chain from the history's first (``meta.chain_from``; rows recorded by versions before the
chain are counted as such): a run inserted without its link, a link removed, rows of a run never recorded,
all are problems :meth:`History.verify` names, as is a run folder's sealed file (``run_files``: results and
plan, hashed at the run) or a recorded report file (any revision) that changed. ``report_chain`` chains the
report rows the same way.

Later tables join older files when they are opened (the schema stays 1: nothing is changed,
only added): ``run_data`` says whether a run's sessions were synthetic or captured (it joins the
run's chain link where recorded), and ``reports`` lists every report file issued, by report id,
revision and state (draft or signed), with its SHA-256, the date, the reason of a reissue and the
revision it supersedes. ``run_calibration`` (from 0.6.0) names the rig calibration a run measured with
and, for a recalibration (kind ``calibration``), the calibration it corrects: the trend report shows a
recalibration as an event between the checks.
"""

from __future__ import annotations

import json
import os
import uuid
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..io.errors import InputError
from ..vocabulary import Vocabulary
from . import chain, schema
from .chain import Verification  # noqa: F401  (the result of History.verify)

ENV_VAR = "RIGVAL_HISTORY"


def default_path() -> Path:
    """``$RIGVAL_HISTORY`` or ``rigval-history.sqlite`` in the working folder.

    Returns
    -------
    Path
    """
    return Path(os.environ.get(ENV_VAR, "rigval-history.sqlite"))


class RunKind(Vocabulary):
    """What a recorded run was."""
    ACCEPTANCE = "acceptance"      # rigval acceptance
    CHECK = "check"                # rigval check (an interim check against the baseline)
    PROTOCOL = "protocol"          # one protocol on its own
    CALIBRATION = "calibration"    # rigval recalibrate: an event in the rig's history, not a measurement


@dataclass
class RunRecord:
    """What is recorded of one run (metrics and verdicts as DataFrames)."""

    rig_serial: str
    kind: str                      # a RunKind
    protocol: str
    protocol_version: str
    run_date: str                  # ISO date (or date-time) of the measurement
    outcome: str
    metrics: pd.DataFrame          # name, value, u, unit, n, lower_limit, upper_limit
    verdicts: pd.DataFrame         # criterion, value, U, unit, lower_limit, upper_limit, rule, outcome
    operator: str = ""
    is_baseline: bool = False
    corrects: int | None = None
    inputs_sha256: dict | None = None
    report_path: str = ""
    report_sha256: str = ""
    software_version: str = ""
    note: str = ""
    data_kind: str = ""            # 'synthetic' (simulated sessions) or 'captured'; '' for runs before 0.3
    files: dict | None = None      # the run folder's sealed files: {path relative to the folder: SHA-256}
    calibration_id: str = ""       # the rig calibration measured with (a recalibration: the new one); '' before 0.6
    parent_calibration_id: str = ""  # a recalibration's: the calibration it corrects


class History:
    """A run history database. Opening checks that the file is one; ``create`` makes a new one
    when the file does not exist (otherwise a missing file is an input error)."""

    def __init__(self, path=None, timeout_s: float = 30.0, create: bool = True):
        self.path = Path(path) if path is not None else default_path()
        self.timeout_s = timeout_s
        if self.path.is_dir():
            raise InputError(self.path, "is a folder", expected="a run-history database file")
        if not self.path.exists():
            if not create:
                raise InputError(self.path, "no such run history", expected="the path of an existing history",
                                 hint="check the --history path (rigval acceptance and check create one)")
            schema.create_database(self.path)
        schema.inspect_database(self.path, self.timeout_s)
        with self.transaction() as con:
            schema.upgrade(con)

    @contextmanager
    def transaction(self, write: bool = False):
        """A connection to the history, closed after the block; ``write``: inside an immediate transaction,
        committed when the block ends and rolled back when it raises (two processes writing at once both land,
        one after the other)."""
        con = schema.connect(self.path, self.timeout_s)
        try:
            if write:
                con.execute("BEGIN IMMEDIATE")
            yield con
            if write:
                con.execute("COMMIT")
        except BaseException:
            if write and con.in_transaction:
                con.execute("ROLLBACK")
            raise
        finally:
            con.close()

    def verify(self, head: str | None = None) -> Verification:
        """Check every row and every recorded file against the chains (:func:`rigval.history.chain.verify`)."""
        return chain.verify(self.path, self.timeout_s, head)

    def head(self) -> tuple[int | None, str]:
        """``(run id, link)`` of the last run on the chain (``(None, "")`` for an empty history)."""
        with self.transaction() as con:
            last = con.execute("SELECT run_id, sha256 FROM run_chain ORDER BY run_id DESC LIMIT 1").fetchone()
        return (int(last[0]), last[1]) if last else (None, "")

    def run_files(self, run_id: int) -> dict:
        """The files sealed at a run: ``{path relative to its folder: SHA-256}``."""
        with self.transaction() as con:
            return dict(con.execute("SELECT path, sha256 FROM run_files WHERE run_id = ?", (int(run_id),)).fetchall())

    def record(self, run: RunRecord) -> int:
        """Append a run with its metrics and verdicts in one transaction; returns its run id."""
        import datetime as dt
        from .. import __version__
        with self.transaction(write=True) as con:
            cur = con.execute(
                "INSERT INTO runs (uuid, recorded_at, run_date, rig_serial, kind, protocol, protocol_version, "
                "operator, outcome, is_baseline, corrects, inputs_sha256, report_path, report_sha256, "
                "software_version, note) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                (str(uuid.uuid4()), dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"), run.run_date,
                 run.rig_serial, run.kind, run.protocol, run.protocol_version, run.operator, run.outcome,
                 int(run.is_baseline), run.corrects, json.dumps(run.inputs_sha256 or {}, sort_keys=True),
                 str(Path(run.report_path).resolve()) if run.report_path else "", run.report_sha256,
                 run.software_version or __version__, run.note))
            run_id = cur.lastrowid
            m = run.metrics
            con.executemany("INSERT INTO metrics VALUES (?,?,?,?,?,?,?,?)",
                            [(run_id, r.name, _f(r.value), _f(r.u), r.unit, _i(r.n), _f(r.lower_limit),
                              _f(r.upper_limit)) for r in m.itertuples(index=False)])
            v = run.verdicts
            con.executemany("INSERT INTO verdicts VALUES (?,?,?,?,?,?,?,?,?)",
                            [(run_id, r.criterion, _f(r.value), _f(r.U), r.unit, _f(r.lower_limit),
                              _f(r.upper_limit), r.rule, r.outcome) for r in v.itertuples(index=False)])
            if run.data_kind:
                con.execute("INSERT INTO run_data VALUES (?, ?)", (run_id, run.data_kind))
            if run.calibration_id:
                con.execute("INSERT INTO run_calibration VALUES (?, ?, ?)",
                            (run_id, run.calibration_id, run.parent_calibration_id or None))
            con.executemany("INSERT INTO run_files VALUES (?, ?, ?)",
                            [(run_id, path, sha) for path, sha in sorted((run.files or {}).items())])
            last = con.execute("SELECT sha256 FROM run_chain ORDER BY run_id DESC LIMIT 1").fetchone()
            con.execute("INSERT INTO run_chain VALUES (?, ?)", (run_id, chain.run_link(con, run_id, last[0] if last else "")))
        return int(run_id)

    def runs(self, rig_serial: str | None = None, protocol: str | None = None, since: str | None = None,
             until: str | None = None, kind: str | None = None) -> pd.DataFrame:
        """Runs matching the filters, oldest first (dates compared as times: a date alone as ``until``
        includes its whole day)."""
        from ..io.dates import in_period
        q, args = ("SELECT runs.*, COALESCE(run_data.data_kind, '') AS data_kind, "
                   "COALESCE(run_calibration.calibration_id, '') AS calibration_id, "
                   "COALESCE(run_calibration.parent_calibration_id, '') AS parent_calibration_id FROM runs "
                   "LEFT JOIN run_data USING (run_id) LEFT JOIN run_calibration USING (run_id) WHERE 1=1"), []
        for col, val in (("rig_serial", rig_serial), ("protocol", protocol), ("kind", kind)):
            if val is not None:
                q += f" AND {col} = ?"
                args.append(val)
        with self.transaction() as con:
            runs = pd.read_sql_query(q, con, params=args)
        if runs.empty:
            return runs
        from ..io.dates import as_utc
        runs = runs[in_period(runs["run_date"], since, until).to_numpy()]
        order = as_utc(runs["run_date"]).to_numpy()
        return runs.iloc[np.lexsort((runs["run_id"].to_numpy(), order))].reset_index(drop=True)

    def record_report(self, report_id: str, revision: int, state: str, path, issued: str, run_id: int | None = None,
                      reason: str = "", supersedes: int | None = None) -> str:
        """Record an issued report file (``state``: 'draft' or 'signed') with its SHA-256; returns the hash.
        A reissue is a new revision naming the one it supersedes and why; nothing recorded is changed."""
        import datetime as dt
        import hashlib
        sha = hashlib.sha256(Path(path).read_bytes()).hexdigest()
        with self.transaction(write=True) as con:
            cur = con.execute("INSERT OR IGNORE INTO reports VALUES (?,?,?,?,?,?,?,?,?,?)",
                              (report_id, int(revision), state, run_id, issued,
                               dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
                               str(Path(path).resolve()), sha, reason, supersedes))
            if cur.rowcount:
                key = (report_id, int(revision), state, sha)
                last = con.execute("SELECT sha256 FROM report_chain ORDER BY seq DESC LIMIT 1").fetchone()
                con.execute("INSERT INTO report_chain (report_id, revision, state, file_sha256, sha256) "
                            "VALUES (?, ?, ?, ?, ?)", (*key, chain.report_link(con, key, last[0] if last else "")))
        return sha

    def reports(self, report_id: str | None = None) -> pd.DataFrame:
        """The recorded report files, oldest first."""
        q, args = "SELECT * FROM reports", []
        if report_id is not None:
            q, args = q + " WHERE report_id = ?", [report_id]
        with self.transaction() as con:
            return pd.read_sql_query(q + " ORDER BY report_id, revision, recorded_at", con, params=args)

    def metrics(self, run_ids) -> pd.DataFrame:
        ids = [int(i) for i in run_ids]
        if not ids:
            return pd.DataFrame(columns=["run_id", "name", "value", "u", "unit", "n", "lower_limit", "upper_limit"])
        with self.transaction() as con:
            return pd.read_sql_query(f"SELECT * FROM metrics WHERE run_id IN ({','.join('?' * len(ids))})", con,
                                     params=ids)

    def baseline(self, rig_serial: str) -> pd.Series | None:
        """The accepted baseline: the latest run of this rig marked as baseline."""
        r = self.runs(rig_serial)
        r = r[r["is_baseline"] == 1]
        return None if r.empty else r.iloc[-1]

    def export_csv(self, path, overwrite: bool = False, **filters) -> pd.DataFrame:
        """Runs with their metrics, one row per metric, as CSV (an earlier export is replaced only
        when the new one is complete)."""
        from ..io.errors import atomic_write
        runs = self.runs(**filters)
        table = runs.merge(self.metrics(runs["run_id"]), on="run_id", how="left")
        with atomic_write(path, overwrite=overwrite, newline="") as fh:
            table.to_csv(fh, index=False, float_format="%.10g")
        return table


def _f(v):
    return None if v is None or (isinstance(v, float) and not np.isfinite(v)) else float(v)


def _i(v):
    return None if v is None or (isinstance(v, float) and not np.isfinite(v)) else int(v)
