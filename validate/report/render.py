"""Acceptance reports: one Jinja2 template, a self-contained HTML file and its PDF.

The HTML embeds its stylesheet and figures (data URIs) and needs no network and no
JavaScript. The PDF is the same HTML printed by WeasyPrint with the print stylesheet:
every page carries the report id and "Page x of y". Everything in a report comes from
the saved results, so :func:`render_html` of a reloaded :class:`Acceptance` gives the
same bytes, apart from the issue timestamp (``issued``), which is passed in.
User-supplied text (metadata, file names) is escaped by the template engine.
"""

from __future__ import annotations

import base64
import json

import jinja2
import numpy as np
import pandas as pd

from .. import __version__
from ..metrology.decision import RULE_TEXT
from ..resources import template_dir
from ..protocols import protocol_for
from .figures import figures_for, png_bytes
from .numbers import with_uncertainty

def fmt(v) -> str:
    """A table cell: 4 significant digits for floats, as is otherwise."""
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        if not np.isfinite(v):
            return "inf" if np.isinf(v) else "-"
        if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
            return f"{v:.3e}"
        return f"{v:.4g}"
    return "" if v is None else str(v)


def _table(df: pd.DataFrame, caption: str, columns):
    cols = [c for c in (columns or list(df.columns)) if c in df.columns]
    rows = [[{"text": fmt(v), "cls": "num" if isinstance(v, (int, float, np.number)) and not isinstance(v, bool)
              else ""} for v in rec] for rec in df[cols].itertuples(index=False)]
    return {"caption": caption, "columns": cols, "rows": rows}


def _limit_text(v) -> str:
    parts = [fmt(x) for x in (v.lower_limit, v.upper_limit) if x is not None]
    return (" .. ".join(parts) if len(parts) == 2 else ("<= " if v.upper_limit is not None else ">= ") + parts[0]) \
        + f" {v.unit}"


def _first(results, key, default=""):
    for r in results:
        s = r.provenance.get("session") or {}
        if s.get(key):
            return s[key]
        for s in r.provenance.get("sessions", []):
            if s.get(key):
                return s[key]
    return default


