"""Decision rules for statements of conformity (ISO 14253-1, ILAC-G8:09/2019).

Guarded acceptance (the default): guard band w = U. A result conforms only when it lies
inside the limits by at least U; it does not conform only when it lies outside them by
at least U; otherwise the statement is inconclusive. Simple acceptance (w = 0, "shared
risk") only when the user declares it. Every verdict carries its rule, its guard band,
its margin and the specific risk of the statement made, from both tails of the stated distribution
(normal, or Student's t where k came from one, with u = U / k, unless the caller gives another); an
inconclusive statement has none. A verdict whose model a consistency test rejects is withheld
(:func:`withheld`): inconclusive, with the reason.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

from ..vocabulary import Vocabulary



class Outcome(Vocabulary):
    """A verdict's outcome (ISO/IEC 17025 7.8.6, ILAC G8)."""
    CONFORMS = "conforms"
    DOES_NOT_CONFORM = "does not conform"
    INCONCLUSIVE = "inconclusive"


class Rule(Vocabulary):
    """How a verdict was reached: a decision rule (ISO 14253-1, ILAC G8) a protocol chooses, or a consistency test."""
    GUARDED = "guarded"
    SIMPLE = "simple"
    TEST = "test"          # a chi-square test of residuals against their stated uncertainties (no limit, no U)


CONFORMS, DOES_NOT_CONFORM, INCONCLUSIVE = Outcome
#: the decision rules a protocol file may state
RULES = (Rule.GUARDED, Rule.SIMPLE)
#: how a consistency test's verdict names its uncertainty (results before 0.4.0 recorded its rule as guarded)
CONSISTENCY_TEST = "chi-square test"

# what a verdict's specific risk is, printed beside every criterion (Annex A1 of the report)
RISK_TEXT = ("The specific risk of a conforming result is the probability that the true value lies outside the "
             "limits; of a non-conforming one, that it lies inside; both from the distribution the coverage "
             "factor came from (normal, or Student's t with the budget's effective degrees of freedom).")

RULE_TEXT = {
    Rule.GUARDED: ("Guarded acceptance after ISO 14253-1 / ILAC-G8, guard band w = U: conformity is stated only "
                "when the result is inside the limit by at least U; non-conformity only when it is outside by at "
                "least U; otherwise the result is inconclusive. A conforming result then lies outside the limits "
                "with a probability of at most about 2.5 % when one limit is near (normal model, 95 % coverage), "
                "at most about 5 % when both are; each verdict states its own specific risk. An inconclusive "
                "result states no conformity and so carries no decision risk."),
    Rule.TEST: ("A consistency test (chi-square of residuals against their stated uncertainties, at its stated "
             "alpha): 'does not conform' when the test rejects, its risk the probability of a statistic at least "
             "that large from consistent data (the p-value); 'conforms' when it does not reject, with no risk "
             "stated: the chance of missing an inconsistency depends on its size. A test has no expanded "
             "uncertainty; its statistic, degrees of freedom and alpha are stated instead."),
    Rule.SIMPLE: ("Simple acceptance (shared risk, w = 0), as declared by the customer: the result is compared with "
               "the limit directly. Near the limit the probability of a false acceptance approaches 50 %; each "
               "verdict states its own specific risk."),
}


