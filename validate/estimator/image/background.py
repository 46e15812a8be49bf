"""The background of an image and its noise, estimated locally: a mesh of boxes, each with a sigma-clipped
median level and a robust noise figure, so that a spot's threshold follows the light (a ramp, vignetting, a
patch of sun), as SExtractor's and photutils' Background2D do; and one level and noise for a whole frame."""

from __future__ import annotations

import cv2
import numpy as np


def estimate_background(image: np.ndarray, step: int = 16) -> tuple[float, float]:
    """Background level and noise (DN) from a sparse pixel sample.

    The level is the sample's median; the noise is the standard deviation of the sample clipped
    at 3 sigma about it (twice, starting from 1.4826 * MAD), corrected for the clipping. Unlike a
    MAD of integer data it is not quantised (for a noise of 1-3 DN a MAD is 0, 1 or 2 DN), and the
    few bright spots are a tiny fraction of the sampled pixels. Integer images are reduced to
    their sample's histogram, which is several times faster than sorting.

    Parameters
    ----------
    image : (H, W) array, DN.
    step : int, the sample: every ``step``-th pixel of every ``step``-th row.

    Returns
    -------
    level, noise : float, DN.
    """
    sample = image[::step, ::step]
    if np.issubdtype(image.dtype, np.integer) and image.dtype.itemsize <= 2:
        hist = np.bincount(sample.ravel(), minlength=2 ** (8 * image.dtype.itemsize)).astype(float)
        values = np.arange(hist.size, dtype=float)
    else:
        values, hist = np.unique(sample.astype(np.float64).ravel(), return_counts=True)
        hist = hist.astype(float)
    cum = np.cumsum(hist)
    level = float(values[np.searchsorted(cum, cum[-1] / 2.0)])
    dev = np.abs(values - level)
    order = np.argsort(dev, kind="stable")
    mad = float(dev[order][np.searchsorted(np.cumsum(hist[order]), cum[-1] / 2.0)])
    noise = max(1.4826 * mad, 0.5)
    for _ in range(2):
        inside = dev <= 3.0 * noise + 0.5
        wsum = hist[inside].sum()
        mean = float(np.sum(hist[inside] * values[inside]) / wsum)
        var = float(np.sum(hist[inside] * (values[inside] - mean) ** 2) / max(wsum - 1.0, 1.0))
        noise = max(np.sqrt(var) / 0.9866, 0.5)      # std of a normal clipped at +-3 sigma: 0.9866 sigma
    return level, noise


BACKGROUND_BOX_PX = 64      # the mesh of the background and noise maps (each measurement window is levelled too)


BACKGROUND_STEP_PX = 16     # pixels sampled in each box: every 16th of every 16th row (16 a box; about 1 ms a 5 MP frame)


def background_map(image: np.ndarray, box: int = BACKGROUND_BOX_PX, step: int = BACKGROUND_STEP_PX):
    """Background level and noise (DN) of each ``box`` x ``box`` px cell of ``image``.

    A cell's level is the median of its sampled pixels (every ``step``-th of every ``step``-th row); its
    noise comes from the differences of neighbouring samples, divided by sqrt(2), as a standard deviation
    clipped at 3 sigma about zero (starting from 1.4826 times their median absolute value) and corrected
    for the clipping, averaged over the 5 x 5 cells about it. A smooth gradient, vignetting or a patch of sun moves the level and leaves the noise
    alone (neighbouring samples are ``step`` px apart), and the few bright spots are clipped. The cells cut
    by the image's edge take their inner neighbours' values. Unlike one level and noise for the whole frame
    (:func:`estimate_background`), the threshold then follows the light: a gradient of 200 DN across the
    image no longer reads as 50 DN of noise.

    Parameters
    ----------
    image : (H, W) array, DN.
    box : int, px, the cells' size.
    step : int, px, the sampling step inside a cell.

    Returns
    -------
    level, noise : (ny, nx) arrays, DN, cell ``(i, j)`` covering rows ``i*box..`` and columns ``j*box..``.
    """
    H, W = image.shape
    ny, nx = -(-H // box), -(-W // box)
    fy, fx = max(H // box, 1), max(W // box, 1)              # the cells the image covers whole
    sample = image[:fy * box:step, :fx * box:step].astype(np.float32)
    cells = sample.reshape(fy, sample.shape[0] // fy, fx, sample.shape[1] // fx).transpose(0, 2, 1, 3)
    level = np.median(cells.reshape(fy, fx, -1), axis=2)
    d = np.abs(cells[..., 1:] - cells[..., :-1]).reshape(fy, fx, -1) * np.float32(1.0 / np.sqrt(2.0))
    noise = np.maximum(1.4826 * np.median(d, axis=2), 0.5)
    for _ in range(2):
        keep = d <= 3.0 * noise[..., None] + 0.5
        noise = np.maximum(np.sqrt(np.sum(np.where(keep, d * d, 0.0), axis=2) / np.maximum(keep.sum(axis=2), 1))
                           / 0.9866, 0.5)
    noise = cv2.blur(noise.astype(np.float32), (5, 5), borderType=cv2.BORDER_REPLICATE)   # 25 cells: ~6 % scatter
    pad = ((0, ny - fy), (0, nx - fx))
    return np.pad(level.astype(float), pad, mode="edge"), np.pad(noise.astype(float), pad, mode="edge")
