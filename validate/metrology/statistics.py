"""Descriptive statistics with confidence intervals, and pose errors per axis.

Every figure carries its sample count; standard deviations are sample (n - 1).
Intervals, each with the coverage it states: Student t for the mean, chi-square for the
standard deviation and for the RMS (zero-mean normal errors: n RMS^2 / sigma^2 ~ chi2(n)), and
the distribution-free order-statistic interval for the 95th percentile of |e| (refused, as NaN
with the reason in ``method``, when n is too small for the level). The sample maximum has no
confidence interval without a model of the tail: none is given.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd
from scipy import stats

from ..estimator.statuses import ResectionStatus
from ..geometry.transforms import POSE_PARAMETERS, POSE_UNITS, matrix_to_rotvec, mean_pose, pose_difference
from ..io.point_files import frame_to_poses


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
            if k != "max_abs":                   # the sample maximum has no interval
                ci = getattr(self, f"{k}_ci")
                out[f"{k}_low"], out[f"{k}_high"] = ci.low, ci.high
        out["confidence"] = self.confidence
        return out

    def to_dict(self) -> dict:
        return asdict(self)


def mean_interval(x: np.ndarray, confidence: float = 0.95) -> Interval:
    """Student-t interval of the mean (needs n >= 2).

    Parameters
    ----------
    x : (n,) array, the sample (its unit).
    confidence : float, the interval's coverage probability.

    Returns
    -------
    Interval, NaN ends for n < 2.
    """
    x = np.asarray(x, float)
    n = x.size
    if n < 2:
        return Interval(np.nan, np.nan, "t")
    half = stats.t.ppf(0.5 + confidence / 2, n - 1) * x.std(ddof=1) / np.sqrt(n)
    return Interval(x.mean() - half, x.mean() + half, "t")


def std_bounds(s: float, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided chi-square bounds of a normal population's standard deviation from a sample
    standard deviation (n - 1) of ``n`` values (n >= 2).

    Parameters
    ----------
    s : float, the sample standard deviation.
    n : int
    confidence : float, the bounds' coverage probability.

    Returns
    -------
    lower, upper : float, in the unit of ``s``.
    """
    a = (1 - confidence) / 2
    return (float(np.sqrt((n - 1) * s**2 / stats.chi2.ppf(1 - a, n - 1))),
            float(np.sqrt((n - 1) * s**2 / stats.chi2.ppf(a, n - 1))))


def std_interval(x: np.ndarray, confidence: float = 0.95) -> Interval:
    """Chi-square interval of the standard deviation of a normal population (n >= 2).

    Parameters
    ----------
    x : (n,) array, the sample (its unit).
    confidence : float, the interval's coverage probability.

    Returns
    -------
    Interval, NaN ends for n < 2.
    """
    x = np.asarray(x, float)
    n = x.size
    if n < 2:
        return Interval(np.nan, np.nan, "chi2")
    return Interval(*std_bounds(float(x.std(ddof=1)), n, confidence), "chi2")


def rms_interval(x: np.ndarray, confidence: float = 0.95) -> Interval:
    """Chi-square interval of the RMS of zero-mean normal errors: n RMS^2 / sigma^2 ~ chi2(n) (n >= 1).

    Parameters
    ----------
    x : (n,) array, the sample (its unit).
    confidence : float, the interval's coverage probability.

    Returns
    -------
    Interval, NaN ends for an empty sample.
    """
    x = np.asarray(x, float)
    n = x.size
    if n < 1:
        return Interval(np.nan, np.nan, "chi2 (zero-mean normal)")
    ss = float(np.sum(x**2))
    a = (1 - confidence) / 2
    return Interval(float(np.sqrt(ss / stats.chi2.ppf(1 - a, n))), float(np.sqrt(ss / stats.chi2.ppf(a, n))),
                    "chi2 (zero-mean normal)")


