from pathlib import Path

import numpy as np
import pytest
import yaml

from rigval.geometry import Camera, invert_transform
from rigval.io import InputError
from rigval.io.point_files import (frame_to_poses, poses_to_frame, read_control_field, read_detections,
                                     read_poses, write_control_field, write_detections, write_poses)
from rigval.io.rig_file import (read_kalibr_camchain, read_opencv_camera, read_rig, write_opencv_camera,
                                  write_rig)
from rigval.io.session import read_session, write_session
from rigval.simulate.capture import CaptureConfig, simulate_static


def test_rig_round_trip(tmp_path, scene):
    write_rig(tmp_path / "rig.yaml", scene.rig)
    back = read_rig(tmp_path / "rig.yaml")
    assert back.names == scene.rig.names
    assert np.allclose(back.T_rig_cam, scene.rig.T_rig_cam, atol=1e-12)
    for a, b in zip(back.cameras, scene.rig.cameras):
        assert a.K.tolist() == b.K.tolist() and a.distortion.tolist() == b.distortion.tolist()
        assert a.serial == b.serial != ""                  # the camera serials the report names
    assert back.metadata["maker"] == scene.rig.metadata["maker"]


def test_a_rig_read_with_rounded_rotations_writes_a_file_that_reads_back(tmp_path, scene):
    """Rotations written to 8 digits are re-orthonormalised on reading (noted in the metadata); the rig
    written again from what was read (as a session or a recalibration does) reads back, that note not
    being a key of the file (it is made again on reading when due)."""
    doc = yaml.safe_load(open_rig_text(tmp_path, scene))
    for cam in doc["cameras"]:
        cam["T_rig_cam"] = [[round(x, 8) for x in row] for row in cam["T_rig_cam"]]
    (tmp_path / "rounded.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    read = read_rig(tmp_path / "rounded.yaml")
    assert read.metadata.get("orthonormalised")
    write_rig(tmp_path / "again.yaml", read)
    again = read_rig(tmp_path / "again.yaml")
    assert np.allclose(again.T_rig_cam, read.T_rig_cam, rtol=0, atol=1e-12)


def open_rig_text(tmp_path, scene) -> str:
    write_rig(tmp_path / "exact.yaml", scene.rig)
    return (tmp_path / "exact.yaml").read_text()


def test_existing_file_is_not_overwritten(tmp_path, scene):
    write_rig(tmp_path / "rig.yaml", scene.rig)
    with pytest.raises(FileExistsError):
        write_rig(tmp_path / "rig.yaml", scene.rig)


@pytest.mark.parametrize("n", [4, 5, 8])
def test_opencv_camera_file_round_trip_and_use_in_rig_file(tmp_path, scene, n):
    cam = Camera("cam0", 2448, 2048, 2001.5, 1999.5, 1223.0, 1020.0, np.arange(1, n + 1) * 1e-3)
    write_opencv_camera(tmp_path / "cam0.yml", cam)
    back = read_opencv_camera(tmp_path / "cam0.yml")
    assert np.allclose(back.K, cam.K) and np.allclose(back.distortion, cam.distortion)
    rig = {"format": "rigval-rig", "format_version": 1, "serial": "R1",
           "cameras": [{"name": "cam0", "opencv_file": "cam0.yml", "T_rig_cam": np.eye(4).tolist()}]}
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump(rig))
    assert read_rig(tmp_path / "rig.yaml").cameras[0].distortion.size == n


