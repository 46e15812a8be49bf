"""``rigval report``: render the report again from saved results, or reissue it as a new revision."""

from __future__ import annotations

import sys
from pathlib import Path

from ..io.errors import InputError
from .common import EXIT_INPUT, EXIT_OK, history_args, output_args, recording_history, refuse_existing, signatory_args


def _amendments(args) -> dict:
    """The report fields a reissue corrects, from the command line: ``{field: new value}``."""
    from ..report.issue import AMENDABLE
    return {path: getattr(args, key) for key, path in AMENDABLE.items() if getattr(args, key, None)}


def add_parser(sub) -> None:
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
    signatory_args(rp)
    output_args(rp, "replace existing report files", None)
    history_args(rp)
    rp.set_defaults(func=run)


def run(args) -> int:
    """Render a saved run's report again: to other files, the same revision; over the run's own report, a
    new revision (``--force --reason``), the superseded files kept under ``revisions/``."""
    from ..protocols.acceptance import Acceptance
    from ..report.issue import reissue, write_reports
    run = Path(args.run)
    own_html, own_pdf = run / "report.html", run / "report.pdf"
    html = Path(args.html) if args.html else own_html
    pdf = Path(args.pdf) if args.pdf else own_pdf
    if not args.force and refuse_existing("report", html, pdf):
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
    done = reissue(run, args.reason, _amendments(args), recording_history(args), html, pdf)
    for note in done.notes:
        print(f"note: {note}", file=sys.stderr)
    old, kept = done.superseded, done.kept
    print(f"report {done.report_id} revision {done.revision} (supersedes revision {old}, kept in {kept}): "
          f"{html}, {pdf}")
    return EXIT_OK
