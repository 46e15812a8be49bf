"""Comparison with the accepted baseline, drift and the forecast of a limit crossing.

A check's metric is compared with the same metric of the baseline run: the change, its
standard uncertainty sqrt(u^2 + u_baseline^2) and z = change / u. A change is
significant when |z| exceeds the two-sided critical value of the family-wise
probability ``alpha`` with Bonferroni's correction over the metrics compared, so a check
of 40 metrics does not cry wolf 40 times as often as a check of one. The recommendation
of a metric: *recalibrate* when it is outside its limit, *watch* when its change is
significant, else *within limits*; a check's recommendation is its worst metric's.

Drift: a weighted straight line through a metric's values over time (weights 1/u^2),
its slope per 30 days with a standard uncertainty, whether the slope differs from zero
(two-sided, 95 %: Student's t with n - 2 degrees of freedom, the normal for two runs), and,
only for a significant slope, the date at which the line reaches a limit it heads towards.
A slope that cannot be told from zero forecasts nothing, and neither do fewer than
:data:`FORECAST_MIN_RUNS` runs or runs spanning less than :data:`FORECAST_MIN_SPAN_DAYS` days (a slope
from runs minutes apart extrapolates noise). A check whose own outcome is inconclusive is
*inconclusive*, never *within limits*.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

from ..io.dates import as_utc
from ..metrology.decision import DOES_NOT_CONFORM, Outcome
from ..vocabulary import Vocabulary



class Recommendation(Vocabulary):
    """What a check recommends for the rig, in rising order of concern."""
    WITHIN = "within limits"
    INCONCLUSIVE = "inconclusive"
    WATCH = "watch"
    RECALIBRATE = "recalibrate"


WITHIN, INCONCLUSIVE, WATCH, RECALIBRATE = Recommendation
ORDER = {WITHIN: 0, INCONCLUSIVE: 1, WATCH: 2, RECALIBRATE: 3}
FORECAST_MIN_RUNS = 4
FORECAST_MIN_SPAN_DAYS = 30.0


def critical_z(alpha: float, m: int) -> float:
    """Two-sided critical value for family-wise ``alpha`` over ``m`` comparisons (Bonferroni).

    Parameters
    ----------
    alpha : float, the family-wise false-alarm probability.
    m : int, the comparisons (at least 1 is used).

    Returns
    -------
    float, the standard normal quantile at 1 - alpha / (2 m).
    """
    return float(stats.norm.ppf(1.0 - alpha / (2.0 * max(m, 1))))


def compare_with_baseline(current: pd.DataFrame, baseline: pd.DataFrame, alpha: float = 0.01) -> pd.DataFrame:
    """One row per metric present in both: change, its uncertainty, z, significance and recommendation.

    Parameters
    ----------
    current, baseline : DataFrames of metrics (``name, value, u, unit``), of the check and of the baseline.
    alpha : float, the family-wise false-alarm probability over the metrics compared.

    Returns
    -------
    DataFrame, one row per metric.
    """
    cur = current.drop_duplicates("name").set_index("name")
    base = baseline.drop_duplicates("name").set_index("name")
    names = [n for n in cur.index if n in base.index and np.isfinite(cur.loc[n, "u"]) and np.isfinite(base.loc[n, "u"])]
    # a count stated without uncertainty (u = 0 in both runs) is judged against its limits only: no
    # significance test can be made of it, and it takes no share of the family-wise alpha
    tested = [n for n in names if np.hypot(cur.loc[n, "u"], base.loc[n, "u"]) > 0]
    zc = critical_z(alpha, len(tested))
    rows = []
    for n in names:
        c, b = cur.loc[n], base.loc[n]
        change = c["value"] - b["value"]
        u = float(np.hypot(c["u"], b["u"]))
        z = change / u if u > 0 else np.nan
        lo, hi = c.get("lower_limit"), c.get("upper_limit")
        outside = (pd.notna(hi) and c["value"] > hi) or (pd.notna(lo) and c["value"] < lo)
        significant = bool(np.isfinite(z) and abs(z) > zc)
        rec = RECALIBRATE if outside else WATCH if significant else WITHIN
        rows.append({"name": n, "unit": c["unit"], "value": c["value"], "u": c["u"], "baseline": b["value"],
                     "u_baseline": b["u"], "change": change, "u_change": u, "z": z, "z_critical": zc,
                     "significant": significant, "outside_limits": bool(outside), "recommendation": rec})
    return pd.DataFrame(rows, columns=["name", "unit", "value", "u", "baseline", "u_baseline", "change", "u_change",
                                       "z", "z_critical", "significant", "outside_limits", "recommendation"])


def recommendation(comparison: pd.DataFrame, outcome: str | None = None) -> str:
    """A check's recommendation: its worst metric's; *recalibrate* when the check does not conform, at
    least *inconclusive* when it is inconclusive (``outcome``, the check's own statement).

    Parameters
    ----------
    comparison : DataFrame, :func:`compare_with_baseline`'s.
    outcome : str, optional, the check's own outcome.

    Returns
    -------
    str, a recommendation.
    """
    rec = WITHIN if comparison.empty else max(comparison["recommendation"], key=ORDER.get)
    if outcome == DOES_NOT_CONFORM:
        return RECALIBRATE
    if outcome == Outcome.INCONCLUSIVE:
        return max(rec, INCONCLUSIVE, key=ORDER.get)
    return rec


@dataclass
class Drift:
    """A straight line through a metric's history; ``slope`` per 30 days, ``crossing`` an ISO date or None."""

    name: str
    unit: str
    n: int
    slope_per_30d: float
    u_slope_per_30d: float
    intercept: float
    t0: str
    crossing: str | None
    limit: float | None
    significant: bool = False
    forecast_note: str = ""        # why no forecast is made, where none is


def drift(name: str, dates, values, u, unit: str = "", lower=None, upper=None,
          horizon_days: float = 3650.0, confidence: float = 0.95) -> Drift:
    """Weighted least-squares line value = a + b (t - t0), t in days; forecast of a limit crossing
    within ``horizon_days`` after the last run (none beyond: the line says nothing that far), when
    the slope is significant at ``confidence``.

    Parameters
    ----------
    name, unit : str, the metric.
    dates : sequence of dates (ISO 8601 or datetime) of the runs.
    values, u : sequences of the metric's values and standard uncertainties, in ``unit``.
    lower, upper : float, optional, its limits.
    horizon_days : float, days.
    confidence : float, of the slope's test.

    Returns
    -------
    Drift
    """
    t = as_utc(dates)
    t0 = t.min()
    days = ((t - t0).dt.total_seconds() / 86400.0).to_numpy()
    y = np.asarray(values, float)
    w = 1.0 / np.maximum(np.asarray(u, float), 1e-12) ** 2
    if len(y) < 2 or np.ptp(days) == 0:
        return Drift(name, unit, len(y), np.nan, np.nan, float(y.mean()) if len(y) else np.nan, t0.isoformat(),
                     None, None)
    A = np.stack([np.ones_like(days), days], 1)
    N = A.T @ (A * w[:, None])
    coef = np.linalg.solve(N, A.T @ (w * y))
    cov = np.linalg.inv(N)
    r = y - A @ coef
    if len(y) > 2:                       # scale by the scatter when it exceeds the stated uncertainties
        chi2 = float(r @ (w * r)) / (len(y) - 2)
        cov = cov * max(chi2, 1.0)
    a, b = coef
    u_b = float(np.sqrt(cov[1, 1]))
    q = stats.t.ppf(0.5 + confidence / 2, len(y) - 2) if len(y) > 2 else stats.norm.ppf(0.5 + confidence / 2)
    significant = bool(abs(b) > q * u_b)
    crossing, limit, note = None, None, ""
    span = float(np.ptp(days))
    if len(y) < FORECAST_MIN_RUNS or span < FORECAST_MIN_SPAN_DAYS:
        note = (f"no forecast: {len(y)} runs over {span:.3g} days (a forecast needs {FORECAST_MIN_RUNS} runs "
                f"over {FORECAST_MIN_SPAN_DAYS:g} days)")
    for lim in (upper, lower):
        if lim is None or not np.isfinite(lim) or b == 0 or not significant or note:
            continue
        t_cross = (lim - a) / b
        if days.max() < t_cross < days.max() + horizon_days and ((lim > a and b > 0) or (lim < a and b < 0)):
            crossing = (t0 + pd.Timedelta(days=float(t_cross))).date().isoformat()
            limit = float(lim)
    return Drift(name, unit, len(y), 30.0 * b, 30.0 * u_b, float(a), t0.isoformat(), crossing, limit, significant,
                 note)
