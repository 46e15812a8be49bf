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
