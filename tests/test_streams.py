"""Reference streams and exports as other tools write them (tests/data/streams, sources in its SOURCES.md): each
read with every number checked against an independent parse (NumPy, the csv module, SciPy), the implausible
streams a conversion makes refused by line, and a session naming its exports in session.yaml judged as from
the suite's own files."""

import csv
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from scipy.spatial.transform import Rotation

from rigval.cli import main
from rigval.io import InputError
from rigval.io.point_exports import read_point_export
from rigval.io.pose_streams import read_pose_stream

DATA = Path(__file__).resolve().parent / "data" / "streams"


def quat_equal(q_ours, q_ref):
    """Equal as rotations (a quaternion and its negative are one rotation), after normalisation."""
    q_ref = q_ref / np.linalg.norm(q_ref, axis=1, keepdims=True)
    return np.allclose(np.abs(np.sum(q_ours * q_ref, axis=1)), 1.0, atol=1e-12)


def test_tum_ground_truth():
    df, notes = read_pose_stream(DATA / "tum_groundtruth.txt", "tum")
    ref = np.loadtxt(DATA / "tum_groundtruth.txt")
    assert np.array_equal(df["time_s"], ref[:, 0])
    assert np.allclose(df[["x_mm", "y_mm", "z_mm"]], ref[:, 1:4] * 1000.0, rtol=0, atol=1e-9)
    assert quat_equal(df[["qx", "qy", "qz", "qw"]].to_numpy(), ref[:, 4:8])


def test_euroc_ground_truth_in_nanoseconds_with_q_w_first():
    df, _ = read_pose_stream(DATA / "euroc_groundtruth.csv", "euroc")
    ref = np.loadtxt(DATA / "euroc_groundtruth.csv", delimiter=",", comments="#", dtype=np.float64)
    ns = [int(r[0]) for r in csv.reader(open(DATA / "euroc_groundtruth.csv")) if not r[0].startswith("#")]
    assert np.allclose(df["time_s"], np.array(ns) / 1e9, rtol=0, atol=1e-9)
    assert np.allclose(df[["x_mm", "y_mm", "z_mm"]], ref[:, 1:4] * 1000.0, rtol=0, atol=1e-9)
    assert quat_equal(df[["qx", "qy", "qz", "qw"]].to_numpy(), ref[:, [5, 6, 7, 4]])


def test_kitti_poses_need_a_rate_or_times(tmp_path):
    with pytest.raises(InputError, match="rate_hz"):
        read_pose_stream(DATA / "kitti_00.txt", "kitti")
    df, _ = read_pose_stream(DATA / "kitti_00.txt", "kitti", rate_hz=10.0)
    M = np.loadtxt(DATA / "kitti_00.txt").reshape(-1, 3, 4)
    assert np.allclose(df["time_s"], [0.0, 0.1])
    assert np.allclose(df[["x_mm", "y_mm", "z_mm"]], M[:, :, 3] * 1000.0, atol=1e-9)
    R = Rotation.from_quat(df[["qx", "qy", "qz", "qw"]].to_numpy()).as_matrix()
    assert np.abs(R - M[:, :, :3]).max() < 1e-6
    (tmp_path / "times.txt").write_text("0.000000e+00\n1.037359e-01\n")
    df, _ = read_pose_stream(DATA / "kitti_00.txt", "kitti", times=tmp_path / "times.txt")
    assert df["time_s"].tolist() == [0.0, 0.1037359]


def motive_csv(path, rows, body="Probe", units="Millimeters", rotation="Quaternion"):
    """A Motive 1.25 rigid-body export in the layout the Motive CSV documentation gives (two bodies)."""
    head = (f"Format Version,1.25,Take Name,take_007,Take Notes,,Capture Frame Rate,120.000000,Export Frame Rate,"
            f"120.000000,Capture Start Time,2026-12-01 10.00.00.000 AM,Capture Start Frame,0,Total Frames in Take,"
            f"{len(rows)},Total Exported Frames,{len(rows)},Rotation Type,{rotation},Length Units,{units},"
            "Coordinate Space,Global\n\n")
    other = "Wand"
    cols = 7 + 1
    lines = [",Type," + ",".join(["Rigid Body"] * cols * 2),
             ",Name," + ",".join([other] * cols + [body] * cols),
             ",ID," + ",".join(["1"] * cols + ["2"] * cols),
             ",," + ",".join((["Rotation"] * 4 + ["Position"] * 3 + ["Mean Marker Error"]) * 2),
             "Frame,Time (Seconds)," + ",".join((list("XYZW") + list("XYZ") + [""]) * 2)]
    for k, (t, q, p) in enumerate(rows):
        mine = ",".join(f"{v:.6f}" for v in [*q, *p]) + ",0.000120" if q is not None else ",,,,,,,"
        lines.append(f"{k},{t:.6f}," + ",".join(["0.0"] * 3 + ["1.0"] + ["1.0"] * 3 + ["0.0"]) + "," + mine)
    path.write_text(head + "\n".join(lines) + "\n")


