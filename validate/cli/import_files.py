"""``rigval import``: make the suite's files of other tools' files (a rig of their calibrations)."""

from __future__ import annotations

import argparse

from .common import COUNT, EXIT_OK, POSITIVE, output_args


def add_parser(sub) -> None:
    im = sub.add_parser("import", help="make the suite's files of other tools' files (a rig of their calibrations)",
                        description="Read files other tools write and write the suite's own format.")
    imsub = im.add_subparsers(dest="what", required=True, metavar="WHAT")
    ir = imsub.add_parser(
        "rig", help="a rig file of Kalibr, ROS, EuRoC, MC-Calib or OpenCV calibrations",
        description="Read one or more calibration files as their tools write them (the format recognised from the "
                    "content): a Kalibr camchain or camchain-imucam (pinhole-radtan, pinhole-equi), a ROS camera_info "
                    "YAML, EuRoC/ASL sensor.yaml files (one per camera), an MC-Calib calibrated_cameras_data.yml, an "
                    "OpenCV FileStorage calibration (YAML, XML or JSON; stereo_calib's intrinsics.yml with its "
                    "extrinsics.yml). Prints what it read and what it did not use, and writes a rig file that "
                    "records its sources (file, format, SHA-256). Every number is the file's (metres become mm).",
        epilog="Example: rigval import rig camchain.yaml --out rig.yaml --serial RIG-7")
    ir.add_argument("files", nargs="+", metavar="FILE", help="calibration files, in camera order")
    ir.add_argument("--out", required=True, help="the rig file to write")
    ir.add_argument("--format", choices=["kalibr", "ros", "euroc", "mc-calib", "opencv"],
                    help="the files' format (default: recognised from their content)")
    ir.add_argument("--image-size", type=COUNT, nargs=2, metavar=("W", "H"),
                    help="image width and height in px, for a file that gives none (stereo_calib)")
    ir.add_argument("--unit", choices=["mm", "m"],
                    help="the unit of a stereo calibration's T, or of MC-Calib's poses (default m)")
    ir.add_argument("--serial", help="the rig's serial number")
    output_args(ir, "replace an existing rig file", None)
    ir.set_defaults(func=run_rig)
    ip = imsub.add_parser(
        "poses", help="a pose stream of Motive, Vicon, TUM, EuRoC or KITTI in the suite's pose CSV",
        description="Read a pose stream as its tool writes it, check it (times strictly increasing and in seconds, "
                    "positions in mm, unit quaternions) and write the suite's pose CSV for a person to inspect. "
                    "A session names the export itself in session.yaml's references; this shows what it reads.",
        epilog="Example: rigval import poses take_007.csv --format motive --body Probe --out probe_poses.csv")
    ip.add_argument("file", metavar="FILE")
    ip.add_argument("--format", required=True, choices=["rigval", "motive", "vicon", "tum", "euroc", "kitti"])
    ip.add_argument("--out", required=True, help="the pose CSV to write")
    ip.add_argument("--body", help="the rigid body or object (Motive, Vicon)")
    ip.add_argument("--rate-hz", type=POSITIVE, help="the stream's rate (KITTI has no times)")
    ip.add_argument("--times", help="a file of one time (s) per pose (KITTI)")
    ip.add_argument("--euler", help="a Vicon export's rotation convention: helical, or a sequence such as xyz or XYZ")
    ip.add_argument("--unit", choices=["mm", "m", "cm", "in"], help="the positions' unit where the file states none")
    output_args(ip, "replace an existing output file", None)
    ip.set_defaults(func=run_stream)
    ipt = imsub.add_parser(
        "points", help="laser-tracker points (any delimited text, Spatial Analyzer) in the suite's CSV",
        description="Read a tracker's point file as its software writes it and write the suite's reference CSV "
                    "(station, x_mm, y_mm, z_mm).",
        epilog="Example: rigval import points stations.txt --format points --columns name,x,y,z --delimiter ';' "
               "--out laser_tracker.csv")
    ipt.add_argument("file", metavar="FILE")
    ipt.add_argument("--format", required=True, choices=["rigval", "points", "spatial-analyzer"])
    ipt.add_argument("--out", required=True, help="the reference CSV to write")
    ipt.add_argument("--columns", help="the columns by position, e.g. name,x,y,z (- skips one; default name,x,y,z)")
    ipt.add_argument("--delimiter", help="the delimiter (default: found from the first line)")
    ipt.add_argument("--header", action=argparse.BooleanOptionalAction, default=None,
                     help="the file has (or has no) header line (default: found)")
    ipt.add_argument("--unit", choices=["mm", "m", "in"], help="the coordinates' unit (default mm)")
    output_args(ipt, "replace an existing output file", None)
    ipt.set_defaults(func=run_stream)


def run_rig(args) -> int:
    """Write a rig file of other tools' calibration files (``rigval import rig``)."""
    from ..io.calibration_rig import describe, rig_from_calibrations
    from ..io.calibrations import read_calibration
    from ..io.rig_file import write_rig
    reads = [read_calibration(f, args.format, args.image_size, args.unit) for f in args.files]
    rig = rig_from_calibrations(reads, serial=args.serial or "")
    write_rig(args.out, rig, overwrite=args.force)            # nothing is written before every file was read
    for line in describe(rig, reads):
        print(line)
    print(f"wrote {args.out}: {rig.n_cameras} camera(s), rig frame {rig.names[0]}'s")
    return EXIT_OK


def run_stream(args) -> int:
    """Write the suite's CSV of another tool's pose stream or tracker points (``rigval import poses``,
    ``rigval import points``)."""
    from ..io.point_files import write_poses
    from ..io.reference_files import write_reference_points
    if args.what == "poses":
        from ..io.pose_streams import read_pose_stream
        df, notes = read_pose_stream(args.file, args.format, body=args.body, rate_hz=args.rate_hz, times=args.times,
                                     euler=args.euler, unit=args.unit)
        write_poses(args.out, df, overwrite=args.force)
        what = f"{len(df)} poses, {df['time_s'].iloc[0]:.6f} to {df['time_s'].iloc[-1]:.6f} s"
    else:
        from ..io.point_exports import parse_columns, read_point_export
        df, notes = read_point_export(args.file, args.format, columns=parse_columns(args.columns) if args.columns
                                      else None, delimiter=args.delimiter, header=args.header, unit=args.unit or "mm")
        write_reference_points(args.out, df, overwrite=args.force)
        what = f"{len(df)} points"
    for line in notes:
        print(f"  {line}")
    print(f"wrote {args.out}: {what}, in the suite's format")
    return EXIT_OK