@dataclass
class Verdict:
    """A statement of conformity for one criterion.

    value : the result; U : its expanded uncertainty above the result (same unit); U_low : below
    it, where the interval is not symmetric (a standard deviation's chi-square bounds), else equal
    to U; limits : (low, high), either may be None; margin : distance from the result to the
    nearest limit (positive inside); guard_band : w (on the side of each limit, U or U_low);
    risk : the specific risk of the statement made, the probability that the true value lies
    outside the limits (for *conforms*) or inside them (for *does not conform*), from both tails
    of the stated distribution; NaN for *inconclusive*, which states nothing; k : coverage factor;
    uncertainty : what U is (how it was evaluated, its coverage, one- or two-sided).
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
    U_low: float | None = None
    uncertainty: str = ""

    @property
    def rule_text(self) -> str:
        return RULE_TEXT[self.rule]

    def to_dict(self) -> dict:
        d = asdict(self)
        d["rule_text"] = self.rule_text
        return d


def decide(value: float, U: float, *, upper: float | None = None, lower: float | None = None,
           rule: str = Rule.GUARDED, criterion: str = "", unit: str = "", k: float = 2.0,
           U_low: float | None = None, p_outside=None, uncertainty: str = "", dof: float = np.inf) -> Verdict:
    """State conformity of ``value`` (interval ``[value - U_low, value + U]``) with ``[lower, upper]``.

    Parameters
    ----------
    value : float, the result, in ``unit``.
    U, U_low : expanded uncertainty above and below the result (``U_low`` defaults to ``U``).
    upper, lower : float, optional, the specification limits (at least one).
    rule : a :class:`Rule`, ISO 14253-1's guarded acceptance by default, or simple acceptance.
    criterion, unit : str, for the report.
    k : the coverage factor U was computed with; ``U / k`` is the standard uncertainty of the
        normal model used for the risk (NaN where ``p_outside`` is given and U is no multiple of a u).
    p_outside : optional probability that the true value lies outside the limits, from a
        distribution other than the normal one (e.g. the chi-square of a standard deviation);
        by default both tails of N(value, (U / k)^2) beyond the limits.
    uncertainty : what U is, for the report.
    dof : the degrees of freedom ``k`` was taken from (Student's t; the effective ones of a budget): the
        risk is then from the same t distribution scaled by ``U / k``; infinite (default): the normal.

    Returns
    -------
    Verdict, its outcome with the guard band, the margin to the nearest limit and the specific risk.

    Raises
    ------
    ValueError for an unknown rule, no limit, a negative or non-finite U, or k <= 0.
    """
    if rule not in RULES:
        raise ValueError(f"unknown decision rule {rule!r}; expected one of {RULES}")
    if upper is None and lower is None:
        raise ValueError("a decision needs at least one limit")
    U_low = U if U_low is None else U_low
    for name, x in (("U", U), ("U_low", U_low)):
        if not (np.isfinite(x) and x >= 0):
            raise ValueError(f"expanded uncertainty {name} must be a finite number >= 0, got {x}")
    if p_outside is None and not (np.isfinite(k) and k > 0):
        raise ValueError(f"coverage factor must be a finite number > 0, got {k}")
    guarded = rule == Rule.GUARDED
    # per limit: how far the result is inside it, and the guard band on that side
    sides = []
    if upper is not None:
        sides.append((upper - value, U if guarded else 0.0, U_low if guarded else 0.0))
    if lower is not None:
        sides.append((value - lower, U_low if guarded else 0.0, U if guarded else 0.0))
    margin = float(min(m for m, _, _ in sides))
    w = float(max(w_in for _, w_in, _ in sides))
    if all(m >= w_in and (w_in > 0 or m >= 0) for m, w_in, _ in sides):
        outcome = CONFORMS
    elif any(m <= -w_out and (w_out > 0 or m < 0) for m, _, w_out in sides):
        outcome = DOES_NOT_CONFORM
    else:
        outcome = INCONCLUSIVE
    if p_outside is None:
        u = U / k
        if u > 0:
            tail = stats.norm.sf if not np.isfinite(dof) else (lambda z: stats.t.sf(z, dof))
            p_outside = sum(float(tail(m / u)) for m, _, _ in sides)
        else:                                    # an exact value: outside only when strictly beyond a limit
            p_outside = 0.0 if all(m >= 0 for m, _, _ in sides) else 1.0
    p_outside = float(min(max(p_outside, 0.0), 1.0))
    risk = p_outside if outcome == CONFORMS else 1.0 - p_outside if outcome == DOES_NOT_CONFORM else float("nan")
    return Verdict(criterion, float(value), float(U), unit, lower, upper, rule, w, margin, outcome, risk,
                   float(k), float(U_low), uncertainty)


def withheld(v: Verdict, reason: str) -> Verdict:
    """A verdict made inconclusive (no risk) because the model it was computed from is rejected.

    Parameters
    ----------
    v : Verdict
    reason : str, why, for the report.

    Returns
    -------
    Verdict, a new one; its uncertainty text says what it was as computed.
    """
    from dataclasses import replace
    return replace(v, outcome=INCONCLUSIVE, risk=float("nan"),
                   uncertainty=f"{v.uncertainty}; withheld ({v.outcome} as computed): {reason}".lstrip("; "))


def overall(verdicts) -> str:
    """Overall statement: conforms only when every criterion conforms; any non-conformity wins.

    Parameters
    ----------
    verdicts : iterable of Verdict

    Returns
    -------
    str, an :class:`Outcome` (inconclusive for none).
    """
    outcomes = [v.outcome for v in verdicts]
    if not outcomes:
        return INCONCLUSIVE
    if DOES_NOT_CONFORM in outcomes:
        return DOES_NOT_CONFORM
    if all(o == CONFORMS for o in outcomes):
        return CONFORMS
    return INCONCLUSIVE


def decide_std(s: float, n: int, *, upper: float, confidence: float = 0.95, rule: str = Rule.GUARDED,
               criterion: str = "", unit: str = "") -> Verdict:
    """Conformity of a sample standard deviation ``s`` (``n`` samples of a normal population) with
    an upper limit.

    The uncertainty is the two-sided chi-square interval of the standard deviation at
    ``confidence`` (U above = high - s, below = s - low), so guarded acceptance conforms when the
    upper bound is inside the limit and does not conform when the lower bound is outside it. The
    specific risk comes from the same distribution: P(sigma > limit) = F_chi2((n - 1) s^2 / limit^2; n - 1).

    Parameters
    ----------
    s : float, the sample standard deviation (n - 1), in ``unit``.
    n : int, the samples.
    upper : float, the limit.
    confidence : float, the interval's coverage probability.
    rule, criterion, unit : as :func:`decide` takes them.

    Returns
    -------
    Verdict
    """
    from .statistics import std_bounds
    low, high = std_bounds(s, n, confidence)
    p_out = float(stats.chi2.cdf((n - 1) * (s / upper) ** 2, n - 1)) if upper > 0 else 1.0
    return decide(s, high - s, U_low=s - low, upper=upper, rule=rule, criterion=criterion, unit=unit,
                  k=float("nan"), p_outside=p_out,
                  uncertainty=f"two-sided {confidence:.0%} chi-square interval of the std (n = {n}): "
                              f"{low:.3g} to {high:.3g} {unit}")


def decide_consistency(chi2: float, dof: int, *, alpha: float = 0.01, criterion: str = "") -> Verdict:
    """A chi-square test of residuals against their stated uncertainties, as a verdict.

    ``chi2`` is the sum of squared normalized residuals with ``dof`` degrees of freedom; the value
    judged is the variance factor chi2 / dof against the upper critical value at ``alpha``.
    *Does not conform* when the test rejects (risk: the p-value, the probability of a statistic at
    least this large from consistent data); *conforms* when it does not (the chance of missing an
    inconsistency depends on its size: no risk is stated); *inconclusive* when there are no
    degrees of freedom to test with.

    Parameters
    ----------
    chi2 : float, the statistic.
    dof : int, its degrees of freedom.
    alpha : float, the test's significance.
    criterion : str, for the report.

    Returns
    -------
    Verdict, under the rule ``Rule.TEST``.
    """
    if not dof >= 1:
        return Verdict(criterion, float("nan"), 0.0, "1", None, None, Rule.TEST, 0.0, float("nan"), INCONCLUSIVE,
                       float("nan"), float("nan"), 0.0, "no redundancy: the test needs more stations")
    critical = float(stats.chi2.ppf(1 - alpha, dof) / dof)
    factor = float(chi2 / dof)
    p_value = float(stats.chi2.sf(chi2, dof))
    rejects = factor > critical
    return Verdict(criterion, factor, 0.0, "1", None, critical, Rule.TEST, 0.0, critical - factor,
                   DOES_NOT_CONFORM if rejects else CONFORMS, p_value if rejects else float("nan"), float("nan"),
                   0.0, f"{CONSISTENCY_TEST}, {dof} degrees of freedom, alpha = {alpha:g}: p = {p_value:.3g}")
