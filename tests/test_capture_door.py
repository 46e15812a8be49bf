"""Captured sessions checked at the door: what the images say must agree with frames.csv and the rig file."""

import shutil

import cv2
import numpy as np
import pandas as pd
import pytest
import yaml

from rigval.cli import main


@pytest.fixture(scope="module")
def still(tmp_path_factory):
    folder = tmp_path_factory.mktemp("door") / "still"
    assert main(["simulate", str(folder), "--frames", "3", "--render", "3", "--seed", "2"]) == 0
    (folder / "detections.csv").unlink()
    return folder


def test_an_image_of_a_frame_frames_csv_does_not_list_is_refused_by_name(still, tmp_path, capsys):
    folder = tmp_path / "s"
    shutil.copytree(still, folder)
    shutil.copy(folder / "images" / "cam1" / "000002.png", folder / "images" / "cam1" / "000007.png")
    assert main(["detect", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "000007.png" in err and "frame 7 is not listed in frames.csv" in err
    assert not (folder / "detections.csv").exists()


def test_an_image_whose_size_is_not_the_rig_files_is_refused_by_detect(still, tmp_path, capsys):
    folder = tmp_path / "s"
    shutil.copytree(still, folder)
    path = folder / "images" / "cam2" / "000001.png"
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(path), np.ascontiguousarray(img.T))            # width and height swapped
    assert main(["detect", str(folder), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "000001.png" in err and f"{img.shape[0]} x {img.shape[1]} px" in err and "swapped" in err
    assert not (folder / "detections.csv").exists()


@pytest.fixture(scope="module")
def relative_pose_session(tmp_path_factory):
    from rigval.io.session import write_session
    from rigval.protocols import load_spec
    from rigval.protocols.builtin.static_relative_pose import synthetic_session
    folder = tmp_path_factory.mktemp("srp") / "s"
    write_session(folder, synthetic_session(load_spec("static_relative_pose")))
    return folder


def test_a_relative_pose_session_on_disk_with_its_probe_mount_runs(relative_pose_session, capsys):
    """session.yaml's probe_mount (as docs/formats.md asks for it) is read, not refused as unknown."""
    assert "probe_mount" in (relative_pose_session / "session.yaml").read_text()
    assert main(["run", "static_relative_pose", "--session", str(relative_pose_session)]) == 0     # conforms
    assert "unknown key" not in capsys.readouterr().err


def test_a_station_without_resected_frames_is_refused_by_name(relative_pose_session, tmp_path, capsys):
    folder = tmp_path / "s"
    shutil.copytree(relative_pose_session, folder)
    det = pd.read_csv(folder / "detections.csv", dtype={"led_id": str})
    meta = yaml.safe_load((folder / "session.yaml").read_text())
    st = meta["stations"][2]
    inside = det["frame"].between(st["first_frame"], st["last_frame"])
    det.loc[inside, "led_id"] = ""                                # the station was not identified
    det.to_csv(folder / "detections.csv", index=False)
    assert main(["run", "static_relative_pose", "--session", str(folder)]) == 2
    err = capsys.readouterr().err
    n = st["last_frame"] - st["first_frame"] + 1
    assert f"station {st['station']}: 0 of {n} frames converged" in err and "not identified" in err


def test_track_reads_the_file_detect_wrote(still, tmp_path, capsys):
    """Unlabelled spots are written with an empty led_id; track streams that file as it is."""
    folder = tmp_path / "s"
    shutil.copytree(still, folder)
    assert main(["detect", str(folder), "--label", "--workers", "1"]) == 0
    det = pd.read_csv(folder / "detections.csv", dtype={"led_id": str}, keep_default_na=False)
    if not (det["led_id"] == "").sum() >= 2:                      # as detect writes an unlabelled spot
        det.loc[det.index[:2], "led_id"] = ""
        det.to_csv(folder / "detections.csv", index=False)
    capsys.readouterr()
    assert main(["track", str(folder), "--json"]) == 0
    assert '"lost": 0' in capsys.readouterr().out


@pytest.mark.parametrize("mount_u, code, text", [
    ({"u_rotation_deg": -0.1, "u_position_mm": 0.02}, 2, "probe_mount.u_rotation_deg"),   # negative
    ({"u_position_mm": 0.02}, 2, "probe_mount.u_rotation_deg"),                           # one of the two
    (None, 0, "the mounting's u not stated: taken as 0"),                                 # neither: said so
])
def test_the_probe_mountings_uncertainty_is_read_or_refused_by_name(relative_pose_session, tmp_path, capsys,
                                                                     mount_u, code, text):
    import json
    folder = tmp_path / "s"
    shutil.copytree(relative_pose_session, folder)
    meta = yaml.safe_load((folder / "session.yaml").read_text())
    meta["probe_mount"] = {"T_rig_probe": meta["probe_mount"]["T_rig_probe"], **(mount_u or {})}
    (folder / "session.yaml").write_text(yaml.safe_dump(meta))
    out = tmp_path / "out"
    assert main(["run", "static_relative_pose", "--session", str(folder), "--out", str(out)]) == code
    if code:
        assert text in capsys.readouterr().err
    else:
        result = json.loads((out / "result.json").read_text())
        assert all(v["uncertainty"].endswith(text) for v in result["verdicts"])


@pytest.fixture(scope="module")
def distance_session(tmp_path_factory):
    from rigval.io.session import write_session
    from rigval.protocols import load_spec
    from rigval.protocols.builtin.distance import synthetic_session
    folder = tmp_path_factory.mktemp("dist") / "s"
    write_session(folder, synthetic_session(load_spec("distance")))
    return folder


@pytest.mark.slow
@pytest.mark.parametrize("edit, words", [
    (lambda t: pd.concat([t.iloc[:3], t.iloc[2:]], ignore_index=True), ["laser_tracker.csv", "line 5", "given twice"]),
    (lambda t: t.assign(**{c: t[c] / 1000.0 for c in ("x_mm", "y_mm", "z_mm")}),
     ["laser_tracker.csv", "0.001 times the rig's", "looks like metres"]),
])
def test_a_tracker_export_that_cannot_be_right_is_refused_by_name(distance_session, tmp_path, capsys, edit, words):
    """A station given twice, or the export in metres: refused naming the file and the cause, exit 2 (not a
    crash, not a rig that 'does not conform')."""
    folder = tmp_path / "s"
    shutil.copytree(distance_session, folder)
    path = folder / "reference" / "laser_tracker.csv"
    edit(pd.read_csv(path, dtype={"station": str})).to_csv(path, index=False)
    assert main(["run", "distance", "--session", str(folder), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err
    assert not (tmp_path / "out").exists()
