"""Recording protocol and acceptance results in the run history."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pandas as pd

from .metrics import result_metrics, result_verdicts
from .store import History, RunRecord


def _inputs(results) -> dict:
    out = {}
    for r in results:
        for s in r.sessions:
            part = f"{s['part']}/" if s.get("part") else ""          # a composite protocol's part
            for name, h in (s or {}).get("files_sha256", {}).items():
                out[f"{r.protocol}/{part}{s.get('session_id', '')}/{name}"] = h
    return out


def data_kind(results) -> str:
    """'synthetic' when any session of the results was simulated, else 'captured'."""
    return "synthetic" if any(s.get("synthetic") for r in results for s in r.sessions) else "captured"


def record_results(history: History, results, *, kind: str, protocol: str, protocol_version: str, outcome: str,
                   run_date: str, rig_serial: str, operator: str = "", report_path: str | None = None,
                   is_baseline: bool = False, corrects: int | None = None, note: str = "",
                   files: dict | None = None) -> int:
    """Append one run made of one or more protocol results; returns the run id. ``files``: the run folder's
    sealed files (:func:`rigval.protocols.acceptance.seal`), chained with the run."""
    metrics = pd.concat([result_metrics(r) for r in results], ignore_index=True)
    verdicts = pd.concat([result_verdicts(r) for r in results], ignore_index=True)
    report_sha = ""
    if report_path and Path(report_path).is_file():
        report_sha = hashlib.sha256(Path(report_path).read_bytes()).hexdigest()
    return history.record(RunRecord(rig_serial, kind, protocol, protocol_version, run_date, outcome, metrics,
                                    verdicts, operator, is_baseline, corrects, _inputs(results),
                                    str(report_path or ""), report_sha, note=note, data_kind=data_kind(results),
                                    files=files))
