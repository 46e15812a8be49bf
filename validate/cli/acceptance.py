"""``rigval acceptance``: run the acceptance plan and write the HTML and PDF report."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from .common import (EXIT_INPUT, history_args, named_sessions, open_history, outcome_exit, output_args, refuse_existing,
                     session_args, session_folders, signatories, signatory_args)


def add_parser(sub) -> None:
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
    signatory_args(ac)
    ac.add_argument("--received", metavar="DATE", help="date the item was received (ISO)")
    output_args(ac, "replace an existing output folder")
    history_args(ac)
    ac.add_argument("--no-history", action="store_true", help="do not record the run in the history")
    ac.add_argument("--not-baseline", action="store_true",
                    help="do not make a conforming run the rig's accepted baseline")
    ac.add_argument("--date", help="date of the test (ISO date or date-time, UTC unless an offset is given; "
                                   "not in the future), default now")
    session_args(ac)
    ac.set_defaults(func=run)


def run(args) -> int:
    """Run the acceptance plan and write the HTML and PDF report (``rigval acceptance``)."""
    from ..io.dates import now_utc, parse_when
    from ..metrology.decision import CONFORMS
    from ..io.errors import atomic_folder
    from ..protocols.acceptance import load_plan, refuse_expired_instruments, run_acceptance, session_dates
    from ..report import issue
    now = now_utc()
    when = parse_when(args.date, "--date", latest=now) if args.date else now
    received = parse_when(args.received, "--received", latest=now).date().isoformat() if args.received else None
    plan = load_plan(args.plan)
    folders = session_folders(args.session, plan.protocols)
    if not args.force and refuse_existing("acceptance", args.out):
        return EXIT_INPUT
    from tqdm import tqdm
    from ..estimator import warm_up
    from ..parallel import executor
    # one pool reads the sessions' images and runs the protocols; it compiles what both need first
    with executor(args.workers, args.scheduler, warm_up=warm_up.tasks_for(folders.values())) as (ex, ex_info):
        sessions = named_sessions(args.session, plan.protocols, args=args, pool=(ex, ex_info))
        refuse_expired_instruments(plan, sessions)
        history = None if args.no_history else open_history(args)    # every output is checked before the work
        with tqdm(desc="acceptance", unit="step", disable=not sys.stderr.isatty(), leave=False) as bar:
            acc = run_acceptance(plan, sessions, progress=bar.update, simulate=args.simulate, executor=ex,
                                 draw_figures=True)
    for r in acc.results:
        r.provenance["executor"] = ex_info.to_dict()
    report_id = issue.report_id(acc, now)
    out = Path(args.out) if args.out else Path("rigval-acceptance") / report_id
    if not args.force and refuse_existing("acceptance", out):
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
                "sign": signatories(args)}
    if history is not None:                       # the chain's head at issue: a copy is checked against it
        head_run, head = history.head()
        acc.info["history_head"] = {"run_id": head_run, "sha256": head, "history": str(history.path.resolve())}
    figures = {r.protocol: r.drawn_figures for r in acc.results}
    with atomic_folder(out, overwrite=args.force) as tmp:
        acc.save(tmp)
        acc = issue.write_reports(tmp, tmp / "report.html", tmp / "report.pdf", force=True, figures=figures)
    run_id = None
    if history is not None:
        from ..history.record import record_results
        from ..history.store import RunKind
        from ..protocols.acceptance import seal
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
    return outcome_exit(acc.outcome)
