"""The error sources of a prediction, each with where its size came from.

A prediction of a rig's pose uncertainty (the error simulation, the work-volume map) is only as good as the
sizes of the error sources it is given. A lab states them in its own files: each spot's fitted sigma with
the camera model's residual (``sigma_u_px``, ``sigma_v_px`` of the detections; ``model_sigma_px`` of every
camera in ``rig.yaml``), each camera's extrinsic and intrinsic covariance (``extrinsic_covariance``,
``intrinsic_covariance`` in ``rig.yaml``), the control points' survey sigma (``control_field.csv``). Where it
states no spot sigma, a still session measures it: the scatter of each LED's spot centre over the frames.
Only where neither is available does a protocol file's default stand in, and the source then says so.

Every source carries a *basis*: ``stated`` (the lab's files), ``measured`` (this capture) or ``assumed`` (a
protocol default), and a provenance sentence for the report.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pandas as pd

from ..vocabulary import Vocabulary



class Basis(Vocabulary):
    """Where an error source's figure comes from."""
    STATED = "stated"          # the lab's files state it
    MEASURED = "measured"      # the capture measures it
    ASSUMED = "assumed"        # neither: the protocol's default, and said so


STATED, MEASURED, ASSUMED = Basis

#: fewest frames a (camera, LED) needs for its own scatter to stand for its spot (else the pooled scatter)
MIN_OWN_FRAMES = 30
#: fewest frames and LEDs for a measured scatter at all
MIN_SCATTER_FRAMES = 5
MIN_SCATTER_LEDS = 6
#: a spot further than this from its centre in the design frame belongs to another station (px)
STILL_RADIUS_PX = 10.0


@dataclass
class CameraCovariance:
    """A camera's calibration uncertainty: ``names`` of the parameters and their ``covariance``
    (extrinsics: rotation deg about the rig axes on the left, camera-centre shift mm in rig axes, the order of
    :data:`rigval.estimator.calibration.extrinsics.EXTRINSIC_NAMES`; intrinsics: px, distortion unitless)."""

    names: tuple
    covariance: np.ndarray

    @cached_property
    def factor(self) -> np.ndarray:
        """A (n, n) ``A`` with ``A A' = covariance`` (a singular covariance allowed: two parameters moving
        together)."""
        w, V = np.linalg.eigh(np.asarray(self.covariance, float))
        return V * np.sqrt(np.clip(w, 0.0, None))

    def sample(self, rng) -> dict:
        """One draw ``{name: change}`` from N(0, covariance)."""
        return dict(zip(self.names, self.factor @ rng.normal(size=len(self.names))))


@dataclass
class ErrorSources:
    """The sizes of the error sources at one station, each with its basis and provenance.

    Attributes
    ----------
    pixel_sigma : (k,) px, each observation's spot-centre standard uncertainty.
    pixel_sigma_known : the pixel sigmas are the lab's absolute statement (spot sigma with the model sigma):
        the resections of the prediction weigh by them, as the protocols do.
    control_sigma : (k, 3) mm, each observed LED's survey standard uncertainty per coordinate.
    extrinsic : one :class:`CameraCovariance` per camera (6 parameters).
    intrinsic : one list of :class:`CameraCovariance` blocks per camera.
    statements : DataFrame, one row per source and camera: ``source, camera, statement, basis, provenance``.
    """

    pixel_sigma: np.ndarray
    pixel_sigma_known: bool
    control_sigma: np.ndarray
    extrinsic: list
    intrinsic: list
    statements: pd.DataFrame


def spot_scatter(camera: np.ndarray, led: np.ndarray, uv: np.ndarray, frame: np.ndarray, design_frame: int):
    """The scatter of each LED's spot centre over a still capture.

    Parameters
    ----------
    camera, led : (m,) the camera and LED of each labelled spot; uv : (m, 2) px; frame : (m,) frame numbers.
    design_frame : the frame whose spots are measured; the other frames' spots of the same camera and LED
        count where they lie within :data:`STILL_RADIUS_PX` of it (a rig moved to another station does not).

    Returns
    -------
    sigma : (n,) px, one per spot of ``design_frame`` in its order: that spot's own sample standard deviation
        (n - 1, both coordinates pooled) where it was seen in at least :data:`MIN_OWN_FRAMES` frames, else the
        scatter pooled over every LED; NaN everywhere when fewer than :data:`MIN_SCATTER_LEDS` LEDs were seen
        in at least :data:`MIN_SCATTER_FRAMES` frames (no still capture to measure from).
    counts : (n,) frames behind each spot's scatter; pooled : (sigma px, degrees of freedom, LEDs).
    """
    camera, led, frame = np.asarray(camera), np.asarray(led), np.asarray(frame)
    uv = np.asarray(uv, float)
    here = np.flatnonzero(frame == design_frame)
    key = pd.MultiIndex.from_arrays([camera, led])
    centre = pd.DataFrame(uv[here], index=key[here], columns=["u", "v"])
    centre = centre[~centre.index.duplicated()]
    joined = centre.reindex(key).to_numpy()
    near = np.isfinite(joined[:, 0]) & (np.hypot(*(uv - joined).T) <= STILL_RADIUS_PX)
    df = pd.DataFrame({"u": uv[near, 0], "v": uv[near, 1]}, index=key[near])
    g = df.groupby(level=[0, 1])
    n = g.size()
    var = (g["u"].var(ddof=1) + g["v"].var(ddof=1)) / 2.0
    use = n >= MIN_SCATTER_FRAMES
    sigma = np.full(here.size, np.nan)
    counts = np.zeros(here.size, int)
    if use.sum() < MIN_SCATTER_LEDS:
        return sigma, counts, (np.nan, 0, int(use.sum()))
    dof = int((n[use] - 1).sum())
    pooled = float(np.sqrt(((n[use] - 1) * var[use]).sum() / dof))
    own = np.sqrt(var.reindex(key[here]).to_numpy())
    seen = n.reindex(key[here]).fillna(0).to_numpy(int)
    sigma = np.where(seen >= MIN_OWN_FRAMES, own, pooled)
    counts = np.where(seen >= MIN_OWN_FRAMES, seen, dof + int(use.sum()))
    return sigma, counts, (pooled, dof, int(use.sum()))


