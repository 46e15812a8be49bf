"""The suite's renderer with a lens's reflections and dead LEDs (rigval simulate --ghosts, --dead-led): the
reflections are counted as close pairs per camera and the spots without one measured where they were rendered;
the dead LEDs are named. (At the renderer's default brightness a few spots with a faint reflection are still
taken whole, with up to 0.7 px of bias: 10 of 609 labelled in this capture; tests/test_spot_fit.py has the
bright case, where none is.)"""

import json

import numpy as np
import pandas as pd
import pytest

from rigval.cli import main


@pytest.mark.slow
def test_reflections_are_rejected_and_the_dead_led_is_named(tmp_path, capsys):
    folder = tmp_path / "s"
    assert main(["simulate", str(folder), "--frames", "12", "--render", "12", "--seed", "4", "--ghosts", "0.3",
                 "--dead-led", "L010", "--dead-led", "L049"]) == 0
    truth = pd.read_csv(folder / "detections.csv", dtype={"led_id": str})
    assert not truth["led_id"].isin(["L010", "L049"]).any()        # a dead LED gives no spot
    (folder / "detections.csv").unlink()
    # the sensor as the renderer has it (8 bits, gain 4 e-/DN, read noise 1.5 DN): the spot test is calibrated
    assert main(["detect", str(folder), "--label", "--workers", "1", "--bit-depth", "8", "--gain", "4",
                 "--read-noise", "1.5"]) == 0
    det = pd.read_csv(folder / "detections.csv", dtype={"led_id": str}).dropna(subset=["led_id"])
    # each labelled spot against the spot the image was rendered at (the simulator's detection): the spots with
    # a reflection are rejected, those labelled are where they were rendered, but for a few
    joined = det.merge(truth, on=["frame", "camera", "led_id"], suffixes=("", "_rendered"))
    err = np.hypot(joined["u_px"] - joined["u_px_rendered"], joined["v_px"] - joined["v_px_rendered"])
    assert len(joined) >= 0.6 * len(truth) and (err > 0.3).mean() < 0.03, (len(joined), np.sort(err)[-12:])
    quality = json.loads((folder / "detections.json").read_text())["quality"]
    assert sum(quality["rejected_close_pair"]) > 0                 # the reflections, counted per camera
    capsys.readouterr()
    main(["run", "static_repeatability", "--session", str(folder), "--json"])
    result = json.loads(capsys.readouterr().out)
    dark = [n for n in result["notes"] if "never seen where it should be visible" in n]
    assert any(n.startswith("LED L010 never seen") for n in dark) and any(n.startswith("LED L049") for n in dark)


@pytest.mark.parametrize("argv, named", [(["--hand", "camX:1:2"], "--hand camX"),
                                         (["--dead-led", "LED999"], "--dead-led LED999")])
def test_a_hand_or_dead_led_that_names_nothing_of_the_scenario_is_refused(tmp_path, capsys, argv, named):
    assert main(["simulate", str(tmp_path / "s"), "--frames", "2", *argv]) == 2
    err = capsys.readouterr().err
    assert named in err and "cam0, cam1, cam2, cam3" in err and "Traceback" not in err
    assert not (tmp_path / "s").exists()
