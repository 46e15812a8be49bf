"""``rigval recalibrate``: recalibrate the cameras that moved and write a new rig file."""

from __future__ import annotations

from pathlib import Path

from .. import __version__
from ..io.errors import InputError
from .common import (EXIT_INPUT, EXIT_OK, history_args, number_type, open_history, open_session, output_args,
                     refuse_existing, session_args)


def add_parser(sub) -> None:
    rc = sub.add_parser("recalibrate", help="recalibrate the cameras that moved and write a new rig file",
                        description="From a capture of the control field at still stations (session.yaml stations), "
                                    "find the cameras whose extrinsics are not consistent with the rig file (the "
                                    "camera check) or take those named with --free, adjust their extrinsics with "
                                    "the station poses while the other cameras hold the rig frame, and write a new "
                                    "rig file: a new calibration_id, its parent, the method, the date and the "
                                    "covariance of each recalibrated parameter, with a calibration report (parameter "
                                    "changes with U, residuals per camera, correlations above 0.9). Intrinsics on "
                                    "request (--intrinsics, --distortion); the control field's coordinates are "
                                    "observations with their sigmas; spot centres failing their test are removed. "
                                    "A capture that does not determine a parameter is refused, naming it.",
                        epilog="Example: rigval recalibrate captures/2027-03/stations --out rig-2027-03.yaml; then "
                               "judge it on a capture it was not computed from")
    rc.add_argument("session", nargs="+", help="session folder(s) with still stations (one rig calibration and "
                                                "control field)")
    rc.add_argument("--out", required=True, help="the new rig file")
    rc.add_argument("--report", help="the calibration report, HTML (default: beside --out, <name>-report.html)")
    rc.add_argument("--pdf", help="the calibration report as PDF/A too")
    rc.add_argument("--free", action="append", metavar="CAMERA", help="recalibrate this camera's extrinsics "
                                                                       "(repeatable; default: the cameras the check "
                                                                       "finds moved and, unless --intrinsics is "
                                                                       "given, the lenses it finds changed)")
    rc.add_argument("--intrinsics", action="append", metavar="CAMERA",
                    help="recalibrate this camera's focal lengths and principal point too (repeatable)")
    rc.add_argument("--distortion", action="append", metavar="CAMERA",
                    help="recalibrate this camera's first four distortion coefficients too (k1, k2, p1, p2; a fisheye lens's k1..k4) (repeatable)")
    rc.add_argument("--field", choices=("observed", "surveyed"), default="observed",
                    help="observed (default): the control points' coordinates are observations with the survey's "
                         "stated sigmas, adjusted with the rig; surveyed: taken as exact")
    rc.add_argument("--alpha", type=number_type(float, 1e-9, 0.5), default=0.01,
                    help="family-wise false-alarm probability of the camera check (default 0.01)")
    rc.add_argument("--outlier-alpha", type=number_type(float, 1e-12, 0.5), default=1e-3,
                    help="false-alarm probability of each spot centre's outlier test (default 0.001)")
    rc.add_argument("--id", help="the new calibration_id (default: the old one with -R<date>)")
    rc.add_argument("--date", help="date of the recalibration's capture, recorded in the history (ISO date or "
                                   "date-time, UTC unless an offset is given; not in the future), default now")
    rc.add_argument("--operator", help="operator name")
    rc.add_argument("--no-history", action="store_true", help="do not record the recalibration in the history")
    history_args(rc)
    output_args(rc, "replace an existing rig file and report", None)
    session_args(rc)
    rc.set_defaults(func=run)


