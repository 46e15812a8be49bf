"""Distance against a laser tracker (paper 5.1.2, Table 2), after VDI/VDE 2634 Part 1.

The rig is moved between pairs of stations (the paper: about 900 mm at 9 places spread
over the volume) and stands still at each. The tracker measures an SMR in a nest on the rig
whose position in the rig frame, the lever arm ``l``, is a stated calibration with its
uncertainty (``smr_nest`` in session.yaml), determined apart from this test: the lengths never
depend on a lever arm fitted to the same data, which would absorb a scale error of the field.
At each station the SMR is carried through the rig's mean pose (p = T_world_rig l), giving the
rig's test length; the length measurement error is E = L_rig - L_tracker. Its budget: Type A,
the rig's frame-to-frame scatter at both stations (s / sqrt(n)); Type B, the tracker's MPE for
a length (rectangular) and the SMR nest calibration (sensitivity (R_b - R_a)' e, so the same
lever-arm error reaches every length, correlated, as the scale fit accounts for).

Verdicts: each length's |E| against the MPE A + L/K; the scale of the field against the tracker
(E = s L fitted by generalized least squares over all lengths, in ppm) against its limit; and
the consistency of the registration of the rig's world frame to the tracker's with the stated
lever arm and a fitted scale: chi-square tests of the fitting stations' variance factor and of
the held-out stations' residuals against their stated uncertainties (tracker, rig scatter,
control-field survey, nest calibration; the held-out test with the full covariance, the nest
calibration's error common to the stations). A failed test withholds every length and scale verdict (inconclusive, the reason
stated): no verdict is drawn from a model the data reject. What the station design can find of an
error in the stated nest calibration, per direction, and the largest length error one it misses
could cause, is tabled (``nest_observability``) and stated in the notes.

The protocol is here; its synthetic scenario, instruments and station checks in :mod:`.inputs`, the stations'
statistics in :mod:`.stations`.
"""

from __future__ import annotations


import numpy as np
import pandas as pd
from scipy import stats

from ....estimator.calibration.extrinsics import station_observations
from ....estimator.pose.frames import resect_frames
from ....geometry.transforms import mean_pose
from ....io.errors import InputError
from ....io.point_files import frame_to_poses
from ....metrology.camera_check import camera_verdicts, check_cameras, check_notes
from ....metrology.field_check import leds_never_seen, never_seen_notes
from ....metrology.decision import DOES_NOT_CONFORM, decide, decide_consistency, withheld
from ....metrology.instruments import MPE
from ....metrology.registration import fit_residual_chi2, register_lever_arm, rigid_fit
from ....metrology.uncertainty import Budget, Component, type_b_normal
from ...parameters import CONFIDENCE, RESECTION, seed
from ...base import Protocol, ProtocolResult, ProtocolSpec, Schema, session_provenance
from ...paper import paper_table
from ...stations import station_frames
from .inputs import (_check_units, _rms, _tracker_from_metadata, check_stations,  # noqa: F401  (imported from here)
                     smr_nest_calibration, station_poses, synthetic_session)
from .stations import (_held_out_chi2, _joint_covariance, _nest_observability, _scale_sensitivity,  # noqa: F401
                       _smr_points, _station_covariance, _station_observations)

NAME = "distance"
SCHEMA = Schema(
    parameters={"n_lengths": ("int", 9), "length_mm": ("float", 900.0), "frames_per_station": ("int", 300),
                "spread_mm": ("float", 1200.0), "seed": seed(7), **RESECTION,
                "fit_every": ("int", 2), "confidence": CONFIDENCE, "consistency_alpha": ("float", 0.01)},
    limits={"mpe_a_mm": ("mm", "constant term A of the MPE A + L/K"),
            "mpe_k": ("1", "K of the MPE A + L/K (the length term is L/K)"),
            "scale_ppm": ("ppm", "scale of the control field against the laser tracker, |s|"),
            "camera_turn_deg": ("deg", "largest turn of one camera against the rig file (camera check)"),
            "camera_shift_mm": ("mm", "largest shift of one camera's centre against the rig file (camera check)")},
    optional_limits=("camera_turn_deg", "camera_shift_mm"),
    bounds={"n_lengths": (1, None), "length_mm": (1e-9, None), "frames_per_station": (2, None), "spread_mm": (0, None),
            "fit_every": (1, None),
            "consistency_alpha": (1e-6, 0.5)},
    positive_limits=("mpe_k", "scale_ppm"),
)


