"""The ``rigval`` command line: parses, calls the library, prints.

Exit codes: 0 success; 2 usage or input error (a message, no traceback);
1 an unexpected internal error.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import pandas as pd

from . import __version__
from .io.errors import InputError

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT = 0, 1, 2

PAPER_TABLE1 = Path(__file__).resolve().parent / "data" / "paper_table1_repeatability.csv"


def _progress(total: int, desc: str):
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit="frame", disable=not sys.stderr.isatty(), leave=False)


def repeatability_table(poses: pd.DataFrame) -> pd.DataFrame:
    """Sample std (n - 1) of each DOF over converged frames, rotations about world axes (deg)."""
    from .geometry.transforms import mean_pose, pose_difference
    from .io.point_files import frame_to_poses
    ok = poses[poses["status"] == "converged"]
    T = frame_to_poses(ok)
    dev = pose_difference(T, mean_pose(T)[None])
    names = ["rx_deg", "ry_deg", "rz_deg", "x_mm", "y_mm", "z_mm"]
    return pd.DataFrame({"dof": names, "std": dev.std(axis=0, ddof=1), "n": len(ok)})


def _cmd_simulate(args) -> int:
    from .io.session import write_session
    from .simulate.capture import CaptureConfig, simulate_static
    cfg = CaptureConfig(n_frames=args.frames, render_frames=args.render, seed=args.seed,
                        spurious_per_camera=args.spurious, labelled=not args.unlabelled)
    session = simulate_static(cfg=cfg)
    try:
        write_session(args.out, session, overwrite=args.force)
    except FileExistsError as exc:
        print(f"rigval simulate: {exc} (use --force to replace it)", file=sys.stderr)
        return EXIT_INPUT
    print(f"wrote synthetic session {args.out}: {len(session.detections)} detections, "
          f"{len(session.images)} images")
    return EXIT_OK


def _resect_session(session, camera, sigma_px):
    from .estimator.frames import resect_frames
    n = session.detections["frame"].nunique()
    with _progress(n, "resection") as bar:
        return resect_frames(session.rig, session.control_field, session.detections, sigma_px=sigma_px,
                             camera=camera, progress=bar.update)


def _cmd_resect(args) -> int:
    from .io.point_files import write_poses
    from .io.session import read_session
    session = read_session(args.session, load_images=False)
    if session.detections is None:
        raise InputError(args.session, "the session has no detections file", expected="detections.csv")
    if session.detections["led_id"].isna().all() if "led_id" in session.detections else True:
        raise InputError(Path(args.session) / "detections.csv", "no labelled detections", field="led_id",
                         expected="LED ids on the spots (tracking of unlabelled spots comes with the tracker)")
    if args.camera is not None:
        session.rig.index(args.camera)
    poses = _resect_session(session, args.camera, args.sigma_px)
    if args.out:
        try:
            write_poses(args.out, poses, overwrite=args.force)
        except FileExistsError as exc:
            print(f"rigval resect: {exc} (use --force to replace it)", file=sys.stderr)
            return EXIT_INPUT
    table = repeatability_table(poses)
    if args.json:
        print(json.dumps({"frames": int(len(poses)),
                          "converged": int((poses['status'] == 'converged').sum()),
                          "std": dict(zip(table["dof"], table["std"].round(6)))}))
    else:
        print(f"{len(poses)} frames, {(poses['status'] == 'converged').sum()} converged")
        print(table.to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    return EXIT_OK


def _cmd_demo(args) -> int:
    """Simulate the default static scenario, resect it, compare with the paper's Table 1."""
    from .io.session import read_session, write_session
    from .simulate.capture import CaptureConfig, simulate_static
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="rigval-demo-")) / "session"
    session = simulate_static(cfg=CaptureConfig(n_frames=args.frames, render_frames=1))
    try:
        write_session(out, session, overwrite=args.force)
    except FileExistsError as exc:
        print(f"rigval demo: {exc} (use --force to replace it)", file=sys.stderr)
        return EXIT_INPUT
    session = read_session(out, load_images=False)
    rows = []
    rig_table = repeatability_table(_resect_session(session, None, None))
    paper = pd.read_csv(PAPER_TABLE1)
    for cam in [None] + session.rig.names[:1]:
        t = rig_table if cam is None else repeatability_table(_resect_session(session, cam, None))
        rows.append(t.assign(mode="rig" if cam is None else f"single camera {cam}"))
    table = pd.concat(rows)
    wide = table.pivot(index="dof", columns="mode", values="std").reindex(rig_table["dof"])
    wide["paper rig"] = paper.set_index("dof")["multi_camera_rig"].reindex(wide.index).to_numpy()
    wide["paper single camera"] = paper.set_index("dof")["single_camera"].reindex(wide.index).to_numpy()
    print(f"synthetic session: {out}")
    print(f"static repeatability, sample std over {int(rig_table['n'].iloc[0])} frames "
          "(deg for rotations about world axes, mm for positions)")
    print(wide.to_string(float_format=lambda v: f"{v:.4f}"))
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rigval",
        description="Accuracy validation of multi-camera 6-DOF measurement rigs "
                    "(Niu et al., Sensors 2019): synthetic captures, space resection, repeatability.",
        epilog="Exit codes: 0 success, 2 usage or input error, 1 internal error. "
               "Example: rigval simulate out/session && rigval resect out/session")
    p.add_argument("--version", action="version", version=f"rigval {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("simulate", help="write a synthetic static session folder",
                       description="Write a synthetic static capture of the default scenario "
                                   "(4 cameras, LEDs on walls and ceiling) as a session folder.",
                       epilog="Example: rigval simulate out/static --frames 200 --render 1")
    s.add_argument("out", help="session folder to create")
    s.add_argument("--frames", type=int, default=100, help="repeated frames (default 100)")
    s.add_argument("--render", type=int, default=0, help="render images for the first N frames (default 0)")
    s.add_argument("--spurious", type=float, default=0.0, help="mean false spots per camera and frame")
    s.add_argument("--unlabelled", action="store_true", help="write detections without LED ids")
    s.add_argument("--seed", type=int, default=2019, help="random seed (default 2019)")
    s.add_argument("--force", action="store_true", help="replace an existing folder")
    s.set_defaults(func=_cmd_simulate)

    r = sub.add_parser("resect", help="solve the rig pose of every frame of a session",
                       description="Multi-camera space resection of each frame of a session's labelled "
                                   "detections; prints the per-DOF sample standard deviation.",
                       epilog="Example: rigval resect out/static --out poses.csv")
    r.add_argument("session", help="session folder")
    r.add_argument("--camera", help="use one camera only (single-camera mode)")
    r.add_argument("--sigma-px", type=float, default=None,
                   help="a-priori image sigma in px (default: unit weights, a-posteriori covariance)")
    r.add_argument("--out", help="write the poses as CSV")
    r.add_argument("--force", action="store_true", help="replace an existing output file")
    r.add_argument("--json", action="store_true", help="print a JSON summary")
    r.set_defaults(func=_cmd_resect)

    d = sub.add_parser("demo", help="simulate the default scenario and resect it (the main job for now)",
                       description="Simulate the default static scenario, resect every frame with the "
                                   "whole rig and with one camera, and compare the repeatability with "
                                   "the paper's Table 1.",
                       epilog="Example: rigval demo --frames 200")
    d.add_argument("--out", help="session folder to write (default: a new temporary folder)")
    d.add_argument("--frames", type=int, default=200, help="repeated frames (default 200)")
    d.add_argument("--force", action="store_true", help="replace an existing folder")
    d.set_defaults(func=_cmd_demo)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except InputError as exc:
        print(f"rigval: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except KeyError as exc:
        print(f"rigval: error: {exc.args[0]}", file=sys.stderr)
        return EXIT_INPUT


if __name__ == "__main__":
    sys.exit(main())
