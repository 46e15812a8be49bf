"""Operating speed on a captured sweep (no ground truth): wrong poses judged against the rotary table."""

import shutil

import numpy as np
import pytest

from rigval.cli import main
from rigval.estimator.tracking.tracker import TrackerConfig, frames_from_detections, group_frames, track
from rigval.geometry.transforms import perturb_pose
from rigval.io.point_files import POSE_ROW, frame_to_poses, poses_to_frame
from rigval.io.session import read_session
from rigval.protocols.builtin.operating_speed import off_table_frames


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    root = tmp_path_factory.mktemp("sweep")
    for omega in (10, 20):
        folder = root / f"w{omega}"
        assert main(["simulate", str(folder), "--motion", "rotary_table", "--omega", str(omega), "--rate", "10",
                     "--frames", "40", "--seed", str(omega)]) == 0
        shutil.rmtree(folder / "ground_truth")                 # as captured: nobody knows the true LEDs
    return root


def test_a_captured_sweep_is_judged_on_the_poses_that_depart_from_the_table(sweep, capsys):
    capsys.readouterr()
    code = main(["run", "operating_speed", "--session", str(sweep), "--json"])
    out = capsys.readouterr().out
    assert code == 0 and "departs from the rotary table" in out and '"outcome": "conforms"' in out


def test_a_pose_two_degrees_off_the_table_is_counted_and_the_rest_are_not(sweep):
    session = read_session(sweep / "w20")
    res = track(session.rig, session.control_field,
                frames_from_detections(group_frames(session.detections), session.rig), TrackerConfig())
    frames = res.frames.copy()
    assert off_table_frames(frames, session, 0.5, 10.0) == 0
    T = frame_to_poses(frames)
    T[17] = perturb_pose(T[17], np.r_[np.radians([2.0, 0.0, 0.0]), 0.0, 0.0, 0.0])
    frames[POSE_ROW] = poses_to_frame(frames["frame"], frames["time_s"], T)[POSE_ROW].to_numpy()
    assert off_table_frames(frames, session, 0.5, 10.0) == 1
