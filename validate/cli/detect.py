"""``rigval detect``: extract the LED spots of a session's images into detections.csv."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..io.errors import InputError
from .common import EXIT_INPUT, EXIT_OK, output_args, progress, refuse_existing, session_args, spot_config


def _json_default(value):
    """NumPy scalars in JSON output."""
    return value.item() if hasattr(value, "item") else str(value)


def add_parser(sub) -> None:
    d = sub.add_parser("detect", help="extract the LED spots of a session's images into detections.csv",
                       description="Spot extraction of every image of a session (PNG or TIFF files per frame, or "
                                   "a multi-page TIFF per camera), in parallel over frames, into the session's "
                                   "detections.csv; detections.json beside it records the extraction "
                                   "parameters, the executor, per-camera quality figures and the SHA-256 of "
                                   "every image. With --label the spots get LED ids by tracking, each station "
                                   "of session.yaml on its own, acquired from its prior_pose where one is given "
                                   "and from the control field's geometry alone where none is; it prints how "
                                   "many frames and spots of each station were identified and warns of every "
                                   "frame that was not. Every later stage then runs without the images.",
                       epilog="Example: rigval detect captures/static --label --workers 2")
    d.add_argument("session", help="session folder with images/ and frames.csv")
    d.add_argument("--label", action="store_true",
                   help="label the spots (no prior pose needed; a prior only narrows the search)")
    output_args(d, "replace an existing detections.csv")
    session_args(d, source=False)
    d.set_defaults(func=run)


def run(args) -> int:
    """Extract the LED spots of a session's images into detections.csv (``rigval detect``)."""
    from ..estimator.image.detection import session_detections
    from ..io.errors import atomic_write
    from ..io.point_files import write_detections
    from ..io.session import read_session
    session = read_session(args.session, load_images=False, load_detections=False)
    if session.image_sequence is None:
        raise InputError(args.session, "the session has no images", expected="images/ and frames.csv")
    folder = Path(args.session)
    out, sidecar = folder / "detections.csv", folder / "detections.json"
    if not args.force and refuse_existing("detect", out, sidecar):
        return EXIT_INPUT
    session.detections = None
    with progress(len(session.image_sequence), "spots") as bar:
        info = session_detections(session, label=args.label, cfg=spot_config(args), workers=args.workers,
                                  scheduler=args.scheduler, progress=bar.update)
    from ..protocols.base import run_environment
    info = {"format": "rigval-detections", "format_version": 1, **info, "software": run_environment()}
    write_detections(out, session.detections, overwrite=args.force)
    with atomic_write(sidecar, overwrite=args.force) as fh:
        json.dump(info, fh, indent=1)
    n = len(session.detections)
    labelled = int(session.detections["led_id"].notna().sum()) if "led_id" in session.detections else 0
    summary = {"frames": info["frames"], "spots": n, "labelled": labelled, "executor": info["executor"]}
    import pandas as pd
    short = []
    if "labelling" in info:
        lab = pd.DataFrame(info["labelling"])
        summary["labelling"], summary["hints"] = info["labelling"], info["hints"]
        short = [f"{r.segment}: {r.frames - r.frames_identified} of {r.frames} frames not identified"
                 for r in lab.itertuples() if r.frames_identified < r.frames]
    if args.json:
        print(json.dumps(summary, default=_json_default))
    else:
        print(f"{summary['frames']} frames, {n} spots ({labelled} labelled) -> {out}")
        print(pd.DataFrame(info["quality"]).to_string(index=False, float_format=lambda v: f"{v:.1f}"))
        if "labelling" in info:
            print(lab.to_string(index=False))
    for line in short:                 # never silently partial: every unidentified frame is counted
        print(f"rigval detect: warning: {line} (their spots stay unlabelled)", file=sys.stderr)
    for hint in info.get("hints", []):
        print(f"rigval detect: hint: {hint['text']}", file=sys.stderr)
    return EXIT_OK