def run(spec: ProtocolSpec, session=None, progress=None, executor=None) -> ProtocolResult:
    p = spec.parameters
    session = session if session is not None else synthetic_session(spec)
    if "laser_tracker" not in session.references or "stations" not in session.metadata:
        raise InputError(session.path or "session", "the distance protocol needs reference/laser_tracker.csv "
                         "and the stations in session.yaml", field="stations",
                         expected="station, first_frame, last_frame per station")
    l, C_l, nest_method = smr_nest_calibration(session)
    tracker = _tracker_from_metadata(session)
    stations = check_stations(session)
    ref = session.references["laser_tracker"]
    dup = ref["station"].astype(str).duplicated().to_numpy()
    if dup.any():
        i = int(dup.argmax())
        raise InputError((session.path / "reference" / "laser_tracker.csv") if session.path is not None else "session",
                         f"station {ref['station'].iloc[i]!r} is given twice", line=i + 2, field="station",
                         expected="one tracker point per station (a duplicated row?)")
    ref = ref.set_index("station")
    poses = resect_frames(session.rig, session.control_field, session.detections, sigma_px=p["sigma_px"],
                          progress=progress, loss=p["loss"])
    T_mean, T_frames, C_rig, dp_ds = [], [], [], []
    for _, st in stations.iterrows():
        sel = station_frames(poses, st["station"], st["first_frame"], st["last_frame"], session)
        T_sel = frame_to_poses(sel)
        T_frames.append(T_sel)
        T_mean.append(mean_pose(T_sel))
        obs = _station_observations(session, int(sel["frame"].iloc[0]))
        C_rig.append(_station_covariance(session, obs, T_sel, T_mean[-1], l))
        dp_ds.append(_scale_sensitivity(session, obs, T_mean[-1], l))
    T_mean, C_rig, dp_ds = np.stack(T_mean), np.stack(C_rig), np.stack(dp_ds)
    _check_units(session, stations, T_mean, ref.loc[stations["station"], ["x_mm", "y_mm", "z_mm"]].to_numpy(), l)
    R_st = T_mean[:, :3, :3]
    C_rig = C_rig + np.einsum("nij,jk,nlk->nil", R_st, C_l, R_st)     # the nest calibration, station by station
    q = ref.loc[stations["station"], ["x_mm", "y_mm", "z_mm"]].to_numpy()

    # registration with the stated lever arm: a consistency check, never an input to the lengths
    n_st = len(stations)
    fit = np.arange(n_st)[:: p["fit_every"]] if p["fit_every"] > 1 else np.arange(n_st)
    held = np.setdiff1d(np.arange(n_st), fit)
    R_tw = rigid_fit(_smr_points(T_mean, l), q)[:3, :3]
    C_q = tracker.point_covariance(q) + np.einsum("ij,njk,lk->nil", R_tw, C_rig, R_tw)
    # the scale between the field and the tracker is a parameter of the model (its own verdict judges it), so
    # a scale inside its limit is no inconsistency; it moves each station's SMR point as the resection does
    reg = register_lever_arm(T_mean, q, C_q, fit=fit, lever_arm_rig=l, scale=True, scale_sensitivity=dp_ds)
    r_held = reg.residuals(T_mean[held], q[held], dp_ds[held])
    chi2_held = _held_out_chi2(r_held, C_q[held], reg.prediction_covariance(T_mean[held], True, dp_ds[held]),
                               R_tw @ R_st[held], C_l) if held.size else 0.0
    chi2_fit, dof_fit = fit_residual_chi2(reg, T_mean, C_q, _joint_covariance(C_q[fit], R_tw @ R_st[fit], C_l),
                                          dp_ds) if 3 * fit.size > 7 else (np.nan, 3 * fit.size - 7)
    res_fit = pd.DataFrame(reg.fit_residuals_mm, columns=["dx_mm", "dy_mm", "dz_mm"]).assign(
        station=stations["station"].to_numpy()[fit], set="fit (flatters: these stations chose the transform)")
    res_held = pd.DataFrame(r_held, columns=["dx_mm", "dy_mm", "dz_mm"]).assign(
        station=stations["station"].to_numpy()[held], set="held out")
    residuals = pd.concat([res_fit, res_held], ignore_index=True)
    residuals["d_mm"] = np.linalg.norm(residuals[["dx_mm", "dy_mm", "dz_mm"]].to_numpy(), axis=1)

    rows, verdicts, budgets, g_rows, d_rows, u_indep = [], [], [], [], [], []
    mpe = MPE(spec.limits["mpe_a_mm"] * 1000.0, 1e6 / spec.limits["mpe_k"])   # um and um/m
    paper = paper_table("table2")
    for i in range(0, n_st - 1, 2):
        a, b = i, i + 1
        pa, pb = _smr_points(T_mean[[a, b]], l)
        L_rig = float(np.linalg.norm(pb - pa))
        L_ref = float(np.linalg.norm(q[b] - q[a]))
        e = (pb - pa) / L_rig
        along = [_smr_points(T_frames[k], l) @ e for k in (a, b)]
        u_a = np.sqrt(sum(x.var(ddof=1) / x.size for x in along))
        dof_a = min(x.size for x in along) - 1
        g = e @ (R_st[b] - R_st[a])
        u_tracker = float(tracker.length_uncertainty(q[a], q[b])[0])
        budget = Budget([
            Component("rig repeatability", float(u_a), 1.0, dof_a, "A", f"s / sqrt(n) at both stations, n = {dof_a + 1}"),
            Component("laser tracker", u_tracker, -1.0, np.inf, "B", tracker.statement()),
            type_b_normal(float(np.sqrt(g @ C_l @ g)), "SMR nest calibration (lever arm)",
                          note=f"stated calibration, sensitivity (R_b - R_a)' e; {nest_method}".rstrip("; ")),
        ], confidence=p["confidence"], unit="mm")
        g_rows.append(g)
        d_rows.append(float(e @ (dp_ds[b] - dp_ds[a])))
        u_indep.append(np.hypot(u_a, u_tracker))
        err = L_rig - L_ref
        limit = float(mpe.at(L_ref))
        n = i // 2 + 1
        budgets.append(budget.table().assign(length=n))
        name = f"length {n} ({stations['station'].iloc[a]}-{stations['station'].iloc[b]})"
        v = decide(err, budget.U, lower=-limit, upper=limit, rule=spec.decision_rule, criterion=name, unit="mm",
                   k=budget.k, uncertainty=budget.statement(), dof=budget.dof_eff)
        verdicts.append(v)
        prow = paper[paper["position"] == n]
        rows.append({"length": n, "from": stations["station"].iloc[a], "to": stations["station"].iloc[b],
                     "L_rig_mm": L_rig, "L_tracker_mm": L_ref, "error_mm": err, "u_c_mm": budget.u_c,
                     "dof_eff": budget.dof_eff, "k": budget.k, "U_mm": budget.U, "mpe_mm": limit,
                     "outcome": v.outcome,
                     "paper_error_mm": float(prow["error_mm"].iloc[0]) if len(prow) else np.nan})
    lengths = pd.DataFrame(rows)
    budget_rows = pd.concat(budgets, ignore_index=True)

    # the field's scale against the tracker: E = s D by generalized least squares, D the sensitivity of each
    # rig length to the field's scale (about L, not exactly: the rig itself does not scale); the nest
    # calibration error is common to all lengths (covariance G C_l G')
    G = np.asarray(g_rows)
    V = np.diag(np.square(u_indep)) + G @ C_l @ G.T
    D = np.asarray(d_rows)
    E = lengths["error_mm"].to_numpy()
    Vi_D = np.linalg.solve(V, D)
    u_s = 1.0 / np.sqrt(D @ Vi_D)
    scale = float((Vi_D @ E) * u_s**2)
    r_scale = E - scale * D
    chi2_scale = float(r_scale @ np.linalg.solve(V, r_scale))
    lengths["dL_ds_mm"] = D                      # mm per unit of scale
    k_s = float(stats.norm.ppf(0.5 + p["confidence"] / 2))
    scale_ppm, U_ppm = scale * 1e6, k_s * u_s * 1e6
    verdicts.append(decide(scale_ppm, U_ppm, lower=-spec.limits["scale_ppm"], upper=spec.limits["scale_ppm"],
                           rule=spec.decision_rule, unit="ppm", k=k_s,
                           criterion="scale of the control field against the laser tracker",
                           uncertainty=f"U = k u, k = {k_s:.3g} (normal), {p['confidence']:.0%} two-sided; "
                                       f"generalized least squares over {len(D)} lengths"))
    alpha = p["consistency_alpha"]
    tests = [decide_consistency(chi2_fit, dof_fit, alpha=alpha,
                                criterion=f"registration with the stated lever arm and a fitted scale: variance "
                                          f"factor on {fit.size} fitting stations (joint, with their correlation)")]
    if held.size:
        tests.append(decide_consistency(chi2_held, 3 * held.size, alpha=alpha,
                                        criterion=f"registration: {held.size} held-out stations against their "
                                                  "stated uncertainties (joint, with their correlation)"))
    rejected = [t.criterion for t in tests if t.outcome == DOES_NOT_CONFORM]
    if rejected:
        # the lengths and the scale rest on the model the data reject (the stated lever arm, the stations'
        # uncertainties): no statement about the rig is made from it, neither pass nor fail
        reason = f"the consistency test rejects the model it was computed from ({'; '.join(rejected)})"
        verdicts = [withheld(v, reason) for v in verdicts]
        tests = [withheld(t, "the data reject the model: check the SMR nest calibration and the stated "
                             "uncertainties") if t.outcome == DOES_NOT_CONFORM else t for t in tests]
    verdicts += tests
    nest, nest_notes = _nest_observability(reg, T_mean, C_q, n_st, alpha, fit, dp_ds)
    cameras = check_cameras(session.rig, session.control_field,
                            station_observations(session.detections, session.rig, session.control_field, stations),
                            T_mean, alpha=alpha, sigma_known=all(c.model_sigma_px for c in session.rig.cameras))
    verdicts += camera_verdicts(cameras, spec.limits.get("camera_turn_deg"), spec.limits.get("camera_shift_mm"),
                                spec.decision_rule)
    dark = leds_never_seen(session.rig, session.control_field, T_mean,
                           session.detections["led_id"] if "led_id" in session.detections else [])
    summary = {"lengths": len(rows), "max_abs_error_mm": float(lengths["error_mm"].abs().max()),
               "rms_error_mm": float(np.sqrt(np.mean(lengths["error_mm"] ** 2))),
               "mpe": f"{spec.limits['mpe_a_mm']:g} mm + L/{spec.limits['mpe_k']:g}",
               "scale_ppm": scale_ppm, "scale_U_ppm": U_ppm, "scale_fit_chi2": chi2_scale,
               "scale_fit_dof": len(D) - 1,
               "lever_arm_rig_mm": l.tolist(), "lever_arm_std_mm": np.sqrt(np.diag(C_l)).tolist(),
               "lever_arm_method": nest_method or "stated calibration",
               "registration_sigma0": reg.sigma0, "registration_dof": dof_fit, "registration_chi2": chi2_fit,
               "held_out_chi2": chi2_held, "held_out_dof": 3 * held.size,
               "held_out_rms_mm": _rms(residuals[residuals["set"] == "held out"]["d_mm"]),
               "fit_rms_mm": _rms(residuals[residuals["set"] != "held out"]["d_mm"]),
               "cameras_not_consistent": cameras.moved, "lenses_not_consistent": cameras.lens_changed}
    if session.ground_truth is not None and session.ground_truth.extra:
        summary["true_lever_arm_rig_mm"] = session.ground_truth.extra.get("lever_arm_rig_mm")
    return ProtocolResult(NAME, spec.version, spec.title, spec.to_dict(),
                          {"lengths": lengths, "registration_residuals": residuals, "budgets": budget_rows,
                           "nest_observability": nest, "camera_check": cameras.table,
                           "intrinsic_check": cameras.intrinsics, "leds_never_seen": dark},
                          verdicts, {**summary, "leds_never_seen": sorted(set(dark["led_id"]))},
                          {"session": session_provenance(session), "reference": tracker.identity.to_dict(),
                           "reference_statement": tracker.statement()},
                          nest_notes + check_notes(cameras) + never_seen_notes(dark))


