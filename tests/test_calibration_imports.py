"""Other tools' calibration files (tests/data/calibrations, sources and licences in its SOURCES.md): each
imported through the command line, every number checked against an independent parse (PyYAML, or OpenCV's
own FileStorage), and every file the suite cannot take refused by name with nothing written."""

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from rigval.cli import main
from rigval.io.rig_file import read_rig

DATA = Path(__file__).resolve().parent / "data" / "calibrations"


def plain_yaml(path):
    """PyYAML alone, after the two things OpenCV writes that YAML does not know."""
    text = path.read_text()
    if text.startswith("%YAML:1.0"):
        text = text.split("\n", 1)[1]
    return yaml.safe_load(text.replace("!!opencv-matrix", ""))


def inv(T):
    return np.linalg.inv(np.asarray(T, float))


def mm(T):
    T = np.array(T, float)
    T[:3, 3] *= 1000.0
    return T


def imported(tmp_path, *files, options=()):
    out = tmp_path / "rig.yaml"
    assert main(["import", "rig", *map(str, files), "--out", str(out), *options]) == 0
    return read_rig(out)


def intrinsics(cam):
    return [cam.fx, cam.fy, cam.cx, cam.cy]


def test_kalibr_fisheye_chain_with_only_imu_poses(tmp_path, capsys):
    f = DATA / "kalibr" / "tum_vi_kalibr_imucam_chain.yaml"
    rig = imported(tmp_path, f)
    ref = plain_yaml(f)
    assert rig.names == ["cam0", "cam1"]
    for cam, key in zip(rig.cameras, ("cam0", "cam1")):
        assert cam.lens_model == "equidistant"
        assert intrinsics(cam) == ref[key]["intrinsics"]
        assert cam.distortion.tolist() == ref[key]["distortion_coeffs"]
        assert [cam.width, cam.height] == ref[key]["resolution"]
    T_c1_c0 = mm(ref["cam1"]["T_cam_imu"]) @ inv(mm(ref["cam0"]["T_cam_imu"]))
    assert np.allclose(rig.T_rig_cam[1], inv(T_c1_c0), rtol=0, atol=1e-9)
    assert 100.0 < np.linalg.norm(rig.T_rig_cam[1][:3, 3]) < 102.0          # TUM VI's stereo baseline, about 10 cm
    out = capsys.readouterr().out
    assert "extrinsics from T_cam_imu" in out and "not used" in out
    assert (tmp_path / "rig.yaml").read_text().count(f.name) >= 2           # calibration_id and source


def test_kalibr_camera_imu_file_says_what_it_did_not_use(tmp_path, capsys):
    f = DATA / "kalibr" / "camchain-imucam-camera_imu.yaml"
    rig = imported(tmp_path, f)
    ref = plain_yaml(f)["cam0"]
    assert intrinsics(rig.cameras[0]) == ref["intrinsics"] and rig.cameras[0].distortion.tolist() == ref["distortion_coeffs"]
    out = capsys.readouterr().out
    assert "timeshift_cam_imu = -0.005869528576852833 s" in out and "T_cam_imu" in out


def test_a_kalibr_chain_whose_two_extrinsics_are_both_given_uses_the_chain_and_says_so(tmp_path, capsys):
    ref = plain_yaml(DATA / "kalibr" / "tum_vi_kalibr_imucam_chain.yaml")
    T_c1_c0 = np.asarray(ref["cam1"]["T_cam_imu"]) @ inv(ref["cam0"]["T_cam_imu"])
    ref["cam1"]["T_cn_cnm1"] = T_c1_c0.tolist()
    (tmp_path / "both.yaml").write_text(yaml.safe_dump(ref))
    rig = imported(tmp_path, tmp_path / "both.yaml")
    assert np.allclose(rig.T_rig_cam[1], inv(mm(T_c1_c0)), atol=1e-9)
    assert "not used: T_cam_imu (the chain is T_cn_cnm1's; the two agree within 0.000 mm)" in capsys.readouterr().out


def test_ros_camera_info(tmp_path):
    f = DATA / "ros" / "test_calibration.yaml"
    rig = imported(tmp_path, f)
    ref = plain_yaml(f)
    K = np.reshape(ref["camera_matrix"]["data"], (3, 3))
    assert intrinsics(rig.cameras[0]) == [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]
    assert rig.cameras[0].distortion.tolist() == ref["distortion_coefficients"]["data"]
    assert (rig.cameras[0].width, rig.cameras[0].height) == (ref["image_width"], ref["image_height"])
    assert rig.cameras[0].name == str(ref["camera_name"])


