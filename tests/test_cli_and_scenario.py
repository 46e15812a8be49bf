import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import pandas as pd

from rigval.metrology.statistics import repeatability_table
from rigval.estimator.pose.frames import resect_frames
from rigval.geometry import pose_difference
from rigval.io.point_files import frame_to_poses
from rigval.simulate.capture import CaptureConfig, simulate_static

ROOT = Path(__file__).resolve().parents[1]


def rigval(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "rigval", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd)


@pytest.mark.slow
def test_simulate_then_resect_from_the_command_line(tmp_path):
    r = rigval("simulate", tmp_path / "s", "--frames", 20)
    assert r.returncode == 0, r.stderr
    r = rigval("resect", tmp_path / "s", "--out", tmp_path / "poses.csv", "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["frames"] == summary["converged"] == 20
    poses = pd.read_csv(tmp_path / "poses.csv")
    truth = pd.read_csv(tmp_path / "s" / "ground_truth" / "poses.csv")
    err = pose_difference(frame_to_poses(poses), frame_to_poses(truth))
    assert np.all(np.abs(err[:, 3:]) < 5 * poses[["std_x_mm", "std_y_mm", "std_z_mm"]].to_numpy())
    # an existing result is not overwritten silently
    r = rigval("resect", tmp_path / "s", "--out", tmp_path / "poses.csv")
    assert r.returncode == 2 and "--force" in r.stderr


@pytest.mark.slow
def test_bad_input_gives_a_message_and_exit_2_without_traceback(tmp_path):
    r = rigval("simulate", tmp_path / "s", "--frames", 2)
    assert r.returncode == 0
    det = tmp_path / "s" / "detections.csv"
    lines = det.read_text().splitlines()
    lines[3] = lines[3].replace("cam0", "camX", 1) if "cam0" in lines[3] else lines[3].split(",", 3)[0] + \
        ",0,camX," + lines[3].split(",", 3)[3]
    det.write_text("\n".join(lines) + "\n")
    r = rigval("resect", tmp_path / "s")
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert "detections.csv, line 4, field 'camera'" in r.stderr and "camX" in r.stderr
    r = rigval("resect", tmp_path / "nowhere")
    assert r.returncode == 2 and "not found" in r.stderr


@pytest.mark.slow
def test_help_explains_each_command():
    for cmd in ("simulate", "resect", "track", "run", "acceptance", "report", "protocols"):
        r = rigval(cmd, "--help")
        assert r.returncode == 0 and "Example:" in r.stdout


def test_default_scenario_repeatability_is_of_the_order_of_the_papers_table1():
    session = simulate_static(cfg=CaptureConfig(n_frames=150))
    table = repeatability_table(resect_frames(session.rig, session.control_field, session.detections))
    paper = pd.read_csv(ROOT / "reference_data" / "paper_table1_repeatability.csv").set_index("dof")
    ratio = table.set_index("dof")["std"] / paper["multi_camera_rig"]
    assert np.all((ratio > 1 / 3) & (ratio < 3)), ratio


def test_injected_control_field_scale_error_is_systematic():
    """A scale error in the survey biases the pose; repetition does not average it away."""
    scale = simulate_static(cfg=CaptureConfig(n_frames=40, control_field_scale_ppm=500.0))
    poses = resect_frames(scale.rig, scale.control_field, scale.detections)
    err = pose_difference(frame_to_poses(poses), frame_to_poses(scale.ground_truth.poses))
    mean = err.mean(axis=0)
    sem = err.std(axis=0, ddof=1) / np.sqrt(len(err))
    # the nominal world is the true one scaled about the room centre, and so is the solved rig position
    t_true = frame_to_poses(scale.ground_truth.poses)[0, :3, 3]
    expected = (t_true - np.array([0.0, 0.0, 2000.0])) * 500e-6          # (0.115, -0.205, -0.25) mm
    assert np.all(np.abs(mean[3:] - expected) < 4 * sem[3:]), (mean[3:], expected, sem[3:])
    assert np.abs(mean[5]) > 4 * sem[5]


def test_same_seed_same_numbers():
    a = simulate_static(cfg=CaptureConfig(n_frames=5, spurious_per_camera=0.5))
    b = simulate_static(cfg=CaptureConfig(n_frames=5, spurious_per_camera=0.5))
    pd.testing.assert_frame_equal(a.detections, b.detections)


@pytest.mark.slow
def test_output_piped_into_a_reader_that_stops_early_is_not_an_error():
    """rigval ... | head: the reader has closed the pipe; the command exits 0 without a message (it used to say
    'cannot write an output file: Broken pipe' and exit 2)."""
    import subprocess
    import sys
    p = subprocess.Popen([sys.executable, "-m", "rigval", "protocols"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    p.stdout.close()                              # nobody reads: every write meets a closed pipe
    _, err = p.communicate(timeout=120)
    assert p.returncode == 0 and err == b"", (p.returncode, err)


def test_the_command_line_starts_without_the_numerical_libraries(tmp_path):
    """``rigval --help`` and ``rigval protocols`` import neither numba, scipy, numpy nor any protocol module (the
    start-up a user waits for; benchmarks/bench_cli.py times it), and the listing equals the registry's."""
    import subprocess
    import sys
    probe = ("import sys, contextlib, io\nfrom rigval.cli import main\nout = io.StringIO()\n"
             "with contextlib.redirect_stdout(out):\n"
             "    try:\n        main(sys.argv[1:])\n    except SystemExit:\n        pass\n"
             "heavy = sorted(m for m in ('numba', 'scipy', 'numpy', 'rigval.protocols.builtin.distance') if m in sys.modules)\n"
             "print(repr(heavy))\nprint(out.getvalue())\n")
    for args in (["--help"], ["protocols"]):
        r = subprocess.run([sys.executable, "-c", probe, *args], capture_output=True, text=True, check=True)
        heavy, _, listing = r.stdout.partition("\n")
        assert heavy == "[]", (args, heavy)
    from rigval.protocols import available, find_protocol_file, load_spec
    expected = "".join(f"{n:22s} {(s := load_spec(n)).version:6s} {s.title}   [{find_protocol_file(n)}]\n"
                       for n in available())
    assert listing.strip() == expected.strip()


def test_the_simulators_visibility_is_opencvs_projection_of_the_leds_a_camera_can_see():
    """All frames in one pass (``visible_leds_many``) against OpenCV's projection and a per-LED check written
    here: in front, within range, facing the camera within the emission cone, inside the image."""
    import cv2
    from rigval.geometry.transforms import perturb_pose
    from rigval.simulate.scene import default_pose, make_scene, visible_leds_many
    scene = make_scene()
    rng = np.random.default_rng(3)
    poses = np.stack([perturb_pose(default_pose(), np.r_[rng.normal(0, 0.4, 3), rng.normal(0, 800, 3)])
                      for _ in range(40)])
    frame, cam, led, uv = visible_leds_many(scene, poses, chunk=7)          # chunks that do not divide 40
    X, n = scene.control_field.xyz, scene.led_normals
    cos_max = np.cos(np.radians(scene.config.led_max_view_angle_deg))
    for f in range(0, 40, 3):
        for k, c in enumerate(scene.rig.cameras):
            T_world_cam = poses[f] @ scene.rig.T_rig_cam[k]
            R, t = np.linalg.inv(T_world_cam)[:3, :3], np.linalg.inv(T_world_cam)[:3, 3]
            Xc = X @ R.T + t
            to_cam = T_world_cam[:3, 3] - X
            d = np.linalg.norm(to_cam, axis=1)
            K = np.array([[c.fx, 0, c.cx], [0, c.fy, c.cy], [0, 0, 1.0]])
            p, _ = cv2.projectPoints(X.reshape(-1, 1, 3), cv2.Rodrigues(R)[0], t, K, np.asarray(c.distortion, float))
            p = p.reshape(-1, 2)
            ideal = Xc[:, :2] / np.maximum(Xc[:, 2:], 1e-9) * [c.fx, c.fy] + [c.cx, c.cy]
            inside = lambda q, m: ((q[:, 0] >= -0.5 + m) & (q[:, 0] <= c.width - 0.5 - m) & (q[:, 1] >= -0.5 + m)
                                   & (q[:, 1] <= c.height - 0.5 - m))
            expect = np.flatnonzero((Xc[:, 2] > 100.0) & (d < scene.config.max_range_mm)
                                    & (np.einsum("ij,ij->i", to_cam, n) / d > cos_max) & inside(p, 4.0)
                                    & inside(ideal, -200.0))
            sel = (frame == f) & (cam == k)
            assert np.array_equal(led[sel], expect), (f, k)
            np.testing.assert_allclose(uv[sel], p[expect], atol=1e-6)
    assert np.all(np.diff(frame) >= 0) and len(frame) > 40 * 50
