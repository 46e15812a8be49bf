"""The run history's hash chains and their verification.

Each run is chained to the one before by a SHA-256 over its row, metrics, verdicts, data kind, sealed files and
calibration (table ``run_chain``), each report row to the report row before (``report_chain``), so a change
made behind the suite's back, with another SQLite client, is found by :func:`verify` (unless the forger
recomputes every later link: keep the last link, which ``rigval history verify`` prints, outside the database).
"""

from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass
from pathlib import Path


@dataclass
class Verification:
    """What :meth:`History.verify` found: ``ok`` when nothing is wrong; each problem names the row or file."""

    ok: bool
    problems: list
    notes: list
    head: str                      # the last run link (keep it outside the database)
    head_run_id: int | None


def run_link(con, run_id: int, previous: str) -> str:
    """The chain link of one run: SHA-256 of the previous link, the run's row, metrics and verdicts.

    Parameters
    ----------
    con : sqlite3.Connection, open on the history.
    run_id : int
    previous : str, the previous run's link (hex).

    Returns
    -------
    str, 64 hex digits.
    """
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


def report_link(con, key: tuple, previous: str) -> str:
    """The chain link of one recorded report file: SHA-256 of the previous report link and the file's row.

    Parameters
    ----------
    con : sqlite3.Connection, open on the history.
    key : tuple, the report id, revision, state and file SHA-256.
    previous : str, the previous report link (hex).

    Returns
    -------
    str, 64 hex digits.
    """
    import hashlib
    row = con.execute("SELECT * FROM reports WHERE report_id = ? AND revision = ? AND state = ? AND sha256 = ?",
                      key).fetchone()
    return hashlib.sha256(json.dumps([previous, row], default=str).encode()).hexdigest()


def resolve(history: Path, path) -> Path:
    """A recorded path: absolute from 0.4.0 on; an earlier relative one is taken from the history's folder.

    Parameters
    ----------
    history : Path, the history's database file.
    path : str or Path, as recorded.

    Returns
    -------
    Path
    """
    p = Path(path)
    return p if p.is_absolute() else (history.resolve().parent / p)


def verify(history: Path, timeout_s: float, head: str | None = None) -> Verification:
    """Check every row and every recorded file; ``head``: a run link kept outside the database (a report
    prints the one at its issue), which must still be on the chain.

    Found as problems: a run changed after it was recorded, a run (from the chain's start on) or a report
    row not on its chain (inserted, or its link removed), a link without its row, metrics, verdicts, data
    kinds, sealed files or reports of a run that is not recorded, a run folder's sealed file changed or
    missing, a recorded report file (any revision, draft or signed) changed or missing, and a ``head`` that
    the chain no longer holds (the history truncated, or its chain recomputed).

    Parameters
    ----------
    history : Path, the history's database file.
    timeout_s : float, s, the busy timeout of the connection.
    head : str, optional, a run link (hex).

    Returns
    -------
    Verification, the problems found (none: the history is whole).
    """
    problems, notes = [], []
    con = sqlite3.connect(f"{history.resolve().as_uri()}?mode=ro", uri=True, timeout=timeout_s)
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
            if run_link(con, run_id, previous) != links[run_id]:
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
        problems += _verify_reports(con, history, int(meta.get("unchained_reports", 0)))
        problems += _verify_run_files(con, history)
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


def _verify_reports(con, history: Path, unchained_allowed: int) -> list:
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
        elif report_link(con, key, previous) != link:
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
        latest[(report_id, int(revision), state, resolve(history, path))] = sha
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


def _verify_run_files(con, history: Path) -> list:
    """Each run's sealed files (results and plan) in its folder, the folder of its recorded report."""
    from ..protocols.acceptance import changed_since_seal
    problems = []
    runs = dict(con.execute("SELECT run_id, report_path FROM runs").fetchall())
    sealed = {}
    for run_id, path, sha in con.execute("SELECT run_id, path, sha256 FROM run_files"):
        sealed.setdefault(run_id, {})[path] = sha
    for run_id, files in sorted(sealed.items()):
        folder = resolve(history, runs.get(run_id) or "").parent
        if not (folder / "acceptance.json").is_file():
            problems.append(f"run {run_id}: its folder {folder} could not be found")
            continue
        problems += [f"run {run_id}: {folder / line}" for line in changed_since_seal(folder, files)]
    return problems