def test_ros_camera_info_named_by_a_rig_file(tmp_path):
    """The ROS file that crashed through opencv_file: read by its own reader, under either key."""
    (tmp_path / "cam.yaml").write_bytes((DATA / "ros" / "test_calibration.yaml").read_bytes())
    for key in ("opencv_file", "calibration_file"):
        doc = {"format": "rigval-rig", "format_version": 2, "serial": "R",
               "cameras": [{"name": "front", key: "cam.yaml", "T_rig_cam": np.eye(4).tolist()}]}
        (tmp_path / "rig.yaml").write_text(yaml.safe_dump(doc))
        rig = read_rig(tmp_path / "rig.yaml")
        assert rig.names == ["front"] and rig.cameras[0].fx == 1168.68


def test_a_rig_file_takes_one_camera_of_a_chain(tmp_path):
    (tmp_path / "chain.yaml").write_bytes((DATA / "kalibr" / "tum_vi_kalibr_imucam_chain.yaml").read_bytes())
    doc = {"format": "rigval-rig", "format_version": 2,
           "cameras": [{"name": "right", "calibration_file": "chain.yaml", "calibration_camera": "cam1",
                        "T_rig_cam": np.eye(4).tolist()}]}
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump(doc))
    cam = read_rig(tmp_path / "rig.yaml").cameras[0]
    assert cam.name == "right" and cam.lens_model == "equidistant" and cam.fx == 190.44236969414825


def test_euroc_sensor_files_make_one_rig_in_cam0s_frame(tmp_path):
    files = [DATA / "euroc" / c / "sensor.yaml" for c in ("cam0", "cam1")]
    rig = imported(tmp_path, *files)
    refs = [plain_yaml(f) for f in files]
    assert rig.names == ["cam0", "cam1"]
    for cam, ref in zip(rig.cameras, refs):
        assert intrinsics(cam) == ref["intrinsics"] and cam.distortion.tolist() == ref["distortion_coefficients"]
    T_B = [mm(np.reshape(r["T_BS"]["data"], (4, 4))) for r in refs]
    assert np.allclose(rig.T_rig_cam[1], inv(T_B[0]) @ T_B[1], rtol=0, atol=1e-6)     # rounding to orthonormal
    assert abs(np.linalg.norm(rig.T_rig_cam[1][:3, 3]) - 110.08) < 0.01


def test_mc_calib_result_read_by_opencv_independently(tmp_path, capsys):
    f = DATA / "mc-calib" / "calibrated_cameras_data.yml"
    rig = imported(tmp_path, f)
    fs = cv2.FileStorage(str(f), cv2.FILE_STORAGE_READ)
    poses = []
    for i, cam in enumerate(rig.cameras):
        node = fs.getNode(f"camera_{i}")
        K = node.getNode("camera_matrix").mat()
        assert intrinsics(cam) == [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]
        assert cam.distortion.tolist() == node.getNode("distortion_vector").mat().ravel().tolist()
        assert (cam.width, cam.height) == (int(node.getNode("img_width").real()), int(node.getNode("img_height").real()))
        poses.append(mm(node.getNode("camera_pose_matrix").mat()))
    fs.release()
    assert np.allclose(rig.T_rig_cam[1], inv(poses[0]) @ poses[1], rtol=0, atol=1e-6)
    assert "K[2][2] written as 0, read as 1" in capsys.readouterr().out


def test_opencvs_older_calibration_sample(tmp_path):
    f = DATA / "opencv" / "out_camera_data.yml"
    rig = imported(tmp_path, f)
    fs = cv2.FileStorage(str(f), cv2.FILE_STORAGE_READ)
    K = fs.getNode("Camera_Matrix").mat()
    assert intrinsics(rig.cameras[0]) == [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]
    assert rig.cameras[0].distortion.tolist() == fs.getNode("Distortion_Coefficients").mat().ravel().tolist()
    assert (rig.cameras[0].width, rig.cameras[0].height) == (640, 480)


