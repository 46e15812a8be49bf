"""LED spot extraction (paper section 3.2).

LED spots are bright blobs on a dark background. A spot is found by a threshold
above the estimated background (``level + threshold_sigma * noise``), isolated as a
connected component, judged by its size, shape and saturation, and located by the
background-subtracted intensity-weighted centroid over the component grown by
``margin_px`` (so the faint skirt of the spot is weighed too and the threshold
does not cut the spot asymmetrically).

Two entry points share one compiled kernel, :func:`_measure_window`:

* :func:`extract_spots` searches a whole frame: the pixels above threshold mark a few
  hot tiles, and each group of hot tiles is measured as one window;
* :func:`extract_spots_roi` measures the brightest blob of each window around a
  predicted position (tracking).

Pixel coordinates follow OpenCV: (0, 0) is the centre of the top-left pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from ..config import ConfigMixin

FLAG_SATURATED = 1        # more than max_saturated_px pixels at the saturation level
FLAG_TRUNCATED = 2        # touches the image or window border
FLAG_ELONGATED = 4        # principal-axis ratio above max_elongation (reflection, streak)
FLAG_TOO_LARGE = 8        # area above max_area_px (reflection, flare)
FLAG_TOO_SMALL = 16       # area below min_area_px (hot pixel, noise)
FLAG_NOT_FOUND = 32       # ROI mode: nothing above threshold in the window
REJECTING = FLAG_SATURATED | FLAG_TRUNCATED | FLAG_ELONGATED | FLAG_TOO_LARGE | FLAG_TOO_SMALL | FLAG_NOT_FOUND


@dataclass
class SpotConfig(ConfigMixin):
    """Parameters of spot extraction (pixels and digital numbers, DN)."""

    threshold_sigma: float = 8.0     # threshold above background in noise standard deviations
    min_threshold_dn: float = 8.0    # ... and at least this many DN above background
    margin_px: int = 1               # growth of the thresholded blob for the centroid
    min_area_px: int = 3
    max_area_px: int = 300
    max_elongation: float = 2.5      # ratio of principal standard deviations
    max_saturated_px: int = 6
    tile_px: int = 16                # coarse search tile (full-frame mode)
    saturation_dn: float | None = None   # default: the dtype's maximum



@dataclass
class Spots:
    """Extracted spots of one image.

    Attributes
    ----------
    uv : (n, 2) px, centroids. NaN where nothing was measured.
    area : (n,) px, pixels above threshold.
    peak : (n,) DN above background.
    intensity : (n,) DN, background-removed sum over the centroid support.
    elongation : (n,) ratio of principal standard deviations (>= 1).
    flags : (n,) int, bitwise ``FLAG_*``; a spot is accepted when no rejecting flag is set.
    """

    uv: np.ndarray
    area: np.ndarray
    peak: np.ndarray
    intensity: np.ndarray
    elongation: np.ndarray
    flags: np.ndarray

    @property
    def accepted(self) -> np.ndarray:
        return (self.flags & REJECTING) == 0

    def __len__(self) -> int:
        return self.uv.shape[0]

    def select(self, mask) -> "Spots":
        return Spots(self.uv[mask], self.area[mask], self.peak[mask], self.intensity[mask],
                     self.elongation[mask], self.flags[mask])

    @staticmethod
    def empty() -> "Spots":
        z = np.zeros(0)
        return Spots(np.zeros((0, 2)), z, z, z, z, np.zeros(0, dtype=int))


def estimate_background(image: np.ndarray, step: int = 16) -> tuple[float, float]:
    """Background level and noise (DN) from a sparse pixel sample: median and 1.4826 * MAD.

    Robust to the few bright spots: they are a tiny fraction of the sampled pixels. For
    integer images both medians come from the sample's histogram (the lower median), which
    is several times faster than sorting.
    """
    sample = image[::step, ::step]
    if np.issubdtype(image.dtype, np.integer) and image.dtype.itemsize <= 2:
        hist = np.bincount(sample.ravel(), minlength=2 ** (8 * image.dtype.itemsize))
        cum = np.cumsum(hist)
        level = int(np.searchsorted(cum, (cum[-1] + 1) // 2))
        dev = np.bincount(np.abs(np.arange(hist.size) - level), weights=hist)
        cdev = np.cumsum(dev)
        mad = float(np.searchsorted(cdev, (cdev[-1] + 1) // 2))
        return float(level), max(1.4826 * mad, 0.5)
    sample = sample.astype(np.float32).ravel()
    level = float(np.median(sample))
    noise = 1.4826 * float(np.median(np.abs(sample - level)))
    return level, max(noise, 0.5)


def _threshold(level, noise, cfg: SpotConfig):
    return level + np.maximum(cfg.threshold_sigma * noise, cfg.min_threshold_dn)


def _saturation(image: np.ndarray, cfg: SpotConfig) -> float:
    if cfg.saturation_dn is not None:
        return cfg.saturation_dn
    return float(np.iinfo(image.dtype).max) if np.issubdtype(image.dtype, np.integer) else np.inf


# Columns of the kernel's output rows.
ROW_U, ROW_V, ROW_AREA, ROW_PEAK, ROW_INTENSITY, ROW_ELONGATION, ROW_FLAGS, ROW_BG = range(8)
N_ROW = 8


def _params(cfg: "SpotConfig", sat: float, noise: float) -> np.ndarray:
    """The kernel's parameter vector (one array keeps the compiled signature short)."""
    return np.array([cfg.threshold_sigma, cfg.min_threshold_dn, noise, cfg.margin_px, sat,
                     cfg.max_saturated_px, cfg.min_area_px, cfg.max_area_px, cfg.max_elongation], float)


