"""Rendering LED spots into camera frames.

A spot is a 2-D Gaussian point-spread function integrated exactly over each pixel
(so its intensity-weighted centre is the true centre to ~1e-9 px), optionally
smeared along a motion path, on a background with a gradient, with shot and read
noise, clipped at saturation and quantized to 8 or 16 bits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import erf

from ..config import POSITIVE, ConfigMixin


@dataclass
class RenderConfig(ConfigMixin):
    BOUNDS = {"bit_depth": (1, 16), "background_dn": (0.0, None), "background_gradient_dn": (0.0, None),
              "read_noise_dn": (0.0, None), "gain_e_per_dn": POSITIVE, "spot_sigma_px": (0.3, 50.0),
              "spot_peak_dn": POSITIVE, "spot_peak_spread": (0.0, 1.0), "motion_samples": (1, 1000),
              "ghost_fraction": (0.0, 1.0), "ghost_offset_px": (0.0, 100.0), "ghost_ratio": (0.0, 10.0)}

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
    """Add an elongated reflection (a Gaussian line segment) in place."""
    a = np.radians(angle_deg)
    d = np.array([np.cos(a), np.sin(a)])
    n = max(int(length_px / max(width_px, 0.5)) * 2, 2)
    pts = np.asarray(centre, float) + np.outer(np.linspace(-0.5, 0.5, n), d * length_px)
    add_spots(image, pts, np.full(n, peak_dn * 0.5), width_px)


def background(shape, cfg: RenderConfig) -> np.ndarray:
    H, W = shape
    ramp = np.linspace(-0.5, 0.5, W)[None, :] + 0.5 * np.linspace(-0.5, 0.5, H)[:, None]
    return cfg.background_dn + cfg.background_gradient_dn * ramp


def expose(signal: np.ndarray, cfg: RenderConfig, rng: np.random.Generator) -> np.ndarray:
    """Noise (shot + read), saturation and quantization of a noise-free signal in DN."""
    var = np.maximum(signal, 0.0) / cfg.gain_e_per_dn + cfg.read_noise_dn**2
    noisy = signal + rng.standard_normal(signal.shape, dtype=np.float32) * np.sqrt(var, dtype=np.float32)
    dtype = np.uint8 if cfg.bit_depth <= 8 else np.uint16
    return np.clip(np.rint(noisy), 0, cfg.saturation_dn).astype(dtype)


def render_frame(shape, centres, peaks, cfg: RenderConfig, rng: np.random.Generator,
                 path=None) -> np.ndarray:
    """One camera frame with spots at ``centres`` (k, 2) px of ``peaks`` (k,) DN."""
    img = background(shape, cfg).astype(np.float32)
    centres, peaks = np.asarray(centres, float).reshape(-1, 2), np.asarray(peaks, float).ravel()
    add_spots(img, centres, peaks, cfg.spot_sigma_px, path, cfg.motion_samples)
    if cfg.ghost_fraction > 0 and len(centres):
        ghosted = rng.random(len(centres)) < cfg.ghost_fraction
        angle = rng.uniform(0.0, 2.0 * np.pi, int(ghosted.sum()))
        offset = cfg.ghost_offset_px * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        add_spots(img, centres[ghosted] + offset, peaks[ghosted] * cfg.ghost_ratio, cfg.spot_sigma_px,
                  None if path is None else np.asarray(path).reshape(-1, 2)[ghosted], cfg.motion_samples)
    return expose(img, cfg, rng)


def spot_centre_crb(cfg: RenderConfig, peak_dn: float | None = None, offset=(0.3, 0.1)) -> float:
    """Cramér-Rao bound (px) of a spot centre coordinate for this rendering model.

    The reference bound of spot extraction: Fisher information of the pixel-integrated
    Gaussian spot under its own noise model (shot noise, read noise and 1/12 DN^2 of
    quantization) for the u coordinate of a spot at sub-pixel ``offset``. No unbiased
    estimator can have a smaller standard deviation; saturation is not modelled here.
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
