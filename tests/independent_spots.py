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


def elliptical(size, centre, flux_dn, sigmas, angle_rad, background_dn=40.0, halo=0.0, halo_sigma=5.0, ss=7):
    """(size, size) mean DN of a rotated elliptical Gaussian spot (std ``sigmas`` along its axes, the first at
    ``angle_rad`` from x), integrated over each pixel by ``ss`` x ``ss`` sub-samples, with a share ``halo`` of its
    flux in a wide circular halo of ``halo_sigma`` px (a lens's scattered light)."""
    y, x = np.mgrid[0:size * ss, 0:size * ss]
    x, y = (x + 0.5) / ss - 0.5 - centre[0], (y + 0.5) / ss - 0.5 - centre[1]
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    a, b = (c * x + s * y) / sigmas[0], (-s * x + c * y) / sigmas[1]
    core = np.exp(-0.5 * (a * a + b * b)) / (2 * np.pi * sigmas[0] * sigmas[1])
    wide = np.exp(-0.5 * (x * x + y * y) / halo_sigma**2) / (2 * np.pi * halo_sigma**2)
    g = ((1 - halo) * core + halo * wide) / ss**2
    return background_dn + flux_dn * g.reshape(size, ss, size, ss).sum(axis=(1, 3))


def elliptical_crb(centre, flux_dn, sigmas, angle_rad, gain=12.0, read_dn=2.5, background_dn=40.0, halo=0.0,
                   size=25):
    """(2,) Cramér-Rao std (px) of (u, v) of :func:`elliptical`, its centre, flux and background unknown (and
    its shape, which the other parameters' columns stand for only as far as they are independent: the bound of
    a model knowing the shape, a lower bound)."""
    eps = 1e-5

    def model(q):
        return elliptical(size, q[:2], q[2], sigmas, angle_rad, q[3], halo)

    q = np.array([centre[0], centre[1], flux_dn, background_dn])
    J = np.stack([(model(q + eps * e) - model(q - eps * e)) / (2 * eps) for e in np.eye(4)], -1).reshape(-1, 4)
    var = (read_dn**2 + 1 / 12 + np.maximum(model(q), 0) / gain).ravel()
    F = J.T @ (J / var[:, None])
    return np.sqrt(np.diag(np.linalg.inv(F))[:2])