def quantile_interval(x: np.ndarray, q: float, confidence: float = 0.95) -> Interval:
    """Distribution-free interval of the ``q`` quantile from order statistics.

    The interval [x_(r), x_(s)] (1-based order statistics) covers the population quantile with
    probability B(s - 1) - B(r - 1) >= ``confidence`` (B the binomial CDF of n trials at q), with
    at most (1 - confidence) / 2 in each tail. When n is too small for either end (e.g. n < 72
    for the 95th percentile at 95 %), the interval is refused: NaN, the reason in ``method``.

    Parameters
    ----------
    x : (n,) array, the sample (its unit).
    confidence : float, the interval's coverage probability.
    q : float, the quantile, 0 < q < 1.

    Returns
    -------
    Interval
    """
    x = np.sort(np.asarray(x, float))
    n = x.size
    a = (1 - confidence) / 2
    k = np.arange(n + 1)
    cdf = stats.binom.cdf(k, n, q)                  # P(#below <= k)
    # lower end x_(r): P(x_(r) > x_q) = P(#below <= r - 1) <= a; upper end x_(s): P(#below >= s) <= a
    r_ok = np.flatnonzero(cdf[:n] <= a)             # r - 1 candidates
    s_ok = np.flatnonzero(1.0 - cdf[:n] <= a)       # s - 1 candidates (P(#below >= s) = 1 - cdf[s - 1])
    method = f"order statistics, distribution-free ({confidence:.0%})"
    if r_ok.size == 0 or s_ok.size == 0:
        return Interval(np.nan, np.nan, f"none: n = {n} is too small for a {confidence:.0%} interval of the "
                                        f"{q:.0%} quantile")
    r, s = int(r_ok.max()) + 1, int(s_ok.min()) + 1
    return Interval(float(x[r - 1]), float(x[s - 1]), method)


def describe(x, name: str = "", unit: str = "", confidence: float = 0.95) -> Summary:
    """n, mean, sample std, RMS, max |e| and 95th percentile of |e|, each with an interval.

    Parameters
    ----------
    x : (n,) array, errors; those not finite are left out.
    name, unit : str, the quantity's.
    confidence : float, the intervals' coverage probability.

    Returns
    -------
    Summary
    """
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
        float(rms(x)) if n else nan, rms_interval(x, confidence),
        float(mx(x)) if n else nan, Interval(nan, nan, "none: the sample maximum has no interval without a tail model"),
        float(p95(x)) if n else nan, quantile_interval(np.abs(x), 0.95, confidence),
        confidence)


def describe_table(df: pd.DataFrame, units: dict, confidence: float = 0.95) -> pd.DataFrame:
    """:func:`describe` of each column named in ``units``, as a tidy table.

    Parameters
    ----------
    df : DataFrame
    units : dict, column -> unit.
    confidence : float

    Returns
    -------
    DataFrame, one row per column.
    """
    return pd.DataFrame([describe(df[c].to_numpy(), c, u, confidence).row() for c, u in units.items()])


def pose_errors(T_world_est: np.ndarray, T_world_ref: np.ndarray, axes: str = "world") -> pd.DataFrame:
    """Per-axis pose errors of estimated against reference poses (n, 4, 4).

    ``axes='world'`` expresses both errors in world axes: rotation vector of
    ``R_est R_ref^T`` and ``t_est - t_ref``; ``axes='rig'`` in the reference rig's axes:
    rotation vector of ``R_ref^T R_est`` and ``R_ref^T (t_est - t_ref)``. Also the rotation
    angle and the position error length. Degrees and mm.

    Parameters
    ----------
    T_world_est, T_world_ref : (n, 4, 4) arrays, mm.
    axes : {'world', 'rig'}

    Returns
    -------
    DataFrame, ``rx_deg, ry_deg, rz_deg, angle_deg, x_mm, y_mm, z_mm, position_mm``, one row per pose.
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


POSE_ERROR_UNITS = {**POSE_UNITS, "angle_deg": "deg", "position_mm": "mm"}


def repeatability_table(poses: pd.DataFrame) -> pd.DataFrame:
    """Sample std (n - 1) of each DOF over the converged frames of a pose table: rotations about world
    axes (deg), positions (mm), with the frame count.

    Parameters
    ----------
    poses : DataFrame in the pose format (``status``, position and quaternion columns).

    Returns
    -------
    DataFrame, ``dof, std, n``, one row per degree of freedom.
    """
    T, _, dev = pose_deviations(poses)
    return pd.DataFrame({"dof": list(POSE_PARAMETERS), "std": dev.std(axis=0, ddof=1), "n": len(T)})


def pose_deviations(poses: pd.DataFrame):
    """The converged poses of a pose table, their mean and each one's deviation from it.

    Parameters
    ----------
    poses : DataFrame in the pose format.

    Returns
    -------
    T : (n, 4, 4) array, mm.
    T_mean : (4, 4) array, mm.
    deviations : (n, 6) array, deg and mm, in the order of ``POSE_PARAMETERS``.
    """
    ok = poses[poses["status"] == ResectionStatus.CONVERGED]
    T = frame_to_poses(ok)
    Tm = mean_pose(T)
    return T, Tm, pose_difference(T, Tm[None])
