"""LED images from a model written for the tests, independently of ``rigval.simulate.render``.

Each spot is a circular Gaussian integrated over the pixel area (``scipy.special.erf``), on a
background with a gradient; electrons are Poisson (``numpy``), read noise Gaussian, the result
quantised to integer DN and clipped at the sensor's ``2**bits - 1`` in a 16-bit image. The
Cramér-Rao bound of a spot centre is computed from the same model's Fisher information.
"""

import numpy as np
from scipy.special import erf


def pixel_gaussian(n, centre, sigma):
    """(n,) integral over pixels 0..n-1 (each +-0.5) of a normal density (centre, sigma)."""
    x = np.arange(n)
    return 0.5 * (erf((x + 0.5 - centre) / (np.sqrt(2) * sigma)) - erf((x - 0.5 - centre) / (np.sqrt(2) * sigma)))


def render(shape, centres, flux_dn, sigma, rng, gain=12.0, read_dn=2.5, bits=12, background_dn=40.0,
           gradient_dn_px=(0.02, -0.015)):
    """A uint16 image (H, W) with Gaussian spots of ``flux_dn`` (DN summed over the spot) at ``centres`` (k, 2)."""
    H, W = shape
    yy, xx = np.mgrid[0:H, 0:W]
    mean = background_dn + gradient_dn_px[0] * (xx - W / 2) + gradient_dn_px[1] * (yy - H / 2)
    for (u, v), f in zip(np.atleast_2d(centres), np.broadcast_to(flux_dn, (len(np.atleast_2d(centres)),))):
        mean = mean + f * np.outer(pixel_gaussian(H, v, sigma), pixel_gaussian(W, u, sigma))
    electrons = rng.poisson(np.maximum(mean, 0) * gain)
    dn = np.round(electrons / gain + rng.normal(0, read_dn, shape))
    return np.clip(dn, 0, 2**bits - 1).astype(np.uint16)


def centre_crb(flux_dn, sigma, centre=(10.3, 10.7), gain=12.0, read_dn=2.5, background_dn=40.0, size=21):
    """(2,) Cramér-Rao std (px) of (u, v) for one spot with unknown centre, flux, width and background."""
    u, v = centre
    eps = 1e-5

    def model(q):
        return q[3] + q[2] * np.outer(pixel_gaussian(size, q[1], q[4]), pixel_gaussian(size, q[0], q[4]))

    q = np.array([u, v, flux_dn, background_dn, sigma])
    J = np.stack([(model(q + eps * e) - model(q - eps * e)) / (2 * eps) for e in np.eye(5)], -1).reshape(-1, 5)
    var = (read_dn**2 + 1 / 12 + np.maximum(model(q) - background_dn, 0) / gain + background_dn / gain).ravel()
    F = J.T @ (J / var[:, None])
    return np.sqrt(np.diag(np.linalg.inv(F))[:2])
