"""Static relative pose against a 6-DOF reference (after the static pose tests of ASTM E2919).

The rig stands still at several stations spread over the work volume; at each, a 6-DOF
reference (a laser tracker's 6-DOF probe fixed on the rig, its mounting ``T_rig_probe``
calibrated) measures the probe's pose in the tracker frame. For every pair of stations (i, j)
the relative pose the rig measured, ``T_ri_rj = T_world_rig_i^-1 T_world_rig_j``, is compared
with the reference's, ``T_rig_probe T_tracker_probe_i^-1 T_tracker_probe_j T_rig_probe^-1``:
the error ``E = T_ref^-1 T_rig`` as a rotation vector (deg) and a translation (mm), on the axes
of the rig at station i. Neither the tracker's placement nor the field's frame enters: a rig
calibration or field scale error shows, a registration cannot absorb it.

Uncertainty of each pair's error, first order (GUM): the rig's mean pose at each station (the
scatter of its frames over sqrt(n)), the probe's stated standard uncertainties (per axis) and the
mounting calibration's (``probe_mount.u_rotation_deg``, ``u_position_mm``: one error common to every
station, so it enters through the conjugation and grows with the pair's rotation), through the
numerical Jacobian of the error. A mounting stated without its uncertainty is taken as exact, and
the verdicts' uncertainty statement says so. Verdicts: per DOF, every pair's error within
+-limit under the file's decision rule; the deciding pair is reported.

Session (captured): ``stations`` in ``session.yaml`` (station, first_frame, last_frame), the
probe's poses in ``reference/probe_station_poses.csv`` (pose format, ``frame`` = the station's
index in ``stations``), ``probe_mount.T_rig_probe`` (with ``u_rotation_deg``, ``u_position_mm``) and the probe in ``instruments`` (role
``6-DOF probe``, ``u_position_mm``, ``u_rotation_deg``).
"""

from __future__ import annotations

from itertools import combinations

import numpy as np
import pandas as pd

from ...estimator.pose.frames import resect_frames
from ...geometry.transforms import (POSE_PARAMETERS, invert_transform, make_transform, matrix_to_rotvec, mean_pose,
                                   perturb_pose, pose_difference, rotvec_to_matrix)
from ...io.errors import InputError
from ...io.point_files import frame_to_poses, poses_to_frame
from ...metrology.decision import CONFORMS, DOES_NOT_CONFORM, decide
from ...metrology.instruments import SixDofProbe
from ...simulate.scene import default_pose
from ...io.units import unit_text
from ..parameters import RESECTION, seed
from ..base import Protocol, ProtocolResult, ProtocolSpec, Schema, session_provenance
from ..scenario import static_session
from ..stations import station_frames

NAME = "static_relative_pose"
ROLE = "6-DOF probe"
REFERENCE = "probe_station_poses"
ERROR_DOF = ("rx_deg", "ry_deg", "rz_deg", "x_mm", "y_mm", "z_mm")
SCHEMA = Schema(
    parameters={"n_stations": ("int", 6), "frames_per_station": ("int", 40), "spread_mm": ("float", 1500.0),
                "spread_deg": ("float", 25.0), "seed": seed(5), **RESECTION},
    limits={"max_rotation_error_deg": ("deg", "largest |rotation error| of a station pair, per axis"),
            "max_translation_error_mm": ("mm", "largest |translation error| of a station pair, per axis")},
    bounds={"n_stations": (2, None), "frames_per_station": (2, None), "spread_mm": (0.0, None),
            "spread_deg": (0.0, 90.0)},
    positive_limits=("max_rotation_error_deg", "max_translation_error_mm"),
)


