import numpy as np
import pytest
from scipy.spatial import cKDTree

from rigval.io.errors import InputError
from rigval.estimator.image.spots import (FLAG_ELONGATED, FLAG_SATURATED, FLAG_TOO_LARGE, FLAG_TOO_SMALL, FLAG_TRUNCATED,
                                    REJECTING, SpotConfig, blob_detector_centres, extract_spots, extract_spots_roi)
from rigval.simulate.render import (RenderConfig, add_spots, add_streak, background, expose,
                                      render_frame, spot_centre_crb)

GRID = np.stack(np.meshgrid(np.arange(40.0, 480.0, 40.0), np.arange(40.0, 480.0, 40.0)), -1).reshape(-1, 2)


def matched_errors(found, truth):
    d, i = cKDTree(found).query(truth)
    assert d.max() < 1.0, "a rendered spot was not found"
    return found[i] - truth


def monte_carlo(extract, n_images=30, seed=3):
    cfg = RenderConfig()
    rng = np.random.default_rng(seed)
    errs = []
    for _ in range(n_images):
        truth = GRID + rng.uniform(-0.5, 0.5, GRID.shape)
        img = render_frame((512, 512), truth, np.full(len(truth), cfg.spot_peak_dn), cfg, rng)
        errs.append(extract(img, truth, rng))
    return np.concatenate(errs), spot_centre_crb(cfg)


def full_frame(img, truth, rng):
    s = extract_spots(img)
    return matched_errors(s.uv[s.accepted], truth)


def test_full_frame_centroid_is_unbiased_and_near_the_cramer_rao_bound():
    errs, crb = monte_carlo(full_frame)
    assert np.all(np.abs(errs.mean(axis=0)) < 0.02)
    std = errs.std(axis=0, ddof=1)
    assert np.all(std < 1.5 * crb), (std, crb)
    assert np.all(std >= 0.95 * crb)       # a bound is a bound: below it means the test is broken


@pytest.mark.slow
def test_roi_mode_matches_full_frame_precision():
    def roi(img, truth, rng):
        s = extract_spots_roi(img, truth + rng.uniform(-2, 2, truth.shape), half_size=8)
        assert s.accepted.mean() > 0.98           # a noise peak beside a spot can flag it as a close pair
        return (s.uv - truth)[s.accepted]
    errs, crb = monte_carlo(roi)
    assert np.all(np.abs(errs.mean(axis=0)) < 0.02)
    assert np.all(errs.std(axis=0, ddof=1) < 1.5 * crb)


def test_more_accurate_than_opencv_blob_detector():
    ours, _ = monte_carlo(full_frame, seed=5)
    blob, _ = monte_carlo(lambda img, truth, rng: matched_errors(blob_detector_centres(img), truth), seed=5)
    rms = lambda e: np.sqrt(np.mean(np.sum(e**2, axis=1)))
    assert rms(ours) < 0.95 * rms(blob), (rms(ours), rms(blob))


def test_reflections_and_flares_are_rejected_while_leds_are_kept():
    cfg = RenderConfig()
    rng = np.random.default_rng(1)
    sig = background((400, 600), cfg).astype(np.float32)
    leds = np.array([[100.3, 100.7], [300.2, 250.6]])
    add_spots(sig, leds, np.array([150.0, 150.0]), cfg.spot_sigma_px)
    add_streak(sig, (450.0, 120.0), 40.0, 1.2, 30.0, 150.0)          # elongated reflection
    add_spots(sig, np.array([[480.0, 320.0]]), np.array([120.0]), 9.0)  # large diffuse flare
    img = expose(sig, cfg, rng)
    s = extract_spots(img)
    kept = s.uv[s.accepted]
    assert len(kept) == 2 and np.abs(np.sort(kept, 0) - np.sort(leds, 0)).max() < 0.1
    rejected = s.flags[~s.accepted]
    assert any(f & FLAG_ELONGATED for f in rejected)
    assert any(f & FLAG_TOO_LARGE for f in rejected)


def test_saturated_hot_and_border_spots_are_flagged():
    cfg = RenderConfig()
    sig = background((200, 200), cfg).astype(np.float32)
    add_spots(sig, np.array([[60.0, 60.0]]), np.array([2000.0]), 2.0)   # saturated flare
    add_spots(sig, np.array([[1.0, 120.0]]), np.array([150.0]), 1.3)    # cut by the image border
    sig[150, 150] = 200.0                                              # hot pixel
    img = expose(sig, cfg, np.random.default_rng(2))
    s = extract_spots(img)
    assert len(s) == 3 and not s.accepted.any()
    assert np.all(s.flags & REJECTING)


