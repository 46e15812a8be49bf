"""Static repeatability (paper 5.1.1, Table 1).

The rig stands still; every frame is resected with the whole rig and with each camera
alone. Reported: the sample standard deviation of each DOF (rotations about world axes,
deg; positions, mm) with its chi-square interval, for the rig and each camera, beside
the paper's Table 1; and each camera's mean pose against the rig's mean pose (a camera
whose extrinsics are off shows a significant offset). Verdicts: the rig's std of each
DOF against its limit, with U = upper confidence bound - s (guarded acceptance then
requires the upper bound to be within the limit); each camera's offset against its limit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ...estimator.tracking.camera_alone import extrinsic_hints
from ...estimator.pose.frames import resect_frames
from ...estimator.statuses import ResectionStatus
from ...metrology.field_check import leds_never_seen, never_seen_notes
from ...geometry.transforms import POSE_PARAMETERS, POSE_UNITS, pose_difference
from ...io.point_files import frame_to_poses
from ...metrology.decision import decide, decide_std
from ...io.units import split_unit, unit_text
from ...metrology.statistics import pose_deviations, std_interval
from ..parameters import CONFIDENCE, RESECTION
from ..base import Protocol, ProtocolResult, ProtocolSpec, Schema, session_provenance
from ..paper import paper_table
from ..stations import converged_frames, identification_hint, session_hints
from ..scenario import static_session

NAME = "static_repeatability"
SCHEMA = Schema(
    parameters={**RESECTION, "confidence": CONFIDENCE,
                "single_camera": ("bool", True)},
    limits={**{f"rig_std_{p}": (POSE_UNITS[p], f"maximum std of {p[:2]} for the whole rig") for p in POSE_PARAMETERS},
            "camera_offset_deg": ("deg", "maximum rotation offset of a single camera's pose from the rig's"),
            "camera_offset_mm": ("mm", "maximum position offset of a single camera's pose from the rig's"),
            "camera_outliers_percent": ("%", "largest share of a camera's observations that the rig's resection "
                                             "rejects as outliers (a camera off its calibration); null: not judged")},
    optional_limits=("camera_outliers_percent",),
    positive_limits=tuple(f"rig_std_{p}" for p in POSE_PARAMETERS),
)


def _enough_frames(spec: ProtocolSpec, session, poses) -> None:
    """At least two frames of the whole rig converged, or an error naming what decides it: the stated
    ``sigma_px``, the synthetic scenario's frame count, or the session's detections."""
    sigma = spec.parameters["sigma_px"]
    captured = session.path is not None
    where = Path(session.path) / "session.yaml" if captured else spec.path
    field = "parameters.sigma_px" if sigma is not None else ("detections" if captured else "scenario.capture.n_frames")
    hint = (f"parameters.sigma_px states {sigma:g} px for every spot: a frame whose spots scatter more is "
            "inconsistent (null weighs each spot by its own sigma)" if sigma is not None else None)
    hint = "; ".join(h for h in (hint, identification_hint(session)) if h) or None
    frames = session.detections["frame"]          # every frame with spots, labelled or not
    first, last = (int(frames.min()), int(frames.max())) if len(frames) else (0, -1)
    converged_frames(poses, first, last, where, what="the still rig", field=field, hint=hint)


def run(spec: ProtocolSpec, session=None, progress=None, executor=None) -> ProtocolResult:
    """Run the protocol on ``session`` (a synthetic one from the spec's scenario when None)."""
    p = spec.parameters
    session = session if session is not None else static_session(spec.scenario)
    labelled = session.detections.dropna(subset=["led_id"])
    seen = labelled.groupby("camera").size().reindex(session.rig.names, fill_value=0)
    blind = [c for c in session.rig.names if seen[c] < 4]
    spots_of = session.detections.groupby("camera").size().reindex(session.rig.names, fill_value=0)
    modes = [("rig", None)] + ([(c, c) for c in session.rig.names if c not in blind] if p["single_camera"] else [])
    rows, means, counts = [], {}, {}
    reprojection = None
    for mode, cam in modes:
        poses = resect_frames(session.rig, session.control_field, session.detections, sigma_px=p["sigma_px"],
                              camera=cam, progress=progress, loss=p["loss"])
        if cam is None:
            rig_poses = poses
            _enough_frames(spec, session, poses)
            rms = poses[[f"rms_{n}_px" for n in session.rig.names]]
            reprojection = pd.DataFrame({"camera": session.rig.names, "n": rms.notna().sum().to_numpy(),
                                         "mean_rms_px": rms.mean().to_numpy(),
                                         "p95_rms_px": rms.quantile(0.95).to_numpy(),
                                         "max_rms_px": rms.max().to_numpy()})
        T, Tm, dev = pose_deviations(poses)
        means[mode] = (Tm, dev)
        counts[mode] = (len(poses), len(T))
        for k, name in enumerate(POSE_PARAMETERS):
            ci = std_interval(dev[:, k], p["confidence"])
            rows.append({"mode": mode, "dof": name, "unit": POSE_UNITS[name], "n": len(T),
                         "std": dev[:, k].std(ddof=1), "std_low": ci.low, "std_high": ci.high})
    table = pd.DataFrame(rows)
    paper = paper_table("table1").set_index("dof")
    table["paper_rig"] = table["dof"].map(paper["multi_camera_rig"])
    table["paper_single_camera"] = table["dof"].map(paper["single_camera"])

    offsets = []
    Tr, dev_r = means["rig"]
    n_r = dev_r.shape[0]
    for mode, cam in modes[1:]:
        Tc, dev_c = means[mode]
        off = pose_difference(Tc, Tr)
        u = np.sqrt(dev_c.var(axis=0, ddof=1) / dev_c.shape[0] + dev_r.var(axis=0, ddof=1) / n_r)
        for k, name in enumerate(POSE_PARAMETERS):
            offsets.append({"camera": cam, "dof": name, "unit": POSE_UNITS[name], "offset": off[k], "u": u[k],
                            "z": off[k] / u[k], "significant": bool(abs(off[k]) > 3 * u[k])})
    offsets = pd.DataFrame(offsets, columns=["camera", "dof", "unit", "offset", "u", "z", "significant"])

    verdicts = []
    rig = table[table["mode"] == "rig"].set_index("dof")
    for name in POSE_PARAMETERS:
        verdicts.append(decide_std(float(rig.loc[name, "std"]), int(rig.loc[name, "n"]),
                                   upper=spec.limits[f"rig_std_{name}"], confidence=p["confidence"],
                                   rule=spec.decision_rule, criterion=f"rig repeatability, std of {name}",
                                   unit=POSE_UNITS[name]))
    for cam in offsets["camera"].unique() if len(offsets) else []:
        o = offsets[offsets["camera"] == cam].set_index("dof")
        for unit, kind, limit in (("deg", "rotation", spec.limits["camera_offset_deg"]),
                                  ("mm", "position", spec.limits["camera_offset_mm"])):
            sub = o[o["unit"] == unit]
            k = int(np.argmax(np.abs(sub["offset"].to_numpy())))
            verdicts.append(decide(float(sub["offset"].iloc[k]), float(2 * sub["u"].iloc[k]), lower=-limit,
                                   upper=limit, rule=spec.decision_rule, unit=unit, k=2.0,
                                   criterion=f"{cam} against rig, largest {kind} offset",
                                   uncertainty="U = 2 u, u from the two means' scatter (s / sqrt(n) each, "
                                               "n large), about 95 % two-sided"))
    ok = rig_poses[rig_poses["status"] == ResectionStatus.CONVERGED]
    n_obs = np.array([ok[f"n_{c}"].sum() for c in session.rig.names])
    n_out = np.array([ok[f"n_outliers_{c}"].sum() for c in session.rig.names])
    reprojection["observations"], reprojection["outliers"] = n_obs, n_out
    with np.errstate(invalid="ignore", divide="ignore"):
        reprojection["outliers_percent"] = 100.0 * n_out / n_obs
    if spec.limits.get("camera_outliers_percent") is not None:
        for c, n, share in zip(session.rig.names, n_obs, reprojection["outliers_percent"]):
            if n:
                verdicts.append(decide(float(share), 0.0, upper=spec.limits["camera_outliers_percent"],
                                       rule=spec.decision_rule, unit="%",
                                       criterion=f"{c}: observations the rig's resection rejects as outliers",
                                       uncertainty=f"a count ({int(n)} observations in {len(ok)} frames): no "
                                                   "uncertainty; under a calibration that fits, the test at alpha "
                                                   "0.001 rejects about 0.1 %"))
    gross = [h.to_dict() for h in extrinsic_hints(session.rig, _cameras_alone(session, means))]
    for h in session_hints(session):
        if h["camera"] in blind:          # its spots never labelled: judged on where its images put it
            for unit, kind, value, limit in (("deg", "rotation", h["rotation_deg"], spec.limits["camera_offset_deg"]),
                                             ("mm", "position", h["shift_mm"], spec.limits["camera_offset_mm"])):
                verdicts.append(decide(float(value), 0.0, lower=-limit, upper=limit, rule=spec.decision_rule,
                                       unit=unit, criterion=f"{h['camera']} where its images put it against the "
                                                            f"rig file, {kind}",
                                       uncertainty="a gross-error check (the camera identified alone, or placed by "
                                                   "another camera, in frames the rig could not label it in): no "
                                                   "uncertainty stated"))
        gross.append(h)
    dark = leds_never_seen(session.rig, session.control_field, frame_to_poses(ok), labelled["led_id"])
    T_world_cam = Tr[None] @ session.rig.T_rig_cam
    layout_cams = pd.DataFrame({"camera": session.rig.names, "x_mm": T_world_cam[:, 0, 3],
                                "y_mm": T_world_cam[:, 1, 3], "z_mm": T_world_cam[:, 2, 3],
                                "axis_x": T_world_cam[:, 0, 2], "axis_y": T_world_cam[:, 1, 2],
                                "axis_z": T_world_cam[:, 2, 2]})
    f = session.control_field
    layout_leds = pd.DataFrame({"led_id": f.ids, "x_mm": f.xyz[:, 0], "y_mm": f.xyz[:, 1], "z_mm": f.xyz[:, 2],
                                "sigma_mm": f.sigma.max(axis=1)})
    summary = {"frames": counts["rig"][0], "converged_frames": counts["rig"][1],
               **{f"rig_std_{n}": float(rig.loc[n, "std"]) for n in POSE_PARAMETERS}}
    if session.ground_truth is not None:
        err = pose_difference(Tr, frame_to_poses(session.ground_truth.poses.iloc[:1])[0])
        summary["rig_mean_error_vs_truth"] = dict(zip(POSE_PARAMETERS, map(float, err)))
    return ProtocolResult(NAME, spec.version, spec.title, spec.to_dict(),
                          {"repeatability": table, "camera_vs_rig": offsets, "reprojection": reprojection,
                           "layout_cameras": layout_cams, "layout_leds": layout_leds, "leds_never_seen": dark},
                          verdicts, {**summary, "leds_never_seen": sorted(set(dark["led_id"]))},
                          {"session": session_provenance(session)},
                          [f"Camera {c} saw fewer than 4 labelled LEDs in the whole session ({spots_of[c]} spots "
                           "in all): its single-camera pose and its offset from the rig could not be measured"
                           + (" (spots the rig's tracking did not identify: its T_rig_cam or intrinsics may be far "
                              "from the rig file's)" if spots_of[c] >= 4 else "") + "." for c in blind]
                          + [f"Gross error, {h['text']}." for h in gross] + never_seen_notes(dark))


def _cameras_alone(session, means) -> np.ndarray:
    """(1, C, 4, 4) each camera's mean pose alone, ``T_world_cam`` (NaN for a camera not resected alone)."""
    rig = session.rig
    out = np.full((1, rig.n_cameras, 4, 4), np.nan)
    for k, name in enumerate(rig.names):
        if name in means:
            out[0, k] = means[name][0] @ rig.T_rig_cam[k]
    return out


def figure_std_per_dof(result):
    from ..figures import OURS, PAPER, legend_below, plt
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
        ax.set_xticks(x, [split_unit(d)[0] for d in rig["dof"]])
        ax.set_ylabel(f"standard deviation ({unit_text(unit)})")
    legend_below(fig, ncol=3)
    fig.suptitle(f"Static repeatability, n = {int(t['n'].iloc[0])} frames")
    return fig


def figure_camera_vs_rig(result):
    from ..figures import legend_below, plain_log_axis, plt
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
        ax.set_xticks(x, [split_unit(d)[0] for d in dofs])
        ax.set_yscale("log")
        plain_log_axis(ax)
        ax.set_ylabel(f"standard deviation ({unit_text(unit)}, log scale)")
    legend_below(fig, ncol=len(cams) + 1)
    fig.suptitle("Whole rig against each camera alone")
    return fig


def figure_reprojection(result):
    from ..figures import OTHER, OURS, legend_below, plt
    t = result.tables["reprojection"]
    fig, ax = plt.subplots(figsize=(5, 2.8))
    ax.bar(t["camera"], t["mean_rms_px"], color=OURS, label="mean")
    ax.scatter(t["camera"], t["p95_rms_px"], color=OTHER, label="95th percentile", zorder=3)
    ax.set_ylabel("residual RMS per frame (px)")
    ax.set_title("Reprojection residuals per camera")
    legend_below(fig)
    return fig


def figure_layout(result):
    from ..figures import OURS, PAPER, plt
    leds, cams = result.tables["layout_leds"], result.tables["layout_cameras"]
    fig, axes = plt.subplots(1, 3, figsize=(10, 3.4), gridspec_kw={"width_ratios": [1.2, 1.2, 0.8]})
    for ax, (a, b) in zip(axes[:2], (("x_mm", "y_mm"), ("x_mm", "z_mm"))):
        ax.scatter(leds[a] / 1000, leds[b] / 1000, s=6, color=PAPER, label="LEDs")
        ax.scatter(cams[a] / 1000, cams[b] / 1000, s=12, color=OURS, marker="s")
        ax.set_xlabel(f"{a[0]} (m)")
        ax.set_ylabel(f"{b[0]} (m)")
        ax.set_aspect("equal")
    # the rig enlarged, top view: each camera and its optical axis, labelled at the arrow's tip
    ax = axes[2]
    centre = cams[["x_mm", "y_mm"]].mean()
    reach = max(float(np.abs(cams[["x_mm", "y_mm"]] - centre).to_numpy().max()), 100.0) * 2.2
    for _, c in cams.iterrows():
        x0, y0 = c["x_mm"] - centre["x_mm"], c["y_mm"] - centre["y_mm"]
        tip = np.array([x0, y0]) + 0.45 * reach * np.array([c["axis_x"], c["axis_y"]])
        ax.annotate("", tuple(tip), (x0, y0), arrowprops={"arrowstyle": "->", "color": OURS})
        ax.text(*(tip + 0.08 * reach * np.array([c["axis_x"], c["axis_y"]])), c["camera"], fontsize=7, color=OURS,
                ha="center", va="center")
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_aspect("equal")
    ax.set_xlabel("x from the rig's centre (mm)")
    ax.set_ylabel("y from the rig's centre (mm)")
    axes[0].set_title("top view")
    axes[1].set_title("side view")
    axes[2].set_title("rig, enlarged (top view)")
    fig.suptitle(f"Rig and LED control field ({len(leds)} LEDs)")
    return fig


class StaticRepeatability(Protocol):
    """Static repeatability (paper 5.1, Table 1): the still rig's pose scatter, the rig against each camera."""

    name = NAME
    schema = SCHEMA
    tables = (
        ("repeatability", "Standard deviation per DOF (sample std, 95 % chi-square interval), with the paper's Table 1",
         ["mode", "dof", "unit", "n", "std", "std_low", "std_high", "paper_rig", "paper_single_camera"]),
        ("camera_vs_rig", "Mean pose of each camera alone against the rig's (u: standard uncertainty of the "
                          "difference; significant: |offset| > 3 u)", None),
        ("reprojection", "Reprojection residual RMS per frame (px), and the observations the rig's resection "
                         "rejected as outliers, per camera", None))
    figures = (("Standard deviation of each DOF, rig against the paper's Table 1 and the limits", figure_std_per_dof),
               ("The whole rig against each camera alone", figure_camera_vs_rig),
               ("Reprojection residuals per camera", figure_reprojection),
               ("Rig and LED field layout", figure_layout))

    run = staticmethod(run)

    def metrics(self, result):
        """Each camera's offset from the rig on every DOF: drift shows there before any limit is reached."""
        if "camera_vs_rig" not in result.tables:
            return []
        limits = result.spec["limits"]
        return [{"name": f"{r.camera} offset from the rig, {r.dof}", "value": r.offset, "u": r.u, "unit": r.unit,
                 "n": np.nan, "lower_limit": -lim, "upper_limit": lim}
                for r in result.tables["camera_vs_rig"].itertuples(index=False)
                for lim in [limits["camera_offset_deg"] if r.unit == "deg" else limits["camera_offset_mm"]]]


PROTOCOL = StaticRepeatability()