@njit(cache=True)
def _scratch(n):
    return (np.empty(n), np.zeros(n, np.int32), np.zeros(n, np.int32), np.empty((n, 2), np.int64),
            np.empty((n, 2), np.int64), np.empty(n + 1, np.int64))


@njit(cache=True)
def _measure_window(image, u0, v0, w, h, p, brightest_only, out, n_out, scratch):
    """Find and measure the spots of one window ``image[v0:v0+h, u0:u0+w]``; the one kernel
    behind both entry points.

    Background and noise come from the window's border ring (median and 1.4826 * MAD;
    ``noise`` > 0 overrides the noise). Pixels above ``bg + max(thr_sigma * noise, min_thr)``
    form 8-connected components; with ``brightest_only`` only the component of the
    brightest pixel is measured. Each component's centroid weighs ``pixel - bg`` over
    the component grown by ``margin`` px (without other components' pixels).
    Appends rows (columns ``ROW_*``, flags ``FLAG_*``) to ``out`` from row ``n_out`` on and
    returns the new row count. ``p`` is :func:`_params`; ``scratch`` is :func:`_scratch`
    of at least ``w * h`` pixels, reused between windows.
    """
    thr_sigma, min_thr, noise, margin, sat = p[0], p[1], p[2], int(p[3]), p[4]
    winf, labels_f, near_f, stack, members, starts = scratch
    win = winf[:h * w].reshape((h, w))
    labels = labels_f[:h * w].reshape((h, w))
    near = near_f[:h * w].reshape((h, w))
    for y in range(h):
        for x in range(w):
            win[y, x] = image[v0 + y, u0 + x]
            labels[y, x] = 0
            near[y, x] = 0
    ring = np.empty(2 * w + 2 * (h - 2))
    k = 0
    for x in range(w):
        ring[k] = win[0, x]
        ring[k + 1] = win[h - 1, x]
        k += 2
    for y in range(1, h - 1):
        ring[k] = win[y, 0]
        ring[k + 1] = win[y, w - 1]
        k += 2
    bg = np.median(ring)
    if noise <= 0.0:
        noise = max(1.4826 * np.median(np.abs(ring - bg)), 0.5)
    thr = bg + max(thr_sigma * noise, min_thr)

    starts[0] = 0
    n_comp = 0
    n_members = 0
    for y in range(h):
        for x in range(w):
            if win[y, x] > thr and labels[y, x] == 0:
                n_comp += 1
                labels[y, x] = n_comp
                top = 0
                stack[0, 0] = y
                stack[0, 1] = x
                top = 1
                while top > 0:
                    top -= 1
                    cy, cx = stack[top, 0], stack[top, 1]
                    members[n_members, 0] = cy
                    members[n_members, 1] = cx
                    n_members += 1
                    for dy in range(-1, 2):
                        for dx in range(-1, 2):
                            ny, nx = cy + dy, cx + dx
                            if 0 <= ny < h and 0 <= nx < w and labels[ny, nx] == 0 and win[ny, nx] > thr:
                                labels[ny, nx] = n_comp
                                stack[top, 0] = ny
                                stack[top, 1] = nx
                                top += 1
                starts[n_comp] = n_members
    if n_comp == 0:
        return n_out
    keep = -1
    if brightest_only:
        best = -np.inf
        for i in range(n_members):
            val = win[members[i, 0], members[i, 1]]
            if val > best:
                best = val
                keep = labels[members[i, 0], members[i, 1]]
    # near[y, x] = the component whose grown support holds the pixel
    for c in range(1, n_comp + 1):
        if keep > 0 and c != keep:
            continue
        if n_out >= out.shape[0]:
            return n_out
        a, b = starts[c - 1], starts[c]
        edge = 0
        for i in range(a, b):
            for dy in range(-margin, margin + 1):
                for dx in range(-margin, margin + 1):
                    ny, nx = members[i, 0] + dy, members[i, 1] + dx
                    if 0 <= ny < h and 0 <= nx < w:
                        lab = labels[ny, nx]
                        if lab == 0 or lab == c:
                            near[ny, nx] = c
                            if ny == 0 or nx == 0 or ny == h - 1 or nx == w - 1:
                                edge = 1
                    else:
                        edge = 1
        m0 = 0.0
        mu = 0.0
        mv = 0.0
        y_lo, y_hi = h, -1
        x_lo, x_hi = w, -1
        for i in range(a, b):
            y_lo = min(y_lo, members[i, 0] - margin)
            y_hi = max(y_hi, members[i, 0] + margin)
            x_lo = min(x_lo, members[i, 1] - margin)
            x_hi = max(x_hi, members[i, 1] + margin)
        for y in range(max(y_lo, 0), min(y_hi + 1, h)):
            for x in range(max(x_lo, 0), min(x_hi + 1, w)):
                if near[y, x] == c:
                    val = win[y, x] - bg
                    m0 += val
                    mu += val * x
                    mv += val * y
        cu = mu / m0
        cv = mv / m0
        peak = -np.inf
        nsat = 0
        wsum = 0.0
        suu = 0.0
        svv = 0.0
        suv = 0.0
        for i in range(a, b):
            y, x = members[i, 0], members[i, 1]
            val = win[y, x]
            peak = max(peak, val)
            if val >= sat:
                nsat += 1
            wv = max(val - bg, 0.0)
            wsum += wv
            suu += wv * (x - cu) ** 2
            svv += wv * (y - cv) ** 2
            suv += wv * (x - cu) * (y - cv)
        suu /= wsum
        svv /= wsum
        suv /= wsum
        tr = suu + svv
        disc = np.sqrt(max(tr * tr / 4.0 - (suu * svv - suv * suv), 0.0))
        l2 = max(tr / 2.0 - disc, 1e-12)
        area = b - a
        elong = np.sqrt((tr / 2.0 + disc) / l2)
        flags = 0
        if nsat > p[5]:
            flags |= FLAG_SATURATED
        if area < p[6]:
            flags |= FLAG_TOO_SMALL
        if area > p[7]:
            flags |= FLAG_TOO_LARGE
        if area >= 2 and elong > p[8]:
            flags |= FLAG_ELONGATED
        if edge:
            flags |= FLAG_TRUNCATED
        out[n_out, ROW_U] = u0 + cu
        out[n_out, ROW_V] = v0 + cv
        out[n_out, ROW_AREA] = area
        out[n_out, ROW_PEAK] = peak - bg
        out[n_out, ROW_INTENSITY] = m0
        out[n_out, ROW_ELONGATION] = elong
        out[n_out, ROW_FLAGS] = flags
        out[n_out, ROW_BG] = bg
        n_out += 1
    return n_out


