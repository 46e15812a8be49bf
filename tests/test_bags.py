"""Image sessions recorded in ROS bags, written by rosbags' own writers from a session's PNG files: a ROS 1 bag of
compressed PNG, ROS 2 bags of raw images in sqlite3 and in mcap storage give the same spots to the last bit, and
the same verdicts and figures, as the PNG files; what the reader cannot take is refused by name."""

import json
import shutil
import numpy as np
import pandas as pd
import pytest
import yaml

from bag_sessions import bag_session
from rigval.cli import main

KINDS = ("ros1", "sqlite3", "mcap")


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    """A rotary-table session rendered (20 frames at 10 Hz), as PNG files and as each kind of bag."""
    root = tmp_path_factory.mktemp("bags")
    png = root / "png"
    assert main(["simulate", str(png), "--motion", "rotary_table", "--omega", "20", "--rate", "10", "--frames", "20",
                 "--render", "100", "--unlabelled", "--seed", "11"]) == 0
    (png / "detections.csv").unlink()
    return {"png": png, **{k: bag_session(png, root / k, k) for k in KINDS}}


def _spots(folder):
    from rigval.estimator.image.detection import detect_sequence, detections_table
    from rigval.estimator.image.spots import SpotConfig
    from rigval.io.session import read_session
    from rigval.parallel import SerialExecutor
    seq = read_session(folder, load_images=False).image_sequence
    return detections_table(detect_sequence(seq, SpotConfig(), SerialExecutor()), seq.cameras)[0]


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_the_spots_from_a_bag_are_those_of_its_png_files(sessions, kind):
    ref, got = _spots(sessions["png"]), _spots(sessions[kind])
    assert len(got) == len(ref) > 500
    pd.testing.assert_frame_equal(got.drop(columns="time_s"), ref.drop(columns="time_s"), check_exact=True)
    assert np.abs(got["time_s"] - ref["time_s"]).max() < 1e-9          # the stamps' nanoseconds


def _dynamic(folder, out, capsys):
    assert main(["run", "dynamic", "--session", str(folder), "--json", "--workers", "1", "--out", str(out)]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def png_result(sessions, tmp_path_factory):
    folder = tmp_path_factory.mktemp("png_run")
    shutil.copytree(sessions["png"], folder / "s")
    assert main(["run", "dynamic", "--session", str(folder / "s"), "--json", "--workers", "1", "--out",
                 str(folder / "r")]) == 0
    return json.loads((folder / "r" / "result.json").read_text())


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_a_bag_session_gives_the_verdicts_and_figures_of_its_png_files(sessions, png_result, kind, tmp_path, capsys):
    shutil.copytree(sessions[kind], tmp_path / "s")
    _dynamic(tmp_path / "s", tmp_path / "r", capsys)
    info = json.loads((tmp_path / "r" / "result.json").read_text())
    assert [(v["criterion"], v["outcome"], v["value"], v["U"]) for v in info["verdicts"]] == \
        [(v["criterion"], v["outcome"], v["value"], v["U"]) for v in png_result["verdicts"]]
    derived = info["provenance"]["session"]["derived"]["detections"]
    assert derived["bag"]["topics"] == {f"cam{k}": f"/cam{k}/image_raw" for k in range(4)}
    assert set(derived["bag"]["messages"].values()) == {20}
    assert any(name.startswith("capture") for name in derived["images_sha256"])


@pytest.mark.slow
def test_a_frame_one_camera_did_not_record_is_a_frame_without_its_image(sessions, tmp_path):
    from rigval.io.session import read_session
    folder = bag_session(sessions["png"], tmp_path / "gap", "mcap", drop={(3, "cam2"), (4, "cam2")})
    seq = read_session(folder, load_images=False).image_sequence
    assert len(seq) == 20 and seq.describe()["messages"]["/cam2/image_raw"] == 18
    got = _spots(folder)
    ref = _spots(sessions["png"])
    kept = ~((ref["camera"] == "cam2") & ref["frame"].isin([3, 4]))
    pd.testing.assert_frame_equal(got.drop(columns="time_s").reset_index(drop=True),
                                  ref[kept].drop(columns="time_s").reset_index(drop=True), check_exact=True)


@pytest.mark.slow
def test_what_a_bag_cannot_give_is_refused_by_name(sessions, tmp_path, capsys):
    def refused(folder, *words):
        assert main(["detect", str(folder), "--workers", "1"]) == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err
        for w in words:
            assert w in err, (w, err)
    colour = bag_session(sessions["png"], tmp_path / "rgb", "sqlite3", encoding="bgr8")
    refused(colour, "encoding 'bgr8' is not read", "mono")
    meta = yaml.safe_load((sessions["mcap"] / "session.yaml").read_text())
    folder = tmp_path / "topic"
    shutil.copytree(sessions["mcap"], folder)
    meta["images"]["topics"]["cam1"] = "/cam1/image_rect"
    (folder / "session.yaml").write_text(yaml.safe_dump(meta))
    refused(folder, "no topic '/cam1/image_rect'", "/cam1/image_raw")
    meta["images"]["topics"] = {"camX": "/cam0/image_raw"}
    (folder / "session.yaml").write_text(yaml.safe_dump(meta))
    refused(folder, "'camX' is not a camera of the rig")
    meta["images"] = {"bag": "nothing.bag", "topics": {"cam0": "/cam0/image_raw"}}
    (folder / "nothing.bag").write_bytes(b"not a bag at all")
    (folder / "session.yaml").write_text(yaml.safe_dump(meta))
    refused(folder, "nothing.bag", "is not a readable ROS bag")
