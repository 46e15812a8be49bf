"""Rendering LED spots into camera frames.

A spot is a 2-D Gaussian point-spread function integrated exactly over each pixel
(so its intensity-weighted centre is the true centre to ~1e-9 px), optionally
smeared along a motion path, on a background with a gradient, with shot and read
noise, clipped at saturation and quantized to 8 or 16 bits. On request what real optics add:
a PSF that widens and turns elliptical toward the corners (sampled on a sub-pixel grid), lens
ghosts beside the spots, hot pixels, and a hand lit by the hall in front of an occluded camera.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.special import erf

from ..config import POSITIVE, ConfigMixin


@dataclass
class RenderConfig(ConfigMixin):
    BOUNDS = {"bit_depth": (1, 16), "background_dn": (0.0, None), "background_gradient_dn": (0.0, None),
              "read_noise_dn": (0.0, None), "gain_e_per_dn": POSITIVE, "spot_sigma_px": (0.3, 50.0),
              "spot_peak_dn": POSITIVE, "spot_peak_spread": (0.0, 1.0), "motion_samples": (1, 1000),
              "ghost_fraction": (0.0, 1.0), "ghost_offset_px": (0.0, 100.0), "ghost_ratio": (0.0, 10.0),
              "hot_pixels": (0, 100000), "corner_sigma_radial_px": (0.0, 50.0),
              "corner_sigma_tangential_px": (0.0, 50.0), "hand_dn": (0.0, None)}

    bit_depth: int = 8
    background_dn: float = 12.0
    background_gradient_dn: float = 6.0     # peak-to-peak across the frame
    read_noise_dn: float = 1.5
    gain_e_per_dn: float = 4.0              # shot noise: variance = signal / gain, DN^2
    spot_sigma_px: float = 1.3
    spot_peak_dn: float = 160.0             # mean peak above background
    spot_peak_spread: float = 0.25          # relative spread of LED brightness
    motion_samples: int = 9                 # sub-exposure samples when a spot moves
    ghost_fraction: float = 0.0             # share of the spots with a reflection beside them (a lens ghost)
    ghost_offset_px: float = 3.0            # ... this far from the spot, in a random direction
    ghost_ratio: float = 0.4                # ... this bright against the spot
    hot_pixels: int = 0                     # per camera, stuck at a quarter to full scale, the same in every frame
    corner_sigma_radial_px: float = 0.0     # the PSF in the image corners along the radius (0: as at the centre) ...
    corner_sigma_tangential_px: float = 0.0  # ... and across it; it widens with the radius squared
    hand_dn: float = 150.0                  # a hand in front of an occluded camera, lit by the hall this much

    @property
    def psf_varies(self) -> bool:
        return bool(self.corner_sigma_radial_px or self.corner_sigma_tangential_px)

    @property
    def saturation_dn(self) -> int:
        return 2 ** self.bit_depth - 1


def _pixel_integrals(edges_lo: np.ndarray, centre: np.ndarray, sigma: float) -> np.ndarray:
    """Integral of a unit 1-D Gaussian over [e, e + 1] for each edge (broadcast)."""
    s = np.sqrt(2.0) * sigma
    return 0.5 * (erf((edges_lo + 1.0 - centre) / s) - erf((edges_lo - centre) / s))


def add_spots(image: np.ndarray, centres: np.ndarray, peaks: np.ndarray, sigma: float,
              path: np.ndarray | None = None, samples: int = 9) -> None:
    """Add Gaussian spots (noise-free, float) into ``image`` in place.

    Parameters
    ----------
    image : (H, W) float array.
    centres : (k, 2) px, spot centres at mid-exposure.
    peaks : (k,) DN, peak of a still spot above background.
    sigma : px, PSF standard deviation.
    path : (k, 2) px, optional displacement from exposure start to end (motion blur);
        the spot's mean position stays ``centres``.
    """
    H, W = image.shape
    r = int(np.ceil(5.0 * sigma))
    offsets = np.linspace(-0.5, 0.5, samples) if path is not None else np.zeros(1)
    for k in range(centres.shape[0]):
        flux = peaks[k] * 2.0 * np.pi * sigma**2 / offsets.size
        for o in offsets:
            c = centres[k] + (0.0 if path is None else o * path[k])
            u0, v0 = int(np.floor(c[0])) - r, int(np.floor(c[1])) - r
            u1, v1 = u0 + 2 * r + 2, v0 + 2 * r + 2
            uu0, vv0, uu1, vv1 = max(u0, 0), max(v0, 0), min(u1, W), min(v1, H)
            if uu0 >= uu1 or vv0 >= vv1:
                continue
            gx = _pixel_integrals(np.arange(uu0, uu1) - 0.5, c[0], sigma)
            gy = _pixel_integrals(np.arange(vv0, vv1) - 0.5, c[1], sigma)
            image[vv0:vv1, uu0:uu1] += flux * np.outer(gy, gx)


def add_streak(image: np.ndarray, centre, length_px: float, width_px: float, angle_deg: float,
               peak_dn: float) -> None:
    """Add an elongated reflection (a Gaussian line segment) in place.

    Parameters
    ----------
    image : (H, W) float array, DN.
    centre : (2,) px.
    length_px, width_px : float, px, the segment's length and its Gaussian width (sigma).
    angle_deg : float, deg, from the image's u axis.
    peak_dn : float, DN.
    """
    a = np.radians(angle_deg)
    d = np.array([np.cos(a), np.sin(a)])
    n = max(int(length_px / max(width_px, 0.5)) * 2, 2)
    pts = np.asarray(centre, float) + np.outer(np.linspace(-0.5, 0.5, n), d * length_px)
    add_spots(image, pts, np.full(n, peak_dn * 0.5), width_px)


def background(shape, cfg: RenderConfig) -> np.ndarray:
    """The frame's background: ``background_dn`` plus ambient light rising by ``background_gradient_dn``
    from the top left corner to the bottom right (light is added, never taken away: the dark corner stays at
    ``background_dn``).

    Parameters
    ----------
    shape : (H, W)
    cfg : RenderConfig

    Returns
    -------
    (H, W) array, DN.
    """
    H, W = shape
    ramp = (np.linspace(0.0, 1.0, W)[None, :] + 0.5 * np.linspace(0.0, 1.0, H)[:, None]) / 1.5
    return cfg.background_dn + cfg.background_gradient_dn * ramp


def expose(signal: np.ndarray, cfg: RenderConfig, rng: np.random.Generator) -> np.ndarray:
    """Noise (shot + read), saturation and quantization of a noise-free signal in DN.

    Parameters
    ----------
    signal : (H, W) float array, DN.
    cfg : RenderConfig, the gain, read noise, saturation and bit depth.
    rng : numpy Generator, seeded.

    Returns
    -------
    (H, W) uint8 array (bit depth 8 or less) or uint16 array, DN.
    """
    var = np.maximum(signal, 0.0) / cfg.gain_e_per_dn + cfg.read_noise_dn**2
    noisy = signal + rng.standard_normal(signal.shape, dtype=np.float32) * np.sqrt(var, dtype=np.float32)
    dtype = np.uint8 if cfg.bit_depth <= 8 else np.uint16
    return np.clip(np.rint(noisy), 0, cfg.saturation_dn).astype(dtype)


def field_psf(centres: np.ndarray, shape, cfg: RenderConfig):
    """The PSF at each spot of a lens whose spot widens toward the corners, from ``cfg.spot_sigma_px`` at the
    image centre to the corner sigmas.

    Parameters
    ----------
    centres : (k, 2) array, px.
    shape : (H, W)
    cfg : RenderConfig

    Returns
    -------
    sigma_radial, sigma_tangential : (k,) arrays, px.
    radial : (k, 2) array, unit vectors from the image centre.
    """
    H, W = shape
    half = np.array([W, H], float) / 2.0
    d = centres - half
    rho2 = np.sum((d / half) ** 2, axis=1) / 2.0          # 0 at the centre, 1 in a corner
    grow = lambda corner: cfg.spot_sigma_px + ((corner or cfg.spot_sigma_px) - cfg.spot_sigma_px) * rho2  # noqa: E731
    radial = d / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)[:, None]
    return grow(cfg.corner_sigma_radial_px), grow(cfg.corner_sigma_tangential_px), radial


def add_elliptical_spots(image: np.ndarray, centres: np.ndarray, flux: np.ndarray, sigma_radial: np.ndarray,
                         sigma_tangential: np.ndarray, radial: np.ndarray, oversample: int = 5) -> None:
    """Add rotated elliptical Gaussian spots in place, each integrated over its pixels on an ``oversample`` x
    ``oversample`` grid of sub-pixel midpoints (no shift of a point-symmetric spot).

    Parameters
    ----------
    image : (H, W) float array.
    centres : (k, 2) px.
    flux : (k,) DN, each spot's light summed over its pixels.
    sigma_radial, sigma_tangential : (k,) px, along and across ``radial`` (k, 2), unit vectors.
    """
    H, W = image.shape
    step = (np.arange(oversample) + 0.5) / oversample - 0.5
    for k in range(centres.shape[0]):
        sr, st = sigma_radial[k], sigma_tangential[k]
        r = int(np.ceil(5.0 * max(sr, st)))
        u, v = centres[k]
        u0, v0 = max(int(np.floor(u)) - r, 0), max(int(np.floor(v)) - r, 0)
        u1, v1 = min(int(np.floor(u)) + r + 2, W), min(int(np.floor(v)) + r + 2, H)
        if u0 >= u1 or v0 >= v1:
            continue
        dx = np.add.outer(np.arange(u0, u1) - u, step).ravel()
        dy = np.add.outer(np.arange(v0, v1) - v, step).ravel()
        along = np.add.outer(dy * radial[k, 1], dx * radial[k, 0])
        across = np.add.outer(dy * radial[k, 0], -dx * radial[k, 1])
        density = np.exp(-0.5 * ((along / sr) ** 2 + (across / st) ** 2)) / (2.0 * np.pi * sr * st)
        image[v0:v1, u0:u1] += flux[k] / oversample**2 * density.reshape(v1 - v0, oversample, u1 - u0,
                                                                         oversample).sum(axis=(1, 3))


def hot_pixels(shape, cfg: RenderConfig, camera: int):
    """A camera's hot pixels, the same in every frame (seeded by the camera).

    Parameters
    ----------
    shape : (H, W)
    cfg : RenderConfig, ``hot_pixels`` of them and their level.
    camera : int, the camera's index.

    Returns
    -------
    where : (m,) int array, flat pixel indices.
    dn : (m,) array, DN.
    """
    return _hot_pixels(int(shape[0]) * int(shape[1]), int(cfg.hot_pixels), float(cfg.saturation_dn), int(camera))


@lru_cache(maxsize=64)
def _hot_pixels(n_pixels: int, n_hot: int, saturation_dn: float, camera: int):
    """Drawn once per camera and kept: every frame of a capture asks for the same places."""
    rng = np.random.default_rng([7919, camera])
    where = rng.choice(n_pixels, n_hot, replace=False)
    dn = np.rint(rng.uniform(0.25, 1.0, n_hot) * saturation_dn)
    where.flags.writeable = dn.flags.writeable = False
    return where, dn


def _spots(img, centres, peaks, cfg: RenderConfig, path):
    if cfg.psf_varies and path is None:
        # the light of a spot stays as it is at the centre; its peak falls as it widens
        add_elliptical_spots(img, centres, peaks * 2.0 * np.pi * cfg.spot_sigma_px**2, *field_psf(centres, img.shape, cfg))
    else:
        add_spots(img, centres, peaks, cfg.spot_sigma_px, path, cfg.motion_samples)


def render_frame(shape, centres, peaks, cfg: RenderConfig, rng: np.random.Generator,
                 path=None, camera: int = 0, hand: bool = False) -> np.ndarray:
    """One frame of a camera. A PSF that varies over the field is drawn for still spots (a moving one keeps the
    round PSF).

    Parameters
    ----------
    shape : (H, W)
    centres : (k, 2) array, px, the spots at mid-exposure.
    peaks : (k,) array, DN, each still spot's peak above the background.
    cfg : RenderConfig
    rng : numpy Generator, seeded.
    path : (k, 2) array, optional, px, each spot's displacement over the exposure (motion blur).
    camera : int, the camera's index (its hot pixels).
    hand : bool, a hand over the lens, out of focus and lit by the hall from one side (its spots are hidden by
        the caller).

    Returns
    -------
    (H, W) uint8 or uint16 array, DN (:func:`expose`).
    """
    img = background(shape, cfg).astype(np.float32)
    centres, peaks = np.asarray(centres, float).reshape(-1, 2), np.asarray(peaks, float).ravel()
    _spots(img, centres, peaks, cfg, path)
    if cfg.ghost_fraction > 0 and len(centres):
        ghosted = rng.random(len(centres)) < cfg.ghost_fraction
        angle = rng.uniform(0.0, 2.0 * np.pi, int(ghosted.sum()))
        offset = cfg.ghost_offset_px * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        _spots(img, centres[ghosted] + offset, peaks[ghosted] * cfg.ghost_ratio, cfg,
               None if path is None else np.asarray(path).reshape(-1, 2)[ghosted])
    if hand:
        edge = np.arange(shape[1]) - 0.6 * shape[1]
        img += (cfg.hand_dn * (0.5 + 0.5 / (1.0 + np.exp(edge / 20.0))))[None, :].astype(np.float32)
    out = expose(img, cfg, rng)
    if cfg.hot_pixels:
        where, dn = hot_pixels(shape, cfg, camera)
        out.ravel()[where] = dn.astype(out.dtype)
    return out


def spot_centre_crb(cfg: RenderConfig, peak_dn: float | None = None, offset=(0.3, 0.1)) -> float:
    """Cramér-Rao bound (px) of a spot centre coordinate for this rendering model.

    The reference bound of spot extraction: Fisher information of the pixel-integrated
    Gaussian spot under its own noise model (shot noise, read noise and 1/12 DN^2 of
    quantization) for the u coordinate of a spot at sub-pixel ``offset``. No unbiased
    estimator can have a smaller standard deviation; saturation is not modelled here.

    Parameters
    ----------
    cfg : RenderConfig
    peak_dn : float, optional, DN (default: the configuration's spot peak).
    offset : (2,) px, the spot's sub-pixel position.

    Returns
    -------
    float, px.
    """
    peak = cfg.spot_peak_dn if peak_dn is None else peak_dn
    sigma = cfg.spot_sigma_px
    r = np.arange(-int(np.ceil(6 * sigma)), int(np.ceil(6 * sigma)) + 1, dtype=float)
    flux = peak * 2.0 * np.pi * sigma**2
    gx = _pixel_integrals(r - 0.5, offset[0], sigma)
    gy = _pixel_integrals(r - 0.5, offset[1], sigma)
    s = np.sqrt(2.0) * sigma
    dgx = (np.exp(-((r - 0.5 - offset[0]) / s) ** 2) - np.exp(-((r + 0.5 - offset[0]) / s) ** 2)) \
        / (np.sqrt(np.pi) * s)                    # d gx / d centre
    mu = flux * np.outer(gy, gx) + cfg.background_dn
    dmu = flux * np.outer(gy, dgx)
    var = mu / cfg.gain_e_per_dn + cfg.read_noise_dn**2 + 1.0 / 12.0
    return float(1.0 / np.sqrt(np.sum(dmu**2 / var)))