def test_kalibr_camchain_import(tmp_path):
    T10 = np.eye(4)
    T10[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]
    T10[:3, 3] = [0.1, 0.02, -0.03]                  # metres, as Kalibr writes them
    chain = {
        "cam0": {"camera_model": "pinhole", "intrinsics": [2000.0, 2001.0, 1224.0, 1024.0],
                 "distortion_model": "radtan", "distortion_coeffs": [-0.1, 0.02, 1e-4, -2e-4],
                 "resolution": [2448, 2048], "rostopic": "/cam0/image_raw"},
        "cam1": {"camera_model": "pinhole", "intrinsics": [1990.0, 1991.0, 1220.0, 1030.0],
                 "distortion_model": "radtan", "distortion_coeffs": [-0.11, 0.03, 0.0, 0.0],
                 "resolution": [2448, 2048], "T_cn_cnm1": T10.tolist(), "rostopic": "/cam1/image_raw"},
    }
    (tmp_path / "camchain.yaml").write_text(yaml.safe_dump(chain))
    rig = read_kalibr_camchain(tmp_path / "camchain.yaml")
    assert rig.names == ["cam0", "cam1"]
    assert np.allclose(rig.T_rig_cam[0], np.eye(4))
    expected = invert_transform(T10)
    expected[:3, 3] = invert_transform(np.block([[T10[:3, :3], T10[:3, 3:] * 1000], [T10[3:]]]))[:3, 3]
    assert np.allclose(rig.T_rig_cam[1], expected)
    assert rig.cameras[1].fx == 1990.0
    chain["cam1"]["camera_model"] = "omni"
    (tmp_path / "camchain.yaml").write_text(yaml.safe_dump(chain))
    with pytest.raises(InputError, match="cam1.camera_model"):
        read_kalibr_camchain(tmp_path / "camchain.yaml")


def test_control_field_and_detection_round_trip(tmp_path, scene):
    write_control_field(tmp_path / "f.csv", scene.control_field)
    f = read_control_field(tmp_path / "f.csv")
    assert f.ids.tolist() == scene.control_field.ids.tolist()
    assert np.allclose(f.xyz, scene.control_field.xyz, atol=1e-6)
    s = simulate_static(scene, cfg=CaptureConfig(n_frames=3, spurious_per_camera=1.0))
    write_detections(tmp_path / "d.csv", s.detections)
    d = read_detections(tmp_path / "d.csv", scene.rig, f)
    assert len(d) == len(s.detections)
    assert np.allclose(d[["u_px", "v_px"]], s.detections[["u_px", "v_px"]], atol=1e-4)
    assert d["led_id"].isna().sum() == s.detections["led_id"].isna().sum() > 0


def test_pose_round_trip(tmp_path, frame):
    T = np.stack([frame[3]] * 3)
    write_poses(tmp_path / "p.csv", poses_to_frame([0, 1, 2], [0.0, 0.1, 0.2], T))
    assert np.allclose(frame_to_poses(read_poses(tmp_path / "p.csv")), T, atol=1e-6)


def test_session_round_trip_with_images(tmp_path, scene):
    s = simulate_static(scene, cfg=CaptureConfig(n_frames=2, render_frames=1))
    write_session(tmp_path / "s", s)
    back = read_session(tmp_path / "s")
    assert len(back.images) == scene.rig.n_cameras
    key = (0, "cam0")
    assert np.array_equal(back.images[key], s.images[key]) and back.images[key].dtype == np.uint8
    assert len(back.detections) == len(s.detections)
    assert back.ground_truth is not None and len(back.ground_truth.poses) == 2
    with pytest.raises(FileExistsError):
        write_session(tmp_path / "s", s)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".partial")]


CF_HEADER = "led_id,x_mm,y_mm,z_mm,sigma_mm\n"


@pytest.mark.parametrize("text, line, field", [
    ("led_id,x_mm,y_mm,sigma_mm\nA,1,2,0.1\n", 1, "z_mm"),                      # missing column
    (CF_HEADER + "A,1,2,3,0.1\nB,1,nan,3,0.1\n", 3, "y_mm"),                    # NaN
    (CF_HEADER + "A,1,2,3,0.1\nB,1,x,3,0.1\n", 3, "y_mm"),                      # not a number
    (CF_HEADER + "A,1,2,3,0.1\nA,4,5,6,0.1\n", 3, "led_id"),                    # duplicate id
    (CF_HEADER + "A,1,2,3,-0.1\n", 2, "sigma_mm"),                              # negative sigma
])
def test_bad_control_field_names_file_line_and_field(tmp_path, text, line, field):
    p = tmp_path / "field.csv"
    p.write_text(text)
    with pytest.raises(InputError) as e:
        read_control_field(p)
    assert e.value.line == line and e.value.field == field
    assert "field.csv" in str(e.value) and f"line {line}" in str(e.value)


