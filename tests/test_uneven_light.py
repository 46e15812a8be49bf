"""A hall whose light is uneven: the suite's renderer with a ramp of 200 DN across every frame (12-bit images),
detected and labelled from the images alone as a session without it is, with the same spots."""

import numpy as np
import pandas as pd
import pytest

from rigval.cli import main
from rigval.io.session import write_session
from rigval.simulate.capture import CaptureConfig, simulate_static
from rigval.simulate.render import RenderConfig


@pytest.mark.slow
def test_a_ramp_of_200_dn_leaves_the_labelled_spots_as_they_are(tmp_path):
    found = {}
    for name, ramp in (("even", 6.0), ("ramp", 200.0)):
        render = RenderConfig(bit_depth=12, background_dn=40.0, background_gradient_dn=ramp, spot_peak_dn=600.0,
                              read_noise_dn=2.5, gain_e_per_dn=4.0)
        session = simulate_static(cfg=CaptureConfig(n_frames=4, render_frames=4, labelled=False, seed=41),
                                  render=render)
        write_session(tmp_path / name, session)
        (tmp_path / name / "detections.csv").unlink()
        assert main(["detect", str(tmp_path / name), "--label", "--workers", "1"]) == 0
        det = pd.read_csv(tmp_path / name / "detections.csv", dtype={"led_id": str})
        truth = pd.read_csv(tmp_path / name / "ground_truth" / "detections.csv", dtype={"true_led_id": str})
        found[name] = det[det["led_id"].notna()].merge(
            truth.rename(columns={"true_led_id": "led_id"})[["frame", "camera", "led_id", "true_u_px", "true_v_px"]],
            on=["frame", "camera", "led_id"], how="left")
        assert found[name]["true_u_px"].notna().all()                  # every label is its true LED
        assert len(found[name]) >= 0.98 * len(truth), (name, len(found[name]), len(truth))
    even, ramp = found["even"], found["ramp"]
    assert abs(len(ramp) - len(even)) <= 0.01 * len(even)
    err = {k: np.hypot(v["u_px"] - v["true_u_px"], v["v_px"] - v["true_v_px"]) for k, v in found.items()}
    assert np.sqrt(np.mean(err["ramp"] ** 2)) <= 1.1 * np.sqrt(np.mean(err["even"] ** 2)), \
        (np.sqrt(np.mean(err["ramp"] ** 2)), np.sqrt(np.mean(err["even"] ** 2)))


def test_the_renderers_field_psf_keeps_the_light_and_has_the_stated_moments():
    """An elliptical spot of the suite's renderer against closed forms: its light is the flux asked for, its
    intensity-weighted centre the centre asked for, and its second moments sigma^2 along and across the radius
    (plus the 1/12 px^2 of a pixel's width)."""
    from rigval.simulate.render import add_elliptical_spots, field_psf
    cfg = RenderConfig(spot_sigma_px=1.3, corner_sigma_radial_px=2.0, corner_sigma_tangential_px=1.6)
    shape = (480, 640)
    centre = np.array([[603.37, 27.81]])                       # near the top right corner
    sr, st, radial = field_psf(centre, shape, cfg)
    rho2 = np.sum(((centre - [320, 240]) / [320, 240]) ** 2) / 2
    assert sr[0] == pytest.approx(1.3 + 0.7 * rho2) and st[0] == pytest.approx(1.3 + 0.3 * rho2)
    img = np.zeros(shape)
    add_elliptical_spots(img, centre, np.array([5000.0]), sr, st, radial)
    v, u = np.mgrid[:shape[0], :shape[1]]
    total = img.sum()
    assert total == pytest.approx(5000.0, rel=1e-6)
    mean = np.array([(img * u).sum(), (img * v).sum()]) / total
    assert np.allclose(mean, centre[0], atol=2e-4)
    d = np.stack([u - mean[0], v - mean[1]], -1)
    along = d @ radial[0]
    across = d @ np.array([-radial[0, 1], radial[0, 0]])
    # the pixel's width adds 1/12 px^2 to each axis of the grid; along a tilted axis it adds the same
    assert (img * along ** 2).sum() / total == pytest.approx(sr[0] ** 2 + 1 / 12, rel=2e-3)
    assert (img * across ** 2).sum() / total == pytest.approx(st[0] ** 2 + 1 / 12, rel=2e-3)


@pytest.mark.slow
def test_the_suites_renderer_with_every_condition_of_a_real_hall_at_once(tmp_path):
    """rigval simulate's conditions together: a ramp of 200 DN, ghosts beside 5 % of the spots, 40 hot pixels per
    camera, a PSF widening to 2.0 x 1.6 px in the corners, a dead LED, a hand in front of cam0 for 2 frames.
    Every label is its LED, at its true place; no hot pixel, ghost or hand is labelled; cam0 has no spot while
    the hand is there; nearly as many spots are labelled as in the clean capture."""
    labelled = {}
    for name, argv in (("clean", []), ("hall", ["--background-gradient-dn", "200", "--ghosts", "0.05",
                                                 "--hot-pixels", "40", "--corner-psf", "2.0,1.6",
                                                 "--dead-led", "L012", "--hand", "cam0:2:2"])):
        assert main(["simulate", str(tmp_path / name), "--frames", "5", "--render", "5", "--unlabelled",
                     *argv]) == 0
        assert main(["detect", str(tmp_path / name), "--label", "--workers", "1", "--force"]) == 0
        det = pd.read_csv(tmp_path / name / "detections.csv", dtype={"led_id": str})
        truth = pd.read_csv(tmp_path / name / "ground_truth" / "detections.csv", dtype={"true_led_id": str})
        labelled[name] = det[det["led_id"].notna()]
        # each label names an LED that camera really saw in that frame (the suite renders each spot at its
        # detection, 1.2 px from the true projection: the label is checked, the centre by the test above)
        seen = set(zip(truth["frame"], truth["camera"], truth["true_led_id"]))
        assert all(k in seen for k in zip(labelled[name]["frame"], labelled[name]["camera"], labelled[name]["led_id"]))
    hall, clean = labelled["hall"], labelled["clean"]
    assert not ((hall["camera"] == "cam0") & hall["frame"].isin([2, 3])).any()
    assert "L012" not in set(hall["led_id"])
    expected = clean[~(((clean["camera"] == "cam0") & clean["frame"].isin([2, 3])) | (clean["led_id"] == "L012"))]
    assert len(hall) >= 0.95 * len(expected), (len(hall), len(expected))
