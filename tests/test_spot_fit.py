"""Spot centres on images from a renderer written for the tests (``independent_spots``), not by the suite."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from independent_spots import centre_crb, pixel_gaussian, render
from rigval.estimator.image.background import estimate_background
from rigval.estimator.image.spots import (FLAG_BLENDED, FLAG_CLIPPED, FLAG_SATURATED, REJECTING, SpotConfig, extract_spots,
                                    extract_spots_roi)

GAIN, READ = 12.0, 2.5
SENSOR = SpotConfig(gain_e_per_dn=GAIN, read_noise_dn=READ, bit_depth=12)
# (gain e-/DN, read noise DN) of the 12-bit sensor above and of an 8-bit one; the renderer's background is 40 DN
SENSORS = {12: (GAIN, READ), 8: (4.0, 1.0)}
BACKGROUND_DN = 40.0
GRID = np.stack(np.meshgrid(np.arange(20.0, 300.0, 25.0), np.arange(20.0, 300.0, 25.0)), -1).reshape(-1, 2)


def flux_for(snr, sigma, gain=GAIN, read=READ):
    """Flux (DN) whose centred pixel peak is ``snr`` times the background's noise (read and shot noise)."""
    return snr * np.sqrt(read**2 + BACKGROUND_DN / gain) / pixel_gaussian(21, 10.0, sigma).max() ** 2


CASES = ([(12, snr, sigma) for snr in (10, 20, 50, 200) for sigma in (0.8, 1.3, 2.0) if (snr, sigma) != (10, 0.8)]
         + [(8, snr, sigma) for snr in (10, 50) for sigma in (1.3, 2.0)])


@pytest.mark.slow
@pytest.mark.parametrize("bits, snr, sigma", CASES)
def test_centres_reach_the_cramer_rao_bound_in_both_modes_with_honest_uncertainty(bits, snr, sigma):
    """8- and 12-bit data in 16-bit images, Poisson + read noise, a background gradient; 8 images of 144 spots at
    random sub-pixel positions: |bias| <= 0.01 px and std <= 1.15 x the model's CRLB in full-frame and ROI mode,
    the two modes give the same centre, and each spot's stated uncertainty is within 15 % of the actual spread.
    Faint spots (SNR 10) are found with a 5-sigma threshold; a 0.8 px spot at SNR 10 has one or two pixels above
    it, too few for a spot (``min_area_px``)."""
    rng = np.random.default_rng(int(10 * sigma) + snr + bits)
    gain, read = SENSORS[bits]
    cfg = SpotConfig(gain_e_per_dn=gain, read_noise_dn=read, bit_depth=bits,
                     **({"threshold_sigma": 5.0, "min_threshold_dn": 1.0} if snr <= 10 else {}))
    flux = flux_for(snr, sigma, gain, read)
    crb = centre_crb(flux, sigma, gain=gain, read_dn=read)
    full, roi, stated, diff = [], [], [], []
    for _ in range(8):
        truth = GRID + rng.uniform(-0.5, 0.5, GRID.shape)
        img = render((320, 320), truth, flux, sigma, rng, gain=gain, read_dn=read, bits=bits)
        s = extract_spots(img, cfg)
        d, i = cKDTree(s.uv).query(truth)
        ok = (d < 1.0) & s.accepted[i]
        full.append((s.uv[i] - truth)[ok])
        stated.append(s.uv_sigma[i][ok])
        r = extract_spots_roi(img, truth + rng.uniform(-1.5, 1.5, truth.shape), 10, cfg)
        roi.append((r.uv - truth)[r.accepted])
        both = ok & r.accepted
        diff.append(np.abs(r.uv[both] - s.uv[i][both]))
    full, roi, stated, diff = map(np.concatenate, (full, roi, stated, diff))
    # the detector needs 3 px above 8 (faint: 5) noise sigmas: a 0.8 px spot at a peak SNR of 20 often has fewer,
    # and so has a spot at SNR 10
    share = 0.4 if snr <= 10 else 0.2 if (sigma < 1.0 and snr < 50) else 0.9
    assert len(full) > share * 8 * len(GRID) and len(roi) > share * 8 * len(GRID), (len(full), len(roi))
    for errs in (full, roi):
        assert np.all(np.abs(errs.mean(axis=0)) <= 0.01), errs.mean(axis=0)
        assert np.all(errs.std(axis=0, ddof=1) <= 1.15 * crb), errs.std(axis=0, ddof=1) / crb
    # the same fit on the same pixels: 99 % of the spots agree within 1 % of the bound (faint ones: 15 %; a centre on
    # a pixel edge can settle with its fit box on either side), none by as much as the bound
    q99, worst = np.quantile(diff, 0.99) / crb.max(), diff.max() / crb.max()
    assert q99 < (0.01 if snr >= 20 else 0.15) and worst < 1.0, (q99, worst)
    ratio = stated.mean(axis=0) / full.std(axis=0, ddof=1)
    assert np.all(np.abs(ratio - 1.0) <= 0.15), ratio


