"""The figures' common style (matplotlib, headless): colours for the paper, this rig and others.

Each protocol makes its own figures from its result object alone (``Protocol.figures``), importing
``plt`` and the colours from here when a figure is drawn, so that importing a protocol does not
import matplotlib.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

PAPER = "#b0b0b0"
OURS = "#1f5fa8"
OTHER = "#d9822b"
plt.rcParams.update({"font.size": 9, "axes.grid": True, "grid.alpha": 0.3, "figure.dpi": 100,
                     "svg.hashsalt": "rigval", "axes.spines.top": False, "axes.spines.right": False,
                     "text.parse_math": False})       # names from the data ('$cam$') are text, never mathtext
