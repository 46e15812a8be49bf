"""The trend report of one rig over a date range (HTML and PDF), from the run history alone."""

from __future__ import annotations

import base64

import numpy as np
import pandas as pd

from .. import __version__
from ..report.figures import control_chart, png_bytes
from ..report.render import fmt, render_pdf, render_template
from .store import History
from .trend import compare_with_baseline, drift, recommendation


def trend_context(history: History, rig_serial: str, since: str | None, until: str | None, issued: str,
                  alpha: float = 0.01, max_charts: int = 12) -> dict:
    runs = history.runs(rig_serial, since=since, until=until)
    if runs.empty:
        from ..io.errors import InputError
        raise InputError(history.path, f"no runs of rig {rig_serial!r} in the range", field="rig_serial",
                         expected="a rig serial with recorded runs (see 'rigval history list')")
    metrics = history.metrics(runs["run_id"]).merge(runs[["run_id", "run_date", "kind"]], on="run_id")
    base_runs = runs[runs["is_baseline"] == 1]
    base = base_runs.iloc[-1] if len(base_runs) else runs.iloc[0]
    base_m = metrics[metrics["run_id"] == base["run_id"]]
    rows, last_cmp = [], pd.DataFrame()
    for _, r in runs.iterrows():
        m = metrics[metrics["run_id"] == r["run_id"]]
        cmp = compare_with_baseline(m, base_m, alpha) if r["run_id"] != base["run_id"] else pd.DataFrame()
        rec = "baseline" if r["run_id"] == base["run_id"] else recommendation(cmp)
        rows.append({"run_id": int(r["run_id"]), "date": r["run_date"], "kind": r["kind"], "protocol": r["protocol"],
                     "version": r["protocol_version"], "outcome": r["outcome"], "recommendation": rec,
                     "significant": int(cmp["significant"].sum()) if len(cmp) else 0})
        if len(cmp):
            last_cmp = cmp
    drifts, charts = [], []
    names = list(dict.fromkeys(metrics["name"]))
    for name in names:
        m = metrics[metrics["name"] == name].sort_values("run_date")
        if len(m) < 2 or not np.isfinite(m["u"]).all():
            continue
        lo = m["lower_limit"].dropna().iloc[-1] if m["lower_limit"].notna().any() else None
        hi = m["upper_limit"].dropna().iloc[-1] if m["upper_limit"].notna().any() else None
        d = drift(name, m["run_date"], m["value"], m["u"], m["unit"].iloc[-1], lo, hi)
        z = float(last_cmp.set_index("name").loc[name, "z"]) if len(last_cmp) and name in set(last_cmp["name"]) else 0.0
        drifts.append((abs(z), d, m, lo, hi, z))
    drifts.sort(key=lambda x: -x[0])
    drift_rows = [{"name": d.name, "unit": d.unit, "n": d.n, "slope": fmt(d.slope_per_30d),
                   "u_slope": fmt(d.u_slope_per_30d), "z_last": fmt(z), "crossing": d.crossing or "-",
                   "limit": fmt(d.limit) if d.limit is not None else "-"} for _, d, _, _, _, z in drifts]
    for i, (_, d, m, lo, hi, _) in enumerate(drifts[:max_charts]):
        fig = control_chart(d.name, d.unit, m["run_date"], m["value"], m["u"],
                            float(base_m.set_index("name")["value"].get(d.name, np.nan)), lo, hi, d)
        charts.append({"number": i + 1, "caption": f"{d.name}: runs with 2 u bars, baseline, limits (dashed) and drift",
                       "data": base64.b64encode(png_bytes(fig)).decode()})
    report_id = f"RT-{rig_serial}-{runs['run_date'].min()[:10]}-{runs['run_date'].max()[:10]}"
    return {"title": f"Trend report of rig {rig_serial}", "report_id": report_id, "issued": issued,
            "rig_serial": rig_serial, "since": since or runs["run_date"].min(), "until": until or runs["run_date"].max(),
            "baseline": {"run_id": int(base["run_id"]), "date": base["run_date"], "protocol": base["protocol"]},
            "runs": rows, "drifts": drift_rows, "charts": charts, "alpha": alpha,
            "recommendation": rows[-1]["recommendation"], "software": f"rigval {__version__}",
            "database": str(history.path)}


def render_trend(history: History, rig_serial: str, since=None, until=None, issued: str = "", alpha: float = 0.01):
    """(html, pdf bytes) of the trend report."""
    html = render_template("trend.html.j2", trend_context(history, rig_serial, since, until, issued, alpha))
    return html, render_pdf(html)