def test_bad_detections_name_the_unknown_camera(tmp_path, scene):
    p = tmp_path / "det.csv"
    p.write_text("frame,time_s,camera,u_px,v_px\n0,0,cam0,1,2\n0,0,cam9,3,4\n")
    with pytest.raises(InputError) as e:
        read_detections(p, scene.rig)
    assert e.value.line == 3 and e.value.field == "camera" and "cam9" in str(e.value)
    p.write_text("frame,time_s,camera,u_px,v_px\n1,0,cam0,1,2\n0,0,cam0,3,4\n")
    with pytest.raises(InputError, match="sorted by frame"):
        read_detections(p, scene.rig)


@pytest.mark.parametrize("mutate, field", [
    (lambda c: c.update(T_rig_cam=[[1, 0, 0], [0, 1, 0]]), "cameras[0].T_rig_cam"),     # wrong shape
    (lambda c: c.update(T_rig_cam=(2 * np.eye(4)).tolist()), "cameras[0].T_rig_cam"),  # not rigid
    (lambda c: c.update(distortion=[0.1, 0.2, 0.3]), "cameras[0].distortion"),          # 3 coefficients
    (lambda c: c.pop("intrinsics"), "cameras[0].intrinsics"),                          # missing
    (lambda c: c.update(sensor={"gain_e_per_dn": -2.0}), "cameras[0].sensor.gain_e_per_dn"),
    (lambda c: c.update(sensor={"bit_depth": 12.5}), "cameras[0].sensor.bit_depth"),
    (lambda c: c.update(sensor={"gain": 12.0}), "cameras[0].sensor.gain"),             # misspelled key
    (lambda c: c.update(serial=["A", 1]), "cameras[0].serial"),                        # not a serial number
    (lambda c: c.update(serial=" "), "cameras[0].serial"),
    (lambda c: c.update(model_sigma_px=-0.1), "cameras[0].model_sigma_px"),           # negative
    (lambda c: c.update(model_sigma_px="0.1 px"), "cameras[0].model_sigma_px"),       # text
    (lambda c: c.update(model_sigma=0.1), "cameras[0].model_sigma"),                   # misspelled key
])
def test_bad_rig_file_names_the_field(tmp_path, scene, mutate, field):
    write_rig(tmp_path / "rig.yaml", scene.rig)
    data = yaml.safe_load((tmp_path / "rig.yaml").read_text())
    mutate(data["cameras"][0])
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(InputError) as e:
        read_rig(tmp_path / "rig.yaml")
    assert e.value.field == field


@pytest.mark.slow
def test_camera_sensor_model_round_trips_and_sets_each_cameras_spot_extraction(tmp_path, scene):
    """A camera's ``sensor`` mapping in the rig file survives a write and read, and spot extraction of that
    camera uses it (its 12-bit saturation level): the same 12-bit clipped image is flagged saturated for it and
    not for a camera with no sensor model; settings given on the command line win."""
    import dataclasses
    from independent_spots import render
    from rigval.estimator.image.detection import REASONS, detect_images
    from rigval.estimator.image.spots import SpotConfig, camera_spot_configs
    sensor = {"gain_e_per_dn": 12.0, "read_noise_dn": 2.5, "bit_depth": 12, "black_level_dn": 10.0}
    cams = (dataclasses.replace(scene.rig.cameras[0], sensor=sensor),) + scene.rig.cameras[1:]
    write_rig(tmp_path / "rig.yaml", dataclasses.replace(scene.rig, cameras=cams))
    rig = read_rig(tmp_path / "rig.yaml")
    assert rig.cameras[0].sensor == sensor and rig.cameras[1].sensor == {}
    configs = camera_spot_configs(rig)
    assert configs[0].bit_depth == 12 and configs[0].black_level_dn == 10.0 and configs[1].bit_depth is None
    assert camera_spot_configs(rig, SpotConfig(bit_depth=16))[0].bit_depth == 16
    rng = np.random.default_rng(12)
    img = render((200, 200), np.array([[60.3, 80.6], [140.2, 120.9]]), 300000.0, 1.3, rng)
    assert img.max() == 4095
    spots = detect_images(0, 0.0, {0: img, 1: img}, rig.n_cameras, configs)
    k = list(REASONS).index("saturated")
    assert spots.rejected[0, k] == 2 and spots.rejected[1, k] == 0
    assert set(spots.camera_index.tolist()) == {1}


