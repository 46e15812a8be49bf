"""Nothing wrong is accepted silently: misspelt keys, spots off their image, duplicates, time going
backwards, files outside the session, bad stations and re-typed identifiers are refused by name
(or kept as they were written)."""

import hashlib
import shutil
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import yaml

from rigval.io import InputError
from rigval.io.session import read_session
from rigval.protocols.base import ProtocolResult, session_provenance
from rigval.resources import sample_session_dir


@pytest.fixture
def session_dir(tmp_path):
    d = tmp_path / "session"
    shutil.copytree(sample_session_dir(), d)
    return d


def _rigval(*args):
    return subprocess.run([sys.executable, "-m", "rigval", *map(str, args)], capture_output=True, text=True)


def _refused(folder, *words):
    """``rigval resect`` refuses the session: exit 2, no traceback, the message names every word."""
    r = _rigval("resect", folder)
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    for w in words:
        assert w in r.stderr, (w, r.stderr)
    return r.stderr


def _edit_yaml(path, change):
    data = yaml.safe_load(path.read_text())
    change(data)
    path.write_text(yaml.safe_dump(data, sort_keys=False))


def _edit_detections(folder, change):
    p = folder / "detections.csv"
    df = pd.read_csv(p, dtype={"led_id": str, "camera": str}, keep_default_na=False)
    df = change(df)
    df.to_csv(p, index=False)


def test_a_misspelt_rig_key_is_named_with_the_key_meant(session_dir):
    def typo(d):
        d["cameras"][1]["distorsion"] = d["cameras"][1].pop("distortion")
    _edit_yaml(session_dir / "rig.yaml", typo)
    _refused(session_dir, "rig.yaml", "cameras[1].distorsion", "Did you mean 'distortion'")


@pytest.mark.parametrize("where,key", [("top", "opertor"), ("files", "detection"), ("prior_pose", "tolerance_dg")])
def test_a_misspelt_session_key_is_named(session_dir, where, key):
    def typo(d):
        if where == "top":
            d[key] = "J. Smith"
        elif where == "files":
            d.setdefault("files", {})[key] = "detections.csv"
        else:
            d["prior_pose"] = {"x_mm": 0, "y_mm": 0, "z_mm": 0, "qx": 0, "qy": 0, "qz": 0, "qw": 1, key: 5}
    _edit_yaml(session_dir / "session.yaml", typo)
    _refused(session_dir, "session.yaml", key)


@pytest.mark.parametrize("value", [-500.0, 2448.0, 1e12])
def test_a_spot_outside_its_image_is_refused_with_line_and_field(session_dir, value):
    def off(df):
        df.loc[3, "u_px"] = value
        return df
    _edit_detections(session_dir, off)
    _refused(session_dir, "detections.csv", "line 5", "u_px", "outside")


def test_spots_beyond_a_smaller_stated_image_are_refused(session_dir):
    _edit_yaml(session_dir / "rig.yaml", lambda d: d["cameras"][0].__setitem__("image_size", [1000, 800]))
    _refused(session_dir, "detections.csv", "outside camera 'cam0'")


def test_a_duplicated_observation_or_frame_block_is_refused(session_dir):
    def dup(df):
        block = df[df["frame"] == 4]
        return pd.concat([df[df["frame"] <= 4], block, df[df["frame"] > 4]], ignore_index=True)
    _edit_detections(session_dir, dup)
    _refused(session_dir, "detections.csv", "twice", "frame 4")


@pytest.mark.parametrize("frame", [10**12, 10**20])
def test_an_implausible_frame_number_is_refused(session_dir, frame):
    def big(df):
        df["frame"] = df["frame"].astype(object)
        last = df["frame"] == df["frame"].max()
        df.loc[last, "frame"] = frame
        return df
    _edit_detections(session_dir, big)
    _refused(session_dir, "detections.csv", "frame")


def test_a_frame_number_far_ahead_of_its_time_is_refused(session_dir):
    def jump(df):
        last = df["frame"] == df["frame"].max()
        df["frame"] = df["frame"].astype(object)
        df.loc[last, "frame"] = 100_000                             # its time is still the next frame's
        return df
    _edit_detections(session_dir, jump)
    _refused(session_dir, "detections.csv", "frame 100000", "jumps by")


def test_time_going_backwards_is_refused(session_dir):
    def back(df):
        df.loc[df["frame"] == 5, "time_s"] = df.loc[df["frame"] == 3, "time_s"].iloc[0]
        return df
    _edit_detections(session_dir, back)
    _refused(session_dir, "detections.csv", "time_s", "backwards")


@pytest.mark.parametrize("path", ["../../etc/passwd", "/etc/passwd"])
def test_files_outside_the_session_are_refused(session_dir, path):
    _edit_yaml(session_dir / "session.yaml", lambda d: d.setdefault("files", {}).__setitem__("detections", path))
    _refused(session_dir, "files.detections", "outside the session folder", "allow_files_outside")