def station_poses(p: dict) -> np.ndarray:
    """(n, 4, 4) synthetic stations ``T_world_rig``: the default pose moved within ``spread_mm`` (a box)
    and turned within ``spread_deg`` about the vertical (a third of it about the horizontal axes).

    Parameters
    ----------
    p : dict, the protocol's parameters (``n_stations``, ``spread_mm``, ``spread_deg``, ``seed``).

    Returns
    -------
    (n, 4, 4) array, mm.
    """
    rng = np.random.default_rng(p["seed"])
    T0 = default_pose()
    n = p["n_stations"]
    shift = rng.uniform(-0.5, 0.5, (n, 3)) * p["spread_mm"] * np.array([1.0, 1.0, 0.3])
    turn = np.radians(rng.uniform(-0.5, 0.5, (n, 3)) * p["spread_deg"] * np.array([1 / 3, 1 / 3, 1.0]))
    return np.stack([perturb_pose(T0, np.r_[r, s]) for r, s in zip(turn, shift)])


def synthetic_session(spec: ProtocolSpec):
    """The scenario's still rig at each station, and the probe's measurement of each station."""
    p = spec.parameters
    ref = dict((spec.scenario.get("reference") or {}).get("probe") or {})
    probe = SixDofProbe(u_position_mm=float(ref.get("u_position_mm", 0.02)),
                        u_rotation_deg=float(ref.get("u_rotation_deg", 0.002)))
    T_rig_probe = make_transform(rotvec_to_matrix(np.radians([0.0, 0.0, 30.0])), [0.0, 0.0, 180.0])
    T_tracker_world = make_transform(rotvec_to_matrix(np.radians([0.0, 0.0, -40.0])), [3000.0, -2000.0, -1000.0])
    truth = station_poses(p)
    session = static_session(spec.scenario, truth, n_frames=p["frames_per_station"])
    rng = np.random.default_rng(np.random.SeedSequence([p["seed"], 1]))
    T = T_tracker_world @ truth @ T_rig_probe
    dR = rotvec_to_matrix(np.radians(rng.normal(0.0, probe.u_rotation_deg, (len(T), 3))))
    T = make_transform(dR @ T[:, :3, :3], T[:, :3, 3] + rng.normal(0.0, probe.u_position_mm, (len(T), 3)))
    k = p["frames_per_station"]
    session.references = {**(session.references or {}),
                          REFERENCE: poses_to_frame(np.arange(len(T)), np.arange(len(T)) * k / 10.0, T)}
    session.metadata["stations"] = [{"station": f"S{i + 1}", "first_frame": i * k, "last_frame": (i + 1) * k - 1}
                                    for i in range(len(T))]
    session.metadata["probe_mount"] = {"T_rig_probe": T_rig_probe.tolist(), "u_rotation_deg": 0.0005,
                                       "u_position_mm": 0.01, "method": "simulated: the true mounting"}
    session.metadata.setdefault("instruments", []).append(
        {**probe.identity.to_dict(), "role": ROLE, "uncertainty": probe.statement(),
         "u_position_mm": probe.u_position_mm, "u_rotation_deg": probe.u_rotation_deg,
         "file": f"reference/{REFERENCE}.csv"})
    return session


def _inputs(session):
    """Stations, ``T_tracker_probe`` per station (n, 4, 4), the mounting, the probe's u and the mounting's u
    (each (6,): rotation deg, position mm; the mounting's None when not stated)."""
    where = (session.path / "session.yaml") if session.path is not None else "session"
    stations = session.metadata.get("stations")
    if not isinstance(stations, list) or len(stations) < 2:
        raise InputError(where, "fewer than 2 stations", field="stations",
                         expected="station, first_frame, last_frame for each still position of the rig")
    ref = (session.references or {}).get(REFERENCE)
    if ref is None or len(ref) != len(stations):
        raise InputError(where, f"reference/{REFERENCE}.csv is missing or has not one row per station",
                         field="stations", expected="the probe's pose at each station, frame = station index")
    try:
        T_rig_probe = np.asarray(session.metadata["probe_mount"]["T_rig_probe"], float).reshape(4, 4)
    except (KeyError, TypeError, ValueError):
        raise InputError(where, "missing or not a 4 x 4 transform", field="probe_mount.T_rig_probe",
                         expected="the calibrated mounting of the probe on the rig, rig <- probe, mm") from None
    inst = next((i for i in session.metadata.get("instruments", []) or [] if i.get("role") == ROLE), None)
    if inst is None or not {"u_position_mm", "u_rotation_deg"} <= set(inst):
        raise InputError(where, f"no {ROLE!r} instrument with its uncertainty", field="instruments",
                         expected="role: 6-DOF probe, u_position_mm, u_rotation_deg")
    mount = session.metadata["probe_mount"]
    u_mount = None
    if "u_rotation_deg" in mount or "u_position_mm" in mount:
        vals = [mount.get(k) for k in ("u_rotation_deg", "u_position_mm")]
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) and v >= 0
                   for v in vals):
            raise InputError(where, f"{vals!r} are not standard uncertainties",
                             field="probe_mount.u_rotation_deg, probe_mount.u_position_mm",
                             expected="both, numbers >= 0: the mounting calibration's u per axis, deg and mm")
        u_mount = np.array([vals[0]] * 3 + [vals[1]] * 3, float)
    T_probe = frame_to_poses(ref.sort_values("frame"))
    return (stations, T_probe, T_rig_probe, np.array([inst["u_rotation_deg"]] * 3 + [inst["u_position_mm"]] * 3),
            u_mount)