def figure_length_errors(result):
    from ...figures import OURS, PAPER, legend_below, plt
    t = result.tables["lengths"]
    fig, ax = plt.subplots(figsize=(8, 3.4))
    x = t["length"].to_numpy()
    ax.fill_between(x, -t["mpe_mm"], t["mpe_mm"], color="#e8f1e8", label="MPE envelope A + L/K", step="mid")
    ax.errorbar(x - 0.1, t["error_mm"], yerr=t["U_mm"], fmt="o", color=OURS, capsize=3,
                label="rig − tracker, with U (95 %)")
    ax.scatter(x + 0.1, t["paper_error_mm"], marker="s", color=PAPER, label="paper Table 2")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xticks(x)
    ax.set_xlabel("test length (number)")
    ax.set_ylabel("length error (mm)")
    ax.set_title(f"Length measurement error, L about {t['L_tracker_mm'].mean():.0f} mm")
    legend_below(fig, ncol=3)
    return fig


def paper_comparison(lengths: pd.DataFrame) -> tuple[str, pd.DataFrame, list]:
    """The paper's Table 2 beside this run: each length's normalized error E_n = (E - E_paper) / U and
    whether the paper's error is within this plan's MPE, with what follows from them.

    Parameters
    ----------
    lengths : pandas.DataFrame, this run's length errors with their U.

    Returns
    -------
    caption : str
    table : pandas.DataFrame
    notes : list of str
    """
    e, U, paper, mpe = (lengths[c].to_numpy(float) for c in ("error_mm", "U_mm", "paper_error_mm", "mpe_mm"))
    known = np.isfinite(paper)
    en = (e - paper) / U
    table = pd.DataFrame({"length": lengths["length"], "error_mm": e, "U_mm": U, "paper_error_mm": paper,
                          "mpe_mm": mpe, "E_n": en, "paper_within_mpe": np.abs(paper) <= mpe})[known]
    n, over, differ = int(known.sum()), int((np.abs(paper[known]) > mpe[known]).sum()), int((np.abs(en[known]) > 1).sum())
    notes = [f"The paper states no uncertainty for its Table 2, so E_n here uses this run's U alone: |E_n| > 1 "
             f"means the two errors differ by more than this run's uncertainty ({differ} of {n} lengths), and with the "
             f"paper's uncertainty added |E_n| would be smaller.",
             f"{over} of the paper's {n} length errors exceed this plan's MPE: a rig that performs as the paper's "
             f"did would not conform to this plan at those lengths." if over else
             f"All {n} of the paper's length errors are within this plan's MPE.",
             "Agreement or disagreement with the paper does not change this run's statements of conformity, "
             "which rest on the tracker comparison alone."]
    return ("Comparison with the paper's Table 2 (normalized error E_n against this run's expanded uncertainty)",
            table, notes)