def _random_stream(n, rate, seed=1):
    rng = np.random.default_rng(seed)
    q = Rotation.random(n, random_state=seed).as_quat()
    p = rng.uniform(-3000, 3000, (n, 3))
    return np.arange(n) / rate, q, p


def test_motive_rigid_body_by_name_and_untracked_frames_left_out(tmp_path):
    t, q, p = _random_stream(12, 120.0)
    rows = [(t[i], None if i == 4 else q[i], p[i]) for i in range(12)]
    motive_csv(tmp_path / "take.csv", rows)
    df, notes = read_pose_stream(tmp_path / "take.csv", "motive", body="Probe")
    keep = np.arange(12) != 4
    assert np.allclose(df["time_s"], np.round(t[keep], 6))
    assert np.allclose(df[["x_mm", "y_mm", "z_mm"]], np.round(p[keep], 6))
    assert quat_equal(df[["qx", "qy", "qz", "qw"]].to_numpy(), np.round(q[keep], 6))
    assert any("1 of 12 frames without the body" in n for n in notes)
    with pytest.raises(InputError, match="2 rigid bodies"):
        read_pose_stream(tmp_path / "take.csv", "motive")
    with pytest.raises(InputError, match="no rigid body 'Tool'"):
        read_pose_stream(tmp_path / "take.csv", "motive", body="Tool")
    motive_csv(tmp_path / "m.csv", [(ti, qi, pi / 1000) for ti, qi, pi in zip(t, q, p)], units="Meters")
    dm, _ = read_pose_stream(tmp_path / "m.csv", "motive", body="Probe")
    assert np.allclose(dm[["x_mm", "y_mm", "z_mm"]], np.round(p / 1000, 6) * 1000)
    motive_csv(tmp_path / "e.csv", rows, rotation="XYZ")
    with pytest.raises(InputError, match="Rotation Type Quaternion"):
        read_pose_stream(tmp_path / "e.csv", "motive", body="Probe")


def vicon_csv(path, t_rate, rot_deg, p_mm, name="Probe:Probe"):
    lines = ["Objects", f"{t_rate:g}", f",,{name},,,,,", "Frame,Sub Frame,RX,RY,RZ,TX,TY,TZ", ",,deg,deg,deg,mm,mm,mm"]
    for k, (r, p) in enumerate(zip(rot_deg, p_mm)):
        lines.append(f"{k + 1},0," + ",".join(f"{v:.6f}" for v in [*r, *p]))
    path.write_text("\n".join(lines) + "\n")


def test_vicon_objects_need_their_rotation_convention(tmp_path):
    t, q, p = _random_stream(10, 100.0, seed=3)
    r = Rotation.from_quat(q).as_euler("XYZ", degrees=True)
    vicon_csv(tmp_path / "v.csv", 100, r, p)
    with pytest.raises(InputError, match="euler"):
        read_pose_stream(tmp_path / "v.csv", "vicon")
    df, _ = read_pose_stream(tmp_path / "v.csv", "vicon", euler="XYZ", body="Probe")
    assert np.allclose(df["time_s"], np.arange(10) / 100.0)
    assert np.allclose(df[["x_mm", "y_mm", "z_mm"]], np.round(p, 6))
    ref = Rotation.from_euler("XYZ", np.round(r, 6), degrees=True).as_quat()
    assert quat_equal(df[["qx", "qy", "qz", "qw"]].to_numpy(), ref)
    vicon_csv(tmp_path / "h.csv", 100, np.degrees(Rotation.from_quat(q).as_rotvec()), p)
    dh, _ = read_pose_stream(tmp_path / "h.csv", "vicon", euler="helical")
    assert quat_equal(dh[["qx", "qy", "qz", "qw"]].to_numpy(), q)