def test_close_pairs_are_never_one_accepted_centre():
    """Two LEDs 4 px apart (spot sigma 0.8 and 1.3 px, SNR 30): no accepted spot sits between them."""
    rng = np.random.default_rng(4)
    for sigma in (0.8, 1.3):
        first = GRID + rng.uniform(-0.5, 0.5, GRID.shape)
        angle = rng.uniform(0, 2 * np.pi, len(GRID))
        centres = np.concatenate([first, first + 4.0 * np.column_stack([np.cos(angle), np.sin(angle)])])
        img = render((320, 320), centres, flux_for(30, sigma), sigma, rng, gain=GAIN, read_dn=READ)
        for spots in (extract_spots(img, SENSOR), extract_spots_roi(img, centres, 8, SENSOR)):
            acc = spots.select(spots.accepted)
            d, _ = cKDTree(centres).query(acc.uv)
            assert np.all(d < 1.0), (sigma, np.sort(d)[-5:])          # every accepted centre is one LED's
        assert np.any(extract_spots(img, SENSOR).flags & FLAG_BLENDED) or sigma < 1.0


def test_twelve_bit_saturation_is_flagged_at_its_level():
    """12-bit data in 16-bit images: spots clipped at 4095 are flagged saturated (rejected) when more than
    max_saturated_px pixels clip, clipped (kept, the clipped pixels left out of the fit) when fewer; the fit
    on a lightly clipped spot stays within 0.01 px."""
    rng = np.random.default_rng(5)
    truth = GRID + rng.uniform(-0.5, 0.5, GRID.shape)
    heavy = render((320, 320), truth, 300000.0, 1.3, rng, gain=GAIN, read_dn=READ)
    assert heavy.max() == 4095
    assert np.all(extract_spots(heavy, SENSOR).flags & FLAG_SATURATED)
    # told nothing about the bit depth, the dtype's 65535 is never reached: the old, silent failure
    assert not np.any(extract_spots(heavy).flags & (FLAG_SATURATED | FLAG_CLIPPED))
    light = render((320, 320), truth, 55000.0, 1.3, rng, gain=GAIN, read_dn=READ)
    s = extract_spots(light, SENSOR)
    clipped = (s.flags & FLAG_CLIPPED) > 0
    assert clipped.sum() > 50 and s.accepted[clipped].all()
    d, i = cKDTree(truth).query(s.uv[clipped])
    assert d.max() < 0.01, d.max()


def test_a_reflection_3_px_from_an_led_at_40_percent_is_rejected_not_fitted_into_it():
    """A ghost beside each of 5 x 144 LEDs (the tests' own renderer, the sensor stated): 3 px away in a random
    direction, 40 % of the LED's flux, merged into one blob with it, which a circular fit would centre 0.5 px
    off the LED. The fit's residuals are not point-symmetric (the cubic template, and the companion test: a
    spot-shaped excess beside the spot that its mirror image lacks): every such spot is flagged a close pair and
    rejected, never taken for the LED. The same LEDs without their ghost are all kept, within 0.1 px, each
    found once."""
    lost, rejected_clean = 0, 0
    for seed in range(5):
        rng = np.random.default_rng(100 + seed)
        truth = GRID + rng.uniform(-0.5, 0.5, GRID.shape)
        angle = rng.uniform(0, 2 * np.pi, len(truth))
        ghosts = truth + 3.0 * np.stack([np.cos(angle), np.sin(angle)], 1)
        flux = np.r_[np.full(len(truth), 3000.0), np.full(len(truth), 1200.0)]
        ghosted = extract_spots(render((320, 320), np.vstack([truth, ghosts]), flux, 1.3, rng, gain=GAIN,
                                       read_dn=READ), SENSOR)
        d, i = cKDTree(truth).query(ghosted.uv)
        lost += len(set(i[(d < 4.0) & ghosted.accepted]))
        clean = extract_spots(render((320, 320), truth, 3000.0, 1.3, rng, gain=GAIN, read_dn=READ), SENSOR)
        d, i = cKDTree(truth).query(clean.uv)
        assert np.array_equal(np.bincount(i, minlength=len(truth)), np.ones(len(truth), int))   # once each
        rejected_clean += int((~clean.accepted).sum())
        assert d[clean.accepted].max() < 0.1
    assert lost == 0, lost
    assert rejected_clean <= 1                                    # p = 1e-3 per spot


