"""The run history: every run recorded in a local SQLite database, append-only.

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

Two later tables join older files when they are opened (the schema stays 1: nothing is changed,
only added): ``run_data`` says whether a run's sessions were synthetic or captured (it joins the
run's chain link where recorded), and ``reports`` lists every report file issued, by report id,
revision and state (draft or signed), with its SHA-256, the date, the reason of a reissue and the
revision it supersedes.
"""

from __future__ import annotations

import json
import os
import sqlite3
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..io.errors import InputError

SCHEMA_VERSION = 1
ENV_VAR = "RIGVAL_HISTORY"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    run_id INTEGER PRIMARY KEY AUTOINCREMENT,
    uuid TEXT NOT NULL UNIQUE,
    recorded_at TEXT NOT NULL,
    run_date TEXT NOT NULL,
    rig_serial TEXT NOT NULL,
    kind TEXT NOT NULL,
    protocol TEXT NOT NULL,
    protocol_version TEXT NOT NULL,
    operator TEXT,
    outcome TEXT NOT NULL,
    is_baseline INTEGER NOT NULL DEFAULT 0,
    corrects INTEGER REFERENCES runs(run_id),
    inputs_sha256 TEXT,
    report_path TEXT,
    report_sha256 TEXT,
    software_version TEXT,
    note TEXT
);
CREATE TABLE IF NOT EXISTS metrics (
    run_id INTEGER NOT NULL REFERENCES runs(run_id),
    name TEXT NOT NULL, value REAL, u REAL, unit TEXT, n INTEGER, lower_limit REAL, upper_limit REAL
);
CREATE TABLE IF NOT EXISTS verdicts (
    run_id INTEGER NOT NULL REFERENCES runs(run_id),
    criterion TEXT NOT NULL, value REAL, U REAL, unit TEXT, lower_limit REAL, upper_limit REAL,
    rule TEXT, outcome TEXT
);
CREATE TABLE IF NOT EXISTS run_chain (
    run_id INTEGER PRIMARY KEY REFERENCES runs(run_id),
    sha256 TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS run_data (
    run_id INTEGER PRIMARY KEY REFERENCES runs(run_id),
    data_kind TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS reports (
    report_id TEXT NOT NULL,
    revision INTEGER NOT NULL,
    state TEXT NOT NULL,
    run_id INTEGER REFERENCES runs(run_id),
    issued TEXT NOT NULL,
    recorded_at TEXT NOT NULL,
    path TEXT NOT NULL,
    sha256 TEXT NOT NULL,
    reason TEXT,
    supersedes INTEGER,
    PRIMARY KEY (report_id, revision, state, sha256)
);
CREATE INDEX IF NOT EXISTS runs_by_rig ON runs (rig_serial, run_date);
CREATE INDEX IF NOT EXISTS metrics_by_run ON metrics (run_id);
"""
_TRIGGERS = [f"""CREATE TRIGGER IF NOT EXISTS {t}_no_{op.lower()} BEFORE {op} ON {t}
BEGIN SELECT RAISE(ABORT, 'the run history is append-only: record a correcting run instead'); END;"""
             for t in ("runs", "metrics", "verdicts", "run_chain", "run_data", "reports") for op in ("UPDATE", "DELETE")]
APPLICATION = "rigval run history"


def default_path() -> Path:
    """``$RIGVAL_HISTORY`` or ``rigval-history.sqlite`` in the working folder."""
    return Path(os.environ.get(ENV_VAR, "rigval-history.sqlite"))


@dataclass
class RunRecord:
    """What is recorded of one run (metrics and verdicts as DataFrames)."""

    rig_serial: str
    kind: str                      # 'acceptance', 'check' or 'protocol'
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
            self._create()
        self._inspect()
        con = self._connect()
        try:
            con.executescript(_SCHEMA + "\n".join(_TRIGGERS))       # an older history gains run_chain
        finally:
            con.close()

    def _create(self) -> None:
        """Build the database under a temporary name, then link it into place: of several processes
        creating it at once, one link wins and every process opens that same whole file."""
        import tempfile
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".partial", dir=self.path.parent)
        os.close(fd)
        try:
            con = sqlite3.connect(tmp, isolation_level=None)
            try:
                con.executescript(_SCHEMA + "\n".join(_TRIGGERS))
                con.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
                con.execute("INSERT INTO meta VALUES ('application', ?)", (APPLICATION,))
            finally:
                con.close()
            try:
                os.link(tmp, self.path)
            except FileExistsError:
                pass                                   # another process made it first: use theirs
        finally:
            os.unlink(tmp)

    def _inspect(self) -> None:
        """Look before writing: a read-only check that the file is a whole rigval history."""
        try:
            con = sqlite3.connect(f"{self.path.resolve().as_uri()}?mode=ro", uri=True, timeout=self.timeout_s)
            try:
                ok = con.execute("PRAGMA quick_check").fetchone()[0]
                if ok != "ok":
                    raise sqlite3.DatabaseError(ok)
                tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
                meta = dict(con.execute("SELECT key, value FROM meta").fetchall()) if "meta" in tables else {}
            finally:
                con.close()
        except sqlite3.DatabaseError as exc:
            raise InputError(self.path, f"is damaged or not an SQLite database ({exc})",
                             expected="a rigval run-history database",
                             hint="nothing was written; restore it from a backup or choose another --history path") \
                from None
        if not {"meta", "runs", "metrics", "verdicts"} <= tables or "schema_version" not in meta or \
                meta.get("application", APPLICATION) != APPLICATION:
            raise InputError(self.path, "is an SQLite database but not a rigval run history",
                             expected="a file created by rigval", hint="nothing was written; choose another --history path")
        version = int(meta["schema_version"])
        if version > SCHEMA_VERSION:
            raise InputError(self.path, f"schema version {version} is newer than this rigval knows",
                             field="meta.schema_version", expected=f"<= {SCHEMA_VERSION}")

    def _connect(self) -> sqlite3.Connection:
        con = sqlite3.connect(self.path, timeout=self.timeout_s, isolation_level=None)
        con.execute(f"PRAGMA busy_timeout = {int(self.timeout_s * 1000)}")
        con.execute("PRAGMA foreign_keys = ON")
        con.execute("PRAGMA recursive_triggers = ON")   # REPLACE's implicit delete fires the delete trigger
        con.execute("PRAGMA journal_mode = WAL")
        return con

    @staticmethod
    def _link(con, run_id: int, previous: str) -> str:
        """The chain link of one run: SHA-256 of the previous link, the run's row, metrics and verdicts."""
        import hashlib
        row = con.execute("SELECT * FROM runs WHERE run_id = ?", (run_id,)).fetchone()
        metrics = con.execute("SELECT * FROM metrics WHERE run_id = ? ORDER BY rowid", (run_id,)).fetchall()
        verdicts = con.execute("SELECT * FROM verdicts WHERE run_id = ? ORDER BY rowid", (run_id,)).fetchall()
        kind = con.execute("SELECT data_kind FROM run_data WHERE run_id = ?", (run_id,)).fetchone()
        # a run recorded before run_data existed keeps its link: the kind joins the link only where recorded
        doc = json.dumps([previous, row, metrics, verdicts] + ([kind[0]] if kind else []), sort_keys=True, default=str)
        return hashlib.sha256(doc.encode()).hexdigest()

    def verify(self) -> tuple[bool, str, str]:
        """Recompute the chain over every run: (all links hold, what was found, the last link)."""
        con = sqlite3.connect(f"{self.path.resolve().as_uri()}?mode=ro", uri=True, timeout=self.timeout_s)
        try:
            links = dict(con.execute("SELECT run_id, sha256 FROM run_chain").fetchall())
            previous, unchained = "", 0
            for (run_id,) in con.execute("SELECT run_id FROM runs ORDER BY run_id").fetchall():
                if run_id not in links:
                    unchained += 1                     # recorded before the chain existed (schema 1 files)
                    continue
                expected = self._link(con, run_id, previous)
                if expected != links[run_id]:
                    return False, f"run {run_id} was changed after it was recorded (its chain link does not match)", \
                        previous
                previous = expected
            orphans = set(links) - {r[0] for r in con.execute("SELECT run_id FROM runs")}
            if orphans:
                return False, f"chain links without their runs: {sorted(orphans)}", previous
        finally:
            con.close()
        n = len(links)
        note = f"{n} runs chained, all links hold" + (f"; {unchained} earlier runs were recorded unchained"
                                                      if unchained else "")
        return True, note, previous

    def record(self, run: RunRecord) -> int:
        """Append a run with its metrics and verdicts in one transaction; returns its run id."""
        import datetime as dt
        from .. import __version__
        con = self._connect()
        try:
            con.execute("BEGIN IMMEDIATE")
            cur = con.execute(
                "INSERT INTO runs (uuid, recorded_at, run_date, rig_serial, kind, protocol, protocol_version, "
                "operator, outcome, is_baseline, corrects, inputs_sha256, report_path, report_sha256, "
                "software_version, note) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                (str(uuid.uuid4()), dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"), run.run_date,
                 run.rig_serial, run.kind, run.protocol, run.protocol_version, run.operator, run.outcome,
                 int(run.is_baseline), run.corrects, json.dumps(run.inputs_sha256 or {}, sort_keys=True),
                 run.report_path, run.report_sha256, run.software_version or __version__, run.note))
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
            last = con.execute("SELECT sha256 FROM run_chain ORDER BY run_id DESC LIMIT 1").fetchone()
            con.execute("INSERT INTO run_chain VALUES (?, ?)", (run_id, self._link(con, run_id, last[0] if last else "")))
            con.execute("COMMIT")
            return int(run_id)
        except BaseException:
            if con.in_transaction:
                con.execute("ROLLBACK")
            raise
        finally:
            con.close()

    def runs(self, rig_serial: str | None = None, protocol: str | None = None, since: str | None = None,
             until: str | None = None, kind: str | None = None) -> pd.DataFrame:
        """Runs matching the filters, oldest first (dates compared as times: a date alone as ``until``
        includes its whole day)."""
        from ..io.dates import in_period
        q, args = ("SELECT runs.*, COALESCE(run_data.data_kind, '') AS data_kind FROM runs "
                   "LEFT JOIN run_data USING (run_id) WHERE 1=1"), []
        for col, val in (("rig_serial", rig_serial), ("protocol", protocol), ("kind", kind)):
            if val is not None:
                q += f" AND {col} = ?"
                args.append(val)
        con = self._connect()
        try:
            runs = pd.read_sql_query(q, con, params=args)
        finally:
            con.close()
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
        con = self._connect()
        try:
            con.execute("INSERT OR IGNORE INTO reports VALUES (?,?,?,?,?,?,?,?,?,?)",
                        (report_id, int(revision), state, run_id, issued,
                         dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"), str(path), sha, reason,
                         supersedes))
        finally:
            con.close()
        return sha

    def changed_reports(self) -> list[str]:
        """Report files whose bytes are not the latest ones recorded at their path (replaced behind the
        history's back); a file that is no longer there is not a change."""
        import hashlib
        rows = self.reports()
        out = []
        for path, group in rows.groupby("path", sort=True):
            last = group.sort_values("recorded_at").iloc[-1]
            f = Path(path)
            if f.is_file() and hashlib.sha256(f.read_bytes()).hexdigest() != last["sha256"]:
                out.append(f"{path} is not report {last['report_id']} revision {int(last['revision'])} "
                           f"({last['state']}) as recorded")
        return out

    def reports(self, report_id: str | None = None) -> pd.DataFrame:
        """The recorded report files, oldest first."""
        q, args = "SELECT * FROM reports", []
        if report_id is not None:
            q, args = q + " WHERE report_id = ?", [report_id]
        con = self._connect()
        try:
            return pd.read_sql_query(q + " ORDER BY report_id, revision, recorded_at", con, params=args)
        finally:
            con.close()

    def metrics(self, run_ids) -> pd.DataFrame:
        ids = [int(i) for i in run_ids]
        if not ids:
            return pd.DataFrame(columns=["run_id", "name", "value", "u", "unit", "n", "lower_limit", "upper_limit"])
        con = self._connect()
        try:
            return pd.read_sql_query(f"SELECT * FROM metrics WHERE run_id IN ({','.join('?' * len(ids))})", con,
                                     params=ids)
        finally:
            con.close()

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
