"""Acceptance reports: one Jinja2 template, a self-contained HTML file and its PDF.

The HTML embeds its stylesheet and figures (data URIs) and needs no network and no
JavaScript. The PDF is the same HTML printed by WeasyPrint with the print stylesheet:
every page carries the report id and "Page x of y". Everything in a report comes from
the saved results (:func:`.content.context`), so :func:`render_html` of a reloaded
:class:`Acceptance` gives the same bytes, apart from the issue timestamp (``issued``),
which is passed in. User-supplied text (metadata, file names) is escaped by the template engine.
"""

from __future__ import annotations

import jinja2
import markupsafe

from ..resources import template_dir
from .content import context


def css_string(text) -> markupsafe.Markup:
    """User text inside a CSS string of the page's running header: quotes, backslashes, line breaks and
    markup escaped as CSS escapes, so that nothing ends the string or the style element.

    Parameters
    ----------
    text : the user's text (any object; its ``str``).

    Returns
    -------
    markupsafe.Markup, the escaped text, safe inside the template.
    """
    out = "".join(f"\\{ord(ch):x} " if ch in '"\\<>&\n\r' or ord(ch) < 32 else ch for ch in str(text))
    return markupsafe.Markup(out)


def render_template(name: str, ctx: dict) -> str:
    """Render a template of ``reports/`` with autoescaping (user text never becomes markup).

    Parameters
    ----------
    name : str, the template's file name.
    ctx : dict, its variables.

    Returns
    -------
    str
    """
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(template_dir())),
                             autoescape=jinja2.select_autoescape(["html", "j2"], default=True),
                             undefined=jinja2.StrictUndefined, keep_trailing_newline=True)
    env.filters["css"] = lambda s: str(s).replace(" ", "-")
    env.filters["css_string"] = css_string
    return env.get_template(name).render(css=(template_dir() / "report.css").read_text(), **ctx)


def render_html(acc, issued: str, final: bool = False, figures: dict | None = None) -> str:
    """The report's HTML.

    Parameters
    ----------
    acc, issued, final, figures : as :func:`context` takes them.

    Returns
    -------
    str, the HTML (self-contained: styles and figures inline).
    """
    return render_template("acceptance.html.j2", context(acc, issued, final, figures))


def render_pdf(html: str, attachments=(), signature_fields: bool = False) -> bytes:
    """The PDF/A-3b of a report's HTML (WeasyPrint, print stylesheet), with ``attachments`` embedded as
    associated files: ``(name, bytes, relationship)`` triples, relationship ``Data`` (the raw results) or
    ``Source`` (the protocol files), so that the one file is the whole record. ``signature_fields``: a
    visible, empty signature field over each cell ``id="sig-<signatory>"`` (a report rendered for signing).

    Parameters
    ----------
    html : str, the report's HTML (:func:`render_html`).
    attachments : iterable of ``(name, bytes, relationship)``.
    signature_fields : bool.

    Returns
    -------
    bytes, the PDF.
    """
    import weasyprint
    files = [weasyprint.Attachment(string=data, name=name, relationship=rel, description=f"{rel.lower()}: {name}")
             for name, data, rel in attachments]
    options = {"pdf_variant": "pdf/a-3b", "attachments": files}
    doc = weasyprint.HTML(string=html, base_url=str(template_dir())).render(**options)
    pdf = doc.write_pdf(**options)
    if signature_fields:
        from .signing import add_fields
        pdf = add_fields(pdf, _signature_boxes(doc))
    return pdf


def _signature_boxes(doc) -> dict:
    """Where each signature cell was laid out: signatory -> (page index, (x1, y1, x2, y2)) in PDF points."""
    px = 0.75                                      # PDF points per CSS px
    out = {}
    for number, page in enumerate(doc.pages):
        for box in page._page_box.descendants():
            ident = box.element.get("id", "") if box.element is not None else ""
            if ident.startswith("sig-") and type(box).__name__ == "TableCellBox" and ident[4:] not in out:
                x, y = box.border_box_x(), box.border_box_y()
                w, h = box.border_width(), box.border_height()
                out[ident[4:]] = (number, tuple(round(v) for v in (x * px, (page.height - y - h) * px,
                                                                    (x + w) * px, (page.height - y) * px)))
    return out


def record_attachments(folder) -> list:
    """The files of a saved run (``acceptance.json``, each result's ``result.json`` and CSV tables) as
    ``Data`` and each protocol file as it was run (from the results) as ``Source``, for :func:`render_pdf`.

    Parameters
    ----------
    folder : path of the saved run.

    Returns
    -------
    list of ``(name, bytes, relationship)``.
    """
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
