"""The distance protocol's inputs: its synthetic scenario (stations, the laser tracker, the SMR nest), the
instruments a captured session states, and the checks of its stations."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pandas as pd

from ....geometry.transforms import make_transform, rotvec_to_matrix
from ....io.errors import InputError
from ....metrology.instruments import MPE, Identity, LaserTracker
from ....simulate.reference import DEFAULT_LEVER_ARM_RIG, add_laser_tracker_stations
from ....simulate.scene import default_pose
from ...base import ProtocolSpec
from ...scenario import static_session
from .stations import _smr_points


def station_poses(n_lengths: int, length_mm: float, spread_mm: float, seed: int):
    """Pairs of still poses (2 n, 4, 4): station A_i, then B_i moved ``length_mm`` horizontally.

    Parameters
    ----------
    n_lengths : int, n.
    length_mm : float, mm.
    spread_mm : float, mm, how far the pairs spread about the default pose.
    seed : int

    Returns
    -------
    (2 n, 4, 4) array, ``T_world_rig``, mm.
    """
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
    """The scenario's still rig at each pair of stations, the laser tracker's points and the stated SMR nest."""
    p = spec.parameters
    poses = station_poses(p["n_lengths"], p["length_mm"], p["spread_mm"], p["seed"])
    session = static_session(spec.scenario, poses, n_frames=p["frames_per_station"])
    n = p["frames_per_station"]
    names = [f"{'AB'[i % 2]}{i // 2 + 1}" for i in range(len(poses))]
    stations = pd.DataFrame({"station": names, "first_frame": np.arange(len(poses)) * n,
                             "last_frame": np.arange(len(poses)) * n + n - 1})
    # the tracker's errors and the nest's calibration error are drawn afresh for every capture seed and
    # station layout (spawned seeds), so that sessions of different seeds are independent
    capture_seed = int((spec.scenario.get("capture") or {}).get("seed", 2019))
    tracker_seed, nest_seed = np.random.SeedSequence([capture_seed, p["seed"]]).spawn(2)
    session = add_laser_tracker_stations(session, stations, _tracker_from_scenario(spec.scenario),
                                         seed=np.random.default_rng(tracker_seed))
    session.metadata["smr_nest"] = _smr_nest_from_scenario(spec.scenario, np.random.default_rng(nest_seed))
    return session


def _smr_nest_from_scenario(scenario: dict, rng: np.random.Generator) -> dict:
    """The stated SMR nest calibration of a synthetic rig: the true lever arm plus a calibration error
    drawn with its stated u, plus any injected ``error_mm``."""
    r = dict((scenario.get("reference") or {}).get("smr_nest") or {})
    u = float(r.get("u_mm", 0.01))
    stated = DEFAULT_LEVER_ARM_RIG + rng.normal(0.0, u, 3) + np.asarray(r.get("error_mm", [0.0, 0.0, 0.0]), float)
    return {"lever_arm_rig_mm": [float(v) for v in stated], "u_mm": u,
            "method": r.get("method", "simulated nest calibration")}


def smr_nest_calibration(session) -> tuple[np.ndarray, np.ndarray, str]:
    """The stated lever arm (3,) mm of the SMR nest in the rig frame, its covariance (3, 3) mm^2 and
    how it was determined, from ``session.yaml``'s ``smr_nest``.

    Parameters
    ----------
    session : Session

    Returns
    -------
    lever_arm : (3,) array, mm.
    covariance : (3, 3) array, mm^2.
    method : str
    """
    where = (session.path / "session.yaml") if session.path is not None else "session"
    nest = session.metadata.get("smr_nest")
    expected = ("smr_nest: {lever_arm_rig_mm: [x, y, z], u_mm: <standard uncertainty per coordinate> "
                "(or covariance_mm2: 3 x 3), method: <how it was calibrated>}")
    if not isinstance(nest, dict):
        raise InputError(where, "the distance protocol (2.0) needs the SMR nest's calibrated position in the "
                         "rig frame; a lever arm fitted to the test's own stations would absorb a scale error",
                         field="smr_nest", expected=expected)
    try:
        l = np.asarray(nest["lever_arm_rig_mm"], float).reshape(3)
        if "covariance_mm2" in nest:
            C = np.asarray(nest["covariance_mm2"], float).reshape(3, 3)
        else:
            C = np.eye(3) * float(nest["u_mm"]) ** 2
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(where, f"incomplete or not numeric ({exc})", field="smr_nest", expected=expected) from None
    if not (np.all(np.isfinite(l)) and np.all(np.isfinite(C)) and np.allclose(C, C.T)
            and np.all(np.linalg.eigvalsh(C) >= 0)):
        raise InputError(where, "not finite, or the covariance is not symmetric positive semi-definite",
                         field="smr_nest", expected=expected)
    return l, C, str(nest.get("method", ""))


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
    where = (session.path / "session.yaml") if session.path is not None else "session"
    for i, inst in enumerate(session.metadata.get("instruments", [])):
        if inst.get("role") == "laser tracker":
            for key, shape in (("ranging_mpe_um", 2), ("transverse_mpe_um", 2), ("certificate_u_mm", 1)):
                if key in inst and inst[key] is not None:
                    v = np.atleast_1d(np.asarray(inst[key], dtype=object))
                    if v.size != shape or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                  and np.isfinite(x) and x >= 0 for x in v) or \
                            (key == "certificate_u_mm" and not float(v[0]) > 0):
                        raise InputError(where, f"{inst[key]!r} is not an accuracy statement",
                                         field=f"instruments[{i}].{key}",
                                         expected="[A_um, B_um_per_m] (MPE A + B L), numbers >= 0" if shape == 2
                                         else "a standard uncertainty > 0 in mm")
            if inst.get("certificate_u_mm") is None and not ("ranging_mpe_um" in inst and "transverse_mpe_um" in inst):
                raise InputError(where, "the laser tracker has no accuracy statement", field=f"instruments[{i}]",
                                 expected="ranging_mpe_um and transverse_mpe_um ([A_um, B_um_per_m]) from its "
                                          "specification, or certificate_u_mm from its calibration certificate")
            ident = Identity(**{f.name: str(inst.get(f.name, "")) for f in fields(Identity)})
            return LaserTracker(ident, MPE(*inst.get("ranging_mpe_um", (10.0, 0.3))),
                                MPE(*inst.get("transverse_mpe_um", (15.0, 6.0))), inst.get("certificate_u_mm"))
    raise InputError(where, "no laser tracker among the instruments", field="instruments",
                     expected="an entry with role: laser tracker and its accuracy statement")


def _rms(x) -> float | None:
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x**2))) if x.size else None


def check_stations(session) -> pd.DataFrame:
    """The stations of ``session.yaml``, refused by ``stations[i]`` unless each names a still rig's frames
    that exist, do not overlap another station's, and has the tracker's measurement; pairs of stations
    (A, B) make the test lengths, so their number is even.

    Parameters
    ----------
    session : Session

    Returns
    -------
    pandas.DataFrame, ``station``, ``first_frame``, ``last_frame``.
    """
    where = (session.path / "session.yaml") if session.path is not None else "session"
    raw = session.metadata["stations"]
    expected = "station: <name>, first_frame <= last_frame (frames of the detections), one tracker row each"
    if not isinstance(raw, list) or len(raw) < 2 or len(raw) % 2:
        raise InputError(where, f"{len(raw) if isinstance(raw, list) else 'no'} stations", field="stations",
                         expected="an even number (pairs A, B) of at least 2")
    frames = np.unique(session.detections["frame"].to_numpy())
    tracked = set(session.references["laser_tracker"]["station"].astype(str))
    seen, rows = set(), []
    for i, st in enumerate(raw):
        try:
            name, a, b = str(st["station"]), st["first_frame"], st["last_frame"]
            if isinstance(a, bool) or isinstance(b, bool) or int(a) != a or int(b) != b:
                raise ValueError
            a, b = int(a), int(b)
        except (KeyError, TypeError, ValueError):
            raise InputError(where, "incomplete or not whole frame numbers", field=f"stations[{i}]",
                             expected=expected) from None
        n = int(np.count_nonzero((frames >= a) & (frames <= b)))
        problem = ("first_frame is after last_frame" if a > b else
                   f"station name {name!r} is used twice" if name in seen else
                   f"frames {a}-{b} hold no detections" if n == 0 else
                   f"last_frame {b} is beyond the detections' last frame {frames.max()}" if b > frames.max() else
                   f"frames {a}-{b} overlap another station's" if any(a <= y and x <= b for x, y in rows) else
                   f"station {name!r} is not in reference/laser_tracker.csv" if name not in tracked else None)
        if problem:
            raise InputError(where, problem, field=f"stations[{i}]", expected=expected)
        seen.add(name)
        rows.append((a, b))
    return pd.DataFrame({"station": [str(st["station"]) for st in raw], "first_frame": [r[0] for r in rows],
                         "last_frame": [r[1] for r in rows]})


def _check_units(session, stations, T_mean, q, lever_arm) -> None:
    """The tracker's distances between stations against the rig's: a ratio near 1000 or 1/1000 (or 25.4) is
    a file in other units, named as such rather than judged as a length error of the rig."""
    p = _smr_points(T_mean, lever_arm)
    i, j = np.triu_indices(len(q), 1)
    d_rig, d_ref = np.linalg.norm(p[i] - p[j], axis=1), np.linalg.norm(q[i] - q[j], axis=1)
    keep = d_rig > 100.0
    if not keep.any():
        return
    ratio = float(np.median(d_ref[keep] / d_rig[keep]))
    for factor, unit in ((1e-3, "metres"), (1 / 25.4, "inches"), (1e3, "micrometres")):
        if abs(ratio / factor - 1.0) < 0.05:
            where = (session.path / "reference" / "laser_tracker.csv") if session.path is not None else "session"
            raise InputError(where, f"the tracker's distances between stations are {ratio:.4g} times the rig's",
                             field="x_mm, y_mm, z_mm", expected="the SMR centres in mm",
                             hint=f"The export looks like {unit}: convert it to mm (docs/formats.md, reference "
                                  "exports: a length_unit)")
