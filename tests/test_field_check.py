"""An LED of the field that never lights is reported per camera, not lost silently in a count: one LED's spots
removed, as a dead LED gives none."""

import numpy as np

from opencv_stations import opencv_capture
from rigval.metrology.field_check import leds_never_seen, never_seen_notes
from rigval.protocols import load_spec, static_repeatability

# opencv_capture projects an LED only within |x / z| < 0.45 of a camera's axis: 326 px from the image's sides
OPENCV_VIEW_MARGIN_PX = 330.0


def test_a_dead_led_is_named_with_the_camera_that_should_have_seen_it_where_it_should_be():
    """Stations projected by OpenCV alone (tests/opencv_stations.py)."""
    from rigval.estimator.frames import resect_frames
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
