"""``rigval track``: track the rig through a session's frames."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from .common import (EXIT_INCONCLUSIVE, EXIT_INPUT, EXIT_OK, POSITIVE, RATIO, loss_arg, open_session, output_args,
                     progress, refuse_existing, session_args, spot_config)


def add_parser(sub) -> None:
    t = sub.add_parser("track", help="track the rig through a session's frames",
                       description="Track the rig frame by frame: motion prediction, predicted image, "
                                   "mutual nearest-neighbour matching with the ratio test, resection. The "
                                   "first frame is acquired from labelled spots, the session's prior pose, or "
                                   "the control field's geometry alone: before the first pose, on each of the "
                                   "first frames, then after doubling gaps (at most 64 frames), 12 attempts at "
                                   "most; a session no attempt identifies ends with exit 3. "
                                   "The detection file is streamed (bounded memory).",
                       epilog="Example: rigval track out/rotary --out track.csv --no-prediction")
    t.add_argument("session", help="session folder")
    t.add_argument("--out", help="write the per-frame track as CSV")
    t.add_argument("--model", default="constant_velocity",
                   choices=["none", "constant_velocity", "constant_acceleration"], help="motion model")
    t.add_argument("--no-prediction", action="store_true", help="the previous pose is the prediction")
    t.add_argument("--ratio", type=RATIO, default=0.5, help="ratio-test threshold, 0 < ratio <= 1 (default 0.5)")
    t.add_argument("--sigma-px", type=POSITIVE, default=None, help="a-priori image sigma, px")
    loss_arg(t)
    t.add_argument("--use-labels", action="store_true", help="match by LED id where spots carry one")
    output_args(t, "replace an existing output file")
    session_args(t)
    t.set_defaults(func=run)


def run(args) -> int:
    """Track the rig through a session's frames (``rigval track``)."""
    from contextlib import ExitStack
    from ..estimator.image.detection import detect_sequence
    from ..estimator.statuses import TrackStatus
    from ..estimator.tracking.tracker import FrameInput, TrackerConfig, frames_from_detections, track
    from ..io.errors import atomic_write
    from ..io.point_files import iter_detection_frames
    from ..io.session import prior_pose, prior_tolerance
    from ..parallel import executor
    session = open_session(args.session, args, stream=True)
    prior = prior_pose(session)
    det_path = session.files_read.get("detections")
    truth = None                                  # a synthetic session knows each spot's true LED
    gt = session.ground_truth
    if det_path is not None and gt is not None and gt.detections_path is not None:
        lines = []
        for path in (det_path, gt.detections_path):   # the truth is row-aligned with the detection file
            with open(path, "rb") as fh:
                lines.append(sum(1 for _ in fh))
        if lines[0] == lines[1]:
            from ..io.tables import ColumnStream
            truth = ColumnStream(gt.detections_path, "true_led_id")
    out = Path(args.out) if args.out else None
    if not args.force and refuse_existing("track", out):
        return EXIT_INPUT
    tol_deg, tol_mm = prior_tolerance(session)
    cfg = TrackerConfig(motion_model="none" if args.no_prediction else args.model, ratio=args.ratio,
                        sigma_px=args.sigma_px, use_labels=args.use_labels, loss=args.loss,
                        acquire_tolerance_deg=tol_deg, acquire_tolerance_mm=tol_mm)
    with ExitStack() as stack:                    # the detections or the images are streamed: memory stays flat
        if det_path is not None:
            n = None
            stream = iter_detection_frames(det_path, session.rig, session.control_field)
            if truth is not None:
                stream = ((f, t, g.assign(true_led_id=truth.rows(g.index.to_numpy()))) for f, t, g in stream)
            frames = frames_from_detections(stream, session.rig)
        else:                                     # spots extracted in parallel, tracked in order
            n = len(session.image_sequence)
            ex, _ = stack.enter_context(executor(args.workers, args.scheduler))
            frames = (FrameInput(r.frame, r.time_s, r.camera_index, r.uv)
                      for r in detect_sequence(session.image_sequence, spot_config(args), ex))
        bar = stack.enter_context(progress(n, "tracking"))
        result = track(session.rig, session.control_field, frames, cfg, prior_pose=prior, progress=bar.update)
    if out is not None:
        with atomic_write(out, overwrite=args.force, newline="") as fh:
            result.frames.to_csv(fh, index=False, float_format="%.9g")
    summary = {"frames": len(result.frames), "lost": result.lost_frames,
               "tracked": int((result.frames["status"] != TrackStatus.LOST).sum()), "motion_model": cfg.motion_model,
               "unaided_searches_failed": result.unaided_searches_failed}
    if truth is not None:
        summary.update(mismatched_frames=result.mismatched_frames, wrong_pose_frames=result.wrong_pose_frames)
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{summary['frames']} frames: {summary['tracked']} with a pose, {summary['lost']} lost "
              f"(motion model: {cfg.motion_model})")
    if result.unaided_exhausted:
        print(f"rigval track: no frame identified; the search without a prior stopped after "
              f"{result.unaided_searches_failed} attempts (its bound, over the first frames): the spots match no "
              "LED layout of the control field. Check that the detections belong to this rig and field, or give "
              "session.yaml a prior_pose", file=sys.stderr)
        return EXIT_INCONCLUSIVE
    return EXIT_OK