def _median_text(x, unit: str) -> str:
    x = np.asarray(x, float)
    return f"{np.median(x):.3g} {unit} (median of {x.size}; {x.min():.3g} to {x.max():.3g})" if x.size else "none"


def _assumed(what: str, where: str) -> str:
    return f"assumed: protocol default {what}; not stated in {where}"


def default_extrinsic(sigma_deg: float, sigma_mm: float) -> CameraCovariance:
    """A camera's extrinsic uncertainty when its calibration states none: independent rotations and shifts.

    Parameters
    ----------
    sigma_deg : float, deg, the standard uncertainty of each rotation about a rig axis.
    sigma_mm : float, mm, that of each component of the camera centre's shift, rig axes.

    Returns
    -------
    CameraCovariance, diagonal, over :data:`rigval.estimator.calibration.extrinsics.EXTRINSIC_NAMES`.
    """
    from ..estimator.calibration.extrinsics import EXTRINSIC_NAMES
    return CameraCovariance(EXTRINSIC_NAMES, np.diag([sigma_deg**2] * 3 + [sigma_mm**2] * 3))


def default_intrinsic(focal_px: float, principal_point_px: float) -> list:
    """A camera's intrinsic uncertainty when its calibration states none: fx and fy moved together by one
    draw (a focal length's error), cx and cy apart.

    Parameters
    ----------
    focal_px : float, px, the standard uncertainty of the focal length.
    principal_point_px : float, px, that of each coordinate of the principal point.

    Returns
    -------
    list of two CameraCovariance: ``(fx, fy)`` fully correlated, ``(cx, cy)`` independent.
    """
    return [CameraCovariance(("fx", "fy"), np.full((2, 2), focal_px**2)),
            CameraCovariance(("cx", "cy"), np.eye(2) * principal_point_px**2)]


