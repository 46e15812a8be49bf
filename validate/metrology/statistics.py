"""Descriptive statistics with confidence intervals, and pose errors per axis.

Every figure carries its sample count; standard deviations are sample (n - 1).
Intervals: Student t for the mean, chi-square for the standard deviation, and a
seeded percentile bootstrap where no closed form fits (RMS, max |e|, percentiles).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd
from scipy import stats

from ..geometry.transforms import matrix_to_rotvec


@dataclass
class Interval:
    low: float
    high: float
    method: str


@dataclass
class Summary:
    """Statistics of one quantity (all in ``unit``) with ``confidence`` intervals."""

    name: str
    unit: str
    n: int
    mean: float
    mean_ci: Interval
    std: float
    std_ci: Interval
    rms: float
    rms_ci: Interval
    max_abs: float
    max_abs_ci: Interval
    p95_abs: float
    p95_abs_ci: Interval
    confidence: float

    def row(self) -> dict:
        out = {"quantity": self.name, "unit": self.unit, "n": self.n}
        for k in ("mean", "std", "rms", "max_abs", "p95_abs"):
            out[k] = getattr(self, k)
            ci = getattr(self, f"{k}_ci")
            out[f"{k}_low"], out[f"{k}_high"] = ci.low, ci.high
        out["confidence"] = self.confidence
        return out

    def to_dict(self) -> dict:
        return asdict(self)


def mean_interval(x: np.ndarray, confidence: float = 0.95) -> Interval:
    """Student-t interval of the mean (needs n >= 2)."""
    x = np.asarray(x, float)
    n = x.size
    if n < 2:
        return Interval(np.nan, np.nan, "t")
    half = stats.t.ppf(0.5 + confidence / 2, n - 1) * x.std(ddof=1) / np.sqrt(n)
    return Interval(x.mean() - half, x.mean() + half, "t")


def std_interval(x: np.ndarray, confidence: float = 0.95) -> Interval:
    """Chi-square interval of the standard deviation of a normal population (n >= 2)."""
    x = np.asarray(x, float)
    n = x.size
    if n < 2:
        return Interval(np.nan, np.nan, "chi2")
    s2 = x.var(ddof=1)
    a = (1 - confidence) / 2
    return Interval(np.sqrt((n - 1) * s2 / stats.chi2.ppf(1 - a, n - 1)),
                    np.sqrt((n - 1) * s2 / stats.chi2.ppf(a, n - 1)), "chi2")


def bootstrap_interval(x: np.ndarray, statistic, confidence: float = 0.95, n_resamples: int = 2000,
                       seed: int = 0) -> Interval:
    """Percentile bootstrap interval of ``statistic(samples (b, n)) -> (b,)``, vectorized and seeded."""
    x = np.asarray(x, float)
    if x.size < 2:
        return Interval(np.nan, np.nan, "bootstrap")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, (n_resamples, x.size))
    values = statistic(x[idx])
    a = (1 - confidence) / 2
    lo, hi = np.quantile(values, [a, 1 - a])
    return Interval(float(lo), float(hi), "bootstrap")


def describe(x, name: str = "", unit: str = "", confidence: float = 0.95, seed: int = 0) -> Summary:
    """n, mean, sample std, RMS, max |e| and 95th percentile of |e|, each with an interval."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    n = x.size
    rms = lambda a: np.sqrt(np.mean(a**2, axis=-1))
    mx = lambda a: np.max(np.abs(a), axis=-1)
    p95 = lambda a: np.quantile(np.abs(a), 0.95, axis=-1)
    nan = float("nan")
    return Summary(
        name, unit, n,
        float(x.mean()) if n else nan, mean_interval(x, confidence),
        float(x.std(ddof=1)) if n > 1 else nan, std_interval(x, confidence),
        float(rms(x)) if n else nan, bootstrap_interval(x, rms, confidence, seed=seed),
        float(mx(x)) if n else nan, bootstrap_interval(x, mx, confidence, seed=seed + 1),
        float(p95(x)) if n else nan, bootstrap_interval(x, p95, confidence, seed=seed + 2),
        confidence)


def describe_table(df: pd.DataFrame, units: dict, confidence: float = 0.95, seed: int = 0) -> pd.DataFrame:
    """:func:`describe` of each column named in ``units`` (column -> unit), as a tidy table."""
    return pd.DataFrame([describe(df[c].to_numpy(), c, u, confidence, seed + 10 * i).row()
                         for i, (c, u) in enumerate(units.items())])


def pose_errors(T_world_est: np.ndarray, T_world_ref: np.ndarray, axes: str = "world") -> pd.DataFrame:
    """Per-axis pose errors of estimated against reference poses (n, 4, 4).

    ``axes='world'`` expresses both errors in world axes: rotation vector of
    ``R_est R_ref^T`` and ``t_est - t_ref``; ``axes='rig'`` in the reference rig's axes:
    rotation vector of ``R_ref^T R_est`` and ``R_ref^T (t_est - t_ref)``. Also the rotation
    angle and the position error length. Degrees and mm.
    """
    R_e, R_r = T_world_est[:, :3, :3], T_world_ref[:, :3, :3]
    dt = T_world_est[:, :3, 3] - T_world_ref[:, :3, 3]
    if axes == "world":
        rot = matrix_to_rotvec(R_e @ np.swapaxes(R_r, 1, 2))
    elif axes == "rig":
        rot = matrix_to_rotvec(np.swapaxes(R_r, 1, 2) @ R_e)
        dt = np.einsum("nji,nj->ni", R_r, dt)
    else:
        raise ValueError(f"axes must be 'world' or 'rig', not {axes!r}")
    rot = np.degrees(rot)
    return pd.DataFrame({"rx_deg": rot[:, 0], "ry_deg": rot[:, 1], "rz_deg": rot[:, 2],
                         "angle_deg": np.linalg.norm(rot, axis=1), "x_mm": dt[:, 0], "y_mm": dt[:, 1],
                         "z_mm": dt[:, 2], "position_mm": np.linalg.norm(dt, axis=1)})


POSE_ERROR_UNITS = {"rx_deg": "deg", "ry_deg": "deg", "rz_deg": "deg", "angle_deg": "deg", "x_mm": "mm",
                    "y_mm": "mm", "z_mm": "mm", "position_mm": "mm"}
