"""Decision rules for statements of conformity (ISO 14253-1, ILAC-G8:09/2019).

Guarded acceptance (the default): guard band w = U. A result conforms only when it lies
inside the limits by at least U; it does not conform only when it lies outside them by
at least U; otherwise the statement is inconclusive. Simple acceptance (w = 0, "shared
risk") only when the user declares it. Every verdict carries its rule, its guard band,
its margin and the specific risk of a wrong decision under a normal model.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

CONFORMS = "conforms"
DOES_NOT_CONFORM = "does not conform"
INCONCLUSIVE = "inconclusive"
RULES = ("guarded", "simple")

RULE_TEXT = {
    "guarded": ("Guarded acceptance after ISO 14253-1 / ILAC-G8, guard band w = U: conformity is stated only "
                "when the result is inside the limit by at least U; non-conformity only when it is outside by at "
                "least U. The probability of a false acceptance is below 2.5 % (k = 2, normal model)."),
    "simple": ("Simple acceptance (shared risk, w = 0), as declared by the customer: the result is compared with "
               "the limit directly. Near the limit the probability of a false acceptance approaches 50 %."),
}


@dataclass
class Verdict:
    """A statement of conformity for one criterion.

    value : the result; U : its expanded uncertainty (same unit); limits : (low, high),
    either may be None; margin : distance from the result to the nearest limit (positive
    inside); guard_band : w; risk : probability that the true value lies on the other
    side of the nearest limit (normal, u = U / k).
    """

    criterion: str
    value: float
    U: float
    unit: str
    lower_limit: float | None
    upper_limit: float | None
    rule: str
    guard_band: float
    margin: float
    outcome: str
    risk: float
    k: float = 2.0

    @property
    def rule_text(self) -> str:
        return RULE_TEXT[self.rule]

    def to_dict(self) -> dict:
        d = asdict(self)
        d["rule_text"] = self.rule_text
        return d


def decide(value: float, U: float, *, upper: float | None = None, lower: float | None = None,
           rule: str = "guarded", criterion: str = "", unit: str = "", k: float = 2.0) -> Verdict:
    """State conformity of ``value`` +- ``U`` with the limits ``[lower, upper]``.

    Raises
    ------
    ValueError for an unknown rule, no limit, or a negative or non-finite U.
    """
    if rule not in RULES:
        raise ValueError(f"unknown decision rule {rule!r}; expected one of {RULES}")
    if upper is None and lower is None:
        raise ValueError("a decision needs at least one limit")
    if not (np.isfinite(U) and U >= 0):
        raise ValueError(f"expanded uncertainty must be a finite number >= 0, got {U}")
    w = U if rule == "guarded" else 0.0
    margins = []
    if upper is not None:
        margins.append(upper - value)
    if lower is not None:
        margins.append(value - lower)
    margin = float(min(margins))
    if margin >= w and (w > 0 or margin >= 0):
        outcome = CONFORMS
    elif margin <= -w and (w > 0 or margin < 0):
        outcome = DOES_NOT_CONFORM
    else:
        outcome = INCONCLUSIVE
    u = U / k if U > 0 else 0.0
    if u > 0:
        p_outside = float(stats.norm.sf(margin / u))   # true value beyond the nearest limit
    else:
        p_outside = 0.0 if margin > 0 else 1.0
    risk = p_outside if outcome == CONFORMS else (1.0 - p_outside if outcome == DOES_NOT_CONFORM
                                                  else min(p_outside, 1.0 - p_outside))
    return Verdict(criterion, float(value), float(U), unit, lower, upper, rule, float(w), margin, outcome,
                   risk, k)


def overall(verdicts) -> str:
    """Overall statement: conforms only when every criterion conforms; any non-conformity wins."""
    outcomes = [v.outcome for v in verdicts]
    if not outcomes:
        return INCONCLUSIVE
    if DOES_NOT_CONFORM in outcomes:
        return DOES_NOT_CONFORM
    if all(o == CONFORMS for o in outcomes):
        return CONFORMS
    return INCONCLUSIVE
