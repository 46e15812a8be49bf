"""Distance against a laser tracker (paper 5.1.2, Table 2), after VDI/VDE 2634 Part 1.

The rig is moved between pairs of stations (the paper: about 900 mm at 9 places spread
over the volume) and stands still at each. The SMR on the rig is carried through the
rig's mean pose at each station (p = T_world_rig l, with the lever arm l from the
registration), giving the rig's test length; the tracker measures the same SMR. The
length measurement error is E = L_rig - L_tracker. Its uncertainty budget: Type A, the
rig's frame-to-frame scatter at both stations (s / sqrt(n)); Type B, the tracker's MPE
for a length (rectangular), the lever arm from the registration's covariance, and the
control-field scale uncertainty. Verdict per length: |E| against the MPE A + L/K by the
decision rule. The registration's fit and held-out residuals are reported apart.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..estimator.frames import resect_frames
from ..geometry.transforms import make_transform, mean_pose, rotvec_to_matrix
from ..io.point_files import frame_to_poses
from ..metrology.decision import decide
from ..metrology.instruments import MPE, Identity, LaserTracker
from ..metrology.registration import register_lever_arm
from ..metrology.uncertainty import Budget, Component, type_b_normal
from ..simulate.reference import add_laser_tracker_stations
from ..simulate.scene import default_pose
from .base import ProtocolResult, ProtocolSpec, Schema, session_provenance
from .paper import paper_table
from .scenario import static_session

NAME = "distance"
SCHEMA = Schema(
    parameters={"n_lengths": ("int", 9), "length_mm": ("float", 900.0), "frames_per_station": ("int", 300),
                "spread_mm": ("float", 1200.0), "seed": ("int", 7), "sigma_px": ("float_or_null", None),
                "field_scale_u_ppm": ("float", 2.0), "fit_every": ("int", 2), "confidence": ("float", 0.95)},
    limits={"mpe_a_mm": ("mm", "constant term A of the MPE A + L/K"),
            "mpe_k": ("1", "K of the MPE A + L/K (the length term is L/K)")},
)


def station_poses(n_lengths: int, length_mm: float, spread_mm: float, seed: int):
    """Pairs of still poses (2 n, 4, 4): station A_i, then B_i moved ``length_mm`` horizontally."""
    rng = np.random.default_rng(seed)
    base = default_pose()
    poses = []
    for i in range(n_lengths):
        yaw = rng.uniform(-30, 30)
        centre = base[:3, 3] + np.r_[rng.uniform(-spread_mm / 2, spread_mm / 2, 2), rng.uniform(-300, 300)]
        d = rng.uniform(0, 2 * np.pi)
        half = 0.5 * length_mm * np.array([np.cos(d), np.sin(d), 0.0])
        for sign in (-1, 1):
            R = rotvec_to_matrix(np.radians([rng.uniform(-5, 5), rng.uniform(-5, 5), yaw + sign * 10])) @ base[:3, :3]
            poses.append(make_transform(R, centre + sign * half))
    return np.stack(poses)


def synthetic_session(spec: ProtocolSpec):
    p = spec.parameters
    poses = station_poses(p["n_lengths"], p["length_mm"], p["spread_mm"], p["seed"])
    session = static_session(spec.scenario, poses, n_frames=p["frames_per_station"])
    n = p["frames_per_station"]
    names = [f"{'AB'[i % 2]}{i // 2 + 1}" for i in range(len(poses))]
    stations = pd.DataFrame({"station": names, "first_frame": np.arange(len(poses)) * n,
                             "last_frame": np.arange(len(poses)) * n + n - 1})
    return add_laser_tracker_stations(session, stations, _tracker_from_scenario(spec.scenario))


def _tracker_from_scenario(scenario: dict) -> LaserTracker:
    r = dict((scenario.get("reference") or {}).get("laser_tracker") or {})
    t = LaserTracker()
    if "ranging_mpe_um" in r:
        t.ranging = MPE(*r.pop("ranging_mpe_um"))
    if "transverse_mpe_um" in r:
        t.transverse = MPE(*r.pop("transverse_mpe_um"))
    if r:
        t.identity = Identity(**{**t.identity.to_dict(), **r})
    return t


def _tracker_from_metadata(session) -> LaserTracker:
    for inst in session.metadata.get("instruments", []):
        if inst.get("role") == "laser tracker":
            ident = Identity(**{k: str(inst.get(k, "")) for k in ("role", "maker", "model", "serial",
                                                                   "certificate", "due_date")})
            return LaserTracker(ident, MPE(*inst.get("ranging_mpe_um", (10.0, 0.3))),
                                MPE(*inst.get("transverse_mpe_um", (15.0, 6.0))), inst.get("certificate_u_mm"))
    return LaserTracker()


def _rms(x) -> float | None:
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x**2))) if x.size else None


def run(spec: ProtocolSpec, session=None, progress=None) -> ProtocolResult:
    p = spec.parameters
    session = session if session is not None else synthetic_session(spec)
    if "laser_tracker" not in session.references or "stations" not in session.metadata:
        from ..io.errors import InputError
        raise InputError(session.path or "session", "the distance protocol needs reference/laser_tracker.csv "
                         "and the stations in session.yaml", field="stations",
                         expected="station, first_frame, last_frame per station")
    tracker = _tracker_from_metadata(session)
    stations = pd.DataFrame(session.metadata["stations"])
    ref = session.references["laser_tracker"].set_index("station")
    poses = resect_frames(session.rig, session.control_field, session.detections, sigma_px=p["sigma_px"],
                          progress=progress)
    poses = poses[poses["status"] == "converged"]
    T_all = frame_to_poses(poses)
    frame_no = poses["frame"].to_numpy()
    T_mean, T_frames = [], []
    for _, st in stations.iterrows():
        sel = (frame_no >= st["first_frame"]) & (frame_no <= st["last_frame"])
        T_frames.append(T_all[sel])
        T_mean.append(mean_pose(T_all[sel]))
    T_mean = np.stack(T_mean)
    q = ref.loc[stations["station"], ["x_mm", "y_mm", "z_mm"]].to_numpy()
    # rig pose scatter enters the registration weights as an isotropic point sigma
    fit = np.arange(len(stations))[:: p["fit_every"]] if p["fit_every"] > 1 else np.arange(len(stations))
    C = tracker.point_covariance(q) + np.eye(3) * 0.05**2
    reg = register_lever_arm(T_mean, q, C, fit=fit)
    held = np.setdiff1d(np.arange(len(stations)), fit)
    res_fit = pd.DataFrame(reg.fit_residuals_mm, columns=["dx_mm", "dy_mm", "dz_mm"]).assign(
        station=stations["station"].to_numpy()[fit], set="fit (flatters: these stations chose the transform)")
    res_held = pd.DataFrame(reg.residuals(T_mean[held], q[held]), columns=["dx_mm", "dy_mm", "dz_mm"]).assign(
        station=stations["station"].to_numpy()[held], set="held out")
    residuals = pd.concat([res_fit, res_held], ignore_index=True)
    residuals["d_mm"] = np.linalg.norm(residuals[["dx_mm", "dy_mm", "dz_mm"]].to_numpy(), axis=1)

    l = reg.lever_arm_rig
    cov_l = reg.covariance[6:9, 6:9]
    rows, verdicts, budgets = [], [], []
    mpe = MPE(spec.limits["mpe_a_mm"] * 1000.0, 1e6 / spec.limits["mpe_k"])   # um and um/m
    paper = paper_table("table2")
    for i in range(0, len(stations) - 1, 2):
        a, b = i, i + 1
        pa = T_mean[a, :3, :3] @ l + T_mean[a, :3, 3]
        pb = T_mean[b, :3, :3] @ l + T_mean[b, :3, 3]
        L_rig = float(np.linalg.norm(pb - pa))
        L_ref = float(np.linalg.norm(q[b] - q[a]))
        e = (pb - pa) / L_rig
        along = [(Tf[:, :3, :3] @ l + Tf[:, :3, 3]) @ e for Tf in (T_frames[a], T_frames[b])]
        u_a = np.sqrt(sum(x.var(ddof=1) / x.size for x in along))
        dof_a = min(x.size for x in along) - 1
        g = e @ (T_mean[b, :3, :3] - T_mean[a, :3, :3])
        budget = Budget([
            Component("rig repeatability", float(u_a), 1.0, dof_a, "A", f"s / sqrt(n) at both stations, n = {dof_a + 1}"),
            Component("laser tracker", float(tracker.length_uncertainty(q[a], q[b])[0]), -1.0, np.inf, "B",
                      tracker.statement()),
            type_b_normal(float(np.sqrt(g @ cov_l @ g)), "SMR lever arm (registration)", note="from the registration covariance"),
            type_b_normal(L_ref * p["field_scale_u_ppm"] * 1e-6, "control field scale",
                          note=f"{p['field_scale_u_ppm']:g} ppm of the length"),
        ], confidence=p["confidence"], unit="mm")
        err = L_rig - L_ref
        limit = float(mpe.at(L_ref))
        n = i // 2 + 1
        budgets.append(budget.table().assign(length=n))
        name = f"length {n} ({stations['station'].iloc[a]}-{stations['station'].iloc[b]})"
        v = decide(err, budget.U, lower=-limit, upper=limit, rule=spec.decision_rule, criterion=name, unit="mm")
        verdicts.append(v)
        prow = paper[paper["position"] == n]
        rows.append({"length": n, "from": stations["station"].iloc[a], "to": stations["station"].iloc[b],
                     "L_rig_mm": L_rig, "L_tracker_mm": L_ref, "error_mm": err, "u_c_mm": budget.u_c,
                     "dof_eff": budget.dof_eff, "k": budget.k, "U_mm": budget.U, "mpe_mm": limit,
                     "outcome": v.outcome,
                     "paper_error_mm": float(prow["error_mm"].iloc[0]) if len(prow) else np.nan})
    lengths = pd.DataFrame(rows)
    budget_rows = pd.concat(budgets, ignore_index=True)
    summary = {"lengths": len(rows), "max_abs_error_mm": float(lengths["error_mm"].abs().max()),
               "rms_error_mm": float(np.sqrt(np.mean(lengths["error_mm"] ** 2))),
               "mpe": f"{spec.limits['mpe_a_mm']:g} mm + L/{spec.limits['mpe_k']:g}",
               "lever_arm_rig_mm": l.tolist(), "lever_arm_std_mm": np.sqrt(np.diag(cov_l)).tolist(),
               "registration_sigma0": reg.sigma0,
               "held_out_rms_mm": _rms(residuals[residuals["set"] == "held out"]["d_mm"]),
               "fit_rms_mm": _rms(residuals[residuals["set"] != "held out"]["d_mm"])}
    if session.ground_truth is not None and session.ground_truth.extra:
        summary["true_lever_arm_rig_mm"] = session.ground_truth.extra.get("lever_arm_rig_mm")
    return ProtocolResult(NAME, spec.version, spec.title, spec.to_dict(),
                          {"lengths": lengths, "registration_residuals": residuals, "budgets": budget_rows},
                          verdicts, summary,
                          {"session": session_provenance(session), "reference": tracker.identity.to_dict(),
                           "reference_statement": tracker.statement()})
