"""Each camera identified alone, and the hint it gives when a rig file's extrinsics are grossly wrong (written
inverted, a camera turned or moved): on the independent lab's spots, projected by OpenCV alone."""

import json

import numpy as np
import pandas as pd
import pytest
import yaml

from independent_lab import as_rigval, lab_field, lab_rig, random_rig_pose, spots, write_lab
from rigval.cli import main
from rigval.estimator.tracking.camera_alone import FAR_DEG, FAR_MM, cameras_alone, extrinsic_hints
from rigval.geometry.rig import Rig
from rigval.geometry.transforms import invert_transform, perturb_pose, pose_difference


def _detections(cams, ids, xyz, normals, poses, rng):
    rows = []
    for f, T in enumerate(poses):
        ci, uv, _ = spots(cams, xyz, normals, T, rng, sigma_px=0.1, spurious=1)
        rows.append(pd.DataFrame({"frame": f, "time_s": f / 10.0, "camera": [cams[k].name for k in ci],
                                  "u_px": uv[:, 0], "v_px": uv[:, 1]}))
    return pd.concat(rows, ignore_index=True)


def _with(rig, k, T):
    T_rig_cam = rig.T_rig_cam.copy()
    T_rig_cam[k] = T
    return Rig(rig.cameras, T_rig_cam)


def test_each_camera_alone_is_found_where_it_is():
    rng = np.random.default_rng(5)
    cams = lab_rig()
    ids, xyz, normals = lab_field()
    rig, field = as_rigval(cams, ids, xyz)
    poses = np.stack([random_rig_pose(rng) for _ in range(3)])
    P = cameras_alone(rig, field, _detections(cams, ids, xyz, normals, poses, rng), range(len(poses)))
    found = np.isfinite(P).all(axis=(2, 3))
    assert found.sum() >= 5                                           # of 9: a camera seeing 4 LEDs may not be
    err = pose_difference(P[found], (poses[:, None] @ rig.T_rig_cam[None])[found])
    assert np.abs(err[:, :3]).max() < 0.5 and np.abs(err[:, 3:]).max() < 50.0     # deg, mm: alone, few LEDs


def test_a_wrong_extrinsic_is_named_by_its_cause():
    """Each camera's pose as a camera alone gives it (0.1 deg and 20 mm of noise), against rig files with one
    camera written inverted, turned 5.7 deg, moved 300 mm, or 30 mm (below the gross-error threshold)."""
    rng = np.random.default_rng(6)
    rig, _ = as_rigval(lab_rig(), *lab_field()[:2])
    poses = np.stack([random_rig_pose(rng) for _ in range(4)])
    P = poses[:, None] @ rig.T_rig_cam[None]
    noise = np.r_[np.radians(0.1) * np.ones(3), 20.0 * np.ones(3)] / np.sqrt(3)
    P = np.stack([[perturb_pose(T, rng.normal(0, noise)) for T in row] for row in P])
    P[1, 2] = np.nan                                                   # a camera not identified in one frame
    assert extrinsic_hints(rig, P) == []                               # the rig file as the cameras stand
    left, right, front = (rig.index(n) for n in ("left", "right", "front"))
    hints = extrinsic_hints(_with(rig, left, invert_transform(rig.T_rig_cam[left])), P)
    assert [(h.camera, h.inverted) for h in hints] == [("left", True)]
    assert "T_cam_rig" in hints[0].text and "invert it" in hints[0].text and hints[0].rotation_deg > FAR_DEG

    turned = rig.T_rig_cam[right].copy()
    turned[:3, :3] = turned[:3, :3] @ np.array([[1, 0, 0], [0, np.cos(0.1), -np.sin(0.1)], [0, np.sin(0.1), np.cos(0.1)]])
    hints = extrinsic_hints(_with(rig, right, turned), P)
    assert [(h.camera, h.inverted) for h in hints] == [("right", False)] and "T_cam_rig" not in hints[0].text
    assert abs(hints[0].rotation_deg - np.degrees(0.1)) < 0.3 and hints[0].shift_mm < FAR_MM
    assert f"{hints[0].rotation_deg:.3g} deg" in hints[0].text

    moved = rig.T_rig_cam[front].copy()
    moved[:3, 3] += [0.0, 3 * FAR_MM, 0.0]
    hints = extrinsic_hints(_with(rig, front, moved), P)
    assert [(h.camera, h.inverted) for h in hints] == [("front", False)]
    assert abs(hints[0].shift_mm - 3 * FAR_MM) < 30.0 and hints[0].rotation_deg < FAR_DEG

    # below the gross-error thresholds nothing is said: small changes are the camera check's
    slight = rig.T_rig_cam[right].copy()
    slight[:3, 3] += [0.0, 0.3 * FAR_MM, 0.0]
    assert extrinsic_hints(_with(rig, right, slight), P) == [] and FAR_DEG >= 1.0