def test_sixteen_bit_frames():
    cfg = RenderConfig(bit_depth=16, background_dn=200.0, read_noise_dn=20.0, spot_peak_dn=20000.0)
    rng = np.random.default_rng(4)
    truth = GRID[:20] + 0.37
    img = render_frame((512, 512), truth, np.full(20, cfg.spot_peak_dn), cfg, rng)
    assert img.dtype == np.uint16
    s = extract_spots(img)
    errs = matched_errors(s.uv[s.accepted], truth)
    assert np.abs(errs).max() < 0.05


def test_spot_config_rejects_unknown_keys():
    with pytest.raises(InputError, match="threshold_sgima"):
        SpotConfig.from_dict({"threshold_sgima": 3})


def _reference_measure(img, bg, thr, margin):
    """scipy.ndimage: 8-connected components above thr; the brightest one's centroid over the component grown
    by margin (a square) without other components' pixels, weights pixel - bg."""
    from scipy import ndimage
    labels, n = ndimage.label(img > thr, structure=np.ones((3, 3)))
    c = labels.flat[np.argmax(np.where(labels > 0, img, -np.inf))]
    grown = ndimage.binary_dilation(labels == c, structure=np.ones((2 * margin + 1,) * 2)) & \
        ((labels == 0) | (labels == c))
    v, u = np.nonzero(grown)
    w = img[v, u] - bg
    return np.array([np.sum(w * u), np.sum(w * v)]) / w.sum(), int((labels == c).sum()), float(w.sum())


def test_window_measurement_equals_a_scipy_ndimage_reference():
    """Pixel-exact: a 17 x 17 window with a flat border (background 100, so threshold 108), an irregular
    blob, a fainter neighbour and a single hot pixel; the kernel picks the blob at the predicted centre and its
    moment centroid (the PSF fit switched off) is exactly the reference's."""
    rng = np.random.default_rng(21)
    for trial in range(20):
        img = np.full((17, 17), 100.0)
        yy, xx = np.mgrid[:17, :17]
        c = rng.uniform(6.5, 9.5, 2)
        img += 900 * np.exp(-((xx - c[0]) ** 2 / (2 * rng.uniform(0.8, 1.6) ** 2)
                              + (yy - c[1]) ** 2 / (2 * rng.uniform(0.8, 1.6) ** 2)))
        img[2, 13] = img[2, 14] = 400.0                             # a fainter second component
        img[13, 3] = 300.0
        img = np.round(img).astype(np.uint16)
        img[0, :], img[-1, :], img[:, 0], img[:, -1] = 100, 100, 100, 100
        s = extract_spots_roi(img, np.array([[8.0, 8.0]]), half_size=8, cfg=SpotConfig(fit=False))
        ref_uv, ref_area, ref_intensity = _reference_measure(img.astype(float), 100.0, 108.0, SpotConfig().margin_px)
        np.testing.assert_allclose(s.uv[0], ref_uv, atol=1e-12)
        assert s.area[0] == ref_area and s.intensity[0] == pytest.approx(ref_intensity, rel=1e-12)


@pytest.mark.parametrize("flag,make", [
    (FLAG_SATURATED, lambda img: img.__setitem__((slice(6, 11), slice(6, 11)), 65535)),
    (FLAG_TRUNCATED, lambda img: img.__setitem__((slice(7, 10), slice(14, 17)), 900)),
    (FLAG_TOO_SMALL, lambda img: img.__setitem__((8, 8), 900)),
])
def test_each_rejecting_flag_on_its_own(flag, make):
    img = np.full((17, 17), 100, np.uint16)
    make(img)
    s = extract_spots_roi(img, np.array([[8.0, 8.0]]), half_size=8)
    assert s.flags[0] & REJECTING == flag, (s.flags[0], flag)


def test_a_window_of_no_finite_prediction_is_not_found_and_leaves_the_others_as_they_are():
    """Tracking's windows: a NaN prediction gives its row ``FLAG_NOT_FOUND`` with NaN centres, and every other
    window measures exactly what it measures without it (each window's row is its own)."""
    from rigval.estimator.image.spots import FLAG_NOT_FOUND
    cfg = RenderConfig()
    truth = GRID[:20] + 0.3
    img = render_frame((512, 512), truth, np.full(len(truth), cfg.spot_peak_dn), cfg, np.random.default_rng(4))
    alone = extract_spots_roi(img, truth, half_size=8)
    centres = np.insert(truth, [3, 10], np.nan, axis=0)
    mixed = extract_spots_roi(img, centres, half_size=8)
    lost = np.isnan(centres[:, 0])
    assert np.all(mixed.flags[lost] & FLAG_NOT_FOUND) and np.all(np.isnan(mixed.uv[lost]))
    np.testing.assert_array_equal(mixed.uv[~lost], alone.uv)
    np.testing.assert_array_equal(mixed.flags[~lost], alone.flags)
    assert np.all(alone.accepted) and np.abs(alone.uv - truth).max() < 0.2
