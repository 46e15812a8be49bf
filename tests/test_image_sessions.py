"""Sessions of images alone: detect, resect, track and protocols, locally and on a Dask cluster."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from rigval.io.point_files import frame_to_poses, read_poses
from rigval.geometry import pose_difference

STD = [f"std_{p}" for p in ("rx_deg", "ry_deg", "rz_deg", "x_mm", "y_mm", "z_mm")]


def rigval(*args):
    return subprocess.run([sys.executable, "-m", "rigval", *map(str, args)], capture_output=True, text=True)


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    """A still and a rotary-table session, every frame rendered; each twice: with its detection file (the
    spots the images were rendered from) and with its images alone."""
    root = tmp_path_factory.mktemp("image_sessions")
    out = {}
    for name, extra in (("static", ["--frames", 10]),
                        ("rotary", ["--motion", "rotary_table", "--omega", 20, "--rate", 10, "--frames", 20])):
        both = root / f"{name}_both"
        r = rigval("simulate", both, *extra, "--render", 100, "--unlabelled", "--seed", 11)
        assert r.returncode == 0, r.stderr
        images = root / f"{name}_images"
        shutil.copytree(both, images)
        (images / "detections.csv").unlink()
        # the twin: the very spots the images were rendered from, labelled from the simulator's truth
        labelled = root / f"{name}_labelled"
        shutil.copytree(both, labelled)
        shutil.rmtree(labelled / "images")
        det = pd.read_csv(labelled / "detections.csv")
        truth = pd.read_csv(labelled / "ground_truth" / "detections.csv", dtype={"true_led_id": str})
        det["led_id"] = truth["true_led_id"].to_numpy()
        det.to_csv(labelled / "detections.csv", index=False)
        out[name] = {"images": images, "labelled": labelled}
    return out


@pytest.mark.slow
def test_detect_writes_labelled_detections_with_provenance(sessions, tmp_path):
    folder = tmp_path / "s"
    shutil.copytree(sessions["static"]["images"], folder)
    r = rigval("detect", folder, "--label", "--workers", 2, "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    det = pd.read_csv(folder / "detections.csv")
    assert summary["spots"] == len(det) and summary["labelled"] >= 0.98 * len(det)
    assert {"sigma_u_px", "sigma_v_px", "flags", "intensity", "area_px"} <= set(det.columns)
    info = json.loads((folder / "detections.json").read_text())
    assert info["executor"] == {"kind": "processes", "workers": 2} and info["frames"] == 10
    assert len(info["images_sha256"]) == 40 and info["spot_extraction"]["fit"] is True
    assert "rigval" in info["software"]
    # an earlier result is not replaced without --force
    again = rigval("detect", folder)
    assert again.returncode == 2 and "exists" in again.stderr


@pytest.mark.slow
def test_an_image_session_resects_like_the_detections_it_was_rendered_from(sessions, tmp_path):
    """Poses from the images alone (spots extracted, labelled by tracking from the prior pose) agree with the
    poses from the simulator's labelled detections of the same frames within 5 of their reported std."""
    a, b = tmp_path / "images.csv", tmp_path / "labelled.csv"
    r = rigval("resect", sessions["static"]["images"], "--out", a, "--workers", 1)
    assert r.returncode == 0, r.stderr
    assert rigval("resect", sessions["static"]["labelled"], "--out", b).returncode == 0
    pa, pb = pd.read_csv(a), pd.read_csv(b)
    assert (pa["status"] == "converged").all() and len(pa) == len(pb) == 10
    err = pose_difference(frame_to_poses(pa), frame_to_poses(pb))
    std = np.hypot(pa[STD].to_numpy(), pb[STD].to_numpy())
    assert np.all(np.abs(err) <= 5 * std), np.abs(err) / std