@pytest.mark.parametrize("suffix", [".xml", ".json", ".yml"])
def test_opencv_storage_in_each_of_its_encodings_and_its_fisheye_flag(tmp_path, suffix):
    K = np.array([[1402.5, 0, 1223.25], [0, 1401.75, 1027.5], [0, 0, 1]])
    D = np.array([[0.021, -0.0042, 0.0007, -0.00005]])
    fs = cv2.FileStorage(str(tmp_path / f"cam{suffix}"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 2448)
    fs.write("image_height", 2048)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", D)
    fs.write("fisheye_model", 1)
    fs.release()
    cam = imported(tmp_path, tmp_path / f"cam{suffix}").cameras[0]
    assert cam.lens_model == "equidistant" and intrinsics(cam) == [1402.5, 1401.75, 1223.25, 1027.5]
    assert cam.distortion.tolist() == D.ravel().tolist()


def _stereo_calib(tmp_path, R, T):
    """intrinsics.yml and extrinsics.yml with stereo_calib's keys, written by OpenCV."""
    fs = cv2.FileStorage(str(tmp_path / "intrinsics.yml"), cv2.FILE_STORAGE_WRITE)
    for k, v in (("M1", [[800.5, 0, 320.25], [0, 801.0, 240.5], [0, 0, 1]]), ("D1", [[-0.2, 0.05, 0.001, 0.0, 0.0]]),
                 ("M2", [[805.0, 0, 318.0], [0, 804.5, 242.0], [0, 0, 1]]), ("D2", [[-0.21, 0.06, 0.0, 0.002, 0.0]])):
        fs.write(k, np.array(v, float))
    fs.release()
    fs = cv2.FileStorage(str(tmp_path / "extrinsics.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("R", R)
    fs.write("T", T.reshape(3, 1))
    for k in ("R1", "R2"):
        fs.write(k, np.eye(3))
    fs.release()


def test_stereo_calib_intrinsics_with_its_extrinsics(tmp_path):
    R = cv2.Rodrigues(np.array([0.01, -0.3, 0.02]))[0]
    T = np.array([-120.0, 1.5, 3.0])                   # mm: the board's squares were given in mm
    _stereo_calib(tmp_path, R, T)
    rig = imported(tmp_path, tmp_path / "intrinsics.yml", tmp_path / "extrinsics.yml",
                   options=["--image-size", "640", "480", "--unit", "mm"])
    assert rig.names == ["cam1", "cam2"] and rig.cameras[1].fx == 805.0
    T21 = np.eye(4)
    T21[:3, :3], T21[:3, 3] = R, T
    assert np.allclose(rig.T_rig_cam[1], inv(T21), atol=1e-9)


def _refused(tmp_path, capsys, files, *words, options=()):
    out = tmp_path / "refused.yaml"
    assert main(["import", "rig", *map(str, files), "--out", str(out), *options]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)
    assert not out.exists()
    return err


def test_what_it_cannot_take_is_refused_saying_what_it_is(tmp_path, capsys):
    _refused(tmp_path, capsys, [DATA / "kalibr" / "april_6x6_80x80cm.yaml"], "Kalibr calibration target", "aprilgrid")
    _refused(tmp_path, capsys, [DATA / "ros" / "test_calibration.yaml"] * 2, "two cameras and no extrinsics", "R and T")
    R = np.eye(3)
    _stereo_calib(tmp_path, R, np.array([-120.0, 0, 0]))
    _refused(tmp_path, capsys, [tmp_path / "intrinsics.yml"], "no image size", "--image-size")
    _refused(tmp_path, capsys, [tmp_path / "intrinsics.yml", tmp_path / "extrinsics.yml"], "--unit",
             options=["--image-size", "640", "480"])
    chain = plain_yaml(DATA / "kalibr" / "tum_vi_kalibr_imucam_chain.yaml")
    chain["cam1"]["camera_model"] = "omni"
    (tmp_path / "omni.yaml").write_text(yaml.safe_dump(chain))
    _refused(tmp_path, capsys, [tmp_path / "omni.yaml"], "cam1.camera_model", "omnidirectional")
    del chain["cam1"]["T_cam_imu"]
    chain["cam1"]["camera_model"] = "pinhole"
    (tmp_path / "loose.yaml").write_text(yaml.safe_dump(chain))
    _refused(tmp_path, capsys, [tmp_path / "loose.yaml"], "cam1 has no T_cn_cnm1")
    (tmp_path / "imu.yaml").write_text(yaml.safe_dump({"imu0": {"accelerometer_noise_density": 0.01}}))
    _refused(tmp_path, capsys, [tmp_path / "imu.yaml"], "Kalibr IMU file")
    euroc = plain_yaml(DATA / "euroc" / "cam0" / "sensor.yaml")
    euroc["sensor_type"] = "imu"
    (tmp_path / "sensor.yaml").write_text(yaml.safe_dump(euroc))
    _refused(tmp_path, capsys, [tmp_path / "sensor.yaml"], "sensor_type 'imu'", "not of a camera")
    (tmp_path / "other.yaml").write_text("exposure: 12\ngain: 3\n")
    _refused(tmp_path, capsys, [tmp_path / "other.yaml"], "not a calibration the suite recognises", "Kalibr camchain")
    (tmp_path / "binary.yml").write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00")
    _refused(tmp_path, capsys, [tmp_path / "binary.yml"], "binary.yml")
    _refused(tmp_path, capsys, [tmp_path / "missing.yaml"], "file not found")


def test_an_existing_rig_file_is_not_overwritten(tmp_path, capsys):
    f = DATA / "ros" / "test_calibration.yaml"
    imported(tmp_path, f)
    before = (tmp_path / "rig.yaml").read_bytes()
    assert main(["import", "rig", str(f), "--out", str(tmp_path / "rig.yaml")]) == 2
    assert "--force" in capsys.readouterr().err and (tmp_path / "rig.yaml").read_bytes() == before
