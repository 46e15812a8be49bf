"""Images to spot detections: the parallel stage in front of resection and tracking.

Each frame is an independent task (read its images, extract the spots of every camera), so
frames run through any executor of :mod:`rigval.parallel` in a bounded window and come back in
order. :func:`detect_sequence` yields one result per frame; :func:`detections_table` gathers them
into the detection table (``docs/formats.md``) with per-camera quality figures; :func:`label_spots`
gives spots their LED ids by tracking them, each station on its own, acquired from a prior pose or
from the control field alone, so that image sessions feed everything that needs labelled detections.
"""

from __future__ import annotations

import contextlib

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ...io.hashing import file_sha256
from ...io.images import ImageSequence, read_frame_images
from ...parallel import ordered_map
from ..tracking.camera_alone import MIN_SPOTS as MIN_SPOTS_ALONE
from .spots import (FLAG_BLENDED, FLAG_BLOOMED, FLAG_CLIPPED, FLAG_ELONGATED, FLAG_NOT_FOUND, FLAG_SATURATED, FLAG_TOO_LARGE,
                    FLAG_TOO_SMALL, FLAG_TRUNCATED, SpotConfig, camera_spot_configs,
                    extract_spots)

#: Rejection reasons counted per camera in the quality figures.
REASONS = {"saturated": FLAG_SATURATED, "bloomed": FLAG_BLOOMED, "truncated": FLAG_TRUNCATED,
           "elongated": FLAG_ELONGATED, "too_large": FLAG_TOO_LARGE, "too_small": FLAG_TOO_SMALL,
           "close_pair": FLAG_BLENDED, "not_found": FLAG_NOT_FOUND}


@dataclass
class FrameSpots:
    """The accepted spots of one frame, and what was rejected, per camera."""
    frame: int
    time_s: float
    camera_index: np.ndarray      # (n,) int
    uv: np.ndarray                # (n, 2) px
    uv_sigma: np.ndarray          # (n, 2) px
    intensity: np.ndarray         # (n,) DN
    area: np.ndarray              # (n,) px
    flags: np.ndarray             # (n,) informational flags of the accepted spots (e.g. clipped)
    rejected: np.ndarray          # (C, len(REASONS)) counts per camera and reason
    found: np.ndarray             # (C,) bool, the camera had an image in this frame
    hashes: dict = None           # SHA-256 of the image files read for the frame


def detect_images(frame: int, time_s: float, images: dict, n_cameras: int, cfg) -> FrameSpots:
    """Spots of one frame's images.

    Parameters
    ----------
    frame : int
    time_s : float, s.
    images : dict, camera index -> (H, W) array, DN; a camera without an image this frame is left out.
    n_cameras : int
    cfg : SpotConfig, or a list of them, one per camera (:func:`camera_spot_configs`).

    Returns
    -------
    FrameSpots, the accepted spots of every camera, with the counts of the blobs rejected by reason.
    """
    parts, rejected, found = [], np.zeros((n_cameras, len(REASONS)), int), np.zeros(n_cameras, bool)
    for k in sorted(images):
        s = extract_spots(images[k], cfg[k] if isinstance(cfg, (list, tuple)) else cfg)
        found[k] = True
        bad = s.flags[~s.accepted]
        rejected[k] = [int(np.count_nonzero(bad & f)) for f in REASONS.values()]
        a = s.select(s.accepted)
        parts.append((np.full(len(a), k), a))
    if not parts:
        z = np.zeros(0)
        return FrameSpots(frame, time_s, np.zeros(0, int), np.zeros((0, 2)), np.zeros((0, 2)), z, z,
                          np.zeros(0, int), rejected, found)
    cat = lambda f: np.concatenate([f(a) for _, a in parts])        # noqa: E731
    return FrameSpots(frame, time_s, np.concatenate([k for k, _ in parts]).astype(int), cat(lambda a: a.uv),
                      cat(lambda a: a.uv_sigma), cat(lambda a: a.intensity), cat(lambda a: a.area),
                      cat(lambda a: a.flags), rejected, found)


