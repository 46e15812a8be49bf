"""``rigval check``: interim check against the accepted baseline, recorded in the history."""

from __future__ import annotations

import json
import math

from .common import (EXIT_FAILED, EXIT_INCONCLUSIVE, EXIT_OK, history_args, named_sessions, open_history, output_args,
                     session_args)


def add_parser(sub) -> None:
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
    output_args(ck, "")
    history_args(ck)
    session_args(ck)
    ck.set_defaults(func=run)


def run(args) -> int:
    """Run the interim check against the accepted baseline and record it in the history (``rigval check``)."""
    from ..history.record import record_results
    from ..history.store import RunKind
    from ..history.trend import RECALIBRATE, WITHIN, compare_with_baseline, recommendation
    from ..io.dates import now_utc, parse_when
    from ..protocols import DEFAULT_CHECK, load_spec, protocol_for, run_protocol
    when = (parse_when(args.date, "--date", latest=now_utc()) if args.date else now_utc()).isoformat()
    history = open_history(args)
    spec = load_spec(args.protocol or DEFAULT_CHECK)
    sessions = named_sessions(args.session, protocol_for(spec.name).session_parts, args=args)
    result = run_protocol(spec, sessions or None)
    rig = args.rig or next((s.get("rig_serial", "") for s in result.sessions), "")
    base = history.baseline(rig)              # looked up before this check is recorded
    run_id = record_results(history, [result], kind=RunKind.CHECK, protocol=spec.name, protocol_version=spec.version,
                            outcome=result.outcome, run_date=when, rig_serial=rig, operator=args.operator or "",
                            is_baseline=args.baseline)
    from ..history.metrics import result_metrics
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
