"""Measurement uncertainty after the GUM (JCGM 100:2008) and its Supplement 1 (JCGM 101:2008).

A :class:`Budget` lists the input quantities' standard uncertainties with their
sensitivity coefficients and degrees of freedom (Type A: s / sqrt(n) with n - 1; Type B:
from a stated bound or certificate, infinite unless given), their correlations, and
gives the combined standard uncertainty, the Welch-Satterthwaite effective degrees of
freedom, the coverage factor from the t-distribution and the expanded uncertainty.
:func:`monte_carlo` propagates distributions through any model instead (GUM S1), with an
adaptive number of trials and a probabilistically symmetric coverage interval.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats


@dataclass
class Component:
    """One input of a budget.

    name : what it is; u : standard uncertainty in the input's unit; sensitivity : c_i,
    d(result)/d(input); dof : degrees of freedom (np.inf for a Type B bound);
    kind : 'A' or 'B'; note : how it was evaluated (for the report).
    """

    name: str
    u: float
    sensitivity: float = 1.0
    dof: float = np.inf
    kind: str = "B"
    note: str = ""

    def __post_init__(self):
        if not (np.isfinite(self.u) and self.u >= 0):
            raise ValueError(f"uncertainty component {self.name!r}: u must be a finite number >= 0, got {self.u}")
        if not (self.dof > 0):                 # also refuses NaN
            raise ValueError(f"uncertainty component {self.name!r}: degrees of freedom must be > 0 "
                             f"(np.inf for a Type B bound), got {self.dof}")

    @property
    def contribution(self) -> float:
        """|c_i| u_i, in the result's unit."""
        return abs(self.sensitivity) * self.u


def type_a(samples, name: str, sensitivity: float = 1.0, note: str = "") -> Component:
    """Type A evaluation of the mean of ``samples``: u = s / sqrt(n), n - 1 degrees of freedom.

    Parameters
    ----------
    samples : (n,) array, n >= 2, in the input's unit.
    name : str, the component's.
    sensitivity : float, the sensitivity coefficient c_i.
    note : str, how it was evaluated (default: the formula and n).

    Returns
    -------
    Component

    Raises
    ------
    ValueError
        For fewer than 2 samples.
    """
    x = np.asarray(samples, float)
    n = x.size
    if n < 2:
        raise ValueError(f"Type A evaluation of {name!r} needs at least 2 samples, got {n}")
    return Component(name, float(x.std(ddof=1) / np.sqrt(n)), sensitivity, n - 1, "A",
                     note or f"s / sqrt(n), n = {n}")


def type_b_rectangular(half_width: float, name: str, sensitivity: float = 1.0, note: str = "") -> Component:
    """Type B evaluation of a bound +-a (an MPE, a resolution): u = a / sqrt(3).

    Parameters
    ----------
    half_width : float, a, in the input's unit.
    name, sensitivity, note : as :func:`type_a` takes them.

    Returns
    -------
    Component, with infinite degrees of freedom.
    """
    return Component(name, float(half_width / np.sqrt(3.0)), sensitivity, np.inf, "B",
                     note or f"rectangular, a = {half_width:g}")


def type_b_normal(u: float, name: str, sensitivity: float = 1.0, dof: float = np.inf, note: str = "") -> Component:
    """Type B evaluation from a stated standard uncertainty (a calibration certificate).

    Parameters
    ----------
    u : float, the standard uncertainty, in the input's unit.
    name, sensitivity, note : as :func:`type_a` takes them.
    dof : float, its degrees of freedom (infinite by default).

    Returns
    -------
    Component
    """
    return Component(name, float(u), sensitivity, dof, "B", note or "stated standard uncertainty")


