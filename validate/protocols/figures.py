"""The figures' common style (matplotlib, headless): colours for the paper, this rig and others.

Each protocol makes its own figures from its result object alone (``Protocol.figures``), importing
``plt`` and the colours from here when a figure is drawn, so that importing a protocol does not
import matplotlib. :func:`svg_text` renders a figure as the report embeds it, and :func:`drawn_figures`
all of a result's (the acceptance draws them as soon as a result is made, while the others are computed).
"""

from __future__ import annotations

import base64
import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

PAPER = "#b0b0b0"
OURS = "#1f5fa8"
OTHER = "#d9822b"
plt.rcParams.update({"font.size": 9, "axes.grid": True, "grid.alpha": 0.3, "figure.dpi": 100,
                     "svg.hashsalt": "rigval", "axes.spines.top": False, "axes.spines.right": False,
                     "text.parse_math": False})       # names from the data ('$cam$') are text, never mathtext


def legend_below(fig, ncol: int = 4) -> None:
    """One legend for the whole figure, under its axes: a legend never hides data. Entries of all axes,
    each label once.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    ncol : int, the legend's columns.
    """
    seen = {}
    for ax in fig.axes:
        for h, label in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(label, h)
    if seen:
        # under the lowest tick label or axis label of any axes (rotated labels reach below the figure)
        renderer = fig.canvas.get_renderer()
        bottom = min([0.0] + [ax.get_tightbbox(renderer).transformed(fig.transFigure.inverted()).y0
                              for ax in fig.axes])
        fig.legend(list(seen.values()), list(seen), loc="upper center", bbox_to_anchor=(0.5, bottom - 0.01),
                   ncol=ncol, fontsize=7, frameon=False)


def plain_log_axis(ax) -> None:
    """Tick labels of a log y axis as plain numbers (mathtext is off: data names are never parsed).

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    """
    from matplotlib import ticker
    ax.yaxis.set_major_locator(ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_formatter(ticker.NullFormatter())


def svg_text(fig) -> str:
    """The figure as SVG, base64-encoded for a data URI, and closed. Reproducible (no date in the file, fixed
    element ids), so that the PDF stays sharp at any zoom and a re-rendered report is byte-identical. Its
    text stays text (``svg.fonttype: none``), set by the PDF engine in the report's embedded fonts:
    searchable, and a fifth quicker to draw than glyphs written out as paths.

    Parameters
    ----------
    fig : matplotlib.figure.Figure, closed after.

    Returns
    -------
    str, base64 of the SVG.
    """
    buf = io.BytesIO()
    with plt.rc_context({"svg.hashsalt": "rigval", "svg.fonttype": "none"}):
        fig.savefig(buf, format="svg", bbox_inches="tight", metadata={"Date": None, "Creator": None})
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


def drawn_figures(result, protocol) -> list[tuple[str, str]]:
    """``(caption, svg_text)`` of each of ``protocol``'s figures (``Protocol.figures``) of ``result``: the
    report's figures, drawn once, wherever the result is.

    Parameters
    ----------
    result : ProtocolResult
    protocol : Protocol or None (None: no figures).

    Returns
    -------
    list of ``(caption, svg_text)``.
    """
    return [(caption, svg_text(fn(result))) for caption, fn in (protocol.figures if protocol else ())]