def test_provenance_hashes_the_file_that_was_read(session_dir, tmp_path):
    other = tmp_path / "elsewhere" / "detections.csv"
    other.parent.mkdir()
    df = pd.read_csv(session_dir / "detections.csv", dtype={"led_id": str})
    df[df["frame"] < 5].to_csv(other, index=False)                  # differs from the in-folder file

    def point(d):
        d.setdefault("files", {})["detections"] = str(other)
        d["allow_files_outside"] = True
    _edit_yaml(session_dir / "session.yaml", point)
    s = read_session(session_dir, load_images=False)
    assert s.detections["frame"].max() == 4
    hashes = session_provenance(s)["files_sha256"]
    assert hashlib.sha256(other.read_bytes()).hexdigest() in hashes.values()
    assert hashlib.sha256((session_dir / "detections.csv").read_bytes()).hexdigest() not in hashes.values()


def test_identifiers_stay_text_when_results_are_reloaded(tmp_path):
    table = pd.DataFrame({"camera": ["007", "010", "NA"], "station": ["1", "02", "NaN"], "offset": [0.1, np.nan, 3.0]})
    ProtocolResult("x", "1", "t", {}, {"t": table}).save(tmp_path / "r")
    back = ProtocolResult.load(tmp_path / "r").tables["t"]
    assert back["camera"].tolist() == ["007", "010", "NA"] and back["station"].tolist() == ["1", "02", "NaN"]
    assert np.isnan(back["offset"].iloc[1]) and back["offset"].iloc[2] == 3.0


def test_distance_stations_are_checked_by_index():
    from rigval.protocols import load_spec
    from rigval.protocols.base import derive_spec
    from rigval.protocols.builtin.distance import check_stations, synthetic_session
    spec = derive_spec(load_spec("distance"), {"n_lengths": 2, "frames_per_station": 5})
    s = synthetic_session(spec)
    good = [dict(st) for st in s.metadata["stations"]]
    for i, change, word in ((1, {"first_frame": 2}, "overlap"), (3, {"last_frame": 99999}, "beyond"),
                            (0, {"first_frame": 4, "last_frame": 1}, "after last_frame"),
                            (2, {"station": "A1"}, "used twice"), (1, {"station": "X9"}, "laser_tracker.csv")):
        s.metadata["stations"] = [dict(st) for st in good]
        s.metadata["stations"][i].update(change)
        with pytest.raises(InputError, match=word) as exc:
            check_stations(s)
        assert exc.value.field == f"stations[{i}]"
    s.metadata["stations"] = good[:3]
    with pytest.raises(InputError, match="even number"):
        check_stations(s)


@pytest.mark.parametrize("entry,field", [
    ({"role": "laser tracker", "ranging_mpe_um": "abc", "transverse_mpe_um": [15, 6]}, "instruments[0].ranging_mpe_um"),
    ({"role": "laser tracker", "ranging_mpe_um": [10], "transverse_mpe_um": [15, 6]}, "instruments[0].ranging_mpe_um"),
    ({"role": "laser tracker", "certificate_u_mm": 0}, "instruments[0].certificate_u_mm"),
    ({"role": "laser tracker", "maker": "Leica"}, "instruments[0]"),
    ({"role": "6-DOF probe"}, "instruments"),
])
def test_the_tracker_accuracy_statement_is_required_and_checked(entry, field):
    from rigval.protocols import load_spec
    from rigval.protocols.base import derive_spec
    from rigval.protocols.builtin.distance import _tracker_from_metadata, synthetic_session
    s = synthetic_session(derive_spec(load_spec("distance"), {"n_lengths": 1, "frames_per_station": 3}))
    s.metadata["instruments"] = [entry]
    with pytest.raises(InputError) as exc:
        _tracker_from_metadata(s)
    assert exc.value.field == field


def test_a_camera_that_sees_nothing_is_noted_not_a_crash(tmp_path):
    from rigval.protocols import load_spec, run_protocol
    from rigval.protocols.scenario import static_session
    spec = load_spec("static_repeatability")
    s = static_session(spec.scenario, n_frames=20)
    s.detections = s.detections[s.detections["camera"] != "cam2"].reset_index(drop=True)
    r = run_protocol(spec, s)
    assert any("cam2" in n for n in r.notes)
    assert "cam2" not in set(r.tables["camera_vs_rig"]["camera"])


def test_a_camera_name_with_dollars_renders_as_text(tmp_path):
    import base64
    from rigval.report.figures import figures_for, svg_text
    from rigval.protocols import load_spec, run_protocol
    from rigval.protocols.scenario import static_session
    spec = load_spec("static_repeatability")
    s = static_session(spec.scenario, n_frames=10)
    names = {"cam0": "$x^$", "cam1": "$\\alpha", "cam2": "cam2", "cam3": "NA"}
    from dataclasses import replace
    from rigval.geometry.rig import Rig
    s.rig = Rig([replace(c, name=names[c.name]) for c in s.rig.cameras], s.rig.T_rig_cam, s.rig.serial,
                s.rig.calibration_id)
    s.detections["camera"] = s.detections["camera"].map(names)
    r = run_protocol(spec, s)
    for _, fig in figures_for(r):
        assert base64.b64decode(svg_text(fig)).lstrip().startswith(b"<?xml")
