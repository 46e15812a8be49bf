"""LED spot extraction (paper section 3.2).

LED spots are bright blobs on a dark background. A spot is found by a threshold
above the estimated background (``level + threshold_sigma * noise``), isolated as a
connected component, judged by its size, shape and saturation, and located by the
background-subtracted intensity-weighted centroid over the component grown by
``margin_px`` (so the faint skirt of the spot is weighed too and the threshold
does not cut the spot asymmetrically).

Two entry points share :func:`_centroids`, which works on a stack of equal windows:

* :func:`extract_spots` searches a whole frame: a coarse tile maximum finds the few
  regions above threshold, components are separated there, each is cut into a window;
* :func:`extract_spots_roi` measures windows around predicted positions (tracking).

Pixel coordinates follow OpenCV: (0, 0) is the centre of the top-left pixel.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import cv2
import numpy as np
import pandas as pd

FLAG_SATURATED = 1        # more than max_saturated_px pixels at the saturation level
FLAG_TRUNCATED = 2        # touches the image or window border
FLAG_ELONGATED = 4        # principal-axis ratio above max_elongation (reflection, streak)
FLAG_TOO_LARGE = 8        # area above max_area_px (reflection, flare)
FLAG_TOO_SMALL = 16       # area below min_area_px (hot pixel, noise)
FLAG_NOT_FOUND = 32       # ROI mode: nothing above threshold in the window
REJECTING = FLAG_SATURATED | FLAG_TRUNCATED | FLAG_ELONGATED | FLAG_TOO_LARGE | FLAG_TOO_SMALL | FLAG_NOT_FOUND
FLAG_NAMES = {FLAG_SATURATED: "saturated", FLAG_TRUNCATED: "truncated", FLAG_ELONGATED: "elongated",
              FLAG_TOO_LARGE: "too_large", FLAG_TOO_SMALL: "too_small", FLAG_NOT_FOUND: "not_found"}


@dataclass
class SpotConfig:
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

    @classmethod
    def from_dict(cls, d: dict) -> "SpotConfig":
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown spot parameter(s) {sorted(unknown)}; known: {sorted(known)}")
        return cls(**d)

    def to_dict(self) -> dict:
        return asdict(self)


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

    def to_frame(self) -> pd.DataFrame:
        return pd.DataFrame({"u_px": self.uv[:, 0], "v_px": self.uv[:, 1], "area_px": self.area,
                             "peak": self.peak, "intensity": self.intensity,
                             "elongation": self.elongation, "flags": self.flags,
                             "accepted": self.accepted})

    @staticmethod
    def empty() -> "Spots":
        z = np.zeros(0)
        return Spots(np.zeros((0, 2)), z, z, z, z, np.zeros(0, dtype=int))


def estimate_background(image: np.ndarray, step: int = 16) -> tuple[float, float]:
    """Background level and noise (DN) from a sparse pixel sample: median and 1.4826 * MAD.

    Robust to the few bright spots: they are a tiny fraction of the sampled pixels.
    """
    sample = image[::step, ::step].astype(np.float32).ravel()
    level = float(np.median(sample))
    noise = 1.4826 * float(np.median(np.abs(sample - level)))
    return level, max(noise, 0.5)


def _threshold(level, noise, cfg: SpotConfig):
    return level + np.maximum(cfg.threshold_sigma * noise, cfg.min_threshold_dn)


def _saturation(image: np.ndarray, cfg: SpotConfig) -> float:
    if cfg.saturation_dn is not None:
        return cfg.saturation_dn
    return float(np.iinfo(image.dtype).max) if np.issubdtype(image.dtype, np.integer) else np.inf


def _dilate_stack(mask: np.ndarray, r: int) -> np.ndarray:
    """Square dilation by ``r`` px of a (k, h, w) boolean stack (separable shifts)."""
    out = mask.copy()
    for axis in (1, 2):
        grown = out.copy()
        for s in range(1, r + 1):
            lo = [slice(None)] * 3
            hi = [slice(None)] * 3
            lo[axis], hi[axis] = slice(s, None), slice(None, -s)
            grown[tuple(lo)] |= out[tuple(hi)]
            grown[tuple(hi)] |= out[tuple(lo)]
        out = grown
    return out


def _centroids(win: np.ndarray, core: np.ndarray, support: np.ndarray, bg: np.ndarray,
               origin: np.ndarray, sat: float, cfg: SpotConfig, truncated=False) -> Spots:
    """Centroids of a stack of windows.

    win : (k, h, w) float DN; core : (k, h, w) bool, pixels above threshold of the spot;
    support : (k, h, w) bool, pixels weighed in the centroid; bg : (k,) local background;
    origin : (k, 2) image coordinates (u, v) of each window's pixel [0, 0].
    """
    k, h, w = win.shape
    val = (win - bg[:, None, None]) * support
    xs = np.arange(w, dtype=float)
    ys = np.arange(h, dtype=float)
    m0 = val.sum(axis=(1, 2))
    colsum = val.sum(axis=1)                       # (k, w)
    rowsum = val.sum(axis=2)                       # (k, h)
    with np.errstate(invalid="ignore", divide="ignore"):
        cu = colsum @ xs / m0
        cv = rowsum @ ys / m0
        # shape from the thresholded core, unit weights above threshold
        wc = np.where(core, np.maximum(val, 0.0), 0.0)
        mc = wc.sum(axis=(1, 2))
        du = xs[None, None, :] - cu[:, None, None]
        dv = ys[None, :, None] - cv[:, None, None]
        suu = (wc * du * du).sum(axis=(1, 2)) / mc
        svv = (wc * dv * dv).sum(axis=(1, 2)) / mc
        suv = (wc * du * dv).sum(axis=(1, 2)) / mc
        tr, det = suu + svv, suu * svv - suv * suv
        disc = np.sqrt(np.maximum(tr * tr / 4.0 - det, 0.0))
        l1, l2 = tr / 2.0 + disc, np.maximum(tr / 2.0 - disc, 1e-12)
        elong = np.sqrt(l1 / l2)
    area = core.sum(axis=(1, 2)).astype(float)
    peak = np.where(core, win, -np.inf).max(axis=(1, 2)) - bg
    nsat = (core & (win >= sat)).sum(axis=(1, 2))
    flags = np.zeros(k, dtype=int)
    flags |= np.where(nsat > cfg.max_saturated_px, FLAG_SATURATED, 0)
    flags |= np.where(area > cfg.max_area_px, FLAG_TOO_LARGE, 0)
    flags |= np.where(area < cfg.min_area_px, FLAG_TOO_SMALL, 0)
    flags |= np.where((area >= 2) & (elong > cfg.max_elongation), FLAG_ELONGATED, 0)
    edge = support[:, 0, :].any(1) | support[:, -1, :].any(1) | support[:, :, 0].any(1) | support[:, :, -1].any(1)
    flags |= np.where(edge | truncated, FLAG_TRUNCATED, 0)
    flags |= np.where(area == 0, FLAG_NOT_FOUND, 0)
    uv = np.stack([origin[:, 0] + cu, origin[:, 1] + cv], axis=1)
    return Spots(uv, area, np.where(area > 0, peak, np.nan), m0, elong, flags)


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
    sat = _saturation(image, cfg)
    H, W = image.shape
    T = cfg.tile_px
    # The few pixels above threshold, found by OpenCV's SIMD scans, mark the hot tiles.
    if image.dtype == np.uint8 or image.dtype == np.uint16:
        above = cv2.compare(image, np.array(np.floor(thr), dtype=image.dtype).item(), cv2.CMP_GT)
    else:
        above = (image > thr).astype(np.uint8) * 255
    pts = cv2.findNonZero(above)
    if pts is None:
        return Spots.empty()
    pts = pts.reshape(-1, 2)
    hot = np.zeros(((H + T - 1) // T, (W + T - 1) // T), np.uint8)
    hot[pts[:, 1] // T, pts[:, 0] // T] = 1
    n_groups, _, stats, _ = cv2.connectedComponentsWithStats(hot, connectivity=8)
    pad = cfg.margin_px + 2
    windows, cores, supports, bgs, origins, truncs = [], [], [], [], [], []
    for g in range(1, n_groups):
        tx, ty, tw, th = stats[g, :4]
        u0, v0 = max(tx * T - pad, 0), max(ty * T - pad, 0)
        u1, v1 = min((tx + tw) * T + pad, W), min((ty + th) * T + pad, H)
        crop = image[v0:v1, u0:u1]
        mask = (crop > thr).astype(np.uint8)
        n, labels, cstats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        if n <= 1:
            continue
        grown_all = cv2.dilate(mask, np.ones((2 * cfg.margin_px + 1,) * 2, np.uint8))
        crop_f = crop.astype(np.float32)
        free = grown_all == 0
        local_bg = float(np.median(crop_f[free])) if free.sum() >= 16 else level
        for c in range(1, n):
            x, y, w, h, _ = cstats[c]
            r = cfg.margin_px + 1
            a0, b0 = x - r, y - r
            a1, b1 = x + w + r, y + h + r
            # window in crop coordinates, clipped; pad to keep the stack rectangular later
            comp = labels == c
            support = cv2.dilate(comp.astype(np.uint8), np.ones((2 * cfg.margin_px + 1,) * 2, np.uint8)) > 0
            support &= (labels == 0) | comp
            ca0, cb0, ca1, cb1 = max(a0, 0), max(b0, 0), min(a1, crop.shape[1]), min(b1, crop.shape[0])
            win = np.full((b1 - b0, a1 - a0), local_bg, np.float32)
            core_w = np.zeros(win.shape, bool)
            sup_w = np.zeros(win.shape, bool)
            sl = (slice(cb0 - b0, cb1 - b0), slice(ca0 - a0, ca1 - a0))
            win[sl] = crop_f[cb0:cb1, ca0:ca1]
            core_w[sl] = comp[cb0:cb1, ca0:ca1]
            sup_w[sl] = support[cb0:cb1, ca0:ca1]
            truncs.append((u0 + a0 < 0) or (v0 + b0 < 0) or (u0 + a1 > W) or (v0 + b1 > H))
            windows.append(win)
            cores.append(core_w)
            supports.append(sup_w)
            bgs.append(local_bg)
            origins.append((u0 + a0, v0 + b0))
    if not windows:
        return Spots.empty()
    # stack windows of different sizes by padding to the largest; padding lies outside every support
    hmax = max(w.shape[0] for w in windows)
    wmax = max(w.shape[1] for w in windows)
    k = len(windows)
    WIN = np.zeros((k, hmax, wmax), np.float32)
    CORE = np.zeros((k, hmax, wmax), bool)
    SUP = np.zeros((k, hmax, wmax), bool)
    for i, (wi, ci, si) in enumerate(zip(windows, cores, supports)):
        WIN[i, : wi.shape[0], : wi.shape[1]] = wi
        CORE[i, : wi.shape[0], : wi.shape[1]] = ci
        SUP[i, : wi.shape[0], : wi.shape[1]] = si
    return _centroids(WIN, CORE, SUP, np.asarray(bgs, float), np.asarray(origins, float), sat, cfg,
                      np.asarray(truncs, bool))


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
    background : (level, noise) DN, optional; by default the noise is taken from each
        window's border ring (median and MAD), which follows background gradients.

    Returns
    -------
    Spots with one row per window, in the order of ``centres``; windows with nothing
    above threshold carry ``FLAG_NOT_FOUND``, windows cut by the image border ``FLAG_TRUNCATED``.
    """
    cfg = cfg or SpotConfig()
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    k = centres.shape[0]
    if k == 0:
        return Spots.empty()
    H, W = image.shape
    n = 2 * half_size + 1
    cu = np.rint(centres[:, 0]).astype(int)
    cv = np.rint(centres[:, 1]).astype(int)
    u0 = np.clip(cu - half_size, 0, W - n)
    v0 = np.clip(cv - half_size, 0, H - n)
    off = np.arange(n)
    win = image[(v0[:, None, None] + off[None, :, None]), (u0[:, None, None] + off[None, None, :])]
    win = win.astype(np.float32)
    ring = np.concatenate([win[:, 0, :], win[:, -1, :], win[:, 1:-1, 0], win[:, 1:-1, -1]], axis=1)
    if background is None:
        bg = np.median(ring, axis=1)
        noise = np.maximum(1.4826 * np.median(np.abs(ring - bg[:, None]), axis=1), 0.5)
    else:
        bg = np.full(k, background[0])
        noise = np.full(k, background[1])
    core = win > _threshold(bg, noise, cfg)[:, None, None]
    support = _dilate_stack(core, cfg.margin_px)
    spots = _centroids(win, core, support, bg, np.stack([u0, v0], 1).astype(float), _saturation(image, cfg), cfg)
    moved = (u0 != cu - half_size) | (v0 != cv - half_size)
    spots.flags |= np.where(moved, FLAG_TRUNCATED, 0)
    return spots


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