@njit(cache=True)
def _measure_roi_windows(image, centres, half, p, out):
    """The brightest spot of the (2 half + 1)-px window around each centre into ``out[i]``;
    windows pushed inside the image by its border are flagged truncated."""
    n = 2 * half + 1
    H, W = image.shape
    scratch = _scratch(n * n)
    for i in range(centres.shape[0]):
        cu = int(np.rint(centres[i, 0])) - half
        cv = int(np.rint(centres[i, 1])) - half
        u0 = min(max(cu, 0), W - n)
        v0 = min(max(cv, 0), H - n)
        if _measure_window(image, u0, v0, n, n, p, True, out[i:i + 1], 0, scratch) == 0:
            out[i, ROW_AREA] = 0.0
            out[i, ROW_FLAGS] = FLAG_NOT_FOUND
        if u0 != cu or v0 != cv:
            out[i, ROW_FLAGS] = int(out[i, ROW_FLAGS]) | FLAG_TRUNCATED


def _spots_from_rows(rows: np.ndarray) -> Spots:
    """Spots viewing the kernel's rows (no copies)."""
    return Spots(rows[:, ROW_U:ROW_V + 1], rows[:, ROW_AREA], rows[:, ROW_PEAK], rows[:, ROW_INTENSITY],
                 rows[:, ROW_ELONGATION], rows[:, ROW_FLAGS].astype(np.int64))