def _detect_task(task):
    frame, time_s, where, n_cameras, cfg = task
    hashes = {}
    out = detect_images(frame, time_s, read_frame_images(where, hashes), n_cameras, cfg)
    out.hashes = hashes
    return out


def detect_sequence(sequence: ImageSequence, cfg, ex, window: int = 16):
    """:class:`FrameSpots` of every frame of ``sequence``, in order, extracted through an executor.

    Parameters
    ----------
    sequence : ImageSequence, the session's images (files or a bag's messages).
    cfg : as :func:`detect_images` takes it.
    ex : concurrent.futures.Executor
    window : int, the most frames in flight at once.

    Returns
    -------
    iterator of FrameSpots, in frame order.
    """
    n = len(sequence.cameras)
    tasks = ((frame, t, where, n, cfg) for frame, t, where in sequence.tasks())
    # a task that carries its pixels (a bag's message) holds them while it waits: fewer frames in flight
    return ordered_map(ex, _detect_task, tasks, min(window, getattr(sequence, "frames_in_flight", window)))


def _counted(results, progress):
    """``results`` unchanged, calling ``progress(1)`` after each (whatever it returns: tqdm's
    ``update`` returns True when it draws)."""
    for r in results:
        progress(1)
        yield r


def detections_table(results, camera_names) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """The detection table (accepted spots, sorted by frame), the per-camera quality figures and the
    SHA-256 of every single-frame image file read.

    Quality: frames with an image, spots per frame (mean, min), spots clipped, and rejected blobs by
    reason, per camera.

    Parameters
    ----------
    results : iterable of FrameSpots (:func:`detect_sequence`).
    camera_names : sequence of str, the rig's cameras in their order.

    Returns
    -------
    detections : DataFrame, one row per spot: ``frame, time_s, camera, u_px, v_px, sigma_u_px, sigma_v_px``
        (px) and the spot's intensity, area and flags.
    quality : DataFrame, one row per camera.
    hashes : dict, file path -> SHA-256 (hex).
    """
    rows, per_frame, hashes = [], [], {}
    n_cam = len(camera_names)
    rejected, frames_seen, clipped = np.zeros((n_cam, len(REASONS)), int), np.zeros(n_cam, int), np.zeros(n_cam, int)
    for r in results:
        rows.append(pd.DataFrame({"frame": r.frame, "time_s": r.time_s,
                                  "camera": np.asarray(camera_names, object)[r.camera_index],
                                  "u_px": r.uv[:, 0], "v_px": r.uv[:, 1], "sigma_u_px": r.uv_sigma[:, 0],
                                  "sigma_v_px": r.uv_sigma[:, 1], "intensity": r.intensity, "area_px": r.area,
                                  "flags": r.flags.astype(int)}))
        per_frame.append(np.where(r.found, np.bincount(r.camera_index, minlength=n_cam), -1))
        rejected += r.rejected
        hashes.update(r.hashes or {})
        frames_seen += r.found
        clipped += np.bincount(r.camera_index[(r.flags & FLAG_CLIPPED) > 0], minlength=n_cam)
    det = pd.concat(rows, ignore_index=True) if rows else pd.DataFrame(
        columns=["frame", "time_s", "camera", "u_px", "v_px", "sigma_u_px", "sigma_v_px", "intensity", "area_px",
                 "flags"])
    counts = np.array(per_frame).reshape(-1, n_cam).astype(float)
    counts[counts < 0] = np.nan
    with np.errstate(all="ignore"):
        quality = pd.DataFrame({"camera": list(camera_names), "frames": frames_seen,
                                "spots_per_frame": np.nanmean(counts, axis=0) if len(counts) else np.nan,
                                "min_spots": np.nanmin(counts, axis=0) if len(counts) else np.nan,
                                "clipped_spots": clipped,
                                **{f"rejected_{name}": rejected[:, i] for i, name in enumerate(REASONS)}})
    return det, quality, hashes


