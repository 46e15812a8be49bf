"""``rigval history``: list, export or verify the recorded runs; list the reports issued."""

from __future__ import annotations

import json
from pathlib import Path

from ..io.errors import InputError
from .common import EXIT_FAILED, EXIT_INPUT, EXIT_OK, check_period, history_args, output_args, refuse_existing


def _head_argument(value):
    """``--head``: a link (64 hex digits) or an acceptance run folder, whose report states the head at its issue."""
    import re
    from ..io.errors import InputError
    if value is None:
        return None
    if re.fullmatch(r"[0-9a-fA-F]{64}", value.strip()):
        return value.strip()
    folder = Path(value)
    if (folder / "acceptance.json").is_file():
        from ..protocols.acceptance import Acceptance
        stated = Acceptance.load(folder).info.get("history_head")
        if stated is not None:
            return stated.get("sha256") or ""          # "": the history was empty at the issue
        raise InputError(folder / "acceptance.json", "states no history head (issued before 0.4.0, or with no "
                         "history)", field="info.history_head", expected="a run issued with a history")
    raise InputError(value, "is neither a chain link nor an acceptance run folder", field="--head",
                     expected="the 64 hex digits of a link (rigval history verify prints the last), or a run folder")


def add_parser(sub) -> None:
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
    output_args(hi, "export: replace an existing file", "list: JSON records")
    history_args(hi)
    hi.set_defaults(func=run)


def run(args) -> int:
    """List, export or verify the recorded runs; list the reports issued (``rigval history``)."""
    from ..history.store import History
    history = History(args.history, create=False)
    check_period(args)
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
        if not args.force and refuse_existing("history", args.csv):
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
