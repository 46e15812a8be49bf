"""LED spot extraction (paper section 3.2).

LED spots are bright blobs on a dark background. A spot is found by a threshold
above the estimated background (``level + threshold_sigma * noise``), isolated as a
connected component, judged by its size, shape and saturation, and located by the
background-subtracted intensity-weighted centroid over the component grown by
``margin_px`` (so the faint skirt of the spot is weighed too and the threshold
does not cut the spot asymmetrically).

Two entry points share one compiled kernel, :func:`.spot_windows._measure_windows`:

* :func:`extract_spots` searches a whole frame: the pixels above threshold mark a few
  hot tiles, and each group of hot tiles is measured as one window;
* :func:`extract_spots_roi` measures the brightest blob of each window around a
  predicted position (tracking).

Pixel coordinates follow OpenCV: (0, 0) is the centre of the top-left pixel.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

from ...config import ConfigMixin
from .background import BACKGROUND_BOX_PX, background_map, estimate_background

# the flags, where the suite and its users import them from
from .spot_flags import (FLAG_BLENDED, FLAG_BLOOMED, FLAG_CLIPPED, FLAG_ELONGATED,  # noqa: F401
                         FLAG_FIT_FAILED, FLAG_NOT_FOUND, FLAG_NOT_PREDICTED, FLAG_SATURATED,
                         FLAG_TOO_LARGE, FLAG_TOO_SMALL, FLAG_TRUNCATED, REJECTING, REJECTING_FLAGS,
                         SpotFlag)
from .spot_windows import (N_PARAMETERS, N_ROW, P_BLACK, P_CLOSE_PAIR, P_FIT, P_FIT_HALF, P_GAIN, P_MARGIN,
                           P_MAX_AREA, P_MAX_ASYMMETRY, P_MAX_COMPANION, P_MAX_DIP, P_MAX_ELONGATION,
                           P_MAX_SATURATED, P_MIN_AREA, P_MIN_THRESHOLD, P_NOISE, P_READ_VAR, P_SATURATION,
                           P_THRESHOLD_SIGMA, ROW_AREA, ROW_ELONGATION, ROW_FLAGS, ROW_INTENSITY, ROW_PEAK, ROW_SU,
                           ROW_SV, ROW_U, ROW_V, _measure_windows)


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
    saturation_dn: float | None = None   # default: 2**bit_depth - 1, else the dtype's maximum
    bit_depth: int | None = None     # significant bits of the sensor (12-bit data in 16-bit images: 12)
    gain_e_per_dn: float | None = None   # sensor gain; None: the weights ignore shot noise
    read_noise_dn: float | None = None   # None: the background noise estimated from the image
    black_level_dn: float | None = None  # dark offset (None: 0): with gain and read noise, the light is above it
    fit: bool = True                 # refine each centroid by a weighted fit of a pixel-integrated Gaussian
    fit_half_px: int = 7             # the fit box: the centroid pixel +- this many px (3.5 sigma of a 2 px spot)
    max_dip_sigma: float = 3.0       # a second maximum this many noise sigmas above its saddle: a close pair
    close_pair_px: float = 5.0       # another blob's pixel this near a spot's centroid: a close pair
    max_asymmetry: float = 13.8      # the fit's residual asymmetry (chi-square, 2 dof; p = 1e-3) beyond which a
                                     # spot is two sources, a reflection or an LED a few px away: a close pair
                                     # (tested where the sensor's gain is stated)
    max_companion: float = 25.0      # the companion test (a squared z, the largest of 12): a second source beside

    def __post_init__(self):
        if self.bit_depth is not None and not 1 <= int(self.bit_depth) <= 32:
            raise ValueError(f"bit_depth {self.bit_depth!r}; expected 1 to 32")
        for key in ("gain_e_per_dn", "read_noise_dn", "saturation_dn"):
            v = getattr(self, key)
            if v is not None and not (np.isfinite(v) and v > 0):
                raise ValueError(f"{key} {v!r}; expected a positive number")
        if self.black_level_dn is not None and not (np.isfinite(self.black_level_dn) and self.black_level_dn >= 0):
            raise ValueError(f"black_level_dn {self.black_level_dn!r}; expected a number >= 0")

    def with_sensor(self, sensor: dict) -> "SpotConfig":
        """This configuration with a camera's sensor model (:attr:`Camera.sensor`) where it sets nothing."""
        unset = {k: v for k, v in sensor.items() if getattr(self, k) is None}
        return dataclasses.replace(self, **unset) if unset else self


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
    uv_sigma : (n, 2) px, standard uncertainty of each centre coordinate (from the PSF fit, or
        the pixel noise propagated through the moment centroid).
    """

    uv: np.ndarray
    area: np.ndarray
    peak: np.ndarray
    intensity: np.ndarray
    elongation: np.ndarray
    flags: np.ndarray
    uv_sigma: np.ndarray = None

    def __post_init__(self):
        if self.uv_sigma is None:
            self.uv_sigma = np.full(self.uv.shape, np.nan)

    @property
    def accepted(self) -> np.ndarray:
        return (self.flags & REJECTING) == 0

    def __len__(self) -> int:
        return self.uv.shape[0]

    def select(self, mask) -> "Spots":
        return Spots(self.uv[mask], self.area[mask], self.peak[mask], self.intensity[mask],
                     self.elongation[mask], self.flags[mask], self.uv_sigma[mask])

    @staticmethod
    def empty() -> "Spots":
        z = np.zeros(0)
        return Spots(np.zeros((0, 2)), z, z, z, z, np.zeros(0, dtype=int))


def _threshold(level, noise, cfg: SpotConfig):
    return level + np.maximum(cfg.threshold_sigma * noise, cfg.min_threshold_dn)


def _saturation(image: np.ndarray, cfg: SpotConfig) -> float:
    """The level at which a pixel is clipped: stated, else the sensor's bit depth, else the dtype's maximum."""
    if cfg.saturation_dn is not None:
        return cfg.saturation_dn
    if cfg.bit_depth is not None:
        return float(2 ** int(cfg.bit_depth) - 1)
    return float(np.iinfo(image.dtype).max) if np.issubdtype(image.dtype, np.integer) else np.inf


def _params(cfg: "SpotConfig", sat: float, noise: float) -> np.ndarray:
    """The kernel's parameter vector, slot ``P_*`` holding what its name says: the configuration's figures,
    the saturation level and the background noise (DN); an unstated gain is 0, an unstated read noise -1."""
    read_var = -1.0 if cfg.read_noise_dn is None else cfg.read_noise_dn ** 2
    p = np.empty(N_PARAMETERS)
    p[P_THRESHOLD_SIGMA], p[P_MIN_THRESHOLD], p[P_NOISE], p[P_MARGIN] = (cfg.threshold_sigma, cfg.min_threshold_dn,
                                                                         noise, cfg.margin_px)
    p[P_SATURATION], p[P_MAX_SATURATED], p[P_MIN_AREA], p[P_MAX_AREA] = (sat, cfg.max_saturated_px, cfg.min_area_px,
                                                                         cfg.max_area_px)
    p[P_MAX_ELONGATION], p[P_GAIN], p[P_READ_VAR] = (cfg.max_elongation,
                                                     0.0 if cfg.gain_e_per_dn is None else cfg.gain_e_per_dn, read_var)
    p[P_FIT], p[P_FIT_HALF], p[P_MAX_DIP], p[P_CLOSE_PAIR] = (float(cfg.fit), cfg.fit_half_px, cfg.max_dip_sigma,
                                                              cfg.close_pair_px)
    p[P_BLACK], p[P_MAX_ASYMMETRY], p[P_MAX_COMPANION] = (cfg.black_level_dn or 0.0, cfg.max_asymmetry,
                                                          cfg.max_companion)
    return p


def camera_spot_configs(rig, cfg: SpotConfig | None = None) -> list[SpotConfig]:
    """One :class:`SpotConfig` per camera of ``rig``: ``cfg`` (the command line's settings win) with
    what it leaves unset taken from each camera's sensor model in the rig file (``Camera.sensor``).

    Parameters
    ----------
    rig : Rig
    cfg : SpotConfig, optional (default: its defaults).

    Returns
    -------
    list of SpotConfig, in the rig's camera order.
    """
    cfg = cfg or SpotConfig()
    return [cfg.with_sensor(cam.sensor) for cam in rig.cameras]


def _spots_from_rows(rows: np.ndarray) -> Spots:
    """Spots viewing the kernel's rows (no copies)."""
    return Spots(rows[:, ROW_U:ROW_V + 1], rows[:, ROW_AREA], rows[:, ROW_PEAK], rows[:, ROW_INTENSITY],
                 rows[:, ROW_ELONGATION], rows[:, ROW_FLAGS].astype(np.int64), rows[:, ROW_SU:ROW_SV + 1])


def extract_spots(image: np.ndarray, cfg: SpotConfig | None = None,
                  background: tuple[float, float] | None = None) -> Spots:
    """Find and measure every LED spot of a full frame.

    Parameters
    ----------
    image : (H, W) uint8 or uint16 array.
    cfg : SpotConfig
    background : (level, noise) in DN, optional: one level and noise for the whole frame; by default each
        place of the frame has its own (:func:`background_map`), so the threshold follows uneven light.

    Returns
    -------
    Spots, all candidates with their flags (``spots.select(spots.accepted)`` keeps the good ones).
    """
    cfg = cfg or SpotConfig()
    H, W = image.shape
    B = BACKGROUND_BOX_PX
    if background is not None:
        level, noise = (np.full((-(-H // B), -(-W // B)), float(v)) for v in background)
    else:
        level, noise = background_map(image)
    thr = _threshold(level, noise, cfg)
    T = cfg.tile_px
    # The pixels above the lowest cell's threshold, found by OpenCV's SIMD scans, then those above their own
    # cell's: they mark the hot tiles.
    low = float(np.floor(thr.min()))
    if image.dtype in (np.uint8, np.uint16):
        above = cv2.compare(image, low, cv2.CMP_GT)
        if cv2.countNonZero(above) > 0.002 * H * W:       # uneven light: compare with each cell's threshold
            cell = np.floor(thr).astype(np.float32)
            full = cv2.resize(cell, (cell.shape[1] * B, cell.shape[0] * B), interpolation=cv2.INTER_NEAREST)
            above = cv2.compare(image, full[:H, :W].astype(image.dtype), cv2.CMP_GT)
    else:
        above = (image > low).astype(np.uint8) * 255
    pts = cv2.findNonZero(above)
    if pts is None:
        return Spots.empty()
    pts = pts.reshape(-1, 2)
    pts = pts[image[pts[:, 1], pts[:, 0]] > thr[pts[:, 1] // B, pts[:, 0] // B]]
    if not len(pts):
        return Spots.empty()
    hot = np.zeros(((H + T - 1) // T, (W + T - 1) // T), np.uint8)
    hot[pts[:, 1] // T, pts[:, 0] // T] = 1
    n_groups, tiles, stats, _ = cv2.connectedComponentsWithStats(hot, connectivity=8)
    pad = max(cfg.margin_px + 3, 10)            # room for the fit box around the spot
    out = np.full((len(pts) + 1, N_ROW), np.nan)
    groups = stats[1:, :4].astype(np.int64)
    lo = np.maximum(groups[:, :2] * T - pad, 0)
    hi = np.minimum((groups[:, :2] + groups[:, 2:]) * T + pad, (W, H))
    centre_v = np.minimum(((groups[:, 1] + groups[:, 3] / 2.0) * T).astype(int) // B, noise.shape[0] - 1)
    centre_u = np.minimum(((groups[:, 0] + groups[:, 2] / 2.0) * T).astype(int) // B, noise.shape[1] - 1)
    n = _measure_windows(image, np.hstack([lo, hi - lo]), np.ascontiguousarray(noise[centre_v, centre_u], dtype=float),
                         np.full((len(groups), 2), -1.0), _params(cfg, _saturation(image, cfg), 0.0), groups,
                         tiles.astype(np.int64), T, out)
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
    Spots with one row per window, in the order of ``centres``; the blob nearest the window's
    prediction is measured, with the same fit as in a full frame. Windows with nothing above
    threshold, and those of a non-finite prediction, carry ``FLAG_NOT_FOUND`` and NaN centres; a
    spot cut by the image border ``FLAG_TRUNCATED``; a spot nearer another window's prediction
    ``FLAG_NOT_PREDICTED``.
    """
    cfg = cfg or SpotConfig()
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    k = centres.shape[0]
    if k == 0:
        return Spots.empty()
    n = 2 * int(half_size) + 1
    H, W = image.shape
    finite = np.isfinite(centres).all(axis=1)
    # a window at the image border is moved inside, so a whole spot there is measured as in a full frame
    corner = np.rint(np.where(finite[:, None], centres, 0.0)).astype(np.int64) - int(half_size)
    corner = np.minimum(np.maximum(corner, 0), (W - n, H - n))
    boxes = np.hstack([corner, np.where(finite, n, 0)[:, None].repeat(2, axis=1)])
    predicted = np.minimum(np.maximum(centres - corner, 0.0), n - 1.0)
    noise = np.full(k, -1.0 if background is None else float(background[1]))
    out = np.full((k, N_ROW), np.nan)
    _measure_windows(image, boxes, noise, predicted, _params(cfg, _saturation(image, cfg), 0.0),
                     np.empty((0, 4), np.int64), np.empty((0, 0), np.int64), 1, out)
    if k > 1:        # a spot nearer another window's prediction than its own is that LED's, not this one's
        d2 = np.sum((out[:, None, ROW_U:ROW_V + 1] - centres[None]) ** 2, axis=-1)
        found = np.isfinite(d2[np.arange(k), np.arange(k)])
        other = found & (np.nanargmin(np.where(np.isfinite(d2), d2, np.inf), axis=1) != np.arange(k))
        out[other, ROW_FLAGS] = out[other, ROW_FLAGS].astype(int) | FLAG_NOT_PREDICTED
    return _spots_from_rows(out)


def blob_detector_centres(image: np.ndarray, min_area: float = 3.0, max_area: float = 300.0) -> np.ndarray:
    """Centres from ``cv2.SimpleBlobDetector`` configured for bright blobs (a baseline).

    Parameters
    ----------
    image : (H, W) integer array, DN.
    min_area, max_area : float, px, the blobs' area range.

    Returns
    -------
    (n, 2) array, px.
    """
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