class Distance(Protocol):
    """Length measurement error against a laser tracker (paper 5.1.2, Table 2)."""

    name = NAME
    schema = SCHEMA
    tables = (
        ("lengths", "Length measurement error E = L_rig - L_tracker with its uncertainty and the MPE",
         ["length", "from", "to", "L_rig_mm", "L_tracker_mm", "error_mm", "u_c_mm", "dof_eff", "k", "U_mm", "mpe_mm",
          "outcome"]),
        ("registration_residuals", "Registration residuals: fitting stations (these flatter the fit) and "
                                   "held-out stations", None),
        ("nest_observability", "What the station design lets the registration's test find of an error in the stated "
                               "SMR nest calibration, per direction (rig axes), and the largest length error one "
                               "it misses could cause", None),
        ("camera_check", "Each camera's extrinsics tested on the stations against the rig frame its steady "
                         "companions define: rotation (deg, axis in rig axes) and shift of its centre (mm), with U "
                         "(95 %, the largest component's)",
         ["camera", "spots", "rotation_deg", "axis_rig", "U_rotation_deg", "shift_mm", "U_shift_mm", "p_value",
          "outcome"]),
        ("intrinsic_check", "Each camera's focal lengths and principal point tested on the stations against the rig "
                            "file's, adjusted with its extrinsics: change (px) with U (95 %)",
         ["camera", "dfx_px", "U_dfx_px", "dfy_px", "U_dfy_px", "dcx_px", "U_dcx_px", "dcy_px", "U_dcy_px",
          "p_value", "outcome"]))
    figures = (("Length errors with their expanded uncertainty, against the MPE envelope and the paper's Table 2",
                figure_length_errors),)

    run = staticmethod(run)

    def report_tables(self, result):
        """The lengths, the budget in two compact tables (each component once; per length its contributions
        and the combination) and the comparison with the paper's Table 2, interpreted."""
        out = super().report_tables(result)
        t = result.tables
        if "budgets" in t:
            b = t["budgets"]
            first = b[b["length"] == b["length"].min()]
            out.insert(1, ("Uncertainty components of every length (GUM): type, degrees of freedom and basis",
                           first[["component", "kind", "dof", "note"]].rename(columns={"dof": "degrees_of_freedom"}),
                           []))
            per = b.pivot_table(index="length", columns="component", values="contribution", sort=False)
            per.columns = [f"{c}_mm" for c in per.columns]
            comb = b.groupby("length")[["u_c", "dof_eff", "k", "U"]].first()
            per = per.join(comb.rename(columns={"u_c": "u_c_mm", "U": "U_mm"})).reset_index()
            out.insert(2, ("Uncertainty budget per length: contribution |c| u of each component, combined standard "
                           "uncertainty, effective degrees of freedom, coverage factor and expanded uncertainty",
                           per, []))
        if "lengths" in t and "paper_error_mm" in t["lengths"]:
            out.insert(3, paper_comparison(t["lengths"]))
        return out

    def metrics(self, result):
        """The mean length error: a scale drift shows in it before any length leaves the MPE."""
        if "lengths" not in result.tables:
            return []
        e = result.tables["lengths"]
        return [{"name": "mean length error", "value": float(e["error_mm"].mean()),
                 "u": float(np.sqrt(np.sum(e["u_c_mm"] ** 2)) / len(e)), "unit": "mm", "n": len(e),
                 "lower_limit": np.nan, "upper_limit": np.nan}]


PROTOCOL = Distance()
