"""Recording protocol and acceptance results in the run history."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pandas as pd

from .metrics import result_metrics, result_verdicts
from .store import History, RunKind, RunRecord


def _inputs(results) -> dict:
    out = {}
    for r in results:
        for s in r.sessions:
            part = f"{s['part']}/" if s.get("part") else ""          # a composite protocol's part
            for name, h in (s or {}).get("files_sha256", {}).items():
                out[f"{r.protocol}/{part}{s.get('session_id', '')}/{name}"] = h
    return out


def data_kind(results) -> str:
    """'synthetic' when any session of the results was simulated, else 'captured'.

    Parameters
    ----------
    results : iterable of ProtocolResult

    Returns
    -------
    str
    """
    return "synthetic" if any(s.get("synthetic") for r in results for s in r.sessions) else "captured"


def calibration_of(results) -> str:
    """The rig calibration the results' sessions were measured with.

    Parameters
    ----------
    results : iterable of ProtocolResult

    Returns
    -------
    str, the calibration id ('' when none states one).
    """
    ids = [str(s.get("calibration_id") or "") for r in results for s in r.sessions]
    return next((i for i in ids if i), "")


def record_results(history: History, results, *, kind: str, protocol: str, protocol_version: str, outcome: str,
                   run_date: str, rig_serial: str, operator: str = "", report_path: str | None = None,
                   is_baseline: bool = False, corrects: int | None = None, note: str = "",
                   files: dict | None = None) -> int:
    """Append one run made of one or more protocol results. ``files``: the run folder's sealed files
    (:func:`rigval.protocols.acceptance.seal`), chained with the run.

    Parameters
    ----------
    history : History
    results : list of ProtocolResult
    kind, protocol, protocol_version, outcome, run_date, rig_serial, operator : str, the run's row.
    report_path : str, optional, the report issued with the run.
    is_baseline : bool, whether later checks compare with this run.
    corrects : int, optional, the run id this one corrects.
    note : str
    files : dict, optional, relative path -> SHA-256 (hex).

    Returns
    -------
    int, the run id.
    """
    metrics = pd.concat([result_metrics(r) for r in results], ignore_index=True)
    verdicts = pd.concat([result_verdicts(r) for r in results], ignore_index=True)
    report_sha = ""
    if report_path and Path(report_path).is_file():
        report_sha = hashlib.sha256(Path(report_path).read_bytes()).hexdigest()
    return history.record(RunRecord(rig_serial, kind, protocol, protocol_version, run_date, outcome, metrics,
                                    verdicts, operator, is_baseline, corrects, _inputs(results),
                                    str(report_path or ""), report_sha, note=note, data_kind=data_kind(results),
                                    files=files, calibration_id=calibration_of(results)))


def record_calibration(history: History, recalibration, *, run_date: str, rig_file, inputs: dict,
                       operator: str = "", report_path=None, data_kind: str = "") -> int:
    """Append a recalibration as a run of kind ``calibration``: its metrics are the parameter changes (the
    change, its standard uncertainty, unit and the spot centres of the camera), its inputs the captures' files
    and the new rig file, its calibration the new one with the parent it corrects.

    Parameters
    ----------
    history : History
    recalibration : Recalibration
    run_date : str, ISO 8601.
    rig_file : Path, the new rig file.
    inputs : dict, the captures' files.
    operator, report_path, data_kind : the run's row.

    Returns
    -------
    int, the run id.
    """
    from .. import __version__
    table, adj = recalibration.parameters, recalibration.adjustment
    spots = recalibration.residuals.set_index("camera")["spot_centres"]
    metrics = pd.DataFrame({"name": table["camera"] + " " + table["parameter"] + "_change",
                            "value": table["change"], "u": table["u"], "unit": table["unit"],
                            "n": table["camera"].map(spots).astype(int), "lower_limit": float("nan"),
                            "upper_limit": float("nan")})
    verdicts = pd.DataFrame(columns=["criterion", "value", "U", "unit", "lower_limit", "upper_limit", "rule",
                                     "outcome"])
    rig = recalibration.rig
    files = dict(inputs)
    files["rig_file"] = hashlib.sha256(Path(rig_file).read_bytes()).hexdigest()
    report_sha = hashlib.sha256(Path(report_path).read_bytes()).hexdigest() if report_path else ""
    note = (f"calibration {rig.calibration_id} (parent {recalibration.stated.calibration_id or 'none'}): "
            f"{'; '.join(f'{c} extrinsics' for c in recalibration.free)}"
            + "".join(f"; {c} {', '.join(g)}" for c, g in recalibration.intrinsics.items())
            + f"; {int(adj.outliers.sum())} spot centres removed; variance factor {adj.variance_factor:.3g}")
    return history.record(RunRecord(rig.serial, RunKind.CALIBRATION, "recalibrate", __version__, run_date, "recalibrated",
                                    metrics, verdicts, operator, inputs_sha256=files,
                                    report_path=str(report_path or ""), report_sha256=report_sha, note=note,
                                    data_kind=data_kind, calibration_id=rig.calibration_id,
                                    parent_calibration_id=recalibration.stated.calibration_id))
