"""A capture of the control field for a calibration: spot centres averaged per station, camera and LED, each
with its standard uncertainty, and each station's pose resected with the rig as calibrated."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ...geometry.rig import ControlField, Rig
from ..pose.resection import resect


@dataclass
class StationObservations:
    """Spot centres of a capture averaged per station, camera and LED.

    station, camera, led : (m,) int indices (station order, rig camera order, control-field row);
    uv : (m, 2) px, the mean spot centre; sigma : (m,) px, its standard uncertainty; n : (m,) frames
    averaged; stations : the station names, in index order; scatter_px : (C,) the frames' pooled sample
    standard deviation per camera (n - 1 weighting; NaN where no station has two frames).
    """

    station: np.ndarray
    camera: np.ndarray
    led: np.ndarray
    uv: np.ndarray
    sigma: np.ndarray
    n: np.ndarray
    stations: list
    scatter_px: np.ndarray

    def subset(self, keep: np.ndarray) -> "StationObservations":
        """The observations where ``keep`` (m,) bool is True; stations and scatter unchanged."""
        return StationObservations(self.station[keep], self.camera[keep], self.led[keep], self.uv[keep],
                                   self.sigma[keep], self.n[keep], self.stations, self.scatter_px)


def station_observations(detections: pd.DataFrame, rig: Rig, field: ControlField, stations: pd.DataFrame,
                         sigma_px: float | None = None) -> StationObservations:
    """Average the labelled spots of each station (``stations``: ``station, first_frame, last_frame``).

    The uncertainty of a mean is the camera's pooled frame scatter over sqrt(n), with the camera model's
    residual (``model_sigma_px`` of the rig file, not averaged by more frames) added in quadrature; with one
    frame per station, ``sigma_px`` (or 1 px, the variance factor then estimated) stands for the scatter.

    Parameters
    ----------
    detections : DataFrame of labelled spots (``frame, camera, u_px, v_px, led_id``, px).
    rig, field : the rig and the control field.
    stations : DataFrame with ``station, first_frame, last_frame``.
    sigma_px : float, optional, px.

    Returns
    -------
    StationObservations, one mean per station, camera and LED.
    """
    if "led_id" not in detections:
        detections = detections.assign(led_id=np.nan)
    det = detections[detections["led_id"].notna()]
    frame = det["frame"].to_numpy()
    which = np.full(len(det), -1)
    for i, st in enumerate(stations.itertuples()):
        which[(frame >= st.first_frame) & (frame <= st.last_frame)] = i
    det = det.assign(station=which, cam=det["camera"].map({n: k for k, n in enumerate(rig.names)}),
                     led=field.indices(det["led_id"].to_numpy()))[which >= 0]
    if det.empty:                                        # nothing labelled at a station: nothing to adjust
        none = np.zeros(0, int)
        return StationObservations(none, none, none, np.zeros((0, 2)), np.zeros(0), none,
                                   list(stations["station"].astype(str)), np.full(rig.n_cameras, np.nan))
    g = det.groupby(["station", "cam", "led"], sort=True)
    mean = g[["u_px", "v_px"]].mean()
    n = g.size().to_numpy()
    var = g[["u_px", "v_px"]].var(ddof=1).to_numpy()                      # NaN for one frame
    keys = mean.index.to_frame(index=False)
    cam = keys["cam"].to_numpy()
    scatter = np.full(rig.n_cameras, np.nan)
    for c in range(rig.n_cameras):
        ok = (cam == c) & (n > 1)
        if ok.any():                                     # pooled over both axes: (n - 1) weighted
            scatter[c] = np.sqrt(np.sum((n[ok, None] - 1) * var[ok]) / (2 * np.sum(n[ok] - 1)))
    fallback = float(sigma_px) if sigma_px is not None else 1.0
    s = np.where(np.isfinite(scatter[cam]), scatter[cam], fallback) / np.sqrt(n)
    model = np.array([c.model_sigma_px or 0.0 for c in rig.cameras])[cam]
    return StationObservations(keys["station"].to_numpy(), cam, keys["led"].to_numpy(), mean.to_numpy(),
                               np.hypot(s, model), n, list(stations["station"].astype(str)), scatter)


def resect_stations(rig: Rig, field: ControlField, obs: StationObservations) -> np.ndarray:
    """Each station's pose resected from its mean spots with the rig as calibrated (the start of
    :func:`adjust_extrinsics`).

    Parameters
    ----------
    rig, field : the rig and the control field (world frame, mm).
    obs : StationObservations

    Returns
    -------
    (S, 4, 4) array, ``T_world_rig`` of each station, mm; NaN for a station with fewer than 4 spots or no
    solution.
    """
    out = np.full((len(obs.stations), 4, 4), np.nan)
    for s in range(len(obs.stations)):
        sel = obs.station == s
        if sel.sum() >= 4:
            out[s] = resect(rig, obs.camera[sel], obs.uv[sel], field.xyz[obs.led[sel]]).T_world_rig
    return out
