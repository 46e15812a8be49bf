"""The metrics of a protocol result that the history keeps and the trends follow.

Every verdict becomes a metric (its value, the standard uncertainty U / k, its limits);
a protocol may add metrics that have no verdict of their own but show drift early
(``Protocol.metrics``).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..protocols import protocol_for

COLUMNS = ["name", "value", "u", "unit", "n", "lower_limit", "upper_limit"]


def _standard_uncertainty(v) -> float:
    """u of a verdict's value: U / k; for an asymmetric interval (k NaN) half its width over 1.96; NaN for
    a test statistic, which has no uncertainty of its own."""
    if np.isfinite(v.k) and v.k > 0:
        return v.U / v.k
    if v.U_low is not None and v.U + v.U_low > 0:
        return (v.U + v.U_low) / 2 / 1.96
    return np.nan


def result_metrics(result) -> pd.DataFrame:
    """The metrics a run records of one protocol result: each verdict's value with its standard uncertainty
    and limits, then the protocol's own metrics (``Protocol.metrics``).

    Parameters
    ----------
    result : ProtocolResult

    Returns
    -------
    DataFrame with the columns of :data:`COLUMNS` (``name, value, u, unit, n, lower_limit, upper_limit``).
    """
    rows = []
    for v in result.verdicts:
        rows.append({"name": v.criterion, "value": v.value,
                     "u": _standard_uncertainty(v), "unit": v.unit, "n": np.nan,
                     "lower_limit": v.lower_limit, "upper_limit": v.upper_limit})
    protocol = protocol_for(result.protocol)
    if protocol is not None:
        rows += protocol.metrics(result)
    return pd.DataFrame(rows, columns=COLUMNS)


def result_verdicts(result) -> pd.DataFrame:
    """The verdicts a run records of one protocol result.

    Parameters
    ----------
    result : ProtocolResult

    Returns
    -------
    DataFrame, one row per verdict: ``criterion, value, U, unit, lower_limit, upper_limit, rule, outcome``.
    """
    return pd.DataFrame([{"criterion": v.criterion, "value": v.value, "U": v.U,
                          "unit": v.unit, "lower_limit": v.lower_limit, "upper_limit": v.upper_limit,
                          "rule": v.rule, "outcome": v.outcome} for v in result.verdicts],
                        columns=["criterion", "value", "U", "unit", "lower_limit", "upper_limit", "rule", "outcome"])
