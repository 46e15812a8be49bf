"""What the tracker takes: one :class:`FrameInput` per frame, from detection rows or images."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ...geometry.rig import Rig


@dataclass
class FrameInput:
    """One frame for the tracker: its spots (camera index, uv) or its images.

    ``led_id`` (labelled spots, '' where unlabelled) and ``true_led_id`` (synthetic
    ground truth, for mismatch accounting) are optional arrays aligned with ``uv``.
    """

    frame: int
    time_s: float
    camera_index: np.ndarray | None = None
    uv: np.ndarray | None = None
    led_id: np.ndarray | None = None
    true_led_id: np.ndarray | None = None
    images: dict | None = None             # camera index -> 2-D image
    uv_sigma: np.ndarray | None = None     # (n,) px, each spot's standard uncertainty (spot fit), optional


def frames_from_detections(chunks, rig: Rig):
    """``FrameInput`` per frame from ``(frame, time_s, DataFrame)`` tuples (detection file rows).

    A frame number missing between two present ones (no spot in any camera, e.g. all
    cameras occluded) is yielded as an empty frame, its time interpolated linearly, so
    that the tracker reports it as lost instead of skipping it.

    Parameters
    ----------
    chunks : iterable of ``(frame, time_s, rows)``, the rows a DataFrame of one frame's spots (``camera, u_px,
        v_px``, px; optional ``led_id``, ``true_led_id``, ``sigma_u_px``, ``sigma_v_px``), in frame order.
    rig : Rig, whose camera names the rows use.

    Yields
    ------
    FrameInput
    """
    lookup = {n: i for i, n in enumerate(rig.names)}
    last = None
    for frame, t, df in chunks:
        if last is not None and frame > last[0] + 1:
            f0, t0 = last
            for f in range(f0 + 1, frame):
                yield FrameInput(f, t0 + (t - t0) * (f - f0) / (frame - f0), np.zeros(0, int), np.zeros((0, 2)))
        last = (frame, t)
        led = df["led_id"].fillna("").astype(str).to_numpy() if "led_id" in df else None
        truth = df["true_led_id"].fillna("").astype(str).to_numpy() if "true_led_id" in df else None
        sig = (np.sqrt(0.5 * (df["sigma_u_px"].to_numpy(float) ** 2 + df["sigma_v_px"].to_numpy(float) ** 2))
               if {"sigma_u_px", "sigma_v_px"} <= set(df.columns) else None)
        yield FrameInput(frame, t, df["camera"].map(lookup).to_numpy(dtype=int),
                         df[["u_px", "v_px"]].to_numpy(dtype=float), led, truth, uv_sigma=sig)


def group_frames(df: pd.DataFrame):
    """``(frame, time_s, rows)`` tuples of an in-memory detection table (sorted by frame).

    Parameters
    ----------
    df : DataFrame with ``frame`` and ``time_s`` (s) columns.

    Yields
    ------
    tuple of int, float (s) and the frame's rows (DataFrame).
    """
    for frame, g in df.groupby("frame", sort=True):
        yield int(frame), float(g["time_s"].iloc[0]), g
