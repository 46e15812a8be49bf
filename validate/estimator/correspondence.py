"""Feature correspondence through a predicted image (paper section 3.4).

The known LEDs are projected with the predicted pose. For each real spot, its
nearest predicted point is kept only if nearest / second-nearest distance is below
the ratio threshold; then the other way, the real spot must be the nearest to that
predicted point with the same ratio test. Only mutual pairs that pass both tests
are matches. One addition to the paper's rule, off by default: ``max_distance_px``
drops pairs farther apart than a gate (useful when a lone LED's spot is missing and
a spurious spot sits near its prediction).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Default ratio threshold for the bundled LED layout: image spacing of neighbouring LEDs
#: is several hundred px, so a correct spot is far nearer to its own prediction than to
#: any other; 0.5 also rejects spots half-way between two predictions.
DEFAULT_RATIO = 0.5


@dataclass
class Matches:
    """Matched pairs of one camera (or of all cameras, concatenated).

    observed : (k,) int, row of each matched real spot.
    predicted : (k,) int, row of each matched predicted point.
    distance_px : (k,) float.
    """

    observed: np.ndarray
    predicted: np.ndarray
    distance_px: np.ndarray

    def __len__(self) -> int:
        return self.observed.size


def _nearest_two(D: np.ndarray):
    """Per row: index of the nearest column, its distance and the second-nearest distance."""
    n, m = D.shape
    if m == 0:
        return np.zeros(n, int), np.full(n, np.inf), np.full(n, np.inf)
    j = np.argmin(D, axis=1)
    d1 = D[np.arange(n), j]
    if m == 1:
        return j, d1, np.full(n, np.inf)
    d2 = np.partition(D, 1, axis=1)[:, 1]
    return j, d1, d2


def match_mutual_nearest(observed: np.ndarray, predicted: np.ndarray, ratio: float = DEFAULT_RATIO,
                         max_distance_px: float | None = None) -> Matches:
    """The paper's mutual nearest-neighbour matching with the ratio test, both ways.

    Parameters
    ----------
    observed : (n, 2) px, real spots of one camera.
    predicted : (m, 2) px, projections of the LEDs with the predicted pose.
    ratio : float, nearest / second-nearest must be below this (the paper's threshold).
    max_distance_px : float, optional gate on the pair distance.

    Returns
    -------
    Matches
    """
    observed = np.asarray(observed, float).reshape(-1, 2)
    predicted = np.asarray(predicted, float).reshape(-1, 2)
    empty = Matches(np.zeros(0, int), np.zeros(0, int), np.zeros(0))
    if observed.shape[0] == 0 or predicted.shape[0] == 0:
        return empty
    D = np.sqrt(((observed[:, None, :] - predicted[None, :, :]) ** 2).sum(axis=2))
    j, d1, d2 = _nearest_two(D)            # real -> predicted
    i, e1, e2 = _nearest_two(D.T)          # predicted -> real
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = (d1 < ratio * d2) & (i[j] == np.arange(observed.shape[0])) & (e1[j] < ratio * e2[j])
    if max_distance_px is not None:
        ok &= d1 <= max_distance_px
    obs = np.flatnonzero(ok)
    return Matches(obs, j[obs], d1[obs])
