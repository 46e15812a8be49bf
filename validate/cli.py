"""The ``rigval`` command line: parses, calls the library, prints.

Exit codes: 0 success (for protocol runs: every criterion conforms); 1 a criterion does
not conform; 2 usage or input error (a message naming the file and field, no traceback);
3 inconclusive (no non-conformity, but not every criterion could be shown to conform);
4 an unexpected internal error (with its traceback, for a bug report).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from . import __version__
from .io.errors import InputError

EXIT_OK, EXIT_FAILED, EXIT_INPUT, EXIT_INCONCLUSIVE, EXIT_INTERNAL = 0, 1, 2, 3, 4



def _number(kind, low, high=None, low_open=False, high_open=False):
    """An argparse type: a finite ``kind`` within [low, high] (open ends where said), named in the error."""
    def parse(text):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a{'n integer' if kind is int else ' number'}") from None
        ok = math.isfinite(v) and (v > low if low_open else v >= low) and \
            (high is None or (v < high if high_open else v <= high))
        if not ok:
            span = f"{'>' if low_open else '>='} {low:g}" + (f" and {'<' if high_open else '<='} {high:g}"
                                                              if high is not None else "")
            raise argparse.ArgumentTypeError(f"{text} is out of range; expected a number {span}")
        return v
    return parse


POSITIVE = _number(float, 0, low_open=True)
NON_NEGATIVE = _number(float, 0)
COUNT = _number(int, 1)
NON_NEGATIVE_INT = _number(int, 0)
RATIO = _number(float, 0, 1, low_open=True)


def _sigma_pair(text: str) -> tuple:
    try:
        pair = tuple(float(x) for x in text.split(","))
    except ValueError:
        pair = ()
    if len(pair) != 2 or not all(0.3 <= x <= 50.0 for x in pair):
        raise argparse.ArgumentTypeError(f"{text!r}: expected two sigmas in px, 0.3 to 50, as RADIAL,TANGENTIAL "
                                         "(e.g. 2.0,1.6)")
    return pair


def _hand(text: str) -> dict:
    camera, _, rest = text.partition(":")
    try:
        first, frames = (int(x) for x in rest.split(":"))
        if not camera or first < 0 or frames < 1:
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected CAMERA:FIRST:FRAMES, a camera name (or 'all'), the "
                                         "first frame >= 0 and a count >= 1 (e.g. cam0:10:5)") from None
    return {"camera": camera, "first_frame": first, "n_frames": frames}


def _progress(total: int, desc: str):
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit="frame", disable=not sys.stderr.isatty(), leave=False)


def _cmd_simulate(args) -> int:
    from .io.session import write_session
    from .simulate.capture import CaptureConfig, simulate_static
    from .simulate.capture import simulate_motion
    from .simulate.motion import make_motion
    from .simulate.scene import SceneConfig, default_pose, make_scene
    from .simulate.render import RenderConfig
    cfg = CaptureConfig(n_frames=args.frames, render_frames=args.render, seed=args.seed, frame_rate_hz=args.rate,
                        spurious_per_camera=args.spurious, labelled=not args.unlabelled,
                        dead_leds=list(args.dead_led or []), occlusions=list(args.hand or []))
    render = RenderConfig(**({"background_gradient_dn": args.background_gradient_dn}
                             if args.background_gradient_dn is not None else {}),
                          **({"ghost_fraction": args.ghosts} if args.ghosts is not None else {}),
                          hot_pixels=args.hot_pixels,
                          **(dict(zip(("corner_sigma_radial_px", "corner_sigma_tangential_px"), args.corner_psf))
                             if args.corner_psf else {}))
    scene = make_scene(SceneConfig())
    cameras, leds = [c.name for c in scene.rig.cameras], set(scene.control_field.ids.astype(str))
    unknown = [f"--hand {h['camera']}" for h in cfg.occlusions if h["camera"] not in cameras + ["all"]] + \
        [f"--dead-led {led}" for led in cfg.dead_leds if led not in leds]
    if unknown:
        print(f"rigval simulate: {', '.join(unknown)} names nothing of the scenario; expected a camera of "
              f"{', '.join(cameras)} (or 'all') and an LED of its field ({min(leds)} to {max(leds)})", file=sys.stderr)
        return EXIT_INPUT
    if args.motion == "static":
        session = simulate_static(scene, cfg=cfg, render=render)
    else:
        params = {"omega_deg_s": args.omega} if args.motion == "rotary_table" else {}
        session = simulate_motion(make_motion(args.motion, default_pose(), **params), args.frames / args.rate,
                                  scene, cfg=cfg, render=render)
    if args.unlabelled:                     # a coarse prior pose, as an operator would give it
        import numpy as np
        from .geometry.transforms import matrix_to_quaternion, perturb_pose
        T = perturb_pose(default_pose(), np.r_[np.radians([1.0, -1.0, 2.0]), [40.0, -30.0, 20.0]])
        q = matrix_to_quaternion(T[:3, :3])
        session.metadata["prior_pose"] = {"x_mm": float(T[0, 3]), "y_mm": float(T[1, 3]), "z_mm": float(T[2, 3]),
                                          "qx": float(q[0]), "qy": float(q[1]), "qz": float(q[2]),
                                          "qw": float(q[3]), "tolerance_mm": 100.0, "tolerance_deg": 5.0}
    try:
        write_session(args.out, session, overwrite=args.force)
    except FileExistsError as exc:
        print(f"rigval simulate: {exc} (use --force to replace it)", file=sys.stderr)
        return EXIT_INPUT
    print(f"wrote synthetic session {args.out}: {len(session.detections)} detections, "
          f"{len(session.images)} images")
    return EXIT_OK


def _session_args(parser, source: bool = True):
    """Options of commands that read a session: which data to trust, and where image work runs."""
    if source:
        parser.add_argument("--source", choices=("auto", "detections", "images"), default="auto",
                            help="auto (default): the detection file when there is one, else the images; "
                                 "images: extract the spots from the images even when a detection file exists")
    parser.add_argument("--workers", type=_number(int, 1), default=None,
                        help="local processes for image work and Monte Carlo trials (default: one per core; 1: in "
                             "this process)")
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                        help="run image work on a Dask cluster (see README, 'Image sessions, parallel and "
                             "distributed')")
    parser.add_argument("--bit-depth", type=_number(int, 1, 16), default=None,
                        help="significant bits of the camera data (12-bit data in 16-bit files: 12); sets the "
                             "saturation level")
    parser.add_argument("--gain", type=POSITIVE, default=None, help="sensor gain, e-/DN (weights of the spot fit)")
    parser.add_argument("--read-noise", type=POSITIVE, default=None, help="read noise, DN (default: measured)")


def _spot_config(args):
    from .estimator.spots import SpotConfig
    return SpotConfig(bit_depth=getattr(args, "bit_depth", None), gain_e_per_dn=getattr(args, "gain", None),
                      read_noise_dn=getattr(args, "read_noise", None))


def _open_session(path, args, label: bool = True, stream: bool = False):
    """Read a session for a command. Without a detection file (or with ``--source images``) its spots
    come from its images (labelled by tracking when ``label``, station by station); with ``stream``
    nothing is extracted or read in full here: the command streams the detection file or the images."""
    from .estimator.detection import session_detections
    from .io.session import read_session
    session = read_session(path, load_images=False, load_detections=not stream)
    source = getattr(args, "source", "auto")
    has_file = "detections" in session.files_read
    if source == "detections" and not has_file:
        raise InputError(path, "the session has no detections file", expected="detections.csv (or --source images)")
    if source == "images" or not has_file:
        if session.image_sequence is None:
            raise InputError(path, "the session has no images", expected="images/ and frames.csv")
        session.detections = None
        session.files_read.pop("detections", None)
        if not stream:
            with _progress(len(session.image_sequence), "spots") as bar:
                session_detections(session, label=label, cfg=_spot_config(args),
                                   workers=getattr(args, "workers", None), scheduler=getattr(args, "scheduler", None),
                                   progress=bar.update)
    return session


def _loss_arg(parser):
    from .estimator.losses import LOSS_CHOICES
    parser.add_argument("--loss", choices=LOSS_CHOICES, default=LOSS_CHOICES[0],
                        help="robust (default): least squares with data snooping; every observation is tested, "
                             "outliers are removed and counted (n_outliers). linear, huber, cauchy: one fit with "
                             "that loss; outliers are only marked")


def _resect_session(session, camera, sigma_px, loss):
    from .estimator.frames import resect_frames
    n = session.detections["frame"].nunique()
    with _progress(n, "resection") as bar:
        return resect_frames(session.rig, session.control_field, session.detections, sigma_px=sigma_px,
                             camera=camera, progress=bar.update, loss=loss)


def _cmd_detect(args) -> int:
    from .estimator.detection import session_detections
    from .io.errors import atomic_write
    from .io.point_files import write_detections
    from .io.session import read_session
    session = read_session(args.session, load_images=False, load_detections=False)
    if session.image_sequence is None:
        raise InputError(args.session, "the session has no images", expected="images/ and frames.csv")
    folder = Path(args.session)
    out, sidecar = folder / "detections.csv", folder / "detections.json"
    if not args.force and _existing("detect", out, sidecar):
        return EXIT_INPUT
    session.detections = None
    with _progress(len(session.image_sequence), "spots") as bar:
        info = session_detections(session, label=args.label, cfg=_spot_config(args), workers=args.workers,
                                  scheduler=args.scheduler, progress=bar.update)
    from .protocols.base import run_environment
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


def _json_default(value):
    """NumPy scalars in JSON output."""
    return value.item() if hasattr(value, "item") else str(value)


def _cmd_resect(args) -> int:
    from .estimator.statuses import ResectionStatus
    from .io.point_files import write_poses
    session = _open_session(args.session, args)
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
    if args.out and not args.force and _existing("resect", args.out):
        return EXIT_INPUT
    poses = _resect_session(session, args.camera, args.sigma_px, args.loss)
    det = session.detections if args.camera is None else \
        session.detections[session.detections["camera"] == args.camera]
    unlabelled = int(det["frame"].nunique() - det.dropna(subset=["led_id"])["frame"].nunique())
    if args.out:
        write_poses(args.out, poses, overwrite=args.force)
    from .metrology.statistics import repeatability_table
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


def _cmd_track(args) -> int:
    from contextlib import ExitStack
    from .estimator.detection import detect_sequence
    from .estimator.statuses import TrackStatus
    from .estimator.tracker import FrameInput, TrackerConfig, frames_from_detections, track
    from .io.errors import atomic_write
    from .io.point_files import iter_detection_frames
    from .io.session import prior_pose, prior_tolerance
    from .parallel import executor
    session = _open_session(args.session, args, stream=True)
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
            from .io.tables import ColumnStream
            truth = ColumnStream(gt.detections_path, "true_led_id")
    out = Path(args.out) if args.out else None
    if not args.force and _existing("track", out):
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
                      for r in detect_sequence(session.image_sequence, _spot_config(args), ex))
        bar = stack.enter_context(_progress(n, "tracking"))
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


def _existing(command: str, *paths) -> bool:
    """True (after saying so) when an output exists: results and reports are replaced only with --force."""
    for p in paths:
        if p is not None and Path(p).exists():
            print(f"rigval {command}: {p} exists (use --force to replace it)", file=sys.stderr)
            return True
    return False


def _named_sessions(items, allowed, flag="--session", args=None) -> dict:
    """``NAME=FOLDER`` options to {name: session(s)}; NAME must be one of ``allowed``."""
    out = {}
    for item in items or []:
        name, _, path = item.partition("=")
        if name not in allowed or not path:
            raise InputError(item, "not NAME=FOLDER", field=flag, expected=f"one of {list(allowed)} = a session folder")
        out[name] = _load_protocol_session(name, path, args)
    return out


def _outcome_exit(outcome: str) -> int:
    from .metrology.decision import CONFORMS, DOES_NOT_CONFORM
    return EXIT_OK if outcome == CONFORMS else EXIT_FAILED if outcome == DOES_NOT_CONFORM else EXIT_INCONCLUSIVE


def _load_protocol_session(name: str, path, args=None):
    """The session(s) protocol ``name`` runs on: None (its synthetic scenario), else what the protocol
    loads from the folder ``path`` (``Protocol.load_session``)."""
    if path is None:
        return None
    from .protocols import protocol_for
    return protocol_for(name).load_session(path, lambda folder: _open_session(folder, args))


def _print_result(result, as_json: bool):
    if as_json:
        print(json.dumps({"protocol": result.protocol, "version": result.version, "outcome": result.outcome,
                          "verdicts": [{"criterion": v.criterion, "outcome": v.outcome, "value": v.value,
                                        "U": v.U, "unit": v.unit} for v in result.verdicts],
                          "notes": result.notes}))
        return
    print(f"{result.title} ({result.protocol} {result.version}): {result.outcome.upper()}")
    for v in result.verdicts:
        lim = " .. ".join(f"{x:g}" for x in (v.lower_limit, v.upper_limit) if x is not None)
        print(f"  {v.outcome:17s} {v.criterion}: {v.value:.4g} +- {v.U:.2g} {v.unit} (limit {lim})")
    for note in result.notes:
        print(f"  note: {note}")


def _cmd_protocols(args) -> int:
    from .resources import shipped_protocol_files
    listed = shipped_protocol_files()            # without importing a protocol, when no plug-in is installed
    if listed is None:
        from .protocols import available, find_protocol_file, load_spec
        listed = [(name, (spec := load_spec(name)).version, spec.title, find_protocol_file(name))
                  for name in available()]
    for name, version, title, path in listed:
        print(f"{name:22s} {version:6s} {title}   [{path}]")
    return EXIT_OK


def _cmd_run(args) -> int:
    from .protocols import load_spec, run_protocol
    spec = load_spec(args.protocol)
    out = Path(args.out) if args.out else None
    if not args.force and _existing("run", out):
        return EXIT_INPUT
    session = _load_protocol_session(spec.name, args.session, args)
    from tqdm import tqdm
    from .parallel import executor
    with tqdm(desc=spec.name, unit="step", disable=not sys.stderr.isatty(), leave=False) as bar, \
            executor(args.workers, args.scheduler) as (ex, info):
        result = run_protocol(spec, session, progress=bar.update, executor=ex)
    result.provenance["command_line"] = "rigval " + " ".join(sys.argv[1:]) if sys.argv else ""
    result.provenance["executor"] = info.to_dict()
    if out is not None:
        result.save(out, overwrite=args.force)
    _print_result(result, args.json)
    return _outcome_exit(result.outcome)


def _signatories(args) -> dict:
    """The signatories named on the command line (the operator performs, unless --performed-by says otherwise)."""
    names = {"performed_by": args.performed_by or getattr(args, "operator", None), "checked_by": args.checked_by,
             "authorised_by": args.authorised_by}
    return {k: v for k, v in names.items() if v}


def _open_history(args, create: bool = True):
    from .history.store import History
    return History(args.history, create=create)


def _cmd_acceptance(args) -> int:
    from .io.dates import now_utc, parse_when
    from .metrology.decision import CONFORMS
    from .io.errors import atomic_folder
    from .protocols.acceptance import load_plan, refuse_expired_instruments, run_acceptance, session_dates
    from .report import issue
    now = now_utc()
    when = parse_when(args.date, "--date", latest=now) if args.date else now
    received = parse_when(args.received, "--received", latest=now).date().isoformat() if args.received else None
    plan = load_plan(args.plan)
    sessions = _named_sessions(args.session, plan.protocols, args=args)
    refuse_expired_instruments(plan, sessions)
    if not args.force and _existing("acceptance", args.out):
        return EXIT_INPUT
    history = None if args.no_history else _open_history(args)    # every output is checked before the work
    from tqdm import tqdm
    from .parallel import executor
    with tqdm(desc="acceptance", unit="step", disable=not sys.stderr.isatty(), leave=False) as bar, \
            executor(args.workers, args.scheduler) as (ex, ex_info):
        acc = run_acceptance(plan, sessions, progress=bar.update, simulate=args.simulate, executor=ex)
    for r in acc.results:
        r.provenance["executor"] = ex_info.to_dict()
    report_id = issue.report_id(acc, now)
    out = Path(args.out) if args.out else Path("rigval-acceptance") / report_id
    if not args.force and _existing("acceptance", out):
        return EXIT_INPUT
    captured_on = session_dates([r for r in acc.results if r.protocol not in acc.simulated])
    test_date = when.date().isoformat() if args.date or not captured_on else captured_on
    acc.info = {"report_id": report_id, "revision": 1, "issued": now.isoformat(), "test_date": test_date,
                **({"sessions_dated": captured_on} if captured_on else {}),
                "command_line": "rigval " + " ".join(sys.argv[1:]), "raw_results": f"{out.name}/results/",
                "laboratory": {**plan.laboratory, **({"name": args.lab} if args.lab else {})},
                "customer": {**plan.customer, **({"name": args.customer} if args.customer else {})},
                "item": {**plan.item, **({"received": received} if received else {})},
                **({"operator": args.operator} if args.operator else {}),
                "sign": _signatories(args)}
    if history is not None:                       # the chain's head at issue: a copy is checked against it
        head_run, head = history.head()
        acc.info["history_head"] = {"run_id": head_run, "sha256": head, "history": str(history.path.resolve())}
    with atomic_folder(out, overwrite=args.force) as tmp:
        acc.save(tmp)
        acc = issue.write_reports(tmp, tmp / "report.html", tmp / "report.pdf", force=True)
    run_id = None
    if history is not None:
        from .history.record import record_results
        from .history.store import RunKind
        from .metrology.decision import CONFORMS
        from .protocols.acceptance import seal
        measured = [r for r in acc.results if r.protocol not in acc.simulated]    # never a simulation's figures
        run_id = record_results(history, measured, kind=RunKind.ACCEPTANCE, protocol=plan.name,
                                protocol_version=plan.version, outcome=acc.outcome, run_date=when.isoformat(),
                                rig_serial=measured[0].provenance.get("session", {}).get("rig_serial", "")
                                if measured else "",
                                operator=args.operator or "", report_path=out / "report.pdf",
                                is_baseline=acc.outcome == CONFORMS and acc.complete and not args.not_baseline,
                                files=seal(out))
        history.record_report(report_id, 1, "draft", out / "report.pdf", now.isoformat(), run_id=run_id)
    summary = {"report_id": report_id, "outcome": acc.outcome, "history_run_id": run_id,
               "history_head": history.head()[1] if run_id is not None else None,
               "html": str(out / "report.html"),
               "pdf": str(out / "report.pdf"), "results": str(out / "results"),
               "protocols": {r.protocol: r.outcome for r in acc.results},
               "not_performed": [p["protocol"] for p in acc.not_performed], "simulated": acc.simulated,
               "baseline": bool(run_id is not None and acc.outcome == CONFORMS and acc.complete
                                and not args.not_baseline)}
    check = acc.prediction_check
    if check is not None:
        summary["prediction_check"] = dict(zip(check["dof"], check["outcome"]))
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"acceptance {report_id}: {acc.outcome.upper()}"
              + (" (of the protocols performed; the plan is incomplete)" if acc.not_performed else ""))
        for r in acc.results:
            mark = " [simulated: not part of the statement]" if r.protocol in acc.simulated else ""
            print(f"  {r.outcome:17s} {r.title} ({r.protocol} {r.version}){mark}")
        for p in acc.not_performed:
            print(f"  {'not performed':17s} {p['protocol']}: {p['reason']}")
        print(f"report (draft until signed with 'rigval sign'): {summary['html']}\n        {summary['pdf']}")
        if run_id is not None:
            print(f"recorded as run {run_id}; history head (keep it outside the history): {history.head()[1]}")
    return _outcome_exit(acc.outcome)


def _cmd_check(args) -> int:
    from .history.record import record_results
    from .history.store import RunKind
    from .history.trend import RECALIBRATE, WITHIN, compare_with_baseline, recommendation
    from .io.dates import now_utc, parse_when
    from .protocols import DEFAULT_CHECK, load_spec, protocol_for, run_protocol
    when = (parse_when(args.date, "--date", latest=now_utc()) if args.date else now_utc()).isoformat()
    history = _open_history(args)
    spec = load_spec(args.protocol or DEFAULT_CHECK)
    sessions = _named_sessions(args.session, protocol_for(spec.name).session_parts, args=args)
    result = run_protocol(spec, sessions or None)
    rig = args.rig or next((s.get("rig_serial", "") for s in result.sessions), "")
    base = history.baseline(rig)              # looked up before this check is recorded
    run_id = record_results(history, [result], kind=RunKind.CHECK, protocol=spec.name, protocol_version=spec.version,
                            outcome=result.outcome, run_date=when, rig_serial=rig, operator=args.operator or "",
                            is_baseline=args.baseline)
    from .history.metrics import result_metrics
    if base is None:
        import pandas as pd
        cmp, rec = None, "baseline" if args.baseline else recommendation(pd.DataFrame(), result.outcome)
    else:
        cmp = compare_with_baseline(result_metrics(result), history.metrics([base["run_id"]]),
                                    spec.parameters["alpha"])
        rec = recommendation(cmp, result.outcome)
    # the parts' camera checks (the key a part's summary gives, prefixed with the part's name)
    def named(key):
        return list(dict.fromkeys(c for k, v in result.summary.items() if k.rsplit(".", 1)[-1] == key for c in v or []))
    cameras, lenses = named("cameras_not_consistent"), named("lenses_not_consistent")
    if args.json:
        print(json.dumps({"run_id": run_id, "rig_serial": rig, "outcome": result.outcome, "recommendation": rec,
                          "significant": [] if cmp is None else cmp[cmp["significant"]]["name"].tolist(),
                          "cameras_to_recalibrate": cameras, "intrinsics_to_recalibrate": lenses}))
    else:
        print(f"interim check of rig {rig} recorded as run {run_id}: {result.outcome}; recommendation: {rec}")
        if cameras:
            print(f"  recalibrate {', '.join(cameras)}: not consistent with the rig file's calibration "
                  "(the camera check of the lengths' stations)")
        if lenses:
            print(f"  recalibrate the intrinsics of {', '.join(lenses)} (rigval recalibrate --intrinsics): their focal "
                  "lengths or principal point are not consistent with the rig file's")
        print(f"  history head (keep it outside the history): {history.head()[1]}")
        if cmp is None:
            print("  no accepted baseline in the history yet" + (" (this run is now the baseline)" if args.baseline
                                                                else ""))
        else:
            sig = cmp[cmp["significant"] | cmp["outside_limits"]]
            for r in sig.itertuples():
                print(f"  {r.recommendation:13s} {r.name}: {r.value:.4g} {r.unit} (baseline {r.baseline:.4g}, "
                      f"change {r.change:+.3g} +- {r.u_change:.2g}"
                      + (f", z = {r.z:.1f})" if math.isfinite(r.z) else ", a count: judged on its limit)"))
    return {WITHIN: EXIT_OK, "baseline": EXIT_OK, RECALIBRATE: EXIT_FAILED}.get(rec, EXIT_INCONCLUSIVE)


def _cmd_recalibrate(args) -> int:
    """Recalibrate the cameras that moved (or those named, and intrinsics on request) from captures of the
    control field at still stations, holding the others (they define the rig frame); write a new rig file
    and its calibration report."""
    import pandas as pd
    from .io.dates import now_utc, parse_when
    from .io.errors import atomic_write
    from .io.rig_file import write_rig
    from .metrology.recalibration import RecalibrationRefused, merged_stations, recalibrate
    from .protocols.result import session_provenance
    from .report.calibration import calibration_html
    out = Path(args.out)
    report = Path(args.report) if args.report else out.with_name(out.stem + "-report.html")
    pdf = Path(args.pdf) if args.pdf else None
    if not args.force and _existing("recalibrate", out, report, pdf):
        return EXIT_INPUT
    when = (parse_when(args.date, "--date", latest=now_utc()) if args.date else now_utc()).isoformat()
    history = None if args.no_history else _open_history(args)    # checked before the work
    captures, first, inputs, synthetic = [], None, {}, False
    for folder in args.session:
        session = _open_session(folder, args)
        where = Path(folder) / "session.yaml"
        if not session.metadata.get("stations"):
            raise InputError(where, "no stations", field="stations",
                             expected="the still stations of the capture: station, first_frame, last_frame each")
        if first is None:
            first = (session, where)
        elif (session.rig.calibration_id, session.rig.names) != (first[0].rig.calibration_id, first[0].rig.names) or \
                list(session.control_field.ids) != list(first[0].control_field.ids):
            raise InputError(where, "its rig calibration or control field differs from that of "
                             f"{first[1].parent}", field="rig",
                             expected="captures of one rig calibration and one control field")
        name = str(session.metadata.get("session_id", Path(folder).name))
        described = session_provenance(session)
        inputs.update({f"{name}/{f}": h for f, h in described.get("files_sha256", {}).items()})
        synthetic = synthetic or described["synthetic"]
        captures.append((name, session.detections,
                         pd.DataFrame(session.metadata["stations"])[["station", "first_frame", "last_frame"]]))
    session, where = first
    rig = session.rig
    detections, stations = merged_stations(captures)
    intrinsics = {}
    for cam in args.intrinsics or []:
        intrinsics.setdefault(cam, []).extend(["focal", "principal_point"])
    for cam in args.distortion or []:
        intrinsics.setdefault(cam, []).append("distortion")
    date = now_utc().date().isoformat()
    new_id = args.id or f"{rig.calibration_id or 'calibration'}-R{date.replace('-', '')}"
    names = [c[0] for c in captures]
    method = (f"rigval {__version__} recalibrate: bundle adjustment of {len(stations)} station poses on "
              f"session{'s' if len(names) > 1 else ''} {', '.join(names)}; the held cameras' extrinsics define the "
              f"rig frame; control field {'observed with its stated sigmas' if args.field == 'observed' else 'as surveyed'}; "
              f"data snooping at alpha = {args.outlier_alpha:g} per spot centre")
    try:
        recal = recalibrate(rig, session.control_field, detections, stations, free=args.free,
                            intrinsics={c: tuple(dict.fromkeys(g)) for c, g in intrinsics.items()},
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
        from .report.render import render_pdf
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
        from .history.record import record_calibration
        run_id = record_calibration(history, recal, run_date=when, rig_file=out, inputs=inputs,
                                    operator=args.operator or "", report_path=report,
                                    data_kind="synthetic" if synthetic else "captured")
        print(f"recorded as run {run_id} in {history.path} (a calibration event of rig {rig.serial or '(no serial)'})")
    return EXIT_OK


def _cmd_history(args) -> int:
    from .history.store import History
    history = History(args.history, create=False)
    _check_period(args)
    filters = {"rig_serial": args.rig, "protocol": args.protocol, "since": args.since, "until": args.until}
    if args.action == "verify":
        check = history.verify(head=_head_argument(args.head))
        if args.json:
            print(json.dumps({"ok": check.ok, "problems": check.problems, "notes": check.notes,
                              "last_link_sha256": check.head, "last_run_id": check.head_run_id}))
        else:
            print(f"{history.path}: " + ("every row and recorded file holds" if check.ok else
                                         f"{len(check.problems)} problems found"))
            for line in check.problems:
                print(f"  problem: {line}")
            for line in check.notes:
                print(f"  note: {line}")
            print(f"last link (run {check.head_run_id}): {check.head or '(none)'}")
        return EXIT_OK if check.ok else EXIT_FAILED
    if args.action == "reports":
        rows = history.reports()
        if args.json:
            print(rows.to_json(orient="records"))
        else:
            print(rows[["report_id", "revision", "state", "issued", "reason", "supersedes", "path"]].to_string(index=False)
                  if len(rows) else "no reports recorded")
        return EXIT_OK
    if args.action == "export":
        if not args.csv:
            raise InputError("--csv", "missing", expected="the CSV file to write")
        if not args.force and _existing("history", args.csv):
            return EXIT_INPUT
        table = history.export_csv(args.csv, overwrite=args.force, **filters)
        print(f"wrote {len(table)} rows to {args.csv}")
        return EXIT_OK
    runs = history.runs(**filters)
    cols = ["run_id", "run_date", "rig_serial", "kind", "protocol", "protocol_version", "outcome", "is_baseline",
            "corrects", "operator"]
    if args.json:
        print(runs[cols].to_json(orient="records"))
    else:
        print(runs[cols].to_string(index=False) if len(runs) else "no runs recorded")
    return EXIT_OK


def _check_period(args) -> None:
    from .io.dates import parse_when
    for option in ("since", "until"):
        if getattr(args, option):
            parse_when(getattr(args, option), f"--{option}")


def _cmd_trend(args) -> int:
    from .history.trend_report import render_trend
    from .io.dates import now_utc
    from .protocols.acceptance import load_plan
    from .io.errors import atomic_write
    _check_period(args)
    out = Path(args.out)
    html_path, pdf_path = out.with_suffix(".html"), out.with_suffix(".pdf")
    if not args.force and _existing("trend", html_path, pdf_path):
        return EXIT_INPUT
    html, pdf = render_trend(_open_history(args, create=False), args.rig, args.since, args.until,
                             issued=now_utc().isoformat(), alpha=args.alpha,
                             laboratory={**load_plan().laboratory,
                                         **{k: v for k, v in (("name", args.lab), ("address", args.lab_address)) if v}},
                             signatories=_signatories(args))
    with atomic_write(html_path, overwrite=args.force, encoding="utf-8") as fh:
        fh.write(html)
    with atomic_write(pdf_path, "wb", overwrite=args.force) as fh:
        fh.write(pdf)
    print(f"trend report: {html_path}, {pdf_path}")
    return EXIT_OK


def _cmd_report(args) -> int:
    """Render a saved run's report again: to other files, the same revision; over the run's own report, a
    new revision (``--force --reason``), the superseded files kept under ``revisions/``."""
    from .io.errors import InputError
    from .protocols.acceptance import Acceptance
    from .report.issue import reissue, write_reports
    run = Path(args.run)
    own_html, own_pdf = run / "report.html", run / "report.pdf"
    html = Path(args.html) if args.html else own_html
    pdf = Path(args.pdf) if args.pdf else own_pdf
    if not args.force and _existing("report", html, pdf):
        return EXIT_INPUT
    acc = Acceptance.load(run)
    over_own = any(p.resolve() == q.resolve() and q.exists() for p, q in ((html, own_html), (pdf, own_pdf)))
    if not over_own:
        if _amendments(args):
            raise InputError(" ".join(f"--{k.replace('_', '-')}" for k in _amendments(args)),
                             "changes the report, which only a reissue may do", field="--reason",
                             expected="a reissue over the run's own report (--force --reason ...), not a copy")
        write_reports(run, html, pdf, args.force, acc=acc)
        print(f"report {acc.info.get('report_id')} revision {acc.info.get('revision', 1)}: {html}, {pdf}")
        return EXIT_OK
    if not args.reason:
        raise InputError(own_pdf, "is the run's issued report", field="--reason",
                         expected="the reason of the reissue: a reissue is a new revision that names the one it "
                                  "supersedes", hint="or render a copy elsewhere with --html and --pdf")
    done = reissue(run, args.reason, _amendments(args), _recording_history(args), html, pdf)
    for note in done.notes:
        print(f"note: {note}", file=sys.stderr)
    old, kept = done.superseded, done.kept
    print(f"report {done.report_id} revision {done.revision} (supersedes revision {old}, kept in {kept}): "
          f"{html}, {pdf}")
    return EXIT_OK


def _head_argument(value):
    """``--head``: a link (64 hex digits) or an acceptance run folder, whose report states the head at its issue."""
    import re
    from .io.errors import InputError
    if value is None:
        return None
    if re.fullmatch(r"[0-9a-fA-F]{64}", value.strip()):
        return value.strip()
    folder = Path(value)
    if (folder / "acceptance.json").is_file():
        from .protocols.acceptance import Acceptance
        stated = Acceptance.load(folder).info.get("history_head")
        if stated is not None:
            return stated.get("sha256") or ""          # "": the history was empty at the issue
        raise InputError(folder / "acceptance.json", "states no history head (issued before 0.4.0, or with no "
                         "history)", field="info.history_head", expected="a run issued with a history")
    raise InputError(value, "is neither a chain link nor an acceptance run folder", field="--head",
                     expected="the 64 hex digits of a link (rigval history verify prints the last), or a run folder")


def _amendments(args) -> dict:
    """The report fields a reissue corrects, from the command line: ``{field: new value}``."""
    from .report.issue import AMENDABLE
    return {path: getattr(args, key) for key, path in AMENDABLE.items() if getattr(args, key, None)}


def _recording_history(args):
    """The history a report is recorded in: the one named or the default, when it exists (none is created)."""
    from .history.store import History, default_path
    path = Path(args.history) if args.history else default_path()
    if not path.exists():
        print(f"note: no run history at {path}; the report is not recorded in one", file=sys.stderr)
        return None
    return History(path, create=False)


def _cmd_sign(args) -> int:
    """Sign a saved run's report: the first signature renders the issue for signing (no DRAFT mark, one
    signature field per signatory) into RUN/report-signed.pdf; later ones add theirs to that file."""
    import os
    from .io.errors import InputError, atomic_write
    from .protocols.acceptance import Acceptance
    from .report.render import signatories
    from .report.issue import write_reports
    from .report.signing import FIELDS, check_credentials, check_order, sign
    run = Path(args.run)
    acc = Acceptance.load(run)
    out = Path(args.out) if args.out else run / "report-signed.pdf"
    passphrase = None
    if args.passphrase_env:
        if args.passphrase_env not in os.environ:
            raise InputError(args.passphrase_env, "is not set", field="--passphrase-env",
                             expected="the name of an environment variable holding the key's passphrase")
        passphrase = os.environ[args.passphrase_env].encode()
    people = signatories(acc.plan, acc.info)
    names = {s["key"]: s["name"] for s in people}
    order = [s["key"] for s in people]
    if not out.exists():                             # nobody has signed: only the first may, before any rendering
        check_order(args.role, order, {FIELDS[r]: False for r in order}, out)
    subject = check_credentials(args.key, args.cert, passphrase, name=args.name or names.get(args.role, ""))
    if out.exists():
        unsigned = out.read_bytes()
        if not (args.name or names.get(args.role)):
            raise InputError(out, f"prints no name for {FIELDS[args.role]!r}, while the signature would read "
                             f"{subject!r}", field=args.role, expected="a signatory named in the report",
                             hint=f"reissue the report naming the signatory (rigval report {run} --force --reason "
                                  f"... --{args.role.replace('_', '-')} NAME), then sign it")
    else:
        if not names.get(args.role):                 # the first signatory's name is the certificate's
            acc.info = {**acc.info, "sign": {**(acc.info.get("sign") or {}), args.role: args.name or subject}}
        tmp = out.with_name(out.name + ".unsigned")
        write_reports(run, None, tmp, True, final=True, acc=acc)
        unsigned = tmp.read_bytes()
        tmp.unlink()
        names = {s["key"]: s["name"] for s in signatories(acc.plan, acc.info)}
    signed = sign(unsigned, args.role, args.key, args.cert, args.chain or (), passphrase,
                  name=args.name or names.get(args.role, ""), location=args.location or "", where=out,
                  order=order, tsa_url=args.tsa)
    with atomic_write(out, "wb", overwrite=True) as fh:
        fh.write(signed)
    history = None if args.no_history else _recording_history(args)
    if history is not None:
        history.record_report(acc.info["report_id"], int(acc.info.get("revision", 1)), "signed", out,
                              acc.info.get("issued", ""))
    print(f"report {acc.info['report_id']} revision {acc.info.get('revision', 1)} signed ({args.role}): {out}")
    return EXIT_OK


def _cmd_import_rig(args) -> int:
    from .io.calibrations import describe, read_calibration, rig_from_calibrations
    from .io.rig_file import write_rig
    reads = [read_calibration(f, args.format, args.image_size, args.unit) for f in args.files]
    rig = rig_from_calibrations(reads, serial=args.serial or "")
    write_rig(args.out, rig, overwrite=args.force)            # nothing is written before every file was read
    for line in describe(rig, reads):
        print(line)
    print(f"wrote {args.out}: {rig.n_cameras} camera(s), rig frame {rig.names[0]}'s")
    return EXIT_OK


def _cmd_import_stream(args) -> int:
    from .io.point_files import write_poses
    from .io.reference_files import write_reference_points
    if args.what == "poses":
        from .io.pose_streams import read_pose_stream
        df, notes = read_pose_stream(args.file, args.format, body=args.body, rate_hz=args.rate_hz, times=args.times,
                                     euler=args.euler, unit=args.unit)
        write_poses(args.out, df, overwrite=args.force)
        what = f"{len(df)} poses, {df['time_s'].iloc[0]:.6f} to {df['time_s'].iloc[-1]:.6f} s"
    else:
        from .io.point_exports import parse_columns, read_point_export
        df, notes = read_point_export(args.file, args.format, columns=parse_columns(args.columns) if args.columns
                                      else None, delimiter=args.delimiter, header=args.header, unit=args.unit or "mm")
        write_reference_points(args.out, df, overwrite=args.force)
        what = f"{len(df)} points"
    for line in notes:
        print(f"  {line}")
    print(f"wrote {args.out}: {what}, in the suite's format")
    return EXIT_OK


def _cmd_map(args) -> int:
    """Predict what the layout can measure over a grid of the work volume; write CSV, HTML and PDF."""
    import numpy as np
    from .io.dates import now_utc
    from .io.errors import InputError
    from .io.point_files import read_control_field
    from .io.rig_file import read_rig
    from .geometry.transforms import rotvec_to_matrix
    from .metrology.error_sources import STATED, error_sources
    from .metrology.work_volume import WorkVolume, central_volume, map_work_volume
    from .parallel import executor
    from .protocols import prediction_defaults
    from .protocols.acceptance import load_plan
    from .report.work_volume_report import map_summary, write_map
    out = Path(args.out)
    if not args.force and _existing("map", out):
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
    with executor(args.workers) as (ex, _), _progress(n_poses, "poses") as bar:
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


def _output_args(p, force_help: str, json_help: str | None = "print a JSON summary"):
    """The options every command that writes or summarises shares: --force and --json."""
    if force_help:
        p.add_argument("--force", action="store_true", help=force_help)
    if json_help:
        p.add_argument("--json", action="store_true", help=json_help)


def _signatory_args(p):
    p.add_argument("--performed-by", help="who performed the test (signature block)")
    p.add_argument("--checked-by", help="who checked the results (signature block)")
    p.add_argument("--authorised-by", help="who authorises the report (signature block)")


def _history_args(p):
    p.add_argument("--history", default=None, metavar="DB",
                   help="run-history database (default $RIGVAL_HISTORY or ./rigval-history.sqlite)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rigval",
        description="Accuracy validation of multi-camera 6-DOF measurement rigs (Niu et al., Sensors 2019): "
                    "acceptance runs with HTML and PDF reports, single protocols, tracking, resection and "
                    "synthetic captures.",
        epilog="Exit codes: 0 success or conforms, 1 does not conform, 2 usage or input error, 3 inconclusive, "
               "4 internal error. Example: rigval acceptance")
    p.add_argument("--version", action="version", version=f"rigval {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("simulate", help="write a synthetic session folder (static or moving rig)",
                       description="Write a synthetic capture of the default scenario (4 cameras, LEDs "
                                   "on walls and ceiling) as a session folder, ground truth beside it.",
                       epilog="Example: rigval simulate out/rotary --motion rotary_table --omega 40 --frames 300")
    s.add_argument("out", help="session folder to create")
    s.add_argument("--frames", type=COUNT, default=100, help="frames (default 100)")
    s.add_argument("--render", type=NON_NEGATIVE_INT, default=0, help="render images for the first N frames (default 0)")
    s.add_argument("--spurious", type=NON_NEGATIVE, default=0.0, help="mean false spots per camera and frame")
    s.add_argument("--unlabelled", action="store_true", help="write detections without LED ids")
    s.add_argument("--motion", default="static",
                   choices=["static", "rotary_table", "linear_rail", "free_hand", "vibration"],
                   help="rig motion (default static)")
    s.add_argument("--omega", type=float, default=30.0, help="rotary table speed, deg/s (default 30)")
    s.add_argument("--rate", type=POSITIVE, default=30.0, help="frame rate, Hz (default 30)")
    s.add_argument("--seed", type=int, default=2019, help="random seed (default 2019)")
    s.add_argument("--background-gradient-dn", type=NON_NEGATIVE, default=None, metavar="DN",
                   help="rendered images: the ambient light's ramp across the frame, peak to peak (default 6 DN; "
                        "a hall with windows: 200)")
    s.add_argument("--ghosts", type=RATIO, default=None, metavar="FRACTION",
                   help="rendered images: the share of spots with a lens reflection beside them, 3 px away at 40 %% "
                        "of their brightness (default 0)")
    s.add_argument("--hot-pixels", type=NON_NEGATIVE_INT, default=0, metavar="N",
                   help="rendered images: N hot pixels per camera, stuck at a quarter to full scale (default 0)")
    s.add_argument("--corner-psf", type=_sigma_pair, default=None, metavar="RADIAL,TANGENTIAL",
                   help="rendered images: the PSF's sigmas in the image corners, px, along and across the radius; "
                        "it widens from the centre's 1.3 px with the radius squared (a wide lens: 2.0,1.6)")
    s.add_argument("--hand", type=_hand, action="append", metavar="CAMERA:FIRST:FRAMES",
                   help="a hand in front of camera CAMERA (or 'all') from frame FIRST for FRAMES frames: its spots "
                        "hidden, its rendered images lit by the hand (repeatable)")
    s.add_argument("--dead-led", action="append", metavar="LED",
                   help="an LED of the field that never lights (dead or covered): the capture has no spot of it "
                        "(repeatable)")
    _output_args(s, "replace an existing folder", None)
    s.set_defaults(func=_cmd_simulate)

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
    _output_args(d, "replace an existing detections.csv")
    _session_args(d, source=False)
    d.set_defaults(func=_cmd_detect)

    r = sub.add_parser("resect", help="solve the rig pose of every frame of a session",
                       description="Multi-camera space resection of each frame of a session's labelled "
                                   "detections; prints the per-DOF sample standard deviation.",
                       epilog="Example: rigval resect out/static --out poses.csv")
    r.add_argument("session", help="session folder")
    r.add_argument("--camera", help="use one camera only (single-camera mode)")
    r.add_argument("--sigma-px", type=POSITIVE, default=None,
                   help="a-priori image sigma in px (default: unit weights, a-posteriori covariance); "
                        "given, each frame's variance factor is tested against it")
    _loss_arg(r)
    r.add_argument("--out", help="write the poses as CSV")
    _output_args(r, "replace an existing output file")
    _session_args(r)
    r.set_defaults(func=_cmd_resect)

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
    _loss_arg(t)
    t.add_argument("--use-labels", action="store_true", help="match by LED id where spots carry one")
    _output_args(t, "replace an existing output file")
    _session_args(t)
    t.set_defaults(func=_cmd_track)

    pl = sub.add_parser("protocols", help="list the protocol files that can be run",
                        description="List the protocols found (the working copy's protocols/ folder first, then "
                                    "the copy installed with the package).",
                        epilog="Example: rigval protocols")
    pl.set_defaults(func=_cmd_protocols)

    rn = sub.add_parser("run", help="run one protocol (on its synthetic scenario, or on a session)",
                        description="Run one protocol by name or protocol file. Without --session the protocol "
                                    "makes the synthetic session of its scenario. Prints each criterion's verdict; "
                                    "the exit code is the overall outcome (0 conforms, 1 does not conform, "
                                    "3 inconclusive).",
                        epilog="Example: rigval run <protocol> --out results/<protocol> (the names: rigval protocols)")
    rn.add_argument("protocol", help="protocol name (see 'rigval protocols') or a protocol file")
    rn.add_argument("--session", help="the captured session: a session folder, or what the protocol's file says "
                                      "(a sweep: a folder of session folders)")
    rn.add_argument("--out", help="save the result (result.json + CSV tables) in this folder")
    _output_args(rn, "replace an existing result folder")
    _session_args(rn)
    rn.set_defaults(func=_cmd_run)

    ac = sub.add_parser("acceptance", help="run the acceptance plan and write the HTML and PDF report",
                        description="Run every protocol of the acceptance plan (protocols/acceptance_plan.yaml) and "
                                    "write one report, HTML and PDF, with the results, their uncertainty, the "
                                    "decision rule and the statements of conformity. Without --session every "
                                    "protocol runs on its bundled synthetic scenario (a demonstration). With "
                                    "--session, only the protocols given a captured session are performed; the "
                                    "rest are listed as not performed (or simulated where --simulate names them, "
                                    "marked and left out of the statement), and such a run is never the rig's "
                                    "baseline. The exit code is the overall outcome of what was performed "
                                    "(0 conforms, 1 does not conform, 3 inconclusive).",
                        epilog="Example: rigval acceptance --out acceptance/RIG-0001 "
                               "--session <protocol>=captures/static")
    ac.add_argument("--plan", default="acceptance_plan", help="acceptance plan file or name")
    ac.add_argument("--session", action="append", metavar="PROTOCOL=FOLDER",
                    help="a captured session for one protocol (repeatable)")
    ac.add_argument("--simulate", action="append", metavar="PROTOCOL", default=[],
                    help="with --session: run this protocol of the plan on its synthetic scenario (repeatable); "
                         "marked as a simulation, not part of the statement")
    ac.add_argument("--out", help="output folder (default rigval-acceptance/<report id>)")
    ac.add_argument("--lab", help="laboratory name for the report")
    ac.add_argument("--customer", help="customer name for the report")
    ac.add_argument("--operator", help="operator name for the report (who performed the test, unless "
                                       "--performed-by says otherwise)")
    _signatory_args(ac)
    ac.add_argument("--received", metavar="DATE", help="date the item was received (ISO)")
    _output_args(ac, "replace an existing output folder")
    _history_args(ac)
    ac.add_argument("--no-history", action="store_true", help="do not record the run in the history")
    ac.add_argument("--not-baseline", action="store_true",
                    help="do not make a conforming run the rig's accepted baseline")
    ac.add_argument("--date", help="date of the test (ISO date or date-time, UTC unless an offset is given; "
                                   "not in the future), default now")
    _session_args(ac)
    ac.set_defaults(func=_cmd_acceptance)

    ck = sub.add_parser("check", help="interim check against the accepted baseline, recorded in the history",
                        description="Run the interim check (a short repeatability burst and a few lengths), record "
                                    "it, and compare every metric with the rig's accepted baseline: the change, its "
                                    "uncertainty and significance, and a recommendation (within limits / watch / "
                                    "recalibrate). Exit code 0 within limits, 3 watch, 1 recalibrate.",
                        epilog="Example: rigval check --session <part>=captures/2027-01/static "
                               "--session <part>=captures/2027-01/lengths (the parts: the check protocol's file)")
    ck.add_argument("--protocol", default=None, help="the check's protocol file or name (default: the interim check)")
    ck.add_argument("--session", action="append", metavar="PART=FOLDER",
                    help="a captured session for one part of the check (repeatable)")
    ck.add_argument("--rig", help="rig serial (default: from the session)")
    ck.add_argument("--date", help="date of the check (ISO date or date-time, UTC unless an offset is given; "
                                   "not in the future), default now")
    ck.add_argument("--operator", help="operator name")
    ck.add_argument("--baseline", action="store_true", help="make this check the accepted baseline")
    _output_args(ck, "")
    _history_args(ck)
    _session_args(ck)
    ck.set_defaults(func=_cmd_check)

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
    _output_args(ir, "replace an existing rig file", None)
    ir.set_defaults(func=_cmd_import_rig)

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
    _output_args(ip, "replace an existing output file", None)
    ip.set_defaults(func=_cmd_import_stream)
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
    _output_args(ipt, "replace an existing output file", None)
    ipt.set_defaults(func=_cmd_import_stream)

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
    rc.add_argument("--alpha", type=_number(float, 1e-9, 0.5), default=0.01,
                    help="family-wise false-alarm probability of the camera check (default 0.01)")
    rc.add_argument("--outlier-alpha", type=_number(float, 1e-12, 0.5), default=1e-3,
                    help="false-alarm probability of each spot centre's outlier test (default 0.001)")
    rc.add_argument("--id", help="the new calibration_id (default: the old one with -R<date>)")
    rc.add_argument("--date", help="date of the recalibration's capture, recorded in the history (ISO date or "
                                   "date-time, UTC unless an offset is given; not in the future), default now")
    rc.add_argument("--operator", help="operator name")
    rc.add_argument("--no-history", action="store_true", help="do not record the recalibration in the history")
    _history_args(rc)
    _output_args(rc, "replace an existing rig file and report", None)
    _session_args(rc)
    rc.set_defaults(func=_cmd_recalibrate)

    hi = sub.add_parser("history", help="list, export or verify the recorded runs; list the reports issued",
                        description="List the runs of the history (append-only), filtered, export them with "
                                    "their metrics as CSV, list the report files issued (every revision, draft "
                                    "and signed, with its hash), or verify that no recorded run was changed (the "
                                    "chain of SHA-256 links over every run) and that each report file is still the "
                                    "one last recorded at its path; exit 1 when either does not hold.",
                        epilog="Example: rigval history list --rig RIG-0001 --since 2027-01-01")
    hi.add_argument("action", choices=["list", "export", "verify", "reports"])
    hi.add_argument("--rig", help="rig serial")
    hi.add_argument("--protocol", help="protocol or plan name")
    hi.add_argument("--since", help="first date (ISO)")
    hi.add_argument("--until", help="last date (ISO)")
    hi.add_argument("--csv", help="export: the CSV file to write")
    hi.add_argument("--head", help="verify: a chain link kept outside the history (64 hex digits), or an acceptance "
                                   "run folder whose report states the head at its issue; it must still be on the "
                                   "chain (a truncated or recomputed history fails)")
    _output_args(hi, "export: replace an existing file", "list: JSON records")
    _history_args(hi)
    hi.set_defaults(func=_cmd_history)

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
    _output_args(mp, "replace an existing folder")
    mp.set_defaults(func=_cmd_map)

    tr = sub.add_parser("trend", help="trend report (HTML and PDF) of a rig over a date range",
                        description="Control charts of every metric across the recorded runs (baseline, limits, "
                                    "each run with its uncertainty), drift per 30 days and the date a limit would be "
                                    "reached, for an audit.",
                        epilog="Example: rigval trend --rig RIG-0001 --since 2027-01-01 --out trend-2027")
    tr.add_argument("--rig", required=True, help="rig serial")
    tr.add_argument("--since", help="first date (ISO)")
    tr.add_argument("--until", help="last date (ISO)")
    tr.add_argument("--alpha", type=float, default=0.01, help="family-wise significance level of a check")
    tr.add_argument("--out", default="trend-report", help="output name without suffix (default trend-report)")
    tr.add_argument("--lab", help="laboratory name for the report")
    tr.add_argument("--lab-address", help="laboratory address for the report")
    _signatory_args(tr)
    _output_args(tr, "replace existing files", None)
    _history_args(tr)
    tr.set_defaults(func=_cmd_trend)

    rp = sub.add_parser("report", help="render the report again from saved results, or reissue it as a new revision",
                        description="Render report.html and report.pdf of a saved acceptance run from its results "
                                    "(no recomputation). To other files (--html, --pdf) it is a copy of the current "
                                    "revision, byte for byte the same HTML. Over the run's own report it is a "
                                    "reissue: a new revision with its date and --reason, naming the revision it "
                                    "supersedes (kept under RUN/revisions/) and recorded in the run history.",
                        epilog="Example: rigval report rigval-acceptance/RV-20261212-101500-1A2B3C --force "
                               "--reason 'customer name corrected' --customer 'ACME Robotics GmbH' (the fields a "
                               "reissue may correct: --lab, --customer and the signatories; the report lists "
                               "each change)")
    rp.add_argument("run", help="folder written by 'rigval acceptance'")
    rp.add_argument("--html", help="HTML output (default RUN/report.html)")
    rp.add_argument("--pdf", help="PDF output (default RUN/report.pdf)")
    rp.add_argument("--reason", help="reissue: why the report is amended (required to replace the run's own report)")
    rp.add_argument("--lab", help="reissue: the laboratory's name, corrected")
    rp.add_argument("--customer", help="reissue: the customer's name, corrected")
    _signatory_args(rp)
    _output_args(rp, "replace existing report files", None)
    _history_args(rp)
    rp.set_defaults(func=_cmd_report)

    sg = sub.add_parser("sign", help="sign a saved run's report digitally (PAdES) with the laboratory's certificate",
                        description="Sign the report of a saved acceptance run for one signatory (performed, "
                                    "checked or authorised). The first signature renders the issue to be signed, "
                                    "without its DRAFT marks and with a visible signature field per signatory, "
                                    "into RUN/report-signed.pdf; each later signature is added to that file as an "
                                    "incremental update, so earlier signatures stay valid. The key and certificate "
                                    "are the laboratory's (PEM or DER); the signature is PAdES baseline B (SHA-256).",
                        epilog="Example: rigval sign rigval-acceptance/RV-20261212-101500-1A2B3C --role authorised_by "
                               "--key signer.key.pem --cert signer.cert.pem --passphrase-env SIGNER_PASSPHRASE")
    sg.add_argument("run", help="folder written by 'rigval acceptance'")
    sg.add_argument("--role", required=True, choices=["performed_by", "checked_by", "authorised_by"],
                    help="which signatory signs")
    sg.add_argument("--key", required=True, help="the signer's private key (PEM or DER)")
    sg.add_argument("--cert", required=True, help="the signer's X.509 certificate (PEM or DER)")
    sg.add_argument("--chain", action="append", metavar="CERT", help="an intermediate certificate (repeatable)")
    sg.add_argument("--passphrase-env", metavar="VAR", help="environment variable holding the key's passphrase")
    sg.add_argument("--name", help="the signer's name in the signature (default: the report's signatory)")
    sg.add_argument("--location", help="where the report was signed")
    sg.add_argument("--tsa", metavar="URL", help="an RFC 3161 time-stamping authority (HTTP): its token over the "
                    "signature is embedded (PAdES B-T); without it the signing time is the signer's clock")
    sg.add_argument("--out", help="signed PDF (default RUN/report-signed.pdf)")
    sg.add_argument("--no-history", action="store_true", help="do not record the signed report in the history")
    _history_args(sg)
    sg.set_defaults(func=_cmd_sign)

    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = args.func(args)
        sys.stdout.flush()                   # a closed pipe shows here, not in the interpreter's exit
        return code
    except InputError as exc:                # every user mistake is one, naming its file and field
        print(f"rigval: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except FileExistsError as exc:
        print(f"rigval: error: {exc} (use --force to replace it)", file=sys.stderr)
        return EXIT_INPUT
    except BrokenPipeError:                  # the reader went away (e.g. piped into head): not an error
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except OSError as exc:                   # an output that cannot be written (read-only, full disk, name)
        if exc.filename is None and exc.errno is None:
            raise
        target = exc.filename or "an output file"
        print(f"rigval: error: cannot write {target}: {exc.strerror or exc}; nothing was left under its name",
              file=sys.stderr)
        return EXIT_INPUT
    except Exception:                        # a bug: keep the traceback for the report
        import traceback
        traceback.print_exc()
        print("rigval: internal error (exit 4); please report it with the traceback above", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
