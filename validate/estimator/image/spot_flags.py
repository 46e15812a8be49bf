"""The flags of a spot: why it is doubtful (the bits of the ``flags`` column, docs/formats.md), as an
``IntFlag`` and as the plain ints the compiled kernels test."""

from __future__ import annotations

from enum import IntFlag


class SpotFlag(IntFlag):
    """Why a spot is doubtful: the bits of a spot's ``flags`` (docs/formats.md)."""
    SATURATED = 1        # more than max_saturated_px pixels at the saturation level
    TRUNCATED = 2        # touches the image or window border
    ELONGATED = 4        # principal-axis ratio above max_elongation (reflection, streak)
    TOO_LARGE = 8        # area above max_area_px (reflection, flare)
    TOO_SMALL = 16       # area below min_area_px (hot pixel, noise)
    NOT_FOUND = 32       # ROI mode: nothing above threshold in the window
    BLENDED = 64         # two sources in one blob (two maxima; or a fit whose residuals are not point-symmetric:
                         # a reflection a few px away): no single centre is right
    FIT_FAILED = 128     # the PSF fit did not converge; the centre is the moment centroid (not rejecting)
    NOT_PREDICTED = 256  # ROI mode: the blob nearest the prediction is nearer another window's prediction
    CLIPPED = 512        # a few pixels at the saturation level, left out of the fit (not rejecting)
    BLOOMED = 1024       # saturated, its saturated pixels a streak along a column (a sensor's blooming)


#: the flags that reject a spot
REJECTING_FLAGS = (SpotFlag.SATURATED | SpotFlag.TRUNCATED | SpotFlag.ELONGATED | SpotFlag.TOO_LARGE
                   | SpotFlag.TOO_SMALL | SpotFlag.NOT_FOUND | SpotFlag.BLENDED | SpotFlag.NOT_PREDICTED
                   | SpotFlag.BLOOMED)
# the same as plain ints, for the compiled kernels
(FLAG_SATURATED, FLAG_TRUNCATED, FLAG_ELONGATED, FLAG_TOO_LARGE, FLAG_TOO_SMALL, FLAG_NOT_FOUND, FLAG_BLENDED,
 FLAG_FIT_FAILED, FLAG_NOT_PREDICTED, FLAG_CLIPPED, FLAG_BLOOMED) = (int(f) for f in SpotFlag)
REJECTING = int(REJECTING_FLAGS)
