"""A prediction set beside the measurement it predicts: do the lab's stated uncertainties describe its rig?

The error simulation predicts, from the sizes of the error sources the lab states (:mod:`.error_sources`),
the standard deviation of each pose DOF that image noise alone causes at a station. A still rig's static
repeatability measures that same standard deviation at that station: image noise is the only error source
that changes from frame to frame (the calibration and the survey errors are the same in every frame). The two
agree when the statements are right. A measured std beyond the predicted one says the statements are too
optimistic (a spot sigma stated too small, a camera noisier than stated, vibration); one below it, too
pessimistic.

Each DOF is tested by the ratio of the two variances, F = s_measured^2 / s_predicted^2 with (n_measured - 1,
n_predicted - 1) degrees of freedom, two-sided, at a family-wise level over the six DOFs (Bonferroni).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from ..vocabulary import Vocabulary



class Agreement(Vocabulary):
    """A prediction's standard deviation against the measured one (an F test)."""
    AGREES = "agrees"
    MEASURED_LARGER = "measured larger than predicted"
    MEASURED_SMALLER = "measured smaller than predicted"


AGREES, MEASURED_LARGER, MEASURED_SMALLER = Agreement
COLUMNS = ["dof", "unit", "predicted_std", "predicted_low", "predicted_high", "n_predicted", "measured_std",
           "measured_low", "measured_high", "n_measured", "ratio", "p_value", "level", "outcome"]


def compare_prediction(predicted: pd.DataFrame, measured: pd.DataFrame, alpha: float = 0.01) -> pd.DataFrame:
    """The predicted std of each DOF beside the measured one, with a test of their ratio.

    Parameters
    ----------
    predicted, measured : DataFrames with ``dof, unit, n, std, std_low, std_high`` (one row per DOF; the
        intervals at the confidence their protocols state): the error simulation's image-noise rows and the
        static repeatability's rig rows.
    alpha : family-wise probability of flagging a disagreement between statements that are right.

    Returns
    -------
    DataFrame, one row per DOF both hold: :data:`COLUMNS`; ``ratio`` is measured / predicted std, ``level`` the
    per-DOF level (``alpha`` / number of DOFs), ``outcome`` :data:`AGREES`, :data:`MEASURED_LARGER` or
    :data:`MEASURED_SMALLER`.
    """
    p = predicted.set_index("dof")
    m = measured.set_index("dof")
    dofs = [d for d in p.index if d in m.index]
    level = alpha / max(len(dofs), 1)
    rows = []
    for d in dofs:
        sp, sm = float(p.loc[d, "std"]), float(m.loc[d, "std"])
        n_p, n_m = int(p.loc[d, "n"]), int(m.loc[d, "n"])
        F = (sm / sp) ** 2 if sp > 0 else np.inf
        tail = min(stats.f.sf(F, n_m - 1, n_p - 1), stats.f.cdf(F, n_m - 1, n_p - 1))
        pv = float(min(1.0, 2.0 * tail))
        outcome = AGREES if pv >= level else (MEASURED_LARGER if sm > sp else MEASURED_SMALLER)
        rows.append({"dof": d, "unit": p.loc[d, "unit"], "predicted_std": sp, "predicted_low": p.loc[d, "std_low"],
                     "predicted_high": p.loc[d, "std_high"], "n_predicted": n_p, "measured_std": sm,
                     "measured_low": m.loc[d, "std_low"], "measured_high": m.loc[d, "std_high"], "n_measured": n_m,
                     "ratio": sm / sp if sp > 0 else np.inf, "p_value": pv, "level": level, "outcome": outcome})
    return pd.DataFrame(rows, columns=COLUMNS)


def check_notes(table: pd.DataFrame, alpha: float = 0.01) -> list[str]:
    """What the comparison of predicted and measured repeatability found, in words for the report.

    Parameters
    ----------
    table : pandas.DataFrame, one row per DOF (``dof``, ``ratio`` measured / predicted variance, ``outcome``).
    alpha : float, the family-wise false-alarm probability of the F tests.

    Returns
    -------
    list of str, one sentence (none for an empty table).
    """
    if not len(table):
        return []
    test = (f"ratio of variances, F test, two-sided, family-wise alpha = {alpha:g} over {len(table)} DOFs "
            "(Bonferroni)")
    off = table[table["outcome"] != AGREES]
    if not len(off):
        return [f"The predicted std of image noise alone agrees with the measured static repeatability in every DOF "
                f"({test}): the stated uncertainties describe the rig at this station."]
    larger = off[off["outcome"] == MEASURED_LARGER]
    said = []
    if len(larger):
        said.append(f"the measured std exceeds the prediction in {', '.join(larger['dof'])} (up to "
                    f"{larger['ratio'].max():.2g} times): the stated image noise is too optimistic (a spot sigma "
                    "stated too small), or the rig is worse than stated (a camera noisier than its statement, "
                    "vibration)")
    smaller = off[off["outcome"] == MEASURED_SMALLER]
    if len(smaller):
        said.append(f"the measured std is below the prediction in {', '.join(smaller['dof'])} (down to "
                    f"{smaller['ratio'].min():.2g} times): the stated image noise is too pessimistic")
    return [f"Disagreement between prediction and measurement ({test}): {'; '.join(said)}. The prediction rests "
            "on statements the rig's own repeatability does not support; correct them before relying on it."]