def _suite_poses(path, t, p, q):
    pd.DataFrame({"frame": np.arange(len(t)), "time_s": t, "x_mm": p[:, 0], "y_mm": p[:, 1], "z_mm": p[:, 2],
                  "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3]}).to_csv(path, index=False)


@pytest.mark.parametrize("change, words", [
    (lambda t, p, q: (t * 1e9, p, q), ["Times in ns", "line 3"]),
    (lambda t, p, q: (t * 1e3, p, q), ["Times in ms"]),
    (lambda t, p, q: (t[::-1].copy(), p, q), ["time goes backwards", "line 3"]),
    (lambda t, p, q: (np.r_[t[:5], t[4], t[6:]], p, q), ["time repeats", "line 7"]),
    (lambda t, p, q: (t, p / 1000.0, q), ["Positions in metres", "unit: m"]),
    (lambda t, p, q: (t, p, q * 1.01), ["quaternion has norm 1.01", "line 2"]),
    (lambda t, p, q: (t, np.where(np.arange(len(p))[:, None] == 3, np.nan, p), q), ["line 5", "finite"]),
])
def test_what_a_conversion_gets_wrong_is_refused_by_line(tmp_path, change, words):
    t, q, p = _random_stream(20, 100.0)
    _suite_poses(tmp_path / "probe_poses.csv", *change(t, p, q))
    with pytest.raises(InputError) as exc:
        read_pose_stream(tmp_path / "probe_poses.csv", "rigval")
    for w in words:
        assert w in str(exc.value), (w, str(exc.value))


def test_tracker_points_by_position_with_no_header_and_trailing_fields(tmp_path):
    (tmp_path / "stations.txt").write_text("A1;1234.5;-250.25;1500.0;;;;\nA2;2134.5;-250.0;1501.5;;;;\n")
    df, notes = read_point_export(tmp_path / "stations.txt", "points", columns=["name", "x", "y", "z"])
    assert df["station"].tolist() == ["A1", "A2"] and df["x_mm"].tolist() == [1234.5, 2134.5]
    assert "no header" in notes[0]
    (tmp_path / "faro.txt").write_text("X Y Z\n1.2345 -0.25025 1.5\n2.1345 -0.25 1.5015\n")
    df, notes = read_point_export(tmp_path / "faro.txt", "points", columns=["x", "y", "z"], unit="m")
    assert df["station"].tolist() == ["P1", "P2"] and np.allclose(df["x_mm"], [1234.5, 2134.5])
    assert any("named P1 to P2" in n for n in notes)
    (tmp_path / "dup.txt").write_text("A1,1,2,3\nA1,4,5,6\n")
    with pytest.raises(InputError, match="given twice"):
        read_point_export(tmp_path / "dup.txt", "points")


def test_spatial_analyzer_repeated_names_are_made_unique_and_said_so(tmp_path):
    (tmp_path / "sa.csv").write_text("Group,Point,X,Y,Z\nStations,A1,1000,0,0\nStations,A2,1900,0,0\n"
                                     "Check,A1,1000.01,0,0\n")
    df, notes = read_point_export(tmp_path / "sa.csv", "spatial-analyzer")
    assert df["station"].tolist() == ["Stations:A1", "A2", "Check:A1"]
    assert any("Group:Point" in n for n in notes)


def test_import_commands_write_the_suites_formats(tmp_path, capsys):
    out = tmp_path / "gt.csv"
    assert main(["import", "poses", str(DATA / "euroc_groundtruth.csv"), "--format", "euroc", "--out", str(out)]) == 0
    from rigval.io.point_files import read_poses
    assert len(read_poses(out)) == 3
    (tmp_path / "st.txt").write_text("A1;1;2;3;;\nA2;4;5;6;;\n")
    assert main(["import", "points", str(tmp_path / "st.txt"), "--format", "points", "--columns", "name,x,y,z",
                 "--delimiter", ";", "--unit", "m", "--out", str(tmp_path / "lt.csv")]) == 0
    assert pd.read_csv(tmp_path / "lt.csv")["x_mm"].tolist() == [1000.0, 4000.0]
    _suite_poses(tmp_path / "ns.csv", *(lambda t, q, p: (t * 1e9, p, q))(*_random_stream(20, 100.0)))
    assert main(["import", "poses", str(tmp_path / "ns.csv"), "--format", "rigval", "--out", str(tmp_path / "x.csv")]) == 2
    assert "Times in ns" in capsys.readouterr().err and not (tmp_path / "x.csv").exists()


@pytest.fixture(scope="module")
def dynamic_session(tmp_path_factory):
    """A dynamic session with its probe stream, written to disk by the suite."""
    from rigval.io.session import write_session
    from rigval.protocols import load_spec
    from rigval.protocols.builtin.dynamic import synthetic_session
    from rigval.protocols.spec import derive_spec
    spec = derive_spec(load_spec("dynamic"), parameters={"duration_s": 6.0})
    folder = tmp_path_factory.mktemp("dyn") / "session"
    write_session(folder, synthetic_session(spec))
    return spec, folder


def _run_dynamic(folder, tmp_path):
    return main(["run", "dynamic", "--session", str(folder), "--out", str(tmp_path / "out"), "--force"])


@pytest.mark.slow
def test_a_probe_stream_named_in_session_yaml_as_motive_wrote_it_gives_the_same_result(dynamic_session, tmp_path,
                                                                                    capsys):
    spec, src = dynamic_session
    from rigval.io.session import read_session
    from rigval.protocols import run_protocol
    base = run_protocol(spec, read_session(src))
    folder = tmp_path / "motive"
    shutil.copytree(src, folder)
    probe = pd.read_csv(folder / "reference" / "probe_poses.csv")
    (folder / "reference" / "probe_poses.csv").unlink()
    rows = [(r.time_s, [r.qx, r.qy, r.qz, r.qw], [r.x_mm, r.y_mm, r.z_mm]) for r in probe.itertuples()]
    motive_csv(folder / "take_007.csv", rows)
    meta = yaml.safe_load((folder / "session.yaml").read_text())
    meta["references"] = {"probe_poses": {"file": "take_007.csv", "format": "motive", "body": "Probe"}}
    (folder / "session.yaml").write_text(yaml.safe_dump(meta))
    res = run_protocol(spec, read_session(folder))
    assert res.outcome == base.outcome
    for name, df in base.tables.items():
        num = df.select_dtypes("number")
        assert np.allclose(res.tables[name][num.columns].to_numpy(float), num.to_numpy(float), rtol=0, atol=5e-3,
                           equal_nan=True), name
    # the same stream written in nanoseconds: refused at the door, exit 2, naming the file and the hint
    probe["time_s"] = (probe["time_s"] * 1e9).round()
    probe.to_csv(folder / "ns_poses.csv", index=False)
    meta["references"] = {"probe_poses": {"file": "ns_poses.csv"}}
    (folder / "session.yaml").write_text(yaml.safe_dump(meta))
    assert main(["run", "dynamic", "--session", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "ns_poses.csv" in err and "Times in ns" in err and "Traceback" not in err


def test_the_line_of_a_bad_cell_after_a_quoted_line_break_is_the_files(tmp_path):
    from rigval.io.point_files import read_detections
    (tmp_path / "d.csv").write_text('frame,time_s,camera,u_px,v_px,led_id\n0,0.0,cam0,1,2,"L\n1"\n'
                                    '0,0.0,cam0,1.5,2,L2\n0,0.0,cam0,x,2,L3\n')
    with pytest.raises(InputError, match="line 5, field 'u_px'"):
        read_detections(tmp_path / "d.csv")


def test_a_value_of_a_megabyte_is_named_not_echoed(tmp_path, capsys):
    from rigval.resources import sample_session_dir
    folder = tmp_path / "s"
    shutil.copytree(sample_session_dir(), folder)
    det = pd.read_csv(folder / "detections.csv", dtype=str)
    det.loc[3, "camera"] = "c" * 1_000_000
    det.to_csv(folder / "detections.csv", index=False)
    assert main(["resect", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "line 5" in err and "(1000002 characters)" in err and len(err) < 2000      # the name and its quotes


def test_a_calibration_file_outside_the_rig_files_folder_is_refused_naming_the_field(tmp_path):
    from rigval.io.rig_file import read_rig
    doc = {"format": "rigval-rig", "format_version": 1,
           "cameras": [{"name": "cam0", "opencv_file": "../../../../etc/passwd", "T_rig_cam": np.eye(4).tolist()}]}
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError) as exc:
        read_rig(tmp_path / "rig.yaml")
    assert exc.value.field == "cameras[0].opencv_file" and "passwd" in str(exc.value) and "outside" in str(exc.value)


@pytest.mark.slow
def test_an_output_the_system_refuses_to_finish_is_named_and_nothing_is_left(tmp_path):
    """A file size limit (RLIMIT_FSIZE, as a full disk refuses a write) while track.csv is written: exit 2,
    the message names track.csv, and no partial file is left under any name."""
    import resource
    import signal
    import subprocess
    import sys
    from rigval.resources import sample_session_dir

    def limited():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (2_000, 2_000))     # track.csv of the sample: 5.9 kB

    out = tmp_path / "out" / "track.csv"
    r = subprocess.run([sys.executable, "-m", "rigval", "track", str(sample_session_dir()), "--out", str(out)],
                       capture_output=True, text=True, preexec_fn=limited)
    assert r.returncode == 2, r.stderr
    assert "track.csv" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists() and not list((tmp_path / "out").glob("*partial*"))
