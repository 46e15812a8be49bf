"""``rigval resect``: solve the rig pose of every frame of a session."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..io.errors import InputError
from .common import (EXIT_INPUT, EXIT_OK, POSITIVE, loss_arg, open_session, output_args, progress, refuse_existing,
                     session_args)


def _resect_session(session, camera, sigma_px, loss):
    from ..estimator.pose.frames import resect_frames
    n = session.detections["frame"].nunique()
    with progress(n, "resection") as bar:
        return resect_frames(session.rig, session.control_field, session.detections, sigma_px=sigma_px,
                             camera=camera, progress=bar.update, loss=loss)


def add_parser(sub) -> None:
    r = sub.add_parser("resect", help="solve the rig pose of every frame of a session",
                       description="Multi-camera space resection of each frame of a session's labelled "
                                   "detections; prints the per-DOF sample standard deviation.",
                       epilog="Example: rigval resect out/static --out poses.csv")
    r.add_argument("session", help="session folder")
    r.add_argument("--camera", help="use one camera only (single-camera mode)")
    r.add_argument("--sigma-px", type=POSITIVE, default=None,
                   help="a-priori image sigma in px (default: unit weights, a-posteriori covariance); "
                        "given, each frame's variance factor is tested against it")
    loss_arg(r)
    r.add_argument("--out", help="write the poses as CSV")
    output_args(r, "replace an existing output file")
    session_args(r)
    r.set_defaults(func=run)


def run(args) -> int:
    """Solve the rig pose of every frame of a session (``rigval resect``)."""
    from ..estimator.statuses import ResectionStatus
    from ..io.point_files import write_poses
    session = open_session(args.session, args)
    if session.detections["led_id"].isna().all() if "led_id" in session.detections else True:
        raise InputError(Path(args.session) / "detections.csv", "no labelled detections", field="led_id",
                         expected="LED ids on the spots ('rigval detect SESSION --label --force' labels spots "
                                  "by tracking them)")
    if args.camera is not None:
        if args.camera not in session.rig.names:
            raise InputError("--camera", f"no camera named {args.camera!r}", expected=f"one of {session.rig.names}")
        if not (session.detections["led_id"].notna() & (session.detections["camera"] == args.camera)).any():
            raise InputError("--camera", f"camera {args.camera!r} has no labelled detections in this session",
                             expected="a camera that saw LEDs")
    if args.out and not args.force and refuse_existing("resect", args.out):
        return EXIT_INPUT
    poses = _resect_session(session, args.camera, args.sigma_px, args.loss)
    det = session.detections if args.camera is None else \
        session.detections[session.detections["camera"] == args.camera]
    unlabelled = int(det["frame"].nunique() - det.dropna(subset=["led_id"])["frame"].nunique())
    if args.out:
        write_poses(args.out, poses, overwrite=args.force)
    from ..metrology.statistics import repeatability_table
    table = repeatability_table(poses)
    if args.json:
        print(json.dumps({"frames": int(len(poses)), "frames_without_labels": unlabelled,
                          "converged": int((poses["status"] == ResectionStatus.CONVERGED).sum()),
                          "outliers": int(poses["n_outliers"].sum()), "dropped": int(poses["n_dropped"].sum()),
                          "std": dict(zip(table["dof"], table["std"].round(6)))}))
    else:
        others = poses.loc[poses["status"] != ResectionStatus.CONVERGED, "status"].value_counts()
        print(f"{len(poses)} frames, {(poses['status'] == ResectionStatus.CONVERGED).sum()} converged"
              + "".join(f", {n} {status}" for status, n in others.items())
              + f"; {poses['n_outliers'].sum()} observations removed as outliers, {poses['n_dropped'].sum()} "
                "not usable")
        print(table.to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    if unlabelled:
        print(f"rigval resect: warning: {unlabelled} frames with spots but no labelled spot were not resected "
              "(not identified: see 'rigval detect --label')", file=sys.stderr)
    return EXIT_OK