@dataclass
class Budget:
    """An uncertainty budget for one result.

    components : list of Component.
    correlation : (m, m) correlation matrix of the inputs, optional (identity).
    confidence : coverage probability of the expanded uncertainty.
    """

    components: list
    correlation: np.ndarray | None = None
    confidence: float = 0.95
    unit: str = ""
    description: str = ""

    @property
    def u_c(self) -> float:
        """Combined standard uncertainty sqrt(c' V c) with V from the u_i and the correlations."""
        cu = np.array([c.sensitivity * c.u for c in self.components])
        r = np.eye(cu.size) if self.correlation is None else np.asarray(self.correlation, float)
        return float(np.sqrt(cu @ r @ cu))

    @property
    def dof_eff(self) -> float:
        """Welch-Satterthwaite effective degrees of freedom (GUM G.2b).

        The formula holds for independent inputs only: a budget in which inputs with finite
        degrees of freedom are correlated is refused (ValueError) rather than given a wrong
        coverage factor; correlations among inputs with infinite dof are allowed.
        """
        if self.correlation is not None:
            r = np.asarray(self.correlation, float)
            finite = np.array([np.isfinite(c.dof) for c in self.components])
            off = r - np.diag(np.diag(r))
            if np.any(off[finite][:, :] != 0) or np.any(off[:, finite] != 0):
                names = [c.name for c, f in zip(self.components, finite) if f]
                raise ValueError("Welch-Satterthwaite does not apply to correlated inputs with finite degrees of "
                                 f"freedom ({names}); state them with infinite dof or combine them first")
        uc = self.u_c
        denom = sum(c.contribution**4 / c.dof for c in self.components if np.isfinite(c.dof) and c.dof > 0)
        return float(uc**4 / denom) if denom > 0 else np.inf

    @property
    def k(self) -> float:
        """Coverage factor: t-distribution at the effective degrees of freedom."""
        nu = self.dof_eff
        p = 0.5 + self.confidence / 2
        return float(stats.norm.ppf(p) if not np.isfinite(nu) else stats.t.ppf(p, nu))

    @property
    def U(self) -> float:
        """Expanded uncertainty k u_c."""
        return self.k * self.u_c

    def statement(self) -> str:
        """What U is, for a report: U = k u_c with k from the t-distribution at nu_eff, its coverage."""
        nu = self.dof_eff
        nu_text = "infinite" if not np.isfinite(nu) else f"{nu:.0f}"
        return (f"U = k u_c, k = {self.k:.3g} (t-distribution, nu_eff = {nu_text}), {self.confidence:.0%} "
                "two-sided coverage")

    def table(self):
        """The budget as rows (for reports), one per component, with the combined figures beside."""
        import pandas as pd
        return pd.DataFrame([{"component": c.name, "kind": c.kind, "u": c.u, "sensitivity": c.sensitivity,
                              "contribution": c.contribution, "dof": c.dof, "note": c.note, "u_c": self.u_c,
                              "dof_eff": self.dof_eff, "k": self.k, "U": self.U, "confidence": self.confidence}
                             for c in self.components])


@dataclass
class MonteCarloResult:
    """GUM S1 output: estimate, standard uncertainty and the shortest or symmetric interval."""

    mean: float
    u: float
    low: float
    high: float
    trials: int
    confidence: float
    converged: bool


def monte_carlo(model, sample_inputs, confidence: float = 0.95, seed: int = 0, batch: int = 10_000,
                max_trials: int = 1_000_000, tolerance: float | None = None) -> MonteCarloResult:
    """Monte Carlo propagation of distributions (JCGM 101, adaptive procedure 7.9).

    Parameters
    ----------
    model : callable ``model(*inputs) -> (N,)``, vectorized over trials.
    sample_inputs : callable ``sample_inputs(rng, N) -> tuple of (N,) arrays``.
    confidence : coverage probability of the probabilistically symmetric interval.
    batch : trials per batch; batches are added until the standard deviations of the
        batch means of the estimate, u and the interval ends are all below ``tolerance / 2``
        (default: 1 % of the running u, standing for half a unit in the last significant digit).
    seed : int, of the generator.
    max_trials : int, the most trials, converged or not.
    tolerance : float, optional, in the result's unit.

    Returns
    -------
    MonteCarloResult, with whether the adaptive procedure converged.
    """
    rng = np.random.default_rng(seed)
    a = (1 - confidence) / 2
    results, per_batch = [], []
    converged = False
    while len(results) * batch < max_trials:
        y = np.asarray(model(*sample_inputs(rng, batch)), float)
        results.append(y)
        per_batch.append([y.mean(), y.std(ddof=1), *np.quantile(y, [a, 1 - a])])
        h = len(per_batch)
        if h >= 10:
            sd = np.asarray(per_batch).std(axis=0, ddof=1) / np.sqrt(h)
            tol = tolerance if tolerance is not None else 0.01 * np.mean([p[1] for p in per_batch])
            if np.all(2 * sd <= tol):
                converged = True
                break
    y = np.concatenate(results)
    lo, hi = np.quantile(y, [a, 1 - a])
    return MonteCarloResult(float(y.mean()), float(y.std(ddof=1)), float(lo), float(hi), y.size, confidence,
                            converged)