def pair_error(Ti, Tj, Pi, Pj, T_rig_probe) -> np.ndarray:
    """(6,) error of the rig's relative pose against the reference's: rotation vector (deg), translation (mm).

    Parameters
    ----------
    Ti, Tj : (4, 4) arrays, mm, the rig's ``T_world_rig`` at stations i and j.
    Pi, Pj : (4, 4) arrays, mm, the reference's poses of its probe there.
    T_rig_probe : (4, 4) array, mm, the probe in the rig frame.

    Returns
    -------
    (6,) array
    """
    rig = invert_transform(Ti) @ Tj
    ref = T_rig_probe @ invert_transform(Pi) @ Pj @ invert_transform(T_rig_probe)
    E = invert_transform(ref) @ rig
    return np.r_[np.degrees(matrix_to_rotvec(E[:3, :3])), E[:3, 3]]


def _pair_covariance(Ti, Tj, Pi, Pj, T_rig_probe, Ci, Cj, u_probe, u_mount=None) -> np.ndarray:
    """(6, 6) covariance of :func:`pair_error`: the Jacobian by central differences (steps of 1e-4 deg / mm)
    over the four poses' and the mounting's left perturbations, with their covariances (deg, mm)."""
    poses = [Ti, Tj, Pi, Pj, T_rig_probe]
    covs = [Ci, Cj, np.diag(u_probe ** 2), np.diag(u_probe ** 2),
            np.diag((np.zeros(6) if u_mount is None else u_mount) ** 2)]
    C = np.zeros((6, 6))
    h = 1e-4
    for k, (T, Ck) in enumerate(zip(poses, covs)):
        J = np.empty((6, 6))
        for a in range(6):
            d = np.zeros(6)
            d[a] = h
            plus, minus = list(poses), list(poses)
            step = np.r_[np.radians(d[:3]), d[3:]]         # perturb_pose takes rad, mm
            plus[k], minus[k] = perturb_pose(T, step), perturb_pose(T, -step)
            J[:, a] = (pair_error(*plus) - pair_error(*minus)) / (2 * h)
        C += J @ Ck @ J.T
    return C