@pytest.mark.slow
@pytest.mark.parametrize("sigmas, flux, halo", [((2.0, 1.6), 3000.0, 0.0), ((2.0, 1.6), 12000.0, 0.0),
                                                ((2.0, 1.6), 12000.0, 0.05)])
def test_an_elliptical_rotated_spot_with_a_halo_is_centred_without_bias_at_the_bound(sigmas, flux, halo):
    """The PSF of a wide lens's corner: 2.0 x 1.6 px turned 30 deg, with 5 % of its light in a 5 px halo (the
    tests' own renderer, sub-sampled). The fit's model stays a circular Gaussian on a plane; a point-symmetric
    spot of any profile leaves it unbiased, and its weights keep it near the bound of a model that knows the
    shape. 300 spots at random sub-pixel places, each fit started from the moment centroid."""
    from independent_spots import elliptical, elliptical_crb
    rng = np.random.default_rng(int(flux) + int(100 * halo))
    errs, rejected = [], 0
    for _ in range(300):
        c = np.array([12.3, 12.7]) + rng.uniform(-0.5, 0.5, 2)
        mean = elliptical(25, c, flux, sigmas, np.radians(30.0), halo=halo)
        img = np.clip(np.round(rng.poisson(mean * GAIN) / GAIN + rng.normal(0, READ, mean.shape)), 0, 4095)
        s = extract_spots(img.astype(np.uint16), SENSOR)
        k = int(np.argmin(np.hypot(*(s.uv - c).T)))
        if s.accepted[k]:
            errs.append(s.uv[k] - c)
        else:
            rejected += 1
    assert rejected <= 3, rejected              # a symmetric spot is no close pair (false alarms about 1e-3 each)
    e = np.array(errs)
    bound = elliptical_crb((12.3, 12.7), flux, sigmas, np.radians(30.0), halo=halo)
    assert np.all(np.abs(e.mean(axis=0)) < 0.005), e.mean(axis=0)          # about 4 standard errors
    ratio = e.std(axis=0, ddof=1) / bound
    assert np.all((ratio > 0.85) & (ratio < 1.2)), ratio


def test_blooming_along_a_column_is_flagged_and_a_round_saturated_spot_is_not():
    """A saturated spot whose charge runs down its column (written here as a streak of full-scale pixels under
    it, as a CCD blooms) is flagged bloomed, counted apart; a round saturated spot only saturated."""
    from rigval.estimator.image.detection import REASONS, detect_images
    from rigval.estimator.image.spots import FLAG_BLOOMED
    rng = np.random.default_rng(9)
    img = render((120, 160), np.array([[40.3, 40.6], [110.2, 60.4]]), 300000.0, 1.3, rng, gain=GAIN, read_dn=READ)
    img[43:58, 40] = 4095                                      # the first spot's charge down its column
    s = extract_spots(img, SENSOR)
    near = [int(np.argmin(np.hypot(*(s.uv - c).T))) for c in ([40.3, 42.0], [110.2, 60.4])]
    assert s.flags[near[0]] & FLAG_BLOOMED and s.flags[near[0]] & FLAG_SATURATED
    assert s.flags[near[1]] & FLAG_SATURATED and not s.flags[near[1]] & FLAG_BLOOMED
    assert not s.accepted[near].any()
    counts = dict(zip(REASONS, detect_images(0, 0.0, {0: img}, 1, SENSOR).rejected[0]))
    assert counts["bloomed"] == 1 and counts["saturated"] == 2


