"""``rigval trend``: trend report (HTML and PDF) of a rig over a date range."""

from __future__ import annotations

from pathlib import Path

from .common import (EXIT_INPUT, EXIT_OK, check_period, history_args, open_history, output_args, refuse_existing,
                     signatories, signatory_args)


def add_parser(sub) -> None:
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
    signatory_args(tr)
    output_args(tr, "replace existing files", None)
    history_args(tr)
    tr.set_defaults(func=run)


def run(args) -> int:
    """Write the trend report (HTML and PDF) of a rig over a date range (``rigval trend``)."""
    from ..history.trend_report import render_trend
    from ..io.dates import now_utc
    from ..protocols.acceptance import load_plan
    from ..io.errors import atomic_write
    check_period(args)
    out = Path(args.out)
    html_path, pdf_path = out.with_suffix(".html"), out.with_suffix(".pdf")
    if not args.force and refuse_existing("trend", html_path, pdf_path):
        return EXIT_INPUT
    html, pdf = render_trend(open_history(args, create=False), args.rig, args.since, args.until,
                             issued=now_utc().isoformat(), alpha=args.alpha,
                             laboratory={**load_plan().laboratory,
                                         **{k: v for k, v in (("name", args.lab), ("address", args.lab_address)) if v}},
                             signatories=signatories(args))
    with atomic_write(html_path, overwrite=args.force, encoding="utf-8") as fh:
        fh.write(html)
    with atomic_write(pdf_path, "wb", overwrite=args.force) as fh:
        fh.write(pdf)
    print(f"trend report: {html_path}, {pdf_path}")
    return EXIT_OK