def test_a_cameras_model_sigma_round_trips(tmp_path, scene):
    import dataclasses
    cams = (dataclasses.replace(scene.rig.cameras[0], model_sigma_px=0.12),) + scene.rig.cameras[1:]
    write_rig(tmp_path / "rig.yaml", dataclasses.replace(scene.rig, cameras=cams))
    rig = read_rig(tmp_path / "rig.yaml")
    assert rig.cameras[0].model_sigma_px == 0.12 and rig.cameras[1].model_sigma_px is None


def test_wrong_format_version_is_refused(tmp_path, scene):
    write_rig(tmp_path / "rig.yaml", scene.rig)
    data = yaml.safe_load((tmp_path / "rig.yaml").read_text())
    data["format_version"] = 99
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(InputError, match="format_version"):
        read_rig(tmp_path / "rig.yaml")


@pytest.mark.slow
def test_bundled_sample_session_reads_resects_and_its_image_matches_its_detections():
    from scipy.spatial import cKDTree
    from rigval.estimator.pose.frames import resect_frames
    from rigval.estimator.image.spots import extract_spots
    from rigval.resources import sample_session_dir
    root = sample_session_dir()
    assert root == Path(__file__).resolve().parents[1] / "reference_data" / "sample_session"
    s = read_session(root)
    poses = resect_frames(s.rig, s.control_field, s.detections)
    assert (poses["status"] == "converged").all() and len(poses) == 10
    img = s.images[(0, "cam0")]
    spots = extract_spots(img)
    found = spots.uv[spots.accepted]
    det = s.detections[(s.detections["frame"] == 0) & (s.detections["camera"] == "cam0")]
    real = det.dropna(subset=["led_id"])[["u_px", "v_px"]].to_numpy()
    d, _ = cKDTree(found).query(real)
    assert len(found) == len(real) and d.max() < 0.2           # rendered at the detections' centres


def test_the_formats_document_shows_the_columns_the_readers_check():
    """docs/formats.md holds each table format's columns exactly as the readers define and check them."""
    from pathlib import Path
    from rigval.io import point_files
    from rigval.io.tables import describe_columns
    doc = (Path(__file__).resolve().parents[1] / "docs" / "formats.md").read_text(encoding="utf-8")
    for name in ("CONTROL_FIELD_COLUMNS", "DETECTION_COLUMNS", "POSE_COLUMNS"):
        assert describe_columns(getattr(point_files, name)) in doc, name


def test_the_formats_document_shows_the_protocol_keys_the_reader_checks():
    """docs/formats.md holds the protocol file's keys, the shared parameters and the scenario's parameter sets
    exactly as their one declaration (rigval.io.schema) prints them."""
    from pathlib import Path
    from rigval.io.schema import schema_table
    from rigval.protocols.parameters import CONFIDENCE, RESECTION
    from rigval.protocols.spec import FILE_FIELDS
    from rigval.simulate.capture import CaptureConfig
    from rigval.simulate.render import RenderConfig
    from rigval.simulate.scene import SceneConfig
    doc = (Path(__file__).resolve().parents[1] / "docs" / "formats.md").read_text(encoding="utf-8")
    assert schema_table(FILE_FIELDS) in doc
    assert schema_table({**RESECTION, "confidence": CONFIDENCE}, "parameters.") in doc
    for part, cls in (("scene", SceneConfig), ("capture", CaptureConfig), ("render", RenderConfig)):
        assert schema_table(cls.schema(), f"scenario.{part}.") in doc, part
    from rigval.io.rig_file import CAMERA_FIELDS, INTRINSICS_FIELDS, RIG_FIELDS, SENSOR_FIELDS
    for fields, where in ((RIG_FIELDS, ""), (CAMERA_FIELDS, "cameras[]."), (INTRINSICS_FIELDS, "cameras[].intrinsics."),
                          (SENSOR_FIELDS, "cameras[].sensor.")):
        assert schema_table(fields, where) in doc, where
    from rigval.io.session import SESSION_SECTIONS
    from rigval.protocols.acceptance import PLAN_SECTIONS
    for fields, where in SESSION_SECTIONS + PLAN_SECTIONS:
        assert schema_table(fields, where) in doc, where
    from rigval.protocols.result import RESULT_FIELDS, VERDICT_FIELDS
    assert schema_table(RESULT_FIELDS) in doc and schema_table(VERDICT_FIELDS, "verdicts[].") in doc