def test_noise_estimate_is_not_quantised():
    """Gaussian noise of 1.0-3.0 DN on integer data: the estimate is within 5 % (a MAD of integers is off by
    up to -33 % / +42 %)."""
    rng = np.random.default_rng(6)
    for true in (1.0, 1.3, 1.7, 2.2, 3.0):
        img = np.round(100 + rng.normal(0, true, (1024, 1024))).astype(np.uint16)
        level, noise = estimate_background(img)
        expected = np.sqrt(true**2 + 1 / 12)                  # the quantisation adds its own variance
        assert abs(noise / expected - 1) < 0.05, (true, noise)


def test_whole_spots_near_the_border_are_measured_in_roi_mode():
    rng = np.random.default_rng(7)
    centres = np.array([[5.0, 160.0], [160.0, 4.0], [314.0, 100.0], [100.0, 315.0]]) + rng.uniform(-0.3, 0.3, (4, 2))
    img = render((320, 320), centres, flux_for(50, 1.0), 1.0, rng, gain=GAIN, read_dn=READ)
    r = extract_spots_roi(img, centres + 1.0, 8, SENSOR)
    s = extract_spots(img, SENSOR)
    assert r.accepted.all(), r.flags
    d, i = cKDTree(s.uv).query(r.uv)
    assert np.all(d < 0.01 * r.uv_sigma.max(axis=1))       # the fit converges to 0.01 standard uncertainties
    assert (r.flags & REJECTING == 0).all()


def _uneven(shape, rng, ramp_dn=200.0, patch_dn=150.0):
    """A hall's uneven light, added to an independent rendering: a ramp of ``ramp_dn`` across the image and a
    bright patch (sun through a window) of ``patch_dn`` at its peak, 120 px wide (sigma)."""
    H, W = shape
    yy, xx = np.mgrid[0:H, 0:W]
    return ramp_dn * xx / (W - 1) + patch_dn * np.exp(-((xx - 0.7 * W) ** 2 + (yy - 0.3 * H) ** 2) / (2 * 120.0 ** 2))


@pytest.mark.slow
def test_uneven_light_is_followed_by_the_threshold_and_the_centres_stay_at_the_bound():
    """Spots of an independent rendering (SNR 50 against the background's noise, sigma 1.3 px) on a ramp of 200 DN
    across the image and a patch of 150 DN: one noise figure for the whole frame reads tens of DN and its
    threshold sits above most peaks; the background map finds every spot, and the centres are as unbiased
    (<= 0.01 px) and as precise (<= 1.15 x the CRLB) as on an even background."""
    rng = np.random.default_rng(41)
    sigma, snr = 1.3, 50
    flux = flux_for(snr, sigma)
    crb = centre_crb(flux, sigma)
    grid = np.stack(np.meshgrid(np.arange(20.0, 1260.0, 30.0), np.arange(20.0, 1000.0, 30.0)), -1).reshape(-1, 2)
    errs, found = [], 0
    for _ in range(3):
        truth = grid + rng.uniform(-0.5, 0.5, grid.shape)
        flat = render((1024, 1280), truth, flux, sigma, rng, gradient_dn_px=(0.0, 0.0))
        light = _uneven(flat.shape, rng)
        img = np.clip(flat + np.round(light), 0, 4095).astype(np.uint16)
        assert estimate_background(img)[1] > 8 * estimate_background(flat)[1]       # the whole frame's noise is wrong
        s = extract_spots(img, SENSOR)
        d, i = cKDTree(s.uv).query(truth)
        ok = (d < 1.0) & s.accepted[i]
        found += ok.sum()
        errs.append((s.uv[i] - truth)[ok])
    errs = np.concatenate(errs)
    assert found >= 0.99 * 3 * len(grid), (found, 3 * len(grid))
    assert np.all(np.abs(errs.mean(axis=0)) <= 0.01), errs.mean(axis=0)
    assert np.all(errs.std(axis=0, ddof=1) <= 1.15 * crb), errs.std(axis=0, ddof=1) / crb