def label_spots(rig, field, detections: pd.DataFrame, prior_pose=None, tracker_config=None, segments=None,
                acquisition=None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The detections with ``led_id`` filled by tracking them, and how much each segment identified.

    Parameters
    ----------
    rig, field : the session's geometry.
    detections : DataFrame of spots (``frame, time_s, camera, u_px, v_px``, ...), any ``led_id`` ignored.
    prior_pose : (4, 4) coarse ``T_world_rig`` that narrows the first acquisition, or None.
    tracker_config : :class:`rigval.estimator.tracking.tracker.TrackerConfig`.
    segments : list of ``{"segment", "first_frame", "last_frame", "prior", "tolerance_deg",
        "tolerance_mm"}`` (:func:`rigval.io.session.segments`): each is acquired on its own (a still rig's
        stations), from its own prior or from the control field alone. None: the whole table, one segment.
    acquisition : :class:`rigval.estimator.tracking.acquisition.AcquisitionConfig` for acquisition with no prior.

    Returns
    -------
    labelled : the detections with ``led_id`` (NaN where the tracker matched no LED; every spot of a
        frame it could not identify stays unlabelled: never a guessed label).
    report : one row per segment: ``segment, first_frame, last_frame, frames, frames_identified,
        spots, spots_labelled``.
    """
    from dataclasses import replace
    from ..tracking.tracker import Tracker, TrackerConfig, frames_from_detections, group_frames
    det = detections.drop(columns=["led_id"], errors="ignore").reset_index(drop=True)
    base = tracker_config or TrackerConfig()
    if segments is None:
        segments = [{"segment": "session", "first_frame": None, "last_frame": None, "prior": prior_pose,
                     "tolerance_deg": base.acquire_tolerance_deg, "tolerance_mm": base.acquire_tolerance_mm}]
    labels = np.full(len(det), None, object)
    frame_of = det["frame"].to_numpy()
    rows_report = []
    for seg in segments:
        lo = -np.inf if seg["first_frame"] is None else seg["first_frame"]
        hi = np.inf if seg["last_frame"] is None else seg["last_frame"]
        part = det[(frame_of >= lo) & (frame_of <= hi)]
        cfg = replace(base, acquire_tolerance_deg=seg["tolerance_deg"], acquire_tolerance_mm=seg["tolerance_mm"])
        tracker = Tracker(rig, field, cfg, seg["prior"], acquisition)
        index = {f: g.index.to_numpy() for f, g in part.groupby("frame", sort=True)}
        identified = 0
        for fi in frames_from_detections(group_frames(part), rig):
            tracker.step(fi)
            rows, leds = tracker.accepted_pairs
            if fi.frame in index and rows.size:
                labels[index[fi.frame][rows]] = field.ids[leds]
                identified += 1
        n_frames = (int(hi - lo + 1) if np.isfinite(lo) and np.isfinite(hi)
                    else int(part["frame"].nunique()))
        rows_report.append({"segment": seg["segment"], "first_frame": seg["first_frame"],
                            "last_frame": seg["last_frame"], "frames": n_frames, "frames_with_spots": len(index),
                            "frames_identified": identified, "spots": len(part),
                            "spots_labelled": int(pd.notna(labels[part.index.to_numpy()]).sum())})
    out = det.copy()
    out["led_id"] = pd.Series(labels, dtype=object).where(pd.notna(labels), np.nan)
    return out, pd.DataFrame(rows_report)


def _doubtful_frames(det: pd.DataFrame) -> np.ndarray:
    """Sorted frames the labelling left in doubt: with spots but none labelled, or, when a camera with
    spots had none of them labelled anywhere, that camera's frames with spots."""
    labelled = det["led_id"].notna()
    lost = np.setdiff1d(det["frame"].unique(), det.loc[labelled, "frame"].unique())
    spots_seen = det.groupby("camera")["frame"].size()
    unused = [c for c, n in det[labelled].groupby("camera").size().reindex(spots_seen.index, fill_value=0).items()
              if n == 0 and spots_seen[c] >= MIN_SPOTS_ALONE]
    return np.union1d(lost, det.loc[det["camera"].isin(unused), "frame"].unique()).astype(int)


def session_detections(session, *, label: bool = True, cfg: SpotConfig | None = None, workers: int | None = None,
                       scheduler: str | None = None, progress=None, pool=None) -> dict:
    """Give an image session its detections: ``session.detections`` from its images when it has none.

    Spots are extracted through :func:`rigval.parallel.executor` (``workers`` local processes, or a
    Dask cluster at ``scheduler``) and, with ``label``, labelled by tracking, each station on its own
    (:func:`rigval.io.session.segments`), acquired from its ``prior_pose`` where session.yaml gives one,
    else from the control field alone (see :func:`label_spots`); ``derived["detections"]["labelling"]``
    says how many frames and spots of each station were identified. Returns what was done, for the
    provenance of results: ``{}`` when the session already had detections, else the extraction
    parameters, the executor, the frame count, the per-camera quality figures and the labelling, with
    ``hints``: what the cameras identified alone say of frames the rig could not identify
    (:func:`rigval.estimator.tracking.camera_alone.identification_hints`). ``pool``: ``(executor,
    ExecutorInfo)`` of a pool started already (as :func:`rigval.parallel.executor` yields them), shared with
    the caller's other work, instead of one of ``workers`` or at ``scheduler`` started here.

    Parameters
    ----------
    session : Session, read from its folder (:func:`rigval.io.session.read_session`).
    label : bool, whether the spots are labelled with their LEDs.
    cfg : SpotConfig, optional, the command line's settings (each camera's sensor model fills the rest).
    workers, scheduler, pool : where the extraction runs (above).
    progress : optional callable, ``progress(n)`` after every ``n`` frames.

    Returns
    -------
    dict, what was done (above).
    """
    from ...io.session import segments
    from ...parallel import executor
    from ..tracking.camera_alone import identification_hints
    from ..tracking.tracker import TrackerConfig
    if session.detections is not None or session.image_sequence is None:
        return {}
    cfg = cfg or SpotConfig()
    configs = camera_spot_configs(session.rig, cfg)
    with (contextlib.nullcontext(pool) if pool is not None else executor(workers, scheduler)) as (ex, info):
        results = detect_sequence(session.image_sequence, configs, ex)
        if progress is not None:
            results = _counted(results, progress)
        det, quality, hashes = detections_table(results, session.rig.names)
    labelling, hints = None, []
    if label:
        det, labelling = label_spots(session.rig, session.control_field, det, tracker_config=TrackerConfig(),
                                     segments=segments(session))
        doubtful = _doubtful_frames(det)
        if doubtful.size:                 # why: a camera's extrinsics far off (written inverted) is the usual cause
            hints = [h.to_dict() for h in identification_hints(session.rig, session.control_field, det, doubtful)]
    session.detections = det
    root = session.image_sequence.root
    for stack in session.image_sequence.paths():             # TIFF stacks: one hash per file
        if str(stack) not in hashes:
            hashes[str(stack)] = file_sha256(stack)
    session.derived["detections"] = {
        "from": "images", "spot_extraction": cfg.to_dict(),
        "spot_extraction_by_camera": {name: c.to_dict() for name, c in zip(session.rig.names, configs)},
        "executor": info.to_dict(),
        "frames": len(session.image_sequence), "labelled_by_tracking": bool(label),
        **({"labelling": labelling.to_dict(orient="list"), "hints": hints} if labelling is not None else {}),
        "quality": quality.to_dict(orient="list"),
        "images_sha256": {str(Path(p).relative_to(root)) if Path(p).is_relative_to(root) else p: h
                          for p, h in sorted(hashes.items())},
        **({"bag": session.image_sequence.describe()} if hasattr(session.image_sequence, "describe") else {})}
    return session.derived["detections"]
