"""Measurement error simulation (paper section 4): which error source costs how much.

Monte Carlo at one station: the scenario's pose, or, for a lab's rig, the first station of one of its
captured sessions (its rig file, control field and the LEDs it saw there). The observations are perturbed by one error source
at a time (image noise; control-point survey uncertainty; each camera's extrinsic
calibration uncertainty; each camera's intrinsic uncertainty), the pose is resected from
a perturbed prior each trial, and the spread of each DOF is the source's contribution.
All sources together give the predicted total, beside the Cramér-Rao bound of image noise
alone. Verdicts: the predicted total std against limits (a design check, not a test).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ...estimator.pose.resection import resect

from ...estimator.pose.pose_covariance import cramer_rao_std
from ...estimator.statuses import ResectionStatus
from ...geometry.transforms import POSE_PARAMETERS, POSE_UNITS, perturb_pose, pose_difference
from ...metrology.decision import decide_std
from ...metrology.error_sources import Basis, error_sources, spot_scatter
from ...metrology.statistics import std_interval
from ...simulate.scene import default_pose, visible_leds
from ...io.units import unit_text
from ..base import Protocol, ProtocolResult, ProtocolSpec, Schema, session_provenance
from ..scenario import configs

NAME = "error_simulation"
SCHEMA = Schema(
    parameters={"trials": ("int", 400), "pixel_sigma_px": ("float", 1.2), "control_sigma_mm": ("float", 0.05),
                "extrinsic_sigma_deg": ("float", 0.005), "extrinsic_sigma_mm": ("float", 0.1),
                "focal_sigma_px": ("float", 0.5), "principal_point_sigma_px": ("float", 0.5), "seed": ("int", 4)},
    limits={"total_std_rotation_deg": ("deg", "largest predicted std of a rotation DOF, all sources"),
            "total_std_position_mm": ("mm", "largest predicted std of a position DOF, all sources")},
    bounds={"trials": (2, None), "pixel_sigma_px": (0, None), "control_sigma_mm": (0, None),
            "extrinsic_sigma_deg": (0, None), "extrinsic_sigma_mm": (0, None), "focal_sigma_px": (0, None),
            "principal_point_sigma_px": (0, None)},
    positive_limits=("total_std_rotation_deg", "total_std_position_mm"),
)


def _perturbed_rig(rig, rng, sources, cams, extrinsic: bool, intrinsic: bool):
    """The rig as it truly is in one trial: the cameras ``cams`` moved and their lenses changed by one draw
    of their stated (or assumed) calibration covariance."""
    from ...estimator.calibration.extrinsics import apply_changes, camera_with_intrinsics, intrinsic_value
    from ...geometry.rig import Rig
    cameras = list(rig.cameras)
    delta = np.zeros((rig.n_cameras, 6))
    for k in cams:
        if extrinsic:
            delta[k] = list(sources.extrinsic[k].sample(rng).values())
        if intrinsic:
            change = {n: v for block in sources.intrinsic[k] for n, v in block.sample(rng).items()}
            cameras[k] = camera_with_intrinsics(cameras[k], {n: intrinsic_value(cameras[k], n) + v
                                                             for n, v in change.items()})
    T = apply_changes(rig.T_rig_cam, delta) if extrinsic else rig.T_rig_cam
    return Rig(cameras, T, rig.serial, rig.calibration_id)


def _source_trials(task):
    """The pose errors (trials, 6) of one error source; its own seed, so any executor gives the same."""
    rig, cam, X, uv, T, trials, sources, what, seed = task
    rng = np.random.default_rng(seed)
    n_cam = rig.n_cameras
    sigma = sources.pixel_sigma[:, None]
    weights = dict(sigma_px=sources.pixel_sigma, variance_known=True) if sources.pixel_sigma_known else {}
    errs = np.empty((trials, 6))
    for i in range(trials):
        true_rig = rig
        if what.get("ext") or what.get("intr"):
            # the truth differs from the calibration the estimator uses
            true_rig = _perturbed_rig(rig, rng, sources, what.get("ext", []) or what.get("intr", []),
                                      bool(what.get("ext")), bool(what.get("intr")))
        Tc = true_rig.T_cam_rig @ np.linalg.inv(T)
        obs = np.empty_like(uv)
        Xt = X + (rng.normal(size=X.shape) * sources.control_sigma if what.get("ctl") else 0.0)
        for k in range(n_cam):
            s = cam == k
            Xc = Xt[s] @ Tc[k, :3, :3].T + Tc[k, :3, 3]
            obs[s] = true_rig.cameras[k].project(Xc)
        if what.get("img"):
            obs = obs + rng.normal(size=obs.shape) * sigma
        prior = perturb_pose(T, np.r_[np.radians(rng.normal(0, 0.2, 3)), rng.normal(0, 5.0, 3)])
        res = resect(rig, cam, obs, X, prior, **weights)
        errs[i] = pose_difference(res.T_world_rig, T) if res.ok else np.nan
    return errs


def design_station(spec: ProtocolSpec, session=None):
    """The station the prediction is made at, and the sizes of its error sources: ``(rig, camera_index (k,),
    points_world (k, 3) mm, uv (k, 2) px noise-free, T_world_rig (4, 4), frame, sources)``.

    Without a session, the scenario's rig and field at its default pose, the sources the protocol's parameters.
    With a captured session, the session's own rig and control field at its first frame that resects: the LEDs
    labelled there, each projected noise-free from that pose; ``frame`` is that frame's number (None without a
    session); ``sources`` (:class:`rigval.metrology.error_sources.ErrorSources`) what the lab's files state or the
    session measured, the protocol's parameters only where neither says anything.

    Parameters
    ----------
    spec : ProtocolSpec
    session : Session, optional.

    Returns
    -------
    tuple, as above.
    """
    p = spec.parameters
    if session is None:
        scene, _, _ = configs(spec.scenario)
        T = default_pose()
        cam, led, uv = visible_leds(scene, T)
        sources = error_sources(scene.rig, p, cam, files={"rig": "the synthetic scenario's rig",
                                                          "field": "the synthetic scenario's field",
                                                          "detections": "the synthetic scenario"})
        return scene.rig, cam, scene.control_field.xyz[led], uv, T, None, sources
    from ...estimator.pose.frames import resect_frames
    from ...io.errors import InputError
    from ...io.point_files import frame_to_poses
    det = session.detections
    labelled = det.dropna(subset=["led_id"]) if det is not None else None
    for frame in ([] if labelled is None else labelled["frame"].unique()[:20]):
        rows = labelled[labelled["frame"] == frame]
        res = resect_frames(session.rig, session.control_field, rows)
        if len(res) and res["status"].iloc[0] == ResectionStatus.CONVERGED:
            T = frame_to_poses(res)[0]
            names = {n: i for i, n in enumerate(session.rig.names)}
            ci = rows["camera"].map(names).to_numpy()
            idx = session.control_field.indices(rows["led_id"].to_numpy())
            X = session.control_field.xyz[idx]
            Tc = session.rig.T_cam_rig @ np.linalg.inv(T)
            uv = np.empty((len(X), 2))
            for k in np.unique(ci):
                s = ci == k
                uv[s] = session.rig.cameras[k].project(X[s] @ Tc[k, :3, :3].T + Tc[k, :3, 3])
            spot = (np.sqrt(0.5 * (rows["sigma_u_px"].to_numpy(float) ** 2 + rows["sigma_v_px"].to_numpy(float) ** 2))
                    if {"sigma_u_px", "sigma_v_px"} <= set(rows.columns) else None)
            scatter = spot_scatter(labelled["camera"].map(names).to_numpy(), labelled["led_id"].to_numpy(),
                                   labelled[["u_px", "v_px"]].to_numpy(float), labelled["frame"].to_numpy(), frame)
            sources = error_sources(session.rig, p, ci, control_sigma_mm=session.control_field.sigma[idx],
                                    spot_sigma_px=spot, scatter=scatter, files=_session_files(session))
            return session.rig, ci, X, uv, T, int(frame), sources
    raise InputError(session.path or "session", "no frame of its first 20 labelled frames could be resected",
                     field="detections", expected="a station whose LEDs are identified, to predict the rig's errors at")


def _session_files(session) -> dict:
    """The names of a session's files, for the sources' provenance."""
    derived = "detections" in (getattr(session, "derived", None) or {})
    det = "the detections derived from its images" if derived else "detections.csv"
    return {"rig": "rig.yaml", "field": "control_field.csv", "detections": det}


def run(spec: ProtocolSpec, session=None, progress=None, executor=None) -> ProtocolResult:
    """``session``: a captured session whose rig, field and first station the prediction is made for (see
    :func:`design_station`); None: the scenario's. Each error source is one task for ``executor`` (a
    ``concurrent.futures`` executor, see :mod:`rigval.parallel`; default: this process), seeded by its own
    child of ``SeedSequence(seed)``."""
    from ...parallel import SerialExecutor, ordered_map
    p = spec.parameters
    rig, cam, X, uv, T, station_frame, stated = design_station(spec, session)
    n_cam = rig.n_cameras
    sources = [("image noise", "all", dict(img=True))]
    sources.append(("control points", "all", dict(ctl=True)))
    for k, c in enumerate(rig.cameras):
        sources.append(("extrinsics", c.name, dict(ext=[k])))
    for k, c in enumerate(rig.cameras):
        sources.append(("intrinsics", c.name, dict(intr=[k])))
    sources.append(("all sources", "all", dict(img=True, ctl=True, ext=list(range(n_cam)), intr=list(range(n_cam)))))
    seeds = np.random.SeedSequence(p["seed"]).spawn(len(sources))
    tasks = [(rig, cam, X, uv, T, p["trials"], stated, what, seed) for (_, _, what), seed in zip(sources, seeds)]
    statements = stated.statements
    rows = []
    for (name, camera, _), errs in zip(sources, ordered_map(executor or SerialExecutor(), _source_trials, tasks)):
        told = statements[(statements["source"] == name) & (statements["camera"] == camera)]
        basis = told["basis"].iloc[0] if len(told) else "as listed per source"
        for k, dof in enumerate(POSE_PARAMETERS):
            e = errs[np.isfinite(errs[:, k]), k]
            ci = std_interval(e)
            rows.append({"source": name, "camera": camera, "dof": dof, "unit": POSE_UNITS[dof], "n": e.size,
                         "std": e.std(ddof=1), "std_low": ci.low, "std_high": ci.high, "bias": e.mean(),
                         "basis": basis})
        if progress is not None:
            progress(1)
    table = pd.DataFrame(rows)
    crb = cramer_rao_std(rig, cam, X, T, stated.pixel_sigma)
    crb_table = pd.DataFrame({"dof": list(POSE_PARAMETERS), "unit": [POSE_UNITS[d] for d in POSE_PARAMETERS],
                              "cramer_rao_std": crb})
    contrib = table[table["source"] != "all sources"].copy()
    contrib["variance_share"] = contrib["std"] ** 2 / contrib.groupby("dof")["std"].transform(lambda s: (s**2).sum())
    ranking = (contrib.groupby(["source", "camera"])["variance_share"].mean().sort_values(ascending=False)
               .reset_index())
    total = table[table["source"] == "all sources"].set_index("dof")
    verdicts = []
    for unit, key in (("deg", "total_std_rotation_deg"), ("mm", "total_std_position_mm")):
        sub = total[total["unit"] == unit]
        worst = sub["std"].idxmax()
        verdicts.append(decide_std(float(sub.loc[worst, "std"]), int(sub.loc[worst, "n"]), upper=spec.limits[key],
                                   confidence=0.95, rule=spec.decision_rule, unit=unit,
                                   criterion=f"prediction (Monte Carlo, not a measurement): std, all sources "
                                             f"({worst})"))
    assumed = statements[statements["basis"] != Basis.STATED]
    summary = {"trials": p["trials"], "points": int(len(cam)),
               "largest_source": f"{ranking['source'].iloc[0]} ({ranking['camera'].iloc[0]})",
               "sources_assumed": [f"{r.source} ({r.camera})" for r in assumed.itertuples() if r.basis == Basis.ASSUMED],
               "sources_measured": [f"{r.source} ({r.camera})" for r in assumed.itertuples() if r.basis == Basis.MEASURED]}
    notes = []
    if summary["sources_assumed"]:
        notes.append("Sources the lab's files do not state, taken from the protocol file's defaults (the prediction "
                     f"is only as good as these): {', '.join(summary['sources_assumed'])}.")
    return ProtocolResult(NAME, spec.version, spec.title, spec.to_dict(),
                          {"sources": table, "ranking": ranking, "cramer_rao": crb_table, "statements": statements},
                          verdicts, summary,
                          {**({"scenario": spec.scenario} if session is None else
                              {"session": session_provenance(session),
                               "station": {"frame": station_frame, "T_world_rig": T.tolist()}}),
                           "seeds": {"seed": p["seed"], "spawned": [list(sq.spawn_key) for sq in seeds]}}, notes)


def figure_error_sources(result):
    from ..figures import legend_below, plt
    t = result.tables["sources"]
    t = t[t["source"] != "all sources"]
    labels = [f"{s}\n{c}" if c != "all" else s for s, c in t[["source", "camera"]].drop_duplicates().to_numpy()]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.4))
    for ax, unit in zip(axes, ("deg", "mm")):
        sub = t[t["unit"] == unit]
        piv = sub.pivot_table(index=["source", "camera"], columns="dof", values="std", sort=False)
        bottom = np.zeros(len(piv))
        for k, dof in enumerate(piv.columns):          # the same colour for a rotation and its translation
            ax.bar(np.arange(len(piv)), piv[dof] ** 2, bottom=bottom, label=("rx / x", "ry / y", "rz / z")[k % 3])
            bottom += piv[dof].to_numpy() ** 2
        ax.set_xticks(np.arange(len(piv)), labels, rotation=60, fontsize=6)
        ax.set_ylabel(f"variance ({unit_text(unit)}²)")
    legend_below(fig, ncol=6)
    fig.suptitle("Pose variance by error source (Monte Carlo prediction)")
    return fig


class ErrorSimulation(Protocol):
    """Measurement error simulation: Monte Carlo over the error sources, ranked."""

    name = NAME
    prediction = True
    schema = SCHEMA
    tables = (("statements", "The size of each error source and where it came from", None),
              ("sources", "Pose spread from each error source (Monte Carlo)",
               ["source", "camera", "dof", "unit", "n", "std", "std_low", "std_high", "basis"]),
              ("ranking", "Mean share of the pose variance, by source", None),
              ("cramer_rao", "Cramér-Rao bound of image noise alone", None))
    figures = (("Pose variance contributed by each error source", figure_error_sources),)

    run = staticmethod(run)


PROTOCOL = ErrorSimulation()
