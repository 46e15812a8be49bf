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
import sqlite3
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..io.errors import InputError
from ..vocabulary import Vocabulary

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
CREATE TABLE IF NOT EXISTS run_calibration (
    run_id INTEGER PRIMARY KEY REFERENCES runs(run_id),
    calibration_id TEXT NOT NULL,
    parent_calibration_id TEXT
);
CREATE TABLE IF NOT EXISTS run_files (
    run_id INTEGER NOT NULL REFERENCES runs(run_id),
    path TEXT NOT NULL,
    sha256 TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS report_chain (
    seq INTEGER PRIMARY KEY,
    report_id TEXT NOT NULL, revision INTEGER NOT NULL, state TEXT NOT NULL, file_sha256 TEXT NOT NULL,
    sha256 TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS runs_by_rig ON runs (rig_serial, run_date);
CREATE INDEX IF NOT EXISTS metrics_by_run ON metrics (run_id);
"""
_TRIGGERS = [f"""CREATE TRIGGER IF NOT EXISTS {t}_no_{op.lower()} BEFORE {op} ON {t}
BEGIN SELECT RAISE(ABORT, 'the run history is append-only: record a correcting run instead'); END;"""
             for t in ("runs", "metrics", "verdicts", "run_chain", "run_data", "reports", "run_files", "report_chain",
                       "run_calibration", "meta") for op in ("UPDATE", "DELETE")]
APPLICATION = "rigval run history"
# the columns each table of a rigval history has had since schema 1 (a look-alike without them is foreign)
_COLUMNS = {"meta": {"key", "value"},
            "runs": {"run_id", "uuid", "recorded_at", "run_date", "rig_serial", "kind", "protocol", "outcome",
                     "is_baseline"},
            "metrics": {"run_id", "name", "value", "u", "unit", "n"},
            "verdicts": {"run_id", "criterion", "value", "U", "outcome"}}


def default_path() -> Path:
    """``$RIGVAL_HISTORY`` or ``rigval-history.sqlite`` in the working folder."""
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


@dataclass
class Verification:
    """What :meth:`History.verify` found: ``ok`` when nothing is wrong; each problem names the row or file."""

    ok: bool
    problems: list
    notes: list
    head: str                      # the last run link (keep it outside the database)
    head_run_id: int | None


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
            con.executescript(_SCHEMA + "\n".join(_TRIGGERS))       # an older history gains the later tables
            self._mark_chain_start(con)
        finally:
            con.close()

    @staticmethod
    def _mark_chain_start(con) -> None:
        """Record, once, from which run on every run must be on the chain, and how many report rows were
        recorded before the report chain existed: rows before were recorded by a version without it. A
        history made by this version chains from its first row."""
        meta = dict(con.execute("SELECT key, value FROM meta").fetchall())
        if "chain_from" not in meta:
            chained = [r[0] for r in con.execute("SELECT run_id FROM run_chain")]
            recorded = [r[0] for r in con.execute("SELECT run_id FROM runs")]
            start = min(chained) if chained else (max(recorded) + 1 if recorded else 1)
            con.execute("INSERT OR IGNORE INTO meta VALUES ('chain_from', ?)", (str(start),))
        if "unchained_reports" not in meta:
            n = con.execute("SELECT COUNT(*) FROM reports").fetchone()[0] - \
                con.execute("SELECT COUNT(*) FROM report_chain").fetchone()[0]
            con.execute("INSERT OR IGNORE INTO meta VALUES ('unchained_reports', ?)", (str(n),))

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
                con.execute("INSERT INTO meta VALUES ('chain_from', '1')")
                con.execute("INSERT INTO meta VALUES ('unchained_reports', '0')")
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
        # a WAL-mode file nobody has open would get -wal and -shm files beside it even read-only: read it as
        # immutable then (a writer in WAL mode always has its -wal file there)
        quiet = not any(self.path.with_name(self.path.name + x).exists() for x in ("-wal", "-shm", "-journal"))
        uri = f"{self.path.resolve().as_uri()}?mode=ro" + ("&immutable=1" if quiet else "")
        try:
            con = sqlite3.connect(uri, uri=True, timeout=self.timeout_s)
            try:
                ok = con.execute("PRAGMA quick_check").fetchone()[0]
                if ok != "ok":
                    raise sqlite3.DatabaseError(ok)
                tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
                meta = dict(con.execute("SELECT key, value FROM meta").fetchall()) if "meta" in tables else {}
                columns = {t: {r[1] for r in con.execute(f"PRAGMA table_info({t})")} for t in _COLUMNS if t in tables}
            finally:
                con.close()
        except sqlite3.DatabaseError as exc:
            raise InputError(self.path, f"is damaged or not an SQLite database ({exc})",
                             expected="a rigval run-history database",
                             hint="nothing was written; restore it from a backup or choose another --history path") \
                from None
        if not {"meta", "runs", "metrics", "verdicts"} <= tables or "schema_version" not in meta or \
                meta.get("application", APPLICATION) != APPLICATION or \
                any(not need <= columns.get(t, set()) for t, need in _COLUMNS.items() if t in tables):
            raise InputError(self.path, "is an SQLite database but not a rigval run history",
                             expected="a file created by rigval", hint="nothing was written; choose another --history path")
        try:
            version = int(meta["schema_version"])
        except (TypeError, ValueError):
            raise InputError(self.path, f"schema version {str(meta['schema_version'])[:40]!r} is not a number",
                             field="meta.schema_version", expected=f"an integer <= {SCHEMA_VERSION}",
                             hint="nothing was written; choose another --history path") from None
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
        files = con.execute("SELECT path, sha256 FROM run_files WHERE run_id = ? ORDER BY path, rowid",
                            (run_id,)).fetchall()
        calibration = con.execute("SELECT calibration_id, parent_calibration_id FROM run_calibration WHERE run_id = ?",
                                  (run_id,)).fetchone()
        # a run recorded before run_data, run_files or run_calibration existed keeps its link: they join it only
        # where recorded
        doc = json.dumps([previous, row, metrics, verdicts] + ([kind[0]] if kind else []) + ([files] if files else [])
                         + ([["calibration", *calibration]] if calibration else []), sort_keys=True, default=str)
        return hashlib.sha256(doc.encode()).hexdigest()

    @staticmethod
    def _report_link(con, key: tuple, previous: str) -> str:
        """The chain link of one recorded report file (``key``: report id, revision, state, file SHA-256):
        SHA-256 of the previous report link and the file's row."""
        import hashlib
        row = con.execute("SELECT * FROM reports WHERE report_id = ? AND revision = ? AND state = ? AND sha256 = ?",
                          key).fetchone()
        return hashlib.sha256(json.dumps([previous, row], default=str).encode()).hexdigest()

    def verify(self, head: str | None = None) -> Verification:
        """Check every row and every recorded file; ``head``: a run link kept outside the database (a report
        prints the one at its issue), which must still be on the chain.

        Found as problems: a run changed after it was recorded, a run (from the chain's start on) or a report
        row not on its chain (inserted, or its link removed), a link without its row, metrics, verdicts, data
        kinds, sealed files or reports of a run that is not recorded, a run folder's sealed file changed or
        missing, a recorded report file (any revision, draft or signed) changed or missing, and a ``head`` that
        the chain no longer holds (the history truncated, or its chain recomputed)."""
        problems, notes = [], []
        con = sqlite3.connect(f"{self.path.resolve().as_uri()}?mode=ro", uri=True, timeout=self.timeout_s)
        try:
            meta = dict(con.execute("SELECT key, value FROM meta").fetchall())
            tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
            chain_from = int(meta.get("chain_from", 1))
            links = dict(con.execute("SELECT run_id, sha256 FROM run_chain").fetchall())
            run_ids = [r[0] for r in con.execute("SELECT run_id FROM runs ORDER BY run_id")]
            previous, legacy, last_id, seen = "", 0, None, {}
            first_link = min(links) if links else None
            for run_id in run_ids:
                if run_id not in links:
                    if run_id < chain_from and (first_link is None or run_id < first_link):
                        legacy += 1                    # recorded before the chain existed (0.1 files)
                    else:
                        problems.append(f"run {run_id} is not on the chain: inserted, or its link removed, "
                                        "behind the history's back")
                    continue
                if self._link(con, run_id, previous) != links[run_id]:
                    problems.append(f"run {run_id} was changed after it was recorded, or a run before it removed "
                                    "(its chain link does not match)")
                previous, last_id = links[run_id], run_id
                seen[links[run_id]] = run_id
            for orphan in sorted(set(links) - set(run_ids)):
                problems.append(f"run {orphan}'s chain link has no run: the run was deleted")
            for table in ("metrics", "verdicts", "run_data", "run_files", "run_calibration", "reports"):
                if table in tables:
                    ids = sorted({r[0] for r in con.execute(f"SELECT run_id FROM {table} WHERE run_id IS NOT NULL")}
                                 - set(run_ids))
                    if ids:
                        problems.append(f"{table} rows of runs {ids} that are not recorded")
            problems += self._verify_reports(con, int(meta.get("unchained_reports", 0)))
            problems += self._verify_run_files(con)
            if legacy:
                notes.append(f"{legacy} runs recorded before the chain existed (before 0.2.0) are not chained")
        finally:
            con.close()
        if head == "":
            notes.append("the head stated was that of an empty history: nothing before it to check")
        elif head is not None:
            head = head.strip().lower()
            if head in seen:
                later = sum(1 for r in run_ids if r > seen[head])
                notes.append(f"the head {head[:16]}... is run {seen[head]}'s link; {later} runs recorded since")
            else:
                problems.append(f"the head {head[:16]}... is not on this history's chain: runs after it were "
                                "removed, or the chain was recomputed")
        notes.insert(0, f"{len(links)} runs chained" + ("" if problems else ", all links hold"))
        return Verification(not problems, problems, notes, previous, last_id)

    def _verify_reports(self, con, unchained_allowed: int) -> list:
        """The report rows' chain, and each recorded report file against the bytes recorded for it."""
        import hashlib
        problems = []
        rows = con.execute("SELECT rowid, report_id, revision, state, path, sha256 FROM reports ORDER BY rowid").fetchall()
        keys = {(r[1], int(r[2]), r[3], r[5]) for r in rows}
        previous, chained = "", set()
        for seq, *key, link in con.execute("SELECT seq, report_id, revision, state, file_sha256, sha256 "
                                           "FROM report_chain ORDER BY seq"):
            key = (key[0], int(key[1]), key[2], key[3])
            what = f"report {key[0]} revision {key[1]} ({key[2]})"
            if key not in keys:
                problems.append(f"{what}: its chain link {seq} has no row: the row was deleted")
            elif self._report_link(con, key, previous) != link:
                problems.append(f"{what} was changed after it was recorded (report link {seq} does not match)")
            previous = link
            chained.add(key)
        loose = [r for r in rows if (r[1], int(r[2]), r[3], r[5]) not in chained]
        if len(loose) > unchained_allowed:
            for r in loose[unchained_allowed:]:
                problems.append(f"report {r[1]} revision {r[2]} ({r[3]}), row {r[0]}, is not on the chain: "
                                "inserted, or its link removed")
        # the latest bytes recorded for a file are the ones it must hold; a superseded revision's files are
        # kept under revisions/rev<N>/ beside it
        latest = {}
        for rowid, report_id, revision, state, path, sha in rows:
            latest[(report_id, int(revision), state, self._resolve(path))] = sha
        current = {}                                   # per run folder (a copy of one may be reissued too)
        for (report_id, revision, _, path) in latest:
            current[report_id, path.parent] = max(current.get((report_id, path.parent), 0), revision)
        for (report_id, revision, state, path), sha in sorted(latest.items(), key=lambda x: (*x[0][:3], str(x[0][3]))):
            here = path if revision == current[report_id, path.parent] else \
                path.parent / "revisions" / f"rev{revision}" / path.name
            what = f"report {report_id} revision {revision} ({state})"
            if not here.is_file():
                problems.append(f"{what}: {here} could not be found")
            elif hashlib.sha256(here.read_bytes()).hexdigest() != sha:
                problems.append(f"{what}: {here} is not the file recorded")
        return problems

    def _verify_run_files(self, con) -> list:
        """Each run's sealed files (results and plan) in its folder, the folder of its recorded report."""
        import hashlib
        from ..protocols.acceptance import changed_since_seal
        problems = []
        runs = dict(con.execute("SELECT run_id, report_path FROM runs").fetchall())
        sealed = {}
        for run_id, path, sha in con.execute("SELECT run_id, path, sha256 FROM run_files"):
            sealed.setdefault(run_id, {})[path] = sha
        for run_id, files in sorted(sealed.items()):
            folder = self._resolve(runs.get(run_id) or "").parent
            if not (folder / "acceptance.json").is_file():
                problems.append(f"run {run_id}: its folder {folder} could not be found")
                continue
            problems += [f"run {run_id}: {folder / line}" for line in changed_since_seal(folder, files)]
        return problems

    def _resolve(self, path) -> Path:
        """A recorded path: absolute from 0.4.0 on; an earlier relative one is taken from the history's folder."""
        p = Path(path)
        return p if p.is_absolute() else (self.path.resolve().parent / p)

    def head(self) -> tuple[int | None, str]:
        """``(run id, link)`` of the last run on the chain (``(None, "")`` for an empty history)."""
        con = self._connect()
        try:
            last = con.execute("SELECT run_id, sha256 FROM run_chain ORDER BY run_id DESC LIMIT 1").fetchone()
        finally:
            con.close()
        return (int(last[0]), last[1]) if last else (None, "")

    def run_files(self, run_id: int) -> dict:
        """The files sealed at a run: ``{path relative to its folder: SHA-256}``."""
        con = self._connect()
        try:
            return dict(con.execute("SELECT path, sha256 FROM run_files WHERE run_id = ?", (int(run_id),)).fetchall())
        finally:
            con.close()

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
        q, args = ("SELECT runs.*, COALESCE(run_data.data_kind, '') AS data_kind, "
                   "COALESCE(run_calibration.calibration_id, '') AS calibration_id, "
                   "COALESCE(run_calibration.parent_calibration_id, '') AS parent_calibration_id FROM runs "
                   "LEFT JOIN run_data USING (run_id) LEFT JOIN run_calibration USING (run_id) WHERE 1=1"), []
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
            con.execute("BEGIN IMMEDIATE")
            cur = con.execute("INSERT OR IGNORE INTO reports VALUES (?,?,?,?,?,?,?,?,?,?)",
                              (report_id, int(revision), state, run_id, issued,
                               dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
                               str(Path(path).resolve()), sha, reason, supersedes))
            if cur.rowcount:
                key = (report_id, int(revision), state, sha)
                last = con.execute("SELECT sha256 FROM report_chain ORDER BY seq DESC LIMIT 1").fetchone()
                con.execute("INSERT INTO report_chain (report_id, revision, state, file_sha256, sha256) "
                            "VALUES (?, ?, ?, ?, ?)", (*key, self._report_link(con, key, last[0] if last else "")))
            con.execute("COMMIT")
        except BaseException:
            if con.in_transaction:
                con.execute("ROLLBACK")
            raise
        finally:
            con.close()
        return sha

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
