"""A lab whose images carry what real halls and lenses put in them (tests/independent_lab.py's renderer, not the
suite's): ambient light rising 200 DN across every image and a patch of sun, 40 hot pixels per camera, lens
ghosts beside 5 % of the LEDs, LEDs near enough to saturate, two LEDs of the field dead, a PSF of 1.3 px widening
to 2.0 x 1.6 px with a halo in the corners, a hand in front of one camera for five frames; its survey states the
LEDs' emission directions. Accepted from its images alone, as the clean lab is; a field 500 ppm larger than
surveyed still fails distance."""

import json

import numpy as np
import pandas as pd
import pytest

from independent_lab import Optics, lab_field, lab_rig, observe, random_rig_pose, write_lab
from rigval.cli import main
from rigval.metrology.decision import CONFORMS, DOES_NOT_CONFORM
from rigval.protocols.acceptance import Acceptance

PROTOCOLS = ("static_repeatability", "distance", "dynamic")


def _accept(lab, out, capsys):
    capsys.readouterr()
    sessions = [a for name, folder in lab.items() for a in ("--session", f"{name}={folder}")]
    code = main(["acceptance", *sessions, "--out", str(out), "--no-history", "--json"])
    return code, json.loads(capsys.readouterr().out)


def _labelled_against_truth(folder):
    """The session's spots as ``rigval detect --label`` labels them, each beside its LED's true image position."""
    assert main(["detect", str(folder), "--label", "--workers", "1"]) == 0
    det = pd.read_csv(folder / "detections.csv", dtype={"led_id": str})
    truth = pd.read_csv(folder.with_name(folder.name + ".truth.csv"), dtype={"led_id": str})
    return det[det["led_id"].notna()].merge(truth, on=["frame", "camera", "led_id"], how="left",
                                            suffixes=("", "_true")), truth


def _hidden_by_the_labs_cones(T_world_rig):
    """The LEDs the still pose's cameras have in their images, facing them, but outside the lab's emission cones
    (70 deg) or range, which the control field does not state: {(LED id, camera)}."""
    cams, (ids, xyz, normals) = lab_rig(), lab_field()
    everywhere = observe(cams, xyz, normals, T_world_rig, cone_deg=90.0, max_range_mm=1e9)
    lit = observe(cams, xyz, normals, T_world_rig)
    return {(ids[i], cams[k].name) for (k, all_leds, _), (_, seen, _) in zip(everywhere, lit)
            for i in set(all_leds) - set(seen)}


@pytest.mark.slow
def test_a_hall_with_real_optics_is_accepted_from_its_images(tmp_path, capsys):
    lab = write_lab(tmp_path / "lab", optics=Optics.hall(), protocols=PROTOCOLS, field_normals=True)
    code, summary = _accept(lab, tmp_path / "acc", capsys)
    assert code == 0 and summary["outcome"] == CONFORMS
    assert summary["protocols"] == {**{name: CONFORMS for name in PROTOCOLS}, "error_simulation": CONFORMS}
    # precision where the spot fit's stated sigmas (with the local background's uncertainty) put it
    assert summary["prediction_check"] == {d: "agrees" for d in ("rx_deg", "ry_deg", "rz_deg", "x_mm", "y_mm", "z_mm")}
    acc = Acceptance.load(tmp_path / "acc")
    result = {r.protocol: r for r in acc.results}
    assert result["dynamic"].summary["lost_frames"] == 0                # the hand's five frames too
    assert abs(result["dynamic"].summary["clock_offset_s"] - 0.02) < 0.005

    # every spot labelled is its LED (within 0.3 px of its true image position), never a ghost or a hot pixel;
    # nearly every lit LED is labelled in the still session
    for name in ("static_repeatability", "distance"):
        labelled, truth = _labelled_against_truth(lab[name])
        assert labelled["u_px_true"].notna().all(), (name, labelled[labelled["u_px_true"].isna()])
        err = np.hypot(labelled["u_px"] - labelled["u_px_true"], labelled["v_px"] - labelled["v_px_true"])
        assert err.max() < 0.3, (name, labelled.assign(err=err).nlargest(5, "err"))
        saturated = truth["peak_dn"] >= 4095
        assert len(labelled) >= 0.95 * len(truth[~saturated & ~truth["ghosted"]]), (name, len(labelled), len(truth))

    # the conditions, counted per camera in the report: the saturated spots, the ghosts, the dead LEDs
    quality = {name: pd.DataFrame(result[name].provenance["session"]["derived"]["detections"]["quality"])
               for name in PROTOCOLS}
    assert sum(q["clipped_spots"].sum() + q["rejected_saturated"].sum() for q in quality.values()) > 0
    assert sum(q["rejected_close_pair"].sum() for q in quality.values()) > 0
    html = " ".join((tmp_path / "acc" / "report.html").read_text().split())
    assert "rejected: close pair" in html and "clipped spots" in html
    T_static = random_rig_pose(np.random.default_rng(11))           # write_lab's still pose (its first draw)
    hidden = _hidden_by_the_labs_cones(T_static)
    never = result["static_repeatability"].tables["leds_never_seen"]
    # the survey states the LEDs' directions: none facing away is reported, only the two dead ones and (asked,
    # not judged) those outside the lab's cones it does not state
    dead = {led for led, cam in zip(never["led_id"], never["camera"]) if (led, cam) not in hidden}
    truth = pd.read_csv(lab["static_repeatability"].with_name("static.truth.csv"))
    assert len(dead) == 2 and not dead & set(truth["led_id"])           # exactly the two dead LEDs, never lit
    for led in dead:
        assert f"LED {led} never seen where it should be visible" in html


@pytest.mark.slow
def test_a_hall_whose_field_is_500_ppm_larger_than_surveyed_fails_distance(tmp_path, capsys):
    lab = write_lab(tmp_path / "lab", optics=Optics.hall(), field_scale_ppm=500.0,
                    protocols=("static_repeatability", "distance"))
    code, summary = _accept(lab, tmp_path / "acc", capsys)
    assert code == 1 and summary["outcome"] == DOES_NOT_CONFORM
    assert summary["protocols"]["distance"] == DOES_NOT_CONFORM
    assert summary["protocols"]["static_repeatability"] == CONFORMS
    distance = next(r for r in Acceptance.load(tmp_path / "acc").results if r.protocol == "distance")
    # the rig reads lengths 500 ppm short (its survey is 500 ppm small), found within its U
    assert abs(distance.summary["scale_ppm"] + 500.0) < distance.summary["scale_U_ppm"]