def context(acc, issued: str) -> dict:
    """Everything the template shows, from an :class:`~rigval.protocols.acceptance.Acceptance`."""
    info, plan, results = acc.info, acc.plan, acc.results
    verdicts, sections, methods, inputs, instruments, spot_stages = [], [], [], [], [], []
    fig_no = 0
    for r in results:
        for v in r.verdicts:
            verdicts.append({"protocol": r.protocol, "criterion": v.criterion, "value": _value_text(v), "unit": v.unit,
                             "U": _uncertainty_text(v), "uncertainty": v.uncertainty, "limit": _limit_text(v),
                             "outcome": v.outcome})
        figs = []
        for caption, fig in figures_for(r):
            fig_no += 1
            figs.append({"number": fig_no, "caption": caption, "data": base64.b64encode(png_bytes(fig)).decode()})
        protocol = protocol_for(r.protocol)
        sections.append({"name": r.protocol, "version": r.version, "title": r.title, "outcome": r.outcome,
                         "figures": figs, "notes": list(r.notes),
                         "tables": [_table(r.tables[t], c, cols) for t, c, cols in (protocol.tables if protocol else ())
                                    if t in r.tables]})
        spec = r.spec
        seeds = {}
        for k, v in (spec.get("scenario") or {}).items():
            if isinstance(v, dict) and "seed" in v:
                seeds[k] = v["seed"]
        if "seed" in spec.get("parameters", {}):
            seeds["parameters"] = spec["parameters"]["seed"]
        methods.append({"name": r.protocol, "version": r.version, "title": r.title, "path": spec.get("path", ""),
                        "sha256": spec.get("sha256", ""), "text": spec.get("text", ""),
                        "parameters": ", ".join(f"{k} = {fmt(v) if not isinstance(v, list) else v}"
                                                for k, v in spec.get("parameters", {}).items()),
                        "seeds": json.dumps(seeds, sort_keys=True) if seeds else "none"})
        sessions = [r.provenance["session"]] if "session" in r.provenance else r.provenance.get("sessions", [])
        for s in sessions:
            for name, h in sorted((s.get("files_sha256") or {}).items()):
                inputs.append({"protocol": r.protocol, "name": f"{s.get('session_id', '')}: {name}", "sha256": h})
            stage = (s.get("derived") or {}).get("detections")
            if stage:
                spot_stages.append(_spot_stage(r.protocol, s.get("session_id", ""), stage))
            for inst in s.get("instruments", []) or []:
                if inst not in instruments:
                    instruments.append(inst)
    rules = sorted({v.rule for r in results for v in r.verdicts})
    # the rig and field are described by the result that holds their layout (and the session's file hashes)
    layout = next((r for r in results if "layout_cameras" in r.tables), None)
    files = ((layout.provenance.get("session") or {}).get("files_sha256") or {}) if layout else {}
    rig_file = next((k for k in files if k.startswith("rig.yaml")), "")
    field_file = next((k for k in files if k.startswith("control_field")), "")
    leds = layout.tables.get("layout_leds") if layout else None
    synthetic = any((r.provenance.get("session") or {}).get("synthetic") for r in results) or \
        any(s.get("synthetic") for r in results for s in r.provenance.get("sessions", []))
    deviations = list(info.get("deviations", []))
    if synthetic:
        deviations.insert(0, "Synthetic data: the sessions were generated by the suite's simulator from each "
                             "protocol's scenario (seeded); no physical measurement was made. The reference "
                             "instruments listed are simulated.")
    if not deviations:
        deviations = ["none"]
    env = info.get("environment") or _first(results, "environment", {}) or {}
    return {
        "title": plan.get("title", "Acceptance test"), "report_id": info["report_id"], "issued": issued,
        "outcome": acc.outcome,
        "verdicts": verdicts, "rule_text": " ".join(RULE_TEXT[r] for r in rules),
        # a plan may leave them out: the report says so rather than fail
        "lab": {"name": "not stated", "address": "", **(info.get("laboratory") or plan.get("laboratory") or {})},
        "customer": {"name": "not stated", "address": "", **(info.get("customer") or plan.get("customer") or {})},
        "rig": {"serial": info.get("rig_serial") or _first(results, "rig_serial"),
                "calibration_id": _first(results, "calibration_id"),
                "cameras": len(layout.tables["layout_cameras"]) if layout is not None else "",
                "calibration_file": rig_file, "calibration_sha256": files.get(rig_file, "")},
        "field": {"n": len(leds) if leds is not None else "", "file": field_file,
                  "sha256": files.get(field_file, ""),
                  "survey": (f"standard uncertainty up to {leds['sigma_mm'].max():.3g} mm per coordinate"
                             if leds is not None else "")},
        "site": info.get("site") or _first(results, "site"),
        "operator": info.get("operator") or _first(results, "operator"),
        "test_date": info.get("test_date", ""),
        "data_kind": "synthetic sessions (simulator)" if synthetic else "captured sessions", "synthetic": synthetic,
        "methods": methods, "environment": sorted((str(k), fmt(v)) for k, v in env.items()),
        "instruments": instruments or [{"role": "none", "maker": "", "model": "", "serial": "", "certificate": "",
                                        "due_date": "", "uncertainty": ""}],
        "deviations": deviations, "sections": sections,
        "sign": {**{"performed_by": "", "checked_by": "", "authorised_by": ""}, **(plan.get("report") or {}),
                 **(info.get("sign") or {})},
        "software": _software_text(results),
        "command_line": info.get("command_line", ""), "raw_results": info.get("raw_results", "results/"),
        "plan": plan, "inputs": inputs, "spot_stages": spot_stages,
    }


