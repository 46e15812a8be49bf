"""Too little to measure is said by name (exit 2), never an internal error: a dynamic session whose frames are all
lost, and a rig file whose distortion no lens can have."""

import shutil

import numpy as np
import pandas as pd
import pytest
import yaml

from rigval.cli import main


@pytest.fixture(scope="module")
def dynamic_folder(tmp_path_factory):
    from rigval.io.session import write_session
    from rigval.protocols import load_spec
    from rigval.protocols.builtin.dynamic import synthetic_session
    from rigval.protocols.spec import derive_spec
    folder = tmp_path_factory.mktemp("dyn") / "s"
    write_session(folder, synthetic_session(derive_spec(load_spec("dynamic"), parameters={"duration_s": 3.0})))
    return folder


@pytest.mark.slow
def test_a_dynamic_session_whose_every_frame_is_lost_is_refused_with_the_count(dynamic_folder, tmp_path, capsys):
    folder = tmp_path / "lost"
    shutil.copytree(dynamic_folder, folder)
    det = pd.read_csv(folder / "detections.csv", dtype={"led_id": str})
    det = det.groupby("frame").head(3).reset_index(drop=True)      # three spots a frame: too few for a pose
    rng = np.random.default_rng(3)
    det["u_px"] = rng.uniform(0, 2447, len(det))             # where no LED is: nothing can be tracked
    det["v_px"] = rng.uniform(0, 2047, len(det))
    det["led_id"] = np.nan
    det.to_csv(folder / "detections.csv", index=False)
    assert main(["run", "dynamic", "--session", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "frames were tracked" in err and "Traceback" not in err and "expanded uncertainty" not in err


@pytest.mark.parametrize("coefficient, factor", [(0, 100.0), (1, -100.0)])
def test_a_distortion_no_lens_can_have_is_refused_at_the_door(tmp_path, capsys, coefficient, factor):
    from rigval.resources import sample_session_dir
    folder = tmp_path / "s"
    shutil.copytree(sample_session_dir(), folder)
    rig = yaml.safe_load((folder / "rig.yaml").read_text())
    rig["cameras"][1]["distortion"][coefficient] *= factor
    (folder / "rig.yaml").write_text(yaml.safe_dump(rig))
    assert main(["resect", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "cameras[1].distortion" in err and "folds the image" in err and "Traceback" not in err


def _random_frames(rig, n_frames, spots_per_camera, seed, first=0):
    """Frames of spots at random positions over each camera's image (numpy alone): no LED layout at all."""
    from rigval.estimator.tracking.tracker import FrameInput
    rng = np.random.default_rng(seed)
    for f in range(first, first + n_frames):
        cam = np.repeat(np.arange(rig.n_cameras), spots_per_camera)
        size = np.array([[c.width, c.height] for c in rig.cameras], float)[cam]
        yield FrameInput(f, f / 30.0, cam, rng.uniform(0, 1, (cam.size, 2)) * (size - 1))


@pytest.mark.slow
def test_a_session_of_spurious_spots_alone_ends_after_its_bounded_searches():
    """Before its first pose the tracker searches without a prior on each of the first frames, then after
    doubling gaps, and stops at max_unaided_without_pose: a session that matches no layout costs a bounded
    number of searches however long it is."""
    from rigval.estimator.tracking.tracker import TrackerConfig, track
    from rigval.simulate.scene import make_scene
    scene = make_scene()
    cfg = TrackerConfig(max_unaided_without_pose=5)
    result = track(scene.rig, scene.control_field, _random_frames(scene.rig, 400, 15, seed=3), cfg)
    assert result.lost_frames == 400 and result.unaided_searches_failed == 5 and result.unaided_exhausted
    # the schedule: frames 0, 1, 2, 3, then gaps of 2, 4, 8, ... (at most unaided_max_gap): 70 frames hold nine
    # searches, at 0 1 2 3 5 9 17 33 65
    short = track(scene.rig, scene.control_field, _random_frames(scene.rig, 70, 15, seed=4), TrackerConfig())
    assert short.unaided_searches_failed == 9 and not short.unaided_exhausted


@pytest.mark.slow
def test_a_rig_hidden_at_the_start_is_still_acquired_after_the_back_off():
    """The first 20 frames only spurious spots, then the rig's own (unlabelled, from the simulator): the
    search scheduled at frame 33 (after failures at 0, 1, 2, 3, 5, 9, 17) finds it; every frame after is tracked."""
    from rigval.estimator.tracking.tracker import FrameInput, TrackerConfig, track
    from rigval.protocols.scenario import static_session
    session = static_session({"capture": {"n_frames": 40, "seed": 5, "spurious_per_camera": 0.0}})
    rig, field, det = session.rig, session.control_field, session.detections
    lookup = {n: i for i, n in enumerate(rig.names)}

    def frames():
        yield from _random_frames(rig, 20, 15, seed=6)
        for f, g in det[det["frame"] >= 20].groupby("frame"):
            yield FrameInput(int(f), f / 30.0, g["camera"].map(lookup).to_numpy(int), g[["u_px", "v_px"]].to_numpy(float))

    result = track(rig, field, frames(), TrackerConfig())
    lost = result.frames.loc[result.frames["status"] == "lost", "frame"].to_numpy()
    assert lost.tolist() == list(range(33)), lost
    assert result.unaided_searches_failed == 7 and not result.unaided_exhausted


@pytest.fixture(scope="module")
def protocol_folders(tmp_path_factory):
    """A small synthetic session of each protocol that takes one, written as a lab would hand it in."""
    from rigval.io.session import write_session
    from rigval.protocols.builtin import distance, dynamic, static_relative_pose
    from rigval.protocols import load_spec
    from rigval.protocols.scenario import static_session
    from rigval.protocols.spec import derive_spec
    root = tmp_path_factory.mktemp("protocols")
    sessions = {"static_repeatability": static_session({"capture": {"n_frames": 20, "seed": 1}}),
                "distance": distance.synthetic_session(derive_spec(load_spec("distance"),
                                                                   parameters={"n_lengths": 3, "frames_per_station": 5})),
                "dynamic": dynamic.synthetic_session(derive_spec(load_spec("dynamic"), parameters={"duration_s": 2.0})),
                "static_relative_pose": static_relative_pose.synthetic_session(load_spec("static_relative_pose"))}
    for name, s in sessions.items():
        write_session(root / name, s)
    return root


DEGRADED = {"one frame": lambda d: d[d["frame"] == d["frame"].min()],
            "two frames": lambda d: d[d["frame"] <= d["frame"].min() + 1],
            "three spots a frame": lambda d: d.groupby("frame").head(3),
            "no labels": lambda d: d.assign(led_id=np.nan)}


@pytest.mark.slow
@pytest.mark.parametrize("protocol", ["static_repeatability", "distance", "dynamic", "static_relative_pose"])
@pytest.mark.parametrize("how", list(DEGRADED))
def test_every_protocol_left_with_too_little_says_so(protocol_folders, protocol, how, tmp_path, capsys):
    """Too few frames or spots, or none identified: exit 2 naming the count, or an inconclusive statement (exit
    3); never an internal error (exit 4) or a traceback. (A dynamic session without labels is acquired by the
    tracker: not a lack of data.)"""
    if protocol == "dynamic" and how == "no labels":
        pytest.skip("the tracker identifies unlabelled spots itself")
    folder = tmp_path / "s"
    shutil.copytree(protocol_folders / protocol, folder)
    det = pd.read_csv(folder / "detections.csv", dtype={"led_id": str})
    DEGRADED[how](det).to_csv(folder / "detections.csv", index=False)
    code = main(["run", protocol, "--session", str(folder)])
    err = capsys.readouterr().err
    assert code in (2, 3), (code, err)
    assert "Traceback" not in err and "internal error" not in err.lower()
    if code == 2:
        assert " of " in err and ("frames" in err or "stations" in err), err      # the count, by name
