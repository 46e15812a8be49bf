"""``rigval map``: predict what a layout can measure over the work volume (CSV, HTML, PDF)."""

from __future__ import annotations

import json
from pathlib import Path

from ..io.errors import InputError
from .common import COUNT, EXIT_INPUT, EXIT_OK, POSITIVE, output_args, progress, refuse_existing


def add_parser(sub) -> None:
    mp = sub.add_parser("map", help="predict what a layout can measure over the work volume (CSV, HTML, PDF)",
                        description="Before measuring: at every rig pose of a grid over the work volume (positions, "
                                    "and turns about the vertical at each), the LEDs each camera sees, the pose's "
                                    "standard uncertainty (first order, the worst rotation and worst position DOF, "
                                    "from image noise, the control field's survey sigma and each camera's stated "
                                    "calibration covariance, the error simulation's defaults where the rig file "
                                    "states none) and whether the rig can be identified there without a prior. "
                                    "Writes map_poses.csv, map_positions.csv, sources.csv and heat maps of the "
                                    "volume in map.html and map.pdf: where to add LEDs, where to put stations.",
                        epilog="Example: rigval map --rig rig.yaml --field control_field.csv --volume -2500 -2000 1000 "
                               "2500 2000 3000 --orientations 8 --out map")
    mp.add_argument("--rig", required=True, help="the rig file")
    mp.add_argument("--field", required=True, help="the control field (control_field.csv)")
    mp.add_argument("--volume", type=float, nargs=6, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"),
                    help="the box of rig positions, mm, world frame (default: the middle half of the field's "
                         "bounding box along each axis)")
    mp.add_argument("--grid", type=COUNT, nargs=3, default=[20, 20, 5], metavar=("NX", "NY", "NZ"),
                    help="grid points along x, y and z (default 20 20 5)")
    mp.add_argument("--orientations", type=COUNT, default=8, help="turns about the vertical at each position (8)")
    mp.add_argument("--rotation-deg", type=float, nargs=3, default=[0.0, 0.0, 0.0], metavar=("RX", "RY", "RZ"),
                    help="the rig's orientation at yaw 0, a rotation vector in deg from the world's axes (0 0 0)")
    mp.add_argument("--pixel-sigma-px", type=POSITIVE,
                    help="the spot-centre noise, px (default: the error simulation's pixel_sigma_px, named assumed)")
    mp.add_argument("--max-range-mm", type=POSITIVE, default=15000.0,
                    help="farthest a camera sees an LED, mm (15000)")
    mp.add_argument("--out", required=True, help="the folder to write")
    mp.add_argument("--workers", type=COUNT, help="worker processes (default: the machine's cores)")
    output_args(mp, "replace an existing folder")
    mp.set_defaults(func=run)


def run(args) -> int:
    """Predict what the layout can measure over a grid of the work volume; write CSV, HTML and PDF."""
    import numpy as np
    from ..io.dates import now_utc
    from ..io.point_files import read_control_field
    from ..io.rig_file import read_rig
    from ..geometry.transforms import rotvec_to_matrix
    from ..metrology.error_sources import STATED, error_sources
    from ..metrology.work_volume import WorkVolume, central_volume, map_work_volume
    from ..parallel import executor
    from ..protocols import prediction_defaults
    from ..protocols.acceptance import load_plan
    from ..report.work_volume_report import map_summary, write_map
    out = Path(args.out)
    if not args.force and refuse_existing("map", out):
        return EXIT_INPUT
    rig, field = read_rig(args.rig), read_control_field(args.field)
    if args.volume:
        lo, hi = args.volume[:3], args.volume[3:]
        if any(h < l for l, h in zip(lo, hi)):
            raise InputError("--volume", f"the upper corner {hi} is below the lower corner {lo} on some axis",
                             field="--volume", expected="X0 Y0 Z0 X1 Y1 Z1 (mm, world frame) with X0 <= X1, Y0 <= Y1, "
                                                        "Z0 <= Z1")
        volume = WorkVolume(tuple(lo), tuple(hi), tuple(args.grid))
    else:
        volume = central_volume(field.xyz, tuple(args.grid))
    params = prediction_defaults()                  # the sizes of the sources where the lab states nothing
    if args.pixel_sigma_px is not None:
        params["pixel_sigma_px"] = args.pixel_sigma_px
    sources = error_sources(rig, params, np.zeros(len(field), int), control_sigma_mm=field.sigma,
                            files={"rig": Path(args.rig).name, "field": Path(args.field).name,
                                   "detections": "no detections (a plan)"})
    if args.pixel_sigma_px is not None:
        sources.statements.loc[sources.statements["source"] == "image noise", ["basis", "provenance"]] = \
            [STATED, f"stated: --pixel-sigma-px {args.pixel_sigma_px:g} px on the command line"]
    n_poses = int(np.prod(volume.shape)) * args.orientations
    with executor(args.workers) as (ex, _), progress(n_poses, "poses") as bar:
        result = map_work_volume(rig, field, volume, sources, args.orientations,
                                 R_world_rig0=rotvec_to_matrix(np.radians(args.rotation_deg)),
                                 normals=field.normals, max_range_mm=args.max_range_mm, executor=ex,
                                 progress=bar.update)
    inputs = {"Rig file": f"{Path(args.rig).name} ({rig.n_cameras} cameras: {', '.join(rig.names)})",
              "Control field": f"{Path(args.field).name} ({len(field)} LEDs)",
              "Seen": f"in front of a camera, inside its image by 4 px, within {args.max_range_mm:g} mm; " + (
                  "facing the camera (the field file's emission directions, within 90 deg)" if field.normals is not None
                  else "LED emission directions not known (every LED facing any way counts)"),
              "Rig at yaw 0": f"rotation vector {list(args.rotation_deg)} deg from the world's axes"}
    write_map(out, result, rig=rig, field=field, inputs=inputs, issued=now_utc().isoformat(),
              laboratory=load_plan().laboratory, overwrite=args.force)
    summary = {**map_summary(result), "folder": str(out)}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"map of {summary['poses']} poses ({summary['positions']} positions x {summary['orientations']} "
              f"orientations): {summary['determined']} determined, {summary['identifiable']} identifiable without "
              f"a prior; LEDs seen {summary['leds_min']} to {summary['leds_max']}")
        if summary["std_position_mm"]:
            print(f"  worst-DOF std: position {summary['std_position_mm'][0]:.3g} to {summary['std_position_mm'][1]:.3g}"
                  f" mm, rotation {summary['std_rotation_deg'][0]:.3g} to {summary['std_rotation_deg'][1]:.3g} deg")
        print(f"  {out / 'map.html'}, {out / 'map.pdf'}, {out / 'map_poses.csv'}")
    return EXIT_OK