def run(spec: ProtocolSpec, session=None, progress=None, executor=None) -> ProtocolResult:
    """Run on ``session`` (the scenario's synthetic stations when None)."""
    p = spec.parameters
    session = session if session is not None else synthetic_session(spec)
    stations, T_probe, T_rig_probe, u_probe, u_mount = _inputs(session)
    poses = resect_frames(session.rig, session.control_field, session.detections, sigma_px=p["sigma_px"],
                          progress=progress, loss=p["loss"])
    means, covs, rows = [], [], []
    for st in stations:
        sel = station_frames(poses, st["station"], st["first_frame"], st["last_frame"], session)
        T = frame_to_poses(sel)
        Tm = mean_pose(T)
        dev = pose_difference(T, Tm[None])
        means.append(Tm)
        covs.append(np.cov(dev, rowvar=False, ddof=1) / len(T))
        rows.append({"station": st["station"], "n": len(T),
                     **{f"std_{d}": s for d, s in zip(POSE_PARAMETERS, dev.std(axis=0, ddof=1))}})
    pairs, verdicts = [], []
    for i, j in combinations(range(len(stations)), 2):
        e = pair_error(means[i], means[j], T_probe[i], T_probe[j], T_rig_probe)
        u = np.sqrt(np.diag(_pair_covariance(means[i], means[j], T_probe[i], T_probe[j], T_rig_probe,
                                             covs[i], covs[j], u_probe, u_mount)))
        dist = float(np.linalg.norm((invert_transform(means[i]) @ means[j])[:3, 3]))
        pairs.append({"pair": f"{stations[i]['station']}-{stations[j]['station']}", "distance_mm": dist,
                      **{f"e_{d}": v for d, v in zip(ERROR_DOF, e)}, **{f"u_{d}": v for d, v in zip(ERROR_DOF, u)}})
    table = pd.DataFrame(pairs)
    severity = {DOES_NOT_CONFORM: 2, CONFORMS: 0}
    budget = ("k = 2: station means' scatter, the probe's stated u and the mounting's stated u (GUM)"
              if u_mount is not None else
              "k = 2: station means' scatter and the probe's stated u (GUM); the mounting's u not stated: taken as 0")
    for d in ERROR_DOF:
        unit = d.rsplit("_", 1)[1]
        limit = spec.limits["max_rotation_error_deg" if unit == "deg" else "max_translation_error_mm"]
        cands = [decide(r[f"e_{d}"], 2.0 * r[f"u_{d}"], lower=-limit, upper=limit, rule=spec.decision_rule,
                        criterion=f"relative pose error {d.split('_')[0]}, worst station pair ({r['pair']})",
                        unit=unit, uncertainty=budget)
                 for _, r in table.iterrows()]
        verdicts.append(max(cands, key=lambda v: (severity.get(v.outcome, 1), abs(v.value) + v.U)))
    summary = {"pairs": len(table), "largest_translation_error_mm": float(table[[f"e_{d}" for d in ERROR_DOF[3:]]]
                                                                          .abs().to_numpy().max()),
               "largest_rotation_error_deg": float(table[[f"e_{d}" for d in ERROR_DOF[:3]]].abs().to_numpy().max())}
    return ProtocolResult(NAME, spec.version, spec.title, spec.to_dict(),
                          {"pair_errors": table, "stations": pd.DataFrame(rows)}, verdicts, summary,
                          {"session": session_provenance(session)})


def figure_pair_errors(result):
    from ..figures import OURS, legend_below, plt
    t = result.tables["pair_errors"]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3))
    for ax, dofs, unit, key in ((axes[0], ERROR_DOF[3:], "mm", "max_translation_error_mm"),
                                (axes[1], ERROR_DOF[:3], "deg", "max_rotation_error_deg")):
        for k, d in enumerate(dofs):
            ax.errorbar(t["distance_mm"] + 15 * (k - 1), t[f"e_{d}"], yerr=2 * t[f"u_{d}"], fmt="o", ms=3,
                        capsize=2, label=d, color=OURS if k == 0 else None)
        lim = result.spec["limits"][key]
        for s in (-1, 1):
            ax.axhline(s * lim, color="#b22222", ls="--", lw=0.9)
        ax.set_xlabel("station distance (mm)")
        ax.set_ylabel(f"error ({unit_text(unit)})")
    legend_below(fig, ncol=6)
    fig.suptitle("Relative pose error of each station pair (k = 2), against the limits")
    return fig


class StaticRelativePose(Protocol):
    """Static relative pose against a 6-DOF reference."""

    name = NAME
    schema = SCHEMA
    tables = (("pair_errors", "Relative pose error of each station pair, rig against the 6-DOF reference "
                              "(rig axes at the first station; u: standard uncertainty)", None),
              ("stations", "Station means: frames and the scatter of the rig's pose", None))
    figures = (("Relative pose errors against station distance, with the limits", figure_pair_errors),)

    run = staticmethod(run)


PROTOCOL = StaticRelativePose()