@pytest.mark.parametrize("protocol,name,expected,exit_code", [
    # 10 still frames: two position std limits cannot be decided either way; the whole run is inconclusive
    ("static_repeatability", "static", "inconclusive", 3),
    ("dynamic", "rotary", "conforms", 0),
])
@pytest.mark.slow
def test_protocols_give_the_same_verdicts_from_images_as_from_detections(sessions, protocol, name, expected,
                                                                       exit_code):
    outcome = {}
    for kind in ("images", "labelled"):
        r = rigval("run", protocol, "--session", sessions[name][kind], "--json", "--workers", 1)
        assert r.returncode == exit_code, (kind, r.returncode, r.stderr)
        result = json.loads(r.stdout)
        assert result["outcome"] == expected, (kind, result["outcome"])
        outcome[kind] = [(v["criterion"], v["outcome"]) for v in result["verdicts"]]
    assert outcome["images"] == outcome["labelled"], (protocol, outcome)


@pytest.mark.slow
def test_tracking_an_image_session_streams_its_images(sessions, tmp_path):
    out = tmp_path / "track.csv"
    r = rigval("track", sessions["rotary"]["images"], "--out", out, "--json", "--workers", 2)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["lost"] == 0
    tr = pd.read_csv(out)
    truth = read_poses(sessions["rotary"]["images"] / "ground_truth" / "poses.csv")
    err = pose_difference(frame_to_poses(tr), frame_to_poses(truth))
    assert np.all(np.abs(err) <= 5 * tr[STD].to_numpy() + 1e-9)


@pytest.mark.slow
def test_a_multipage_tiff_stack_per_camera_gives_the_same_spots_as_png_files(sessions, tmp_path):
    import cv2
    import tifffile
    from rigval.estimator.image.detection import detect_sequence, detections_table
    from rigval.estimator.image.spots import SpotConfig
    from rigval.io.session import read_session
    from rigval.parallel import SerialExecutor
    stack = tmp_path / "stack"
    shutil.copytree(sessions["static"]["images"], stack)
    for cam in read_session(stack, load_images=False).rig.names:
        files = sorted((stack / "images" / cam).glob("*.png"))
        tifffile.imwrite(stack / "images" / f"{cam}.tif", np.stack([cv2.imread(str(f), -1) for f in files]))
        shutil.rmtree(stack / "images" / cam)

    def spots(folder):
        seq = read_session(folder, load_images=False).image_sequence
        return detections_table(detect_sequence(seq, SpotConfig(), SerialExecutor()), seq.cameras)[0]

    pd.testing.assert_frame_equal(spots(sessions["static"]["images"]), spots(stack), check_exact=True)


@pytest.mark.slow
def test_a_dask_local_cluster_gives_bit_identical_results(sessions):
    """A real distributed.LocalCluster with 2 workers: spot extraction of an image session and the
    error-simulation Monte Carlo give exactly the single-process results."""
    distributed = pytest.importorskip("distributed")
    from rigval.estimator.image.detection import detect_sequence, detections_table
    from rigval.estimator.image.spots import SpotConfig
    from rigval.io.session import read_session
    from rigval.parallel import SerialExecutor, executor
    from rigval.protocols import load_spec, run_protocol
    from rigval.protocols.base import derive_spec
    seq = read_session(sessions["rotary"]["images"], load_images=False).image_sequence
    names = seq.cameras
    spec = derive_spec(load_spec("error_simulation"), parameters={"trials": 60})
    serial_det, _, _ = detections_table(detect_sequence(seq, SpotConfig(), SerialExecutor()), names)
    serial_mc = run_protocol(spec, executor=SerialExecutor()).tables["sources"]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
        with executor(scheduler=cl.scheduler_address) as (ex, info):
            assert info.kind == "dask" and info.workers == 2
            dask_det, _, _ = detections_table(detect_sequence(seq, SpotConfig(), ex), names)
            dask_mc = run_protocol(spec, executor=ex).tables["sources"]
    pd.testing.assert_frame_equal(serial_det, dask_det, check_exact=True)
    pd.testing.assert_frame_equal(serial_mc, dask_mc, check_exact=True)


@pytest.mark.slow
def test_a_session_with_neither_detections_nor_images_is_refused(tmp_path):
    folder = tmp_path / "empty"
    assert rigval("simulate", folder, "--frames", 3).returncode == 0
    (folder / "detections.csv").unlink()
    r = rigval("resect", folder)
    assert r.returncode == 2 and "neither a detections file nor images" in r.stderr