def extract_spots(image: np.ndarray, cfg: SpotConfig | None = None,
                  background: tuple[float, float] | None = None) -> Spots:
    """Find and measure every LED spot of a full frame.

    Parameters
    ----------
    image : (H, W) uint8 or uint16 array.
    cfg : SpotConfig
    background : (level, noise) in DN, optional; estimated from the frame when omitted.

    Returns
    -------
    Spots, all candidates with their flags (``spots.select(spots.accepted)`` keeps the good ones).
    """
    cfg = cfg or SpotConfig()
    level, noise = background or estimate_background(image)
    thr = _threshold(level, noise, cfg)
    H, W = image.shape
    T = cfg.tile_px
    # The few pixels above threshold, found by OpenCV's SIMD scans, mark the hot tiles.
    if image.dtype in (np.uint8, np.uint16):
        above = cv2.compare(image, float(np.floor(thr)), cv2.CMP_GT)
    else:
        above = (image > thr).astype(np.uint8) * 255
    pts = cv2.findNonZero(above)
    if pts is None:
        return Spots.empty()
    pts = pts.reshape(-1, 2)
    hot = np.zeros(((H + T - 1) // T, (W + T - 1) // T), np.uint8)
    hot[pts[:, 1] // T, pts[:, 0] // T] = 1
    n_groups, _, stats, _ = cv2.connectedComponentsWithStats(hot, connectivity=8)
    pad = cfg.margin_px + 3
    p = _params(cfg, _saturation(image, cfg), float(noise))
    out = np.full((len(pts) + 1, N_ROW), np.nan)
    n = 0
    for g in range(1, n_groups):
        tx, ty, tw, th = (int(v) for v in stats[g, :4])
        u0, v0 = max(tx * T - pad, 0), max(ty * T - pad, 0)
        u1, v1 = min((tx + tw) * T + pad, W), min((ty + th) * T + pad, H)
        n = _measure_window(image, u0, v0, u1 - u0, v1 - v0, p, False, out, n, _scratch((u1 - u0) * (v1 - v0)))
    return _spots_from_rows(out[:n])


def extract_spots_roi(image: np.ndarray, centres: np.ndarray, half_size: int = 8,
                      cfg: SpotConfig | None = None,
                      background: tuple[float, float] | None = None) -> Spots:
    """Measure one spot in each window around predicted positions (tracking mode).

    Parameters
    ----------
    image : (H, W) array.
    centres : (k, 2) px, predicted spot positions.
    half_size : int, windows are (2 * half_size + 1) px square.
    cfg : SpotConfig
    background : (level, noise) DN, optional; only the noise is used. By default each
        window's border ring gives its noise (median absolute deviation).

    Returns
    -------
    Spots with one row per window, in the order of ``centres``; the brightest blob of
    each window is measured. Windows with nothing above threshold carry
    ``FLAG_NOT_FOUND`` and NaN centres, windows cut by the image border ``FLAG_TRUNCATED``.
    """
    cfg = cfg or SpotConfig()
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    k = centres.shape[0]
    if k == 0:
        return Spots.empty()
    out = np.full((k, N_ROW), np.nan)
    noise = -1.0 if background is None else float(background[1])
    _measure_roi_windows(image, centres, int(half_size), _params(cfg, _saturation(image, cfg), noise), out)
    return _spots_from_rows(out)


def blob_detector_centres(image: np.ndarray, min_area: float = 3.0, max_area: float = 300.0) -> np.ndarray:
    """Centres (n, 2) from ``cv2.SimpleBlobDetector`` configured for bright blobs (a baseline)."""
    p = cv2.SimpleBlobDetector_Params()
    p.filterByColor = True
    p.blobColor = 255
    level, noise = estimate_background(image)
    p.minThreshold = float(level + 4 * noise)
    p.maxThreshold = float(min(np.iinfo(image.dtype).max, level + 200))
    p.thresholdStep = 5.0
    p.filterByArea = True
    p.minArea = min_area
    p.maxArea = max_area
    p.filterByCircularity = False
    p.filterByInertia = False
    p.filterByConvexity = False
    p.minDistBetweenBlobs = 3.0
    det = cv2.SimpleBlobDetector_create(p)
    img8 = image if image.dtype == np.uint8 else cv2.convertScaleAbs(image, alpha=255.0 / 65535.0)
    kps = det.detect(img8)
    return np.array([kp.pt for kp in kps], dtype=float).reshape(-1, 2)
