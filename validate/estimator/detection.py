"""Images to spot detections: the parallel stage in front of resection and tracking.

Each frame is an independent task (read its images, extract the spots of every camera), so
frames run through any executor of :mod:`rigval.parallel` in a bounded window and come back in
order. :func:`detect_sequence` yields one result per frame; :func:`detections_table` gathers them
into the detection table (``docs/formats.md``) with per-camera quality figures; :func:`label_spots`
gives spots their LED ids by tracking them from the session's prior pose, so that image sessions
feed everything that needs labelled detections.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..io.images import ImageSequence, read_frame_images
from ..parallel import ordered_map
from .spots import (FLAG_BLENDED, FLAG_CLIPPED, FLAG_ELONGATED, FLAG_NOT_FOUND, FLAG_SATURATED, FLAG_TOO_LARGE,
                    FLAG_TOO_SMALL, FLAG_TRUNCATED, SpotConfig, camera_spot_configs,
                    extract_spots)

#: Rejection reasons counted per camera in the quality figures.
REASONS = {"saturated": FLAG_SATURATED, "truncated": FLAG_TRUNCATED, "elongated": FLAG_ELONGATED,
           "too_large": FLAG_TOO_LARGE, "too_small": FLAG_TOO_SMALL, "close_pair": FLAG_BLENDED,
           "not_found": FLAG_NOT_FOUND}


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
    """Spots of one frame's images ``{camera index: (H, W) array}``; ``cfg`` is one
    :class:`SpotConfig` or a list of them, one per camera (:func:`camera_spot_configs`)."""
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
    """:class:`FrameSpots` of every frame of ``sequence``, in order, extracted through executor ``ex``
    (``cfg``: as for :func:`detect_images`)."""
    n = len(sequence.cameras)
    tasks = ((frame, t, where, n, cfg) for frame, t, where in sequence.tasks())
    return ordered_map(ex, _detect_task, tasks, window)


def detections_table(results, camera_names) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """The detection table (accepted spots, sorted by frame), the per-camera quality figures and the
    SHA-256 of every single-frame image file read.

    Quality: frames with an image, spots per frame (mean, min), spots clipped, and rejected blobs by
    reason, per camera.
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


def label_spots(rig, field, detections: pd.DataFrame, prior_pose, tracker_config=None) -> pd.DataFrame:
    """The detections with ``led_id`` filled by tracking them from ``prior_pose`` (frame by frame;
    spots the tracker did not match, and every spot of a lost frame, stay unlabelled)."""
    from .tracker import Tracker, frames_from_detections, group_frames
    tracker = Tracker(rig, field, tracker_config, prior_pose)
    det = detections.reset_index(drop=True)
    labels = np.full(len(det), None, object)
    index = {f: g.index.to_numpy() for f, g in det.groupby("frame", sort=True)}
    for fi in frames_from_detections(group_frames(det.drop(columns=["led_id"], errors="ignore")), rig):
        tracker.step(fi)
        rows, leds = tracker.accepted_pairs
        if fi.frame in index and rows.size:
            labels[index[fi.frame][rows]] = field.ids[leds]
    out = det.copy()
    out["led_id"] = pd.Series(labels, dtype=object).where(pd.notna(labels), np.nan)
    return out


def session_detections(session, *, label: bool = True, cfg: SpotConfig | None = None, workers: int | None = None,
                       scheduler: str | None = None, progress=None) -> dict:
    """Give an image session its detections: ``session.detections`` from its images when it has none.

    Spots are extracted through :func:`rigval.parallel.executor` (``workers`` local processes, or a
    Dask cluster at ``scheduler``) and, with ``label``, labelled by tracking from the session's
    ``prior_pose`` (see :func:`label_spots`). Returns what was done, for the provenance of results:
    ``{}`` when the session already had detections, else the extraction parameters, the executor,
    the frame count and the per-camera quality figures.
    """
    from ..io.errors import InputError
    from ..io.session import prior_pose, prior_tolerance
    from ..parallel import executor
    from .tracker import TrackerConfig
    if session.detections is not None or session.image_sequence is None:
        return {}
    cfg = cfg or SpotConfig()
    configs = camera_spot_configs(session.rig, cfg)
    with executor(workers, scheduler) as (ex, info):
        results = detect_sequence(session.image_sequence, configs, ex)
        if progress is not None:
            results = (progress(1) or r for r in results)
        det, quality, hashes = detections_table(results, session.rig.names)
    if label:
        prior = prior_pose(session)
        if prior is None:
            raise InputError((session.path or ".") / "session.yaml", "an image session needs a prior pose to label "
                             "its spots", field="prior_pose", expected="x_mm .. qw, tolerance_mm, tolerance_deg")
        tol_deg, tol_mm = prior_tolerance(session)
        det = label_spots(session.rig, session.control_field, det, prior,
                          TrackerConfig(acquire_tolerance_deg=tol_deg, acquire_tolerance_mm=tol_mm))
    session.detections = det
    root = session.image_sequence.root
    for stack in session.image_sequence.paths():             # TIFF stacks: one hash per file
        if str(stack) not in hashes:
            hashes[str(stack)] = hashlib.sha256(Path(stack).read_bytes()).hexdigest()
    session.derived["detections"] = {
        "from": "images", "spot_extraction": cfg.to_dict(),
        "spot_extraction_by_camera": {name: c.to_dict() for name, c in zip(session.rig.names, configs)},
        "executor": info.to_dict(),
        "frames": len(session.image_sequence), "labelled_by_tracking": bool(label),
        "quality": quality.to_dict(orient="list"),
        "images_sha256": {str(Path(p).relative_to(root)) if Path(p).is_relative_to(root) else p: h
                          for p, h in sorted(hashes.items())}}
    return session.derived["detections"]
