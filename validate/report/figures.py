"""Figures of protocol results (matplotlib), made from the result objects alone.

Every function takes a :class:`~rigval.protocols.base.ProtocolResult` and returns a
``matplotlib.figure.Figure``; :func:`figures_for` lists a result's figures with their
captions, and :func:`png_bytes` renders one reproducibly (no timestamps or versions in
the file, so a re-rendered report is byte-identical).
"""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

PAPER = "#b0b0b0"
OURS = "#1f5fa8"
OTHER = "#d9822b"
plt.rcParams.update({"font.size": 9, "axes.grid": True, "grid.alpha": 0.3, "figure.dpi": 100,
                     "svg.hashsalt": "rigval", "axes.spines.top": False, "axes.spines.right": False,
                     "text.parse_math": False})       # names from the data ('$cam$') are text, never mathtext


def png_bytes(fig, dpi: int = 110) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def static_repeatability(result):
    t = result.tables["repeatability"]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    for ax, unit in zip(axes, ("deg", "mm")):
        rig = t[(t["mode"] == "rig") & (t["unit"] == unit)]
        x = np.arange(len(rig))
        err = np.vstack([rig["std"] - rig["std_low"], rig["std_high"] - rig["std"]])
        ax.bar(x - 0.2, rig["std"], 0.4, yerr=err, color=OURS, label="rig (95 % interval)", capsize=3)
        ax.bar(x + 0.2, rig["paper_rig"], 0.4, color=PAPER, label="paper Table 1, rig")
        limits = [result.spec["limits"][f"rig_std_{d}"] for d in rig["dof"]]
        ax.scatter(x, limits, marker="_", s=400, color="#b22222", label="limit", zorder=3)
        ax.set_xticks(x, rig["dof"])
        ax.set_ylabel(f"standard deviation ({unit})")
        ax.legend(fontsize=7)
    fig.suptitle(f"Static repeatability, n = {int(t['n'].iloc[0])} frames")
    return fig


def camera_vs_rig(result):
    t = result.tables["repeatability"]
    cams = [m for m in t["mode"].unique() if m != "rig"]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    for ax, unit in zip(axes, ("deg", "mm")):
        sub = t[t["unit"] == unit]
        dofs = list(sub["dof"].unique())
        x = np.arange(len(dofs))
        w = 0.8 / (len(cams) + 1)
        for i, mode in enumerate(["rig"] + cams):
            s = sub[sub["mode"] == mode].set_index("dof").loc[dofs]
            ax.bar(x + (i - len(cams) / 2) * w, s["std"], w, label=mode, color="#1b1f24" if mode == "rig" else None)
        ax.set_xticks(x, dofs)
        ax.set_yscale("log")
        ax.set_ylabel(f"standard deviation ({unit})")
    axes[0].legend(fontsize=7)
    fig.suptitle("Whole rig against each camera alone")
    return fig


def reprojection(result):
    t = result.tables["reprojection"]
    fig, ax = plt.subplots(figsize=(5, 2.8))
    ax.bar(t["camera"], t["mean_rms_px"], color=OURS, label="mean")
    ax.scatter(t["camera"], t["p95_rms_px"], color=OTHER, label="95th percentile", zorder=3)
    ax.set_ylabel("residual RMS per frame (px)")
    ax.set_title("Reprojection residuals per camera")
    ax.legend(fontsize=7)
    return fig


def layout(result):
    leds, cams = result.tables["layout_leds"], result.tables["layout_cameras"]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, (a, b) in zip(axes, (("x_mm", "y_mm"), ("x_mm", "z_mm"))):
        ax.scatter(leds[a] / 1000, leds[b] / 1000, s=6, color=PAPER, label="LEDs")
        for _, c in cams.iterrows():
            ax.annotate("", (c[a] / 1000 + 0.8 * c[f"axis_{a[0]}"], c[b] / 1000 + 0.8 * c[f"axis_{b[0]}"]),
                        (c[a] / 1000, c[b] / 1000), arrowprops={"arrowstyle": "->", "color": OURS})
            ax.text(c[a] / 1000 + 0.9 * c[f"axis_{a[0]}"], c[b] / 1000 + 0.9 * c[f"axis_{b[0]}"], c["camera"],
                    fontsize=7, color=OURS)
        ax.set_xlabel(f"{a[0]} (m)")
        ax.set_ylabel(f"{b[0]} (m)")
        ax.set_aspect("equal")
    axes[0].set_title("top view")
    axes[1].set_title("side view")
    fig.suptitle(f"Rig and LED control field ({len(leds)} LEDs)")
    return fig


def distance(result):
    t = result.tables["lengths"]
    fig, ax = plt.subplots(figsize=(8, 3.4))
    x = t["length"].to_numpy()
    ax.fill_between(x, -t["mpe_mm"], t["mpe_mm"], color="#e8f1e8", label="MPE envelope A + L/K", step="mid")
    ax.errorbar(x - 0.1, t["error_mm"], yerr=t["U_mm"], fmt="o", color=OURS, capsize=3,
                label="rig - tracker, with U (95 %)")
    ax.scatter(x + 0.1, t["paper_error_mm"], marker="s", color=PAPER, label="paper Table 2")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xticks(x)
    ax.set_xlabel("test length")
    ax.set_ylabel("length error (mm)")
    ax.set_title(f"Length measurement error, L about {t['L_tracker_mm'].mean():.0f} mm")
    ax.legend(fontsize=7, ncol=3, loc="lower center")
    return fig


