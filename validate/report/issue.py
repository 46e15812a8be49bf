"""Issuing a run's report: its id, its files, its revisions (a reissue), each checked against the results
sealed at the run. The command line's ``acceptance``, ``report`` and ``sign`` are thin layers over these."""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from ..io.errors import InputError, atomic_write

# a reissue's command-line corrections: the option's name -> the report field it corrects
AMENDABLE = {"lab": "laboratory.name", "customer": "customer.name", "performed_by": "sign.performed_by",
             "checked_by": "sign.checked_by", "authorised_by": "sign.authorised_by"}


def report_id(acc, when) -> str:
    """``RV-<date>-<time>-<6 hex>``: the issue time and a digest of the results' summaries.

    Parameters
    ----------
    acc : Acceptance, the run.
    when : datetime, the issue time (UTC).

    Returns
    -------
    str
    """
    digest = hashlib.sha256(json.dumps([r.summary for r in acc.results], sort_keys=True, default=str).encode())
    return f"RV-{when:%Y%m%d-%H%M%S}-{digest.hexdigest()[:6].upper()}"


def write_reports(acc_folder: Path, html_path: Path | None, pdf_path: Path, force: bool, final: bool = False,
                  acc=None, figures: dict | None = None):
    """Render the report of a saved acceptance folder to HTML and PDF (each written atomically), as issued
    (the issue date and revision recorded in ``acceptance.json``).

    Parameters
    ----------
    acc_folder : Path, the saved run.
    html_path : Path or None, where the HTML goes (None: not written).
    pdf_path : Path, where the PDF goes.
    force : bool, replace existing files.
    final : bool, the issue to be signed (no DRAFT mark, signature fields).
    acc : Acceptance, optional, the run already loaded from ``acc_folder``.
    figures : dict, optional, protocol name -> its figures as drawn when its result was made
        (``ProtocolResult.drawn_figures``), the same as those drawn from the saved results.

    Returns
    -------
    Acceptance
    """
    from ..io.dates import now_utc
    from ..protocols.acceptance import Acceptance
    from .render import record_attachments, render_html, render_pdf
    acc = acc or Acceptance.load(acc_folder)
    # runs saved before 0.3.0 recorded no issue date: a copy of one is issued when it is rendered
    html = render_html(acc, acc.info.get("issued") or now_utc().isoformat(), final=final, figures=figures)
    pdf = render_pdf(html, record_attachments(acc_folder), signature_fields=final)
    if html_path is not None:
        with atomic_write(html_path, overwrite=force, encoding="utf-8") as fh:
            fh.write(html)
    with atomic_write(pdf_path, "wb", overwrite=force) as fh:
        fh.write(pdf)
    return acc


def check_sealed_results(run: Path, acc, history) -> list[str]:
    """Refuse a run whose results differ from those sealed in ``history`` at the run.

    Parameters
    ----------
    run : Path, the run folder.
    acc : Acceptance, the run as loaded.
    history : History or None.

    Returns
    -------
    list of str, notes on what could not be checked (no history, no seal); empty when the seal was checked.

    Raises
    ------
    InputError
        Naming the first file that differs from its seal.
    """
    from ..protocols.acceptance import changed_since_seal
    if history is None:
        return ["no run history: the results cannot be checked against their seal"]
    rows = history.reports(acc.info.get("report_id"))
    run_ids = rows["run_id"].dropna().astype(int).unique() if len(rows) else []
    sealed = history.run_files(run_ids[0]) if len(run_ids) else {}
    if not sealed:
        return [f"the history holds no seal of report {acc.info.get('report_id')}'s results (recorded before "
                "0.4.0, or elsewhere): not checked"]
    changed = changed_since_seal(run, sealed)
    if changed:
        raise InputError(run / changed[0].split(":")[0], changed[0].split(": ", 1)[1], field="results",
                         expected=f"the results sealed at run {run_ids[0]} ({len(changed)} files differ: "
                                  f"{'; '.join(changed[:5])})",
                         hint="a reissue renders the results as measured; a changed result needs a new run")
    return []


@dataclass
class Reissue:
    """What a reissue did: the revision it superseded and the new one, where the superseded files are kept,
    the fields it changed, and notes (what could not be checked)."""

    report_id: str
    superseded: int
    revision: int
    kept: Path
    changes: list = field(default_factory=list)
    notes: list = field(default_factory=list)


def reissue(run, reason: str, amendments: dict | None = None, history=None, html: Path | None = None,
            pdf: Path | None = None) -> Reissue:
    """A new revision of ``run``'s report, superseding the current one (kept under ``revisions/rev<N>/``).

    Parameters
    ----------
    run : the acceptance run folder.
    reason : why (printed in the report's revision table).
    amendments : ``{field: value}`` corrections (see :data:`AMENDABLE`), recorded as the revision's changes.
    history : the :class:`~rigval.history.store.History` the revision is recorded in and whose seal the
        results are checked against (None: neither).
    html, pdf : where the new report goes (default the run's own ``report.html``, ``report.pdf``).

    Returns
    -------
    Reissue
    """
    from ..io.dates import now_utc
    from ..protocols.acceptance import Acceptance, amended_info
    run = Path(run)
    acc = Acceptance.load(run)
    notes = check_sealed_results(run, acc, history)
    old = int(acc.info.get("revision", 1))
    now = now_utc().isoformat()
    info, changes = amended_info(acc.info, amendments or {})
    acc.info = {**info, "revision": old + 1, "issued": now,
                "revisions": [*acc.info.get("revisions", []), {"revision": old + 1, "issued": now,
                                                              "reason": reason, "supersedes": old,
                                                              "changes": changes}]}
    kept = run / "revisions" / f"rev{old}"
    kept.mkdir(parents=True, exist_ok=True)
    for f in (run / "report.html", run / "report.pdf", run / "report-signed.pdf"):
        if f.exists():
            os.replace(f, kept / f.name)
    with atomic_write(run / "acceptance.json", overwrite=True, encoding="utf-8") as fh:
        fh.write(acc.document())
    pdf = pdf or run / "report.pdf"
    write_reports(run, html or run / "report.html", pdf, True, acc=acc)
    if history is not None:
        history.record_report(acc.info["report_id"], old + 1, "draft", pdf, now, reason=reason, supersedes=old)
    return Reissue(acc.info["report_id"], old, old + 1, kept, changes, notes)
