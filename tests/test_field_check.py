"""An LED of the field that never lights is reported per camera, not lost silently in a count: one LED's spots
removed, as a dead LED gives none."""

import numpy as np

from opencv_stations import opencv_capture
from rigval.metrology.field_check import leds_never_seen, never_seen_notes
from rigval.protocols.builtin import static_repeatability
from rigval.protocols import load_spec

# opencv_capture projects an LED only within |x / z| < 0.45 of a camera's axis: 326 px from the image's sides
OPENCV_VIEW_MARGIN_PX = 330.0


def test_a_dead_led_is_named_with_the_camera_that_should_have_seen_it_where_it_should_be():
    """Stations projected by OpenCV alone (tests/opencv_stations.py)."""
    from rigval.estimator.pose.frames import resect_frames
    from rigval.io.point_files import frame_to_poses
    rig, field, det, _, _ = opencv_capture(9, {}, n_stations=3, n_frames=2, sigma_px=0.3)
    poses = frame_to_poses(resect_frames(rig, field, det))
    every = leds_never_seen(rig, field, poses, det["led_id"], margin_px=OPENCV_VIEW_MARGIN_PX)
    assert len(every) == 0
    counts = det.groupby(["led_id", "camera"]).size()
    dead, camera = counts.index[int(np.argmax(counts.to_numpy()))]
    alive = det[det["led_id"] != dead]
    table = leds_never_seen(rig, field, poses, alive["led_id"], margin_px=OPENCV_VIEW_MARGIN_PX)
    assert table["led_id"].tolist() == [str(dead)] and table["camera"].tolist() == [camera]
    seen_at = det.loc[det["led_id"] == dead, ["u_px", "v_px"]].mean().to_numpy()
    assert table["frames_predicted"].iloc[0] == counts.loc[(dead, camera)]
    assert np.hypot(*(table[["u_px", "v_px"]].to_numpy()[0] - seen_at)) < 2.0
    assert never_seen_notes(table)[0].startswith(f"LED {dead} never seen where it should be visible ({camera} in ")


def test_the_static_protocol_reports_a_dead_led_and_nothing_when_every_led_lights():
    from rigval.protocols.scenario import static_session
    session = static_session({"capture": {"n_frames": 30, "seed": 3}})
    spec = load_spec("static_repeatability")
    lit = static_repeatability.run(spec, session)
    assert len(lit.tables["leds_never_seen"]) == 0 and not [n for n in lit.notes if "never seen" in n]
    det = session.detections
    dead = det["led_id"].dropna().value_counts().index[0]
    session.detections = det[det["led_id"] != dead]
    dark = static_repeatability.run(spec, session)
    assert dark.summary["leds_never_seen"] == [dead]
    assert any(n.startswith(f"LED {dead} never seen where it should be visible") for n in dark.notes)


def test_an_led_facing_away_is_not_expected_where_the_field_states_its_direction(tmp_path):
    """The same dead LED with an emission direction in the field file (nx, ny, nz, written and read back): facing
    its camera it is reported; turned to face away it is not expected there, and nothing is reported."""
    import dataclasses
    from rigval.estimator.pose.frames import resect_frames
    from rigval.io.point_files import frame_to_poses, read_control_field, write_control_field
    rig, field, det, _, _ = opencv_capture(9, {}, n_stations=3, n_frames=2, sigma_px=0.3)
    poses = frame_to_poses(resect_frames(rig, field, det))
    counts = det.groupby(["led_id", "camera"]).size()
    dead, camera = counts.index[int(np.argmax(counts.to_numpy()))]
    alive = det[det["led_id"] != dead]["led_id"]
    k, i = rig.names.index(camera), int(field.indices([dead])[0])
    centre = (poses[0] @ rig.T_rig_cam[k])[:3, 3]
    toward = (centre - field.xyz[i]) / np.linalg.norm(centre - field.xyz[i])
    for sign, reported in ((1.0, [str(dead)]), (-1.0, [])):
        normals = np.tile(toward, (len(field), 1)) * 1.0
        normals[i] = sign * toward * 3.0                 # any length: the reader normalises
        path = tmp_path / f"field{sign:+g}.csv"
        write_control_field(path, dataclasses.replace(field, normals=normals))
        back = read_control_field(path)
        assert np.allclose(back.normals[i], sign * toward, atol=1e-6)
        table = leds_never_seen(rig, back, poses, alive, margin_px=OPENCV_VIEW_MARGIN_PX)
        assert table["led_id"].tolist() == reported, sign


def test_a_field_file_with_part_of_a_direction_or_a_zero_one_is_refused(tmp_path):
    from rigval.io.errors import InputError
    from rigval.io.point_files import read_control_field
    rows = "led_id,x_mm,y_mm,z_mm,sigma_mm,{}\nA,0,0,0,0.01,{}\nB,1000,0,0,0.01,{}\n"
    for header, a, b, message, line in (("nx,ny", "0,1", "0,1", "gives nx, ny but not nz", 1),
                                        ("nx,ny,nz", "0,1,0", "0,0,0", "missing or zero", 3)):
        path = tmp_path / "control_field.csv"
        path.write_text(rows.format(header, a, b))
        try:
            read_control_field(path)
        except InputError as exc:
            text = str(exc)
        else:
            raise AssertionError("accepted")
        assert message in text and "nx" in text and f"line {line}" in text, text