def operating_speed(result):
    t = result.tables["speed_sweep"]
    fig, ax = plt.subplots(figsize=(7, 3.2))
    w = t["angular_velocity_deg_s"]
    ax.plot(w, t["mismatched_without_prediction"], "o-", color=OTHER, label="without prediction")
    ax.plot(w, t["mismatched_with_prediction"], "o-", color=OURS, label="with prediction")
    ax.plot(w, t["paper_mismatched_without_prediction"], "s--", color=OTHER, alpha=0.5,
            label="paper, without prediction")
    ax.plot(w, t["paper_mismatched_with_prediction"], "s--", color=OURS, alpha=0.5, label="paper, with prediction")
    ax.set_xlabel("angular velocity (deg/s)")
    ax.set_ylabel(f"mismatched frames (of {int(t['frames'].max())})")
    ax.set_title("Feature correspondence at speed")
    ax.legend(fontsize=7)
    return fig


def dynamic_series(result):
    e = result.tables["errors"]
    fig, axes = plt.subplots(2, 3, figsize=(10, 4.4), sharex=True)
    for ax, dof in zip(axes.ravel(), ("rx_deg", "ry_deg", "rz_deg", "x_mm", "y_mm", "z_mm")):
        ax.plot(e["time_s"], e[dof], lw=0.7, color=OURS)
        lim = 3 * result.spec["limits"][f"std_{dof}"]
        ax.axhline(lim, color="#b22222", lw=0.8, ls="--")
        ax.axhline(-lim, color="#b22222", lw=0.8, ls="--")
        ax.set_title(dof, fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    fig.suptitle("Dynamic errors against the reference (dashed: 3 x the std limit)")
    return fig


def dynamic_histograms(result):
    e = result.tables["errors"]
    s = result.tables["dof_errors"].set_index("quantity")
    fig, axes = plt.subplots(2, 3, figsize=(10, 4.2))
    for ax, dof in zip(axes.ravel(), ("rx_deg", "ry_deg", "rz_deg", "x_mm", "y_mm", "z_mm")):
        ax.hist(e[dof], bins=30, color=OURS, alpha=0.8)
        ax.set_title(f"{dof}: s = {s.loc[dof, 'std']:.3g} (paper {s.loc[dof, 'paper_std']:.3g})", fontsize=8)
    fig.suptitle(f"Error histograms, n = {len(e)} frames")
    fig.tight_layout()
    return fig


def error_sources(result):
    t = result.tables["sources"]
    t = t[t["source"] != "all sources"]
    labels = [f"{s}\n{c}" if c != "all" else s for s, c in t[["source", "camera"]].drop_duplicates().to_numpy()]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.4))
    for ax, unit in zip(axes, ("deg", "mm")):
        sub = t[t["unit"] == unit]
        piv = sub.pivot_table(index=["source", "camera"], columns="dof", values="std", sort=False)
        bottom = np.zeros(len(piv))
        for dof in piv.columns:
            ax.bar(np.arange(len(piv)), piv[dof] ** 2, bottom=bottom, label=dof)
            bottom += piv[dof].to_numpy() ** 2
        ax.set_xticks(np.arange(len(piv)), labels, rotation=60, fontsize=6)
        ax.set_ylabel(f"variance ({unit}^2)")
        ax.legend(fontsize=7)
    fig.suptitle("Pose variance by error source")
    return fig


FIGURES = {
    "static_repeatability": [("Standard deviation of each DOF, rig against the paper's Table 1 and the limits",
                              static_repeatability),
                             ("The whole rig against each camera alone", camera_vs_rig),
                             ("Reprojection residuals per camera", reprojection),
                             ("Rig and LED field layout", layout)],
    "distance": [("Length errors with their expanded uncertainty, against the MPE envelope and the paper's Table 2",
                  distance)],
    "operating_speed": [("Mismatched frames against angular velocity, with and without motion prediction, "
                         "beside the paper's Table 3", operating_speed)],
    "dynamic": [("Per-DOF errors in motion over time", dynamic_series),
                ("Error histograms per DOF, with the paper's Table 4 std", dynamic_histograms)],
    "error_simulation": [("Pose variance contributed by each error source", error_sources)],
}


def figures_for(result) -> list:
    """``(caption, Figure)`` pairs of a protocol result."""
    return [(caption, fn(result)) for caption, fn in FIGURES.get(result.protocol, [])]


def control_chart(name: str, unit: str, dates, values, u, baseline: float | None, lower=None, upper=None,
                  drift=None, k: float = 2.0):
    """A metric across runs: each value with its expanded uncertainty bar (k u), the baseline,
    the limits and the fitted drift line."""
    import pandas as pd
    t = pd.to_datetime(pd.Series(dates), utc=True).dt.tz_localize(None)
    fig, ax = plt.subplots(figsize=(8, 2.6))
    ax.errorbar(t, values, yerr=k * np.asarray(u, float), fmt="o", color=OURS, capsize=3, label=f"run, +- {k:g} u")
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
                label=f"drift {drift.slope_per_30d:.3g} {unit}/30 d")
    ax.set_title(name, fontsize=9)
    ax.set_ylabel(unit)
    ax.legend(fontsize=7, loc="best")
    fig.autofmt_xdate()
    return fig