def _spot_stage(protocol: str, session_id: str, stage: dict) -> dict:
    """The spot-extraction stage of an image session, for the report: what ran and per-camera quality."""
    q = pd.DataFrame(stage.get("quality") or {})
    first = [c for c in ("camera", "frames", "spots_per_frame", "min_spots", "clipped_spots") if c in q]
    q = q[first + sorted(c for c in q.columns if c not in first)]
    columns = [c.replace("rejected_", "rejected: ").replace("_", " ") for c in q.columns]
    rows = [[fmt(v) if isinstance(v, float) else v for v in row] for row in q.itertuples(index=False)]
    ex = stage.get("executor") or {}
    params = stage.get("spot_extraction") or {}
    return {"protocol": protocol, "session": session_id, "frames": stage.get("frames", ""),
            "images": len(stage.get("images_sha256") or {}),
            "executor": f"{ex.get('kind', '?')} x {ex.get('workers', '?')}" + (f" at {ex['address']}"
                                                                              if ex.get("address") else ""),
            "parameters": ", ".join(f"{k} = {v}" for k, v in params.items()), "columns": columns, "rows": rows}


def _value_text(v) -> str:
    """A verdict's result rounded to the decimal place of its uncertainty (GUM 7.2.6)."""
    return with_uncertainty(v.value, v.U, _asymmetric_low(v))[0]


def _asymmetric_low(v):
    return v.U_low if v.U_low is not None and np.isfinite(v.U_low) and not np.isclose(v.U_low, v.U) else None


def _uncertainty_text(v) -> str:
    """A verdict's uncertainty as stated: U, or -U_low / +U where it is not symmetric, at most two significant
    digits (rounded up), with its unit."""
    _, U, U_low = with_uncertainty(v.value, v.U, _asymmetric_low(v))
    return f"-{U_low} / +{U} {v.unit}" if U_low is not None else f"{U} {v.unit}"


def _software_text(results) -> str:
    """The software the results were computed with, as they recorded it (not the rendering environment's)."""
    env = next((r.provenance["software"] for r in results if "software" in r.provenance), None)
    if env is None:                         # results saved before 0.2.0 recorded nothing
        return f"not recorded in the results (rendered with rigval {__version__})"
    libs = "; ".join(f"{k} {v}" for k, v in env.get("libraries", {}).items())
    return f"rigval {env['rigval']}; Python {env['python']}; {libs}; {env['platform']}; computer {env['computer']}"


def render_template(name: str, ctx: dict) -> str:
    """Render a template of ``reports/`` with autoescaping (user text never becomes markup)."""
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(template_dir())),
                             autoescape=jinja2.select_autoescape(["html", "j2"], default=True),
                             undefined=jinja2.StrictUndefined, keep_trailing_newline=True)
    env.filters["css"] = lambda s: str(s).replace(" ", "-")
    return env.get_template(name).render(css=(template_dir() / "report.css").read_text(), **ctx)


def render_html(acc, issued: str) -> str:
    return render_template("acceptance.html.j2", context(acc, issued))


def render_pdf(html: str, attachments=()) -> bytes:
    """The PDF/A-3b of a report's HTML (WeasyPrint, print stylesheet), with ``attachments`` embedded as
    associated files: ``(name, bytes, relationship)`` triples, relationship ``Data`` (the raw results) or
    ``Source`` (the protocol files), so that the one file is the whole record."""
    import weasyprint
    files = [weasyprint.Attachment(string=data, name=name, relationship=rel, description=f"{rel.lower()}: {name}")
             for name, data, rel in attachments]
    return weasyprint.HTML(string=html, base_url=str(template_dir())).write_pdf(
        pdf_variant="pdf/a-3b", attachments=files)


def record_attachments(folder) -> list:
    """The files of a saved run (``acceptance.json``, each result's ``result.json`` and CSV tables) as
    ``Data`` and each protocol file as it was run (from the results) as ``Source``, for :func:`render_pdf`."""
    import json
    from pathlib import Path
    folder = Path(folder)
    out = [(p.relative_to(folder).as_posix(), p.read_bytes(), "Data") for p in sorted(folder.rglob("*"))
           if p.is_file() and p.suffix in (".json", ".csv")]
    for p in sorted(folder.glob("results/*/result.json")):
        spec = json.loads(p.read_text(encoding="utf-8")).get("spec", {})
        if spec.get("text"):
            out.append((f"protocols/{spec.get('protocol', p.parent.name)}.yaml", spec["text"].encode("utf-8"), "Source"))
    return out