def _invert_in_rig_file(path, camera):
    doc = yaml.safe_load(path.read_text())
    cam = next(c for c in doc["cameras"] if c["name"] == camera)
    cam["T_rig_cam"] = invert_transform(np.array(cam["T_rig_cam"])).tolist()
    path.write_text(yaml.safe_dump(doc, sort_keys=False))


@pytest.mark.slow
def test_a_rig_file_with_an_inverted_extrinsic_is_refused_naming_the_camera_and_the_fix(tmp_path, capsys):
    """A lab's images with 'left' written as T_cam_rig: nothing identifies, and the error says why."""
    lab = write_lab(tmp_path / "lab", protocols=["distance"], n_pairs=1)
    _invert_in_rig_file(lab["distance"] / "rig.yaml", "left")
    capsys.readouterr()
    assert main(["run", "distance", "--session", str(lab["distance"]), "--out", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err
    assert "station A1" in err and "camera 'left'" in err and "T_cam_rig" in err and "Traceback" not in err
    assert not (tmp_path / "d").exists()


@pytest.mark.slow
def test_a_still_rig_with_an_inverted_extrinsic_is_refused_or_does_not_conform_saying_why(tmp_path, capsys):
    """'left' written inverted: from the images nothing identifies and the error names the cause; spots
    labelled with the right rig file, then that file inverted: the static protocol does not conform and its
    notes name the cause; with the file as it was, no such note."""
    lab = write_lab(tmp_path / "lab", protocols=["static_repeatability"], static_frames=6)
    folder = lab["static_repeatability"]
    nominal = (folder / "rig.yaml").read_text()
    _invert_in_rig_file(folder / "rig.yaml", "left")         # images only: nothing identifies, the error says why
    capsys.readouterr()
    assert main(["run", "static_repeatability", "--session", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "not identified" in err and "camera 'left'" in err and "T_cam_rig" in err and "Traceback" not in err
    (folder / "rig.yaml").write_text(nominal)
    # 'right' sees 4 LEDs a frame, too few to be identified alone: placed by the others and tried inverted
    _invert_in_rig_file(folder / "rig.yaml", "right")
    assert main(["run", "static_repeatability", "--session", str(folder), "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    failed = [v["criterion"] for v in out["verdicts"] if v["outcome"] == "does not conform"]
    assert failed and all(c.startswith("right where its images put it") for c in failed)
    assert any("camera 'right'" in n and "T_cam_rig" in n for n in out["notes"])
    (folder / "rig.yaml").write_text(nominal)
    assert main(["detect", str(folder), "--label"]) == 0
    capsys.readouterr()
    assert main(["run", "static_repeatability", "--session", str(folder), "--json"]) == 0
    assert not any("Gross error" in n for n in json.loads(capsys.readouterr().out)["notes"])
    _invert_in_rig_file(folder / "rig.yaml", "right")
    assert main(["run", "static_repeatability", "--session", str(folder), "--json"]) == 1
    notes = json.loads(capsys.readouterr().out)["notes"]
    gross = [n for n in notes if n.startswith("Gross error")]
    assert len(gross) == 1 and "camera 'right'" in gross[0] and "T_cam_rig" in gross[0]
