"""Numbers as the GUM states them (JCGM 100:2008, 7.2.6): an uncertainty to at most two significant
digits, rounded up (never stating less doubt than computed), and the result rounded to the same
decimal place, so that a reader can recompute a verdict from what is printed.
"""

from __future__ import annotations

import math


def uncertainty_decimals(U: float) -> int:
    """Decimal places that leave ``U`` two significant digits.

    Parameters
    ----------
    U : float, > 0.

    Returns
    -------
    int, the decimal places (negative: tens, hundreds ...).
    """
    return 1 - math.floor(math.log10(U))


def round_up(x: float, decimals: int) -> float:
    """``x`` rounded up (towards +inf) to ``decimals`` places, free of binary noise (0.1 + 0.2 stays 0.3).

    Parameters
    ----------
    x : float
    decimals : int, negative for tens, hundreds ...

    Returns
    -------
    float
    """
    scale = 10.0 ** decimals
    return math.ceil(round(x * scale, 9)) / scale


def _text(x: float, decimals: int) -> str:
    if decimals > 0:
        return f"{x:.{decimals}f}"
    return f"{round(x, decimals):.0f}"


def _decimals(U: float) -> int:
    """Places for ``U`` rounded up to two significant digits, after any carry (0.0995 -> 0.10, not 0.100)."""
    d = uncertainty_decimals(U)
    return min(d, uncertainty_decimals(round_up(U, d)))


def with_uncertainty(value: float, U: float, U_low: float | None = None) -> tuple[str, str, str | None]:
    """``(value, U, U_low)`` as text: the uncertainties rounded up to at most two significant digits (an
    asymmetric pair at the places of the larger), the value rounded to the same decimal place. A zero or
    non-finite U leaves the value with 4 significant digits and U as it is (``0``, ``inf``).

    Parameters
    ----------
    value : float, the measured value.
    U : float, its expanded uncertainty (the upper one of an asymmetric pair).
    U_low : float, optional, the lower one.

    Returns
    -------
    value, U, U_low : str, str and str or None (None without ``U_low``).
    """
    us = [u for u in (U, U_low) if u is not None and math.isfinite(u) and u > 0]
    if not us or not math.isfinite(value):
        v = f"{value:.4g}" if math.isfinite(value) else ("inf" if math.isinf(value) else "-")
        return v, _plain(U), None if U_low is None else _plain(U_low)
    d = min(_decimals(u) for u in us)
    return (_text(round(value, d), d), _text(round_up(U, d), d) if U > 0 else _plain(U),
            None if U_low is None else (_text(round_up(U_low, d), d) if U_low > 0 else _plain(U_low)))


def _plain(x) -> str:
    if x is None:
        return "-"
    if not math.isfinite(x):
        return "inf" if math.isinf(x) else "-"
    return "0" if x == 0 else f"{x:.2g}"