def error_sources(rig, parameters: dict, camera_index: np.ndarray, *, control_sigma_mm=None, spot_sigma_px=None,
                  scatter=None, files: dict | None = None) -> ErrorSources:
    """The error sources of a prediction at one station, from what the lab states or measured, else defaults.

    Parameters
    ----------
    rig : the rig as its file states it (``model_sigma_px`` per camera; ``metadata`` with the
        ``extrinsic_covariance`` and ``intrinsic_covariance`` of its file).
    parameters : the protocol's parameters (``pixel_sigma_px``, ``control_sigma_mm``, ``extrinsic_sigma_deg``,
        ``extrinsic_sigma_mm``, ``focal_sigma_px``, ``principal_point_sigma_px``): the defaults.
    camera_index : (k,) the camera of each observation of the station.
    control_sigma_mm : (k, 3) mm, the survey sigma of each observed LED (the control field's), or None.
    spot_sigma_px : (k,) px, each spot's own fitted sigma (the detections'), or None.
    scatter : the result of :func:`spot_scatter` for the station, or None.
    files : the names of the lab's files for the provenance (``rig``, ``field``, ``detections``).

    The image noise is, in this order: each spot's stated sigma (with its camera's model sigma where the rig
    file states one for every camera, as the protocols weigh it); else the still capture's measured scatter;
    else ``pixel_sigma_px``.

    Returns
    -------
    ErrorSources
    """
    from ..estimator.calibration.extrinsics import stated_covariance
    files = {"rig": "rig.yaml", "field": "control_field.csv", "detections": "the detections", **(files or {})}
    cam = np.asarray(camera_index, int)
    k = cam.size
    p = parameters
    rows = []
    model = [c.model_sigma_px for c in rig.cameras]
    stated_spots = (spot_sigma_px is not None and np.all(np.isfinite(spot_sigma_px))
                    and np.all(np.asarray(spot_sigma_px) > 0))
    if stated_spots:
        # the protocols weigh by these sigmas as absolute ones only with every camera's model sigma stated
        known = all(m is not None for m in model)
        sigma = np.sqrt(np.asarray(spot_sigma_px, float) ** 2 + np.array([model[c] or 0.0 for c in cam]) ** 2)
        prov = f"stated: each spot's own sigma ({files['detections']}: sigma_u_px, sigma_v_px)"
        prov += (f" with each camera's model_sigma_px ({files['rig']})" if known else
                 f", alone: {files['rig']} states no model_sigma_px for every camera")
        basis = STATED
        if scatter is not None and np.isfinite(scatter[2][0]):
            prov += f"; the capture's measured scatter is {scatter[2][0]:.3g} px ({scatter[2][2]} LEDs)"
    elif scatter is not None and np.all(np.isfinite(scatter[0])):
        sigma, known = np.asarray(scatter[0], float), False
        pooled, dof, leds = scatter[2]
        basis, prov = MEASURED, (f"measured: the spot centres' scatter over the still frames (sample std, n - 1; "
                                 f"pooled {pooled:.3g} px over {leds} LEDs, {dof} degrees of freedom)")
    else:
        sigma, known = np.full(k, float(p["pixel_sigma_px"])), False
        why = (f"no spot sigma stated ({files['detections']}, with every camera's model_sigma_px in {files['rig']}) "
               "and none measured from a still capture")
        basis, prov = ASSUMED, f"assumed: protocol default pixel_sigma_px = {p['pixel_sigma_px']:g} px; {why}"
    rows.append({"source": "image noise", "camera": "all", "statement": _median_text(sigma, "px"), "basis": basis,
                 "provenance": prov})

    if control_sigma_mm is not None:
        ctl = np.broadcast_to(np.asarray(control_sigma_mm, float).reshape(k, -1), (k, 3)).copy()
        rows.append({"source": "control points", "camera": "all", "statement": _median_text(ctl, "mm"),
                     "basis": STATED, "provenance": f"stated: the survey's sigma of each LED ({files['field']})"})
    else:
        ctl = np.full((k, 3), float(p["control_sigma_mm"]))
        rows.append({"source": "control points", "camera": "all", "statement": f"{p['control_sigma_mm']:g} mm",
                     "basis": ASSUMED, "provenance": _assumed(f"control_sigma_mm = {p['control_sigma_mm']:g} mm",
                                                             files["field"])})

    stated_ext = stated_covariance(rig)
    stated_int = rig.metadata.get("intrinsic_covariance") or {}
    extrinsic, intrinsic = [], []
    for c, camera in enumerate(rig.cameras):
        if c in stated_ext:
            Q = stated_ext[c]
            extrinsic.append(CameraCovariance(default_extrinsic(0, 0).names, Q))
            sd = np.sqrt(np.diag(Q))
            rows.append({"source": "extrinsics", "camera": camera.name,
                         "statement": f"{sd[:3].max():.2g} deg, {sd[3:].max():.2g} mm (largest std per axis)",
                         "basis": STATED, "provenance": f"stated: extrinsic_covariance of {camera.name} ({files['rig']})"})
        else:
            extrinsic.append(default_extrinsic(p["extrinsic_sigma_deg"], p["extrinsic_sigma_mm"]))
            rows.append({"source": "extrinsics", "camera": camera.name,
                         "statement": f"{p['extrinsic_sigma_deg']:g} deg, {p['extrinsic_sigma_mm']:g} mm per axis",
                         "basis": ASSUMED,
                         "provenance": _assumed(f"extrinsic_sigma_deg = {p['extrinsic_sigma_deg']:g} deg, "
                                                f"extrinsic_sigma_mm = {p['extrinsic_sigma_mm']:g} mm",
                                                f"{files['rig']} (extrinsic_covariance of {camera.name})")})
        entry = stated_int.get(camera.name) or {}
        names = tuple(entry.get("parameters", ()))
        blocks = []
        if names:
            Q = np.asarray(entry.get("covariance"), float).reshape(len(names), len(names))
            blocks.append(CameraCovariance(names, Q))
        defaults = [b for b in default_intrinsic(p["focal_sigma_px"], p["principal_point_sigma_px"])
                    if not set(b.names) & set(names)]
        blocks += defaults
        intrinsic.append(blocks)
        said = []
        if names:
            said.append(f"stated: intrinsic_covariance of {camera.name} ({', '.join(names)}; {files['rig']})")
        if defaults:
            which = ", ".join(n for b in defaults for n in b.names)
            said.append(_assumed(f"focal_sigma_px = {p['focal_sigma_px']:g} px, principal_point_sigma_px = "
                                 f"{p['principal_point_sigma_px']:g} px for {which}",
                                 f"{files['rig']} (intrinsic_covariance of {camera.name})"))
        sd = np.concatenate([np.sqrt(np.diag(b.covariance)) for b in blocks])
        rows.append({"source": "intrinsics", "camera": camera.name,
                     "statement": ", ".join(f"{n} {s:.2g}" for n, s in zip((n for b in blocks for n in b.names), sd)),
                     "basis": STATED if not defaults else (ASSUMED if not names else f"{STATED} and {ASSUMED}"),
                     "provenance": "; ".join(said)})
    return ErrorSources(sigma, known, ctl, extrinsic, intrinsic, pd.DataFrame(rows))
