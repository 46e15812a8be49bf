"""The trend report of one rig over a date range (HTML and PDF), from the run history alone.

The accepted baseline is the latest baseline run of the rig up to the end of the range, also
when it lies before the range's start: every check is compared with it. A recalibration (a run of kind
``calibration``) is an event: listed with the calibration it replaces, marked on every control chart, and
the start of each drift line after it (a drift measured across a recalibration is not the rig's). Runs dated after the
report's issue are left out (and said so). A drift line forecasts a limit crossing only where its
slope is significant.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .. import __version__
from ..io.dates import as_utc, in_period
from ..io.errors import InputError
from ..report.figures import control_chart, svg_text
from ..report.render import render_pdf, render_template
from ..report.tables import presented
from .store import History, RunKind
from .trend import FORECAST_MIN_RUNS, FORECAST_MIN_SPAN_DAYS, compare_with_baseline, drift, recommendation

NO_BASELINE = "no accepted baseline"
CALIBRATION = RunKind.CALIBRATION


def _date_text(value: str) -> str:
    """A run date as printed: the day alone when only a day was recorded, else the UTC time to the minute."""
    t = as_utc([value]).iloc[0]
    return t.strftime("%Y-%m-%d") if len(str(value).strip()) == 10 else t.strftime("%Y-%m-%d %H:%M UTC")


def _latest_recommendation(rows) -> tuple[str, str]:
    """The latest measured run's recommendation (its verdict class) and the text shown: with a recalibration
    since, which that run does not judge."""
    last = max((i for i, r in enumerate(rows) if r["kind"] != CALIBRATION), default=-1)
    verdict = rows[last]["recommendation"] if last >= 0 else "no measured run"
    if last < len(rows) - 1:                   # rows after the last measured run are recalibrations
        return verdict, f"{verdict}; since recalibrated ({rows[-1]['calibration']}, {rows[-1]['date']}): not yet verified"
    return verdict, verdict


def trend_context(history: History, rig_serial: str, since: str | None, until: str | None, issued: str,
                  alpha: float = 0.01, max_charts: int = 12, laboratory: dict | None = None,
                  signatories: dict | None = None) -> dict:
    """What the trend report's template shows of a rig's runs in a period: each check against the baseline
    and the drift of each metric (at most ``max_charts`` charts); runs dated after the issue are left out.

    Parameters
    ----------
    history : History
    rig_serial : str
    since, until : str or None, ISO 8601 dates bounding the period.
    issued : str, ISO 8601, the issue time.
    alpha : float, the family-wise false-alarm probability of the comparisons.
    max_charts : int
    laboratory, signatories : dict, optional, the report's header and signature fields.

    Returns
    -------
    dict, the template's context.

    Raises
    ------
    InputError
        When the rig has no runs in the period.
    """
    everything = history.runs(rig_serial)
    after_issue = everything[~in_period(everything["run_date"], until=issued).to_numpy()] if len(everything) \
        else everything
    known = everything.drop(after_issue.index)
    upto = known[in_period(known["run_date"], until=until).to_numpy()] if len(known) else known
    runs = upto[in_period(upto["run_date"], since=since).to_numpy()] if len(upto) else upto
    if runs.empty:
        later = f" ({len(after_issue)} dated after the issue, {issued}, are left out)" if len(after_issue) else ""
        raise InputError(history.path, f"no runs of rig {rig_serial!r} in the range{later}", field="rig_serial",
                         expected="a rig serial with runs recorded in the range (see 'rigval history list')")
    base_runs = upto[upto["is_baseline"] == 1]
    base = base_runs.iloc[-1] if len(base_runs) else None
    shown = runs if base is None or base["run_id"] in set(runs["run_id"]) else \
        pd.concat([upto[upto["run_id"] == base["run_id"]], runs])
    events = shown[shown["kind"] == CALIBRATION]                 # recalibrations: events, not measurements
    metrics = history.metrics(shown["run_id"]).merge(shown[["run_id", "run_date", "kind"]], on="run_id")
    metrics = metrics[metrics["kind"] != CALIBRATION]
    base_m = metrics[metrics["run_id"] == base["run_id"]] if base is not None else metrics.iloc[0:0]
    rows, last_cmp = [], pd.DataFrame()
    for _, r in shown.iterrows():
        m = metrics[metrics["run_id"] == r["run_id"]]
        is_base = base is not None and r["run_id"] == base["run_id"]
        event = r["kind"] == CALIBRATION
        cmp = compare_with_baseline(m, base_m, alpha) if base is not None and not is_base and not event \
            else pd.DataFrame()
        rec = (f"calibration event: {r['calibration_id']} replaces {r['parent_calibration_id'] or 'none'}" if event
               else "accepted baseline" + (" (before the period)" if r["run_id"] not in set(runs["run_id"]) else "")
               if is_base else recommendation(cmp, r["outcome"]) if base is not None else NO_BASELINE)
        rows.append({"run": int(r["run_id"]), "date": _date_text(r["run_date"]), "kind": r["kind"],
                     "protocol": f"{r['protocol']} {r['protocol_version']}", "data": r.get("data_kind") or "not recorded",
                     "calibration": r.get("calibration_id") or "not recorded",
                     "outcome": r["outcome"], "significant_changes": int(cmp["significant"].sum()) if len(cmp) else 0,
                     "recommendation": rec})
        if len(cmp):
            last_cmp = cmp
    event_marks = list(zip(events["run_date"], events["calibration_id"].astype(str)))
    event_times = list(zip(as_utc(events["run_date"]), events["calibration_id"].astype(str))) if len(events) else []
    drifts = []
    for name in dict.fromkeys(metrics["name"]):
        m = metrics[metrics["name"] == name].sort_values("run_date")
        if len(m) < 2 or not np.isfinite(m["u"]).all():
            continue
        t = as_utc(m["run_date"])
        since = max(((when, cid) for when, cid in event_times if when < t.max()), default=None, key=lambda e: e[0])
        # a recalibration restarts the drift: the line runs through the runs after the latest one
        seg = m[(t > since[0]).to_numpy()] if since else m
        lo = m["lower_limit"].dropna().iloc[-1] if m["lower_limit"].notna().any() else None
        hi = m["upper_limit"].dropna().iloc[-1] if m["upper_limit"].notna().any() else None
        d = drift(name, seg["run_date"], seg["value"], seg["u"], m["unit"].iloc[-1], lo, hi)
        z = float(last_cmp.set_index("name").loc[name, "z"]) if len(last_cmp) and name in set(last_cmp["name"]) else 0.0
        drifts.append((abs(z) if np.isfinite(z) else 0.0, d, m, lo, hi, z, since[1] if since else ""))  # NaN z: a count
    drifts.sort(key=lambda x: -x[0])
    drift_table = pd.DataFrame([{
        "metric": d.name, "unit": d.unit, "runs": d.n, "drift_per_30_days": d.slope_per_30d,
        "u": d.u_slope_per_30d, "significant": d.significant, "z_of_the_last_check": z,
        "limit_reached_on": d.crossing or d.forecast_note or ("no significant drift" if not d.significant
                                                              else "not within 10 years"),
        "limit": d.limit if d.limit is not None else np.nan,
        "runs_since": f"calibration {cid}" if cid else "the first run"} for _, d, _, _, _, z, cid in drifts],
        columns=["metric", "unit", "runs", "drift_per_30_days", "u", "significant", "z_of_the_last_check",
                 "limit_reached_on", "limit", "runs_since"])
    charts = []
    for i, (_, d, m, lo, hi, _, _) in enumerate(drifts[:max_charts]):
        baseline = float(base_m.set_index("name")["value"].get(d.name, np.nan)) if len(base_m) else None
        fig = control_chart(d.name, d.unit, m["run_date"], m["value"], m["u"], baseline, lo, hi, d,
                            events=event_marks)
        charts.append({"number": i + 1, "caption": f"{d.name}: runs with 2 u bars, baseline, limits (dashed) and "
                                                   f"the drift line{'' if d.significant else ' (not significant)'}",
                       "svg": svg_text(fig)})
    synthetic = any(r["data"] == "synthetic" for r in rows)
    latest = _latest_recommendation(rows)
    first, last = str(shown["run_date"].min())[:10], str(shown["run_date"].max())[:10]
    lab = {"name": "not stated", "address": "not stated", **{k: v for k, v in (laboratory or {}).items() if v}}
    sign = signatories or {}
    return {"title": f"Trend report of rig {rig_serial}", "report_id": f"RT-{rig_serial}-{first}-{last}",
            "issued": issued, "revision": 1, "rig_serial": rig_serial, "lab": lab, "synthetic": synthetic,
            "since": since or str(runs["run_date"].min()), "until": until or issued,
            "baseline": None if base is None else {"run_id": int(base["run_id"]), "date": base["run_date"],
                                                   "protocol": base["protocol"]},
            "run_rows": rows, "drift_table": drift_table,
            "runs": presented(pd.DataFrame(rows), "Runs of the rig, compared with the accepted baseline"),
            "drifts": presented(drift_table, "Drift of each metric per 30 days (weighted straight line) and the "
                                             "forecast limit crossing"),
            "charts": charts, "alpha": alpha, "forecast_min_runs": FORECAST_MIN_RUNS,
            "forecast_min_days": f"{FORECAST_MIN_SPAN_DAYS:g}",
            "after_issue": [f"run {int(r['run_id'])} dated {r['run_date']}" for _, r in after_issue.iterrows()],
            "recommendation_verdict": latest[0], "recommendation": latest[1], "software": f"rigval {__version__}",
            "calibration_events": [f"{_date_text(d)}: {cid}" for d, cid in event_marks],
            "database": history.path.name,
            "history_head": dict(zip(("run_id", "sha256"), history.head())),
            "signatories": [{"key": key, "role": role, "name": (sign.get(key) or ""), "function": ""}
                            for key, role in (("performed_by", "Performed by"), ("checked_by", "Checked by"),
                                              ("authorised_by", "Authorised by"))]}


def render_trend(history: History, rig_serial: str, since=None, until=None, *, issued: str, alpha: float = 0.01,
                 laboratory: dict | None = None, signatories: dict | None = None):
    """The trend report of a rig.

    Parameters
    ----------
    history : History
    rig_serial : str
    since, until : str, optional, ISO 8601 dates bounding the period.
    issued : str, ISO 8601, the issue time.
    alpha : float, the family-wise false-alarm probability of the comparisons.
    laboratory, signatories : dict, optional, the report's header and signature fields.

    Returns
    -------
    html : str
    pdf : bytes
    """
    html = render_template("trend.html.j2", trend_context(history, rig_serial, since, until, issued, alpha,
                                                         laboratory=laboratory, signatories=signatories))
    return html, render_pdf(html)