def run(args) -> int:
    """Recalibrate the cameras that moved (or those named, and intrinsics on request) from captures of the
    control field at still stations, holding the others (they define the rig frame); write a new rig file
    and its calibration report."""
    from ..io.dates import now_utc, parse_when
    from ..io.errors import atomic_write
    from ..io.rig_file import write_rig
    from ..metrology.recalibration import (RecalibrationRefused, intrinsic_groups, merged_stations, method_text,
                                           recalibrate, station_captures)
    from ..protocols.result import session_provenance
    from ..report.calibration import calibration_html
    out = Path(args.out)
    report = Path(args.report) if args.report else out.with_name(out.stem + "-report.html")
    pdf = Path(args.pdf) if args.pdf else None
    if not args.force and refuse_existing("recalibrate", out, report, pdf):
        return EXIT_INPUT
    when = (parse_when(args.date, "--date", latest=now_utc()) if args.date else now_utc()).isoformat()
    history = None if args.no_history else open_history(args)    # checked before the work
    read = [(folder, open_session(folder, args)) for folder in args.session]
    captures = station_captures(read)
    inputs, synthetic = {}, False
    for (name, _, _), (_, session) in zip(captures, read):
        described = session_provenance(session)
        inputs.update({f"{name}/{f}": h for f, h in described.get("files_sha256", {}).items()})
        synthetic = synthetic or described["synthetic"]
    session, where = read[0][1], Path(read[0][0]) / "session.yaml"
    rig = session.rig
    detections, stations = merged_stations(captures)
    date = now_utc().date().isoformat()
    new_id = args.id or f"{rig.calibration_id or 'calibration'}-R{date.replace('-', '')}"
    names = [c[0] for c in captures]
    method = method_text(__version__, len(stations), names, field_observed=args.field == "observed",
                         outlier_alpha=args.outlier_alpha)
    try:
        recal = recalibrate(rig, session.control_field, detections, stations, free=args.free,
                            intrinsics=intrinsic_groups(args.intrinsics or (), args.distortion or ()),
                            field_observed=args.field == "observed", alpha=args.alpha,
                            outlier_alpha=args.outlier_alpha, calibration_id=new_id, method=method, date=date)
    except RecalibrationRefused as exc:      # an option the rig does not allow, or what the capture lacks
        option = {"free": "--free", "intrinsics": "--intrinsics/--distortion"}.get(exc.parameter)
        if option:
            raise InputError(option, str(exc), expected=exc.expected) from None
        raise InputError(where, str(exc), field=exc.parameter, expected=exc.expected) from None
    if recal is None:
        print(f"every camera of rig {rig.serial or '(no serial)'} is consistent with calibration "
              f"{rig.calibration_id!r}: nothing to recalibrate, no rig file written")
        return EXIT_OK
    html = calibration_html(recal, sessions=names, issued=now_utc().strftime("%Y-%m-%d %H:%M UTC"),
                            field_observed=args.field == "observed", outlier_alpha=args.outlier_alpha)
    if pdf is not None:                     # rendered first: a failure leaves nothing written
        from ..report.render import render_pdf
        document = render_pdf(html)
    with atomic_write(report, overwrite=args.force, encoding="utf-8") as fh:
        fh.write(html)
    if pdf is not None:
        with atomic_write(pdf, "wb", overwrite=args.force) as fh:
            fh.write(document)
    write_rig(out, recal.rig, overwrite=args.force)
    for c in recal.free:
        rows = recal.parameters[recal.parameters["camera"] == c]
        rot, shift = rows[rows["unit"] == "deg"], rows[rows["unit"] == "mm"]
        print(f"{c}: turned {float((rot['change'] ** 2).sum()) ** 0.5:.3g} deg, moved "
              f"{float((shift['change'] ** 2).sum()) ** 0.5:.3g} mm (U {rot['U'].max():.2g} deg, {shift['U'].max():.2g} mm)")
    for c in recal.intrinsics:
        rows = recal.parameters[(recal.parameters["camera"] == c) & (recal.parameters["unit"] == "px")]
        print(f"{c}: " + ", ".join(f"{r.parameter} {r.adjusted:.2f} px (change {r.change:+.2f}, U {r.U:.2g})"
                                   for r in rows.itertuples()))
    removed = int(recal.adjustment.outliers.sum())
    if removed:
        print(f"{removed} spot centre(s) removed by data snooping (see the report's residuals)")
    print(f"rig calibration {new_id} (parent {rig.calibration_id!r}) written: {out}")
    print(f"calibration report: {report}" + (f", {pdf}" if pdf is not None else ""))
    if history is not None:
        from ..history.record import record_calibration
        run_id = record_calibration(history, recal, run_date=when, rig_file=out, inputs=inputs,
                                    operator=args.operator or "", report_path=report,
                                    data_kind="synthetic" if synthetic else "captured")
        print(f"recorded as run {run_id} in {history.path} (a calibration event of rig {rig.serial or '(no serial)'})")
    return EXIT_OK
