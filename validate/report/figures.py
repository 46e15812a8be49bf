"""Figures of the report: each protocol's (``Protocol.figures``) and the trend control charts.

:func:`figures_for` lists a result's figures with their captions, and :func:`svg_text` renders one
as vector graphics, reproducibly (:mod:`rigval.protocols.figures`).
"""

from __future__ import annotations

import numpy as np

from ..protocols import protocol_for
from ..protocols.figures import OTHER, OURS, plt, svg_text  # noqa: F401 (svg_text: the report's name for it)


def figures_for(result) -> list:
    """The figures of a protocol result, as its protocol draws them.

    Parameters
    ----------
    result : ProtocolResult

    Returns
    -------
    list of ``(caption, matplotlib.figure.Figure)`` pairs (empty when the result's protocol is not installed).
    """
    protocol = protocol_for(result.protocol)
    return [(caption, fn(result)) for caption, fn in (protocol.figures if protocol else ())]


def control_chart(name: str, unit: str, dates, values, u, baseline: float | None, lower=None, upper=None,
                  drift=None, k: float = 2.0, events=()):
    """A metric across runs: each value with its expanded uncertainty bar (k u), the baseline,
    the limits, the fitted drift line and the recalibrations as vertical lines.

    Parameters
    ----------
    name : str, the metric's name (the axis label and title).
    unit : str, its unit.
    dates : (n,) dates of the runs (ISO text or datetimes).
    values, u : (n,) arrays, the metric and its standard uncertainty at each run, in ``unit``.
    baseline : float or None, the accepted baseline's value.
    lower, upper : float or None, the limits.
    drift : :class:`rigval.history.trend.Drift` or None, the fitted drift line.
    k : float, the coverage factor of the bars.
    events : iterable of ``(date, calibration id)``, the recalibrations.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import pandas as pd
    from ..io.dates import as_utc
    t = as_utc(dates).dt.tz_localize(None)
    fig, ax = plt.subplots(figsize=(8, 2.6))
    ax.errorbar(t, values, yerr=k * np.asarray(u, float), fmt="o", color=OURS, capsize=3, label=f"run, ± {k:g} u")
    if baseline is not None and np.isfinite(baseline):
        ax.axhline(baseline, color="k", lw=0.8, label="baseline")
    for lim in (lower, upper):
        if lim is not None and np.isfinite(lim):
            ax.axhline(lim, color="#b22222", lw=0.9, ls="--")
    if drift is not None and np.isfinite(drift.slope_per_30d):
        t0 = pd.Timestamp(drift.t0).tz_localize(None) if pd.Timestamp(drift.t0).tzinfo is None else \
            pd.Timestamp(drift.t0).tz_convert(None)
        end = t.max() if drift.crossing is None else max(t.max(), pd.Timestamp(drift.crossing))
        xs = pd.date_range(t0, end, periods=20)
        days = (xs - t0).total_seconds() / 86400.0
        ax.plot(xs, drift.intercept + drift.slope_per_30d / 30.0 * days, color=OTHER, lw=1,
                ls="-" if drift.significant else ":",
                label=f"drift {drift.slope_per_30d:.2g} ± {drift.u_slope_per_30d:.2g} {unit}/30 d"
                      + ("" if drift.significant else " (not significant)"))
    for i, (when, calibration) in enumerate(events):
        x = as_utc([when]).dt.tz_localize(None).iloc[0]
        ax.axvline(x, color="#6a3d9a", lw=1, ls="-.", label="recalibration" if i == 0 else None)
        ax.annotate(calibration, (x, 1.0), xycoords=("data", "axes fraction"), fontsize=6, rotation=90, va="top",
                    ha="right", color="#6a3d9a")
    ax.set_title(name, fontsize=9)
    ax.set_ylabel(f"{name} ({unit})" if unit else name, fontsize=8)
    ax.set_xlabel("date of the run", fontsize=8)
    # outside the axes: a legend never hides a run
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    fig.autofmt_xdate()
    return fig
