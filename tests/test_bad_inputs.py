"""A table of bad inputs through the command line: each is refused with exit 2, a message naming the file
and the field (or line), no traceback, nothing written and no input changed."""

import hashlib
import shutil
from pathlib import Path

import pandas as pd
import pytest
import yaml

from helpers import run_cli
from rigval.resources import protocol_dir, sample_session_dir


def _yaml(name, change):
    def edit(folder):
        p = folder / name
        d = yaml.safe_load(p.read_text())
        change(d)
        p.write_text(yaml.safe_dump(d, sort_keys=False))
    return edit


def _text(name, old, new):
    def edit(folder):
        p = folder / name
        t = p.read_text()
        assert old in t, (name, old)
        p.write_text(t.replace(old, new, 1))
    return edit


def _csv(name, change):
    def edit(folder):
        p = folder / name
        df = pd.read_csv(p, dtype=str, keep_default_na=False)
        df = change(df)
        df.to_csv(p, index=False)
    return edit


def _cell(name, row, col, value):
    def change(df):
        df.loc[row, col] = value
        return df
    return _csv(name, change)


def _cam(i, key, value):
    return _yaml("rig.yaml", lambda d: d["cameras"][i].__setitem__(key, value))


def _intr(i, key, value):
    return _yaml("rig.yaml", lambda d: d["cameras"][i]["intrinsics"].__setitem__(key, value))


def _meta(key, value):
    return _yaml("session.yaml", lambda d: d.__setitem__(key, value))


def _with_spot_sigma(row, value):
    """detections.csv given spot sigmas (0.1 px), one of them ``value``."""
    def change(df):
        df = df.assign(sigma_u_px="0.1", sigma_v_px="0.1")
        df.loc[row, "sigma_u_px"] = value
        return df
    return _csv("detections.csv", change)


def _opencv_camera(fx):
    """cam0's intrinsics from an OpenCV FileStorage file beside the rig file, with focal length ``fx``."""
    def edit(folder):
        import cv2
        import numpy as np
        fs = cv2.FileStorage(str(folder / "cam0.yml"), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", 2448)
        fs.write("image_height", 2048)
        fs.write("camera_matrix", np.array([[fx, 0, 1224.0], [0, 2000.0, 1024.0], [0, 0, 1]]))
        fs.write("distortion_coefficients", np.zeros((1, 5)))
        fs.release()
        _yaml("rig.yaml", lambda d: (d["cameras"][0].clear() or d["cameras"][0].update(
            name="cam0", opencv_file="cam0.yml", T_rig_cam=d["cameras"][1]["T_rig_cam"])))(folder)
    return edit


def _outside(name, link):
    """``name`` in the session a symbolic link to a copy of the file outside the session folder."""
    def edit(folder):
        target = folder.parent / f"outside-{Path(name).name}"
        shutil.copy(folder / ("control_field.csv" if link == "copy-field" else name), target)
        (folder / name).parent.mkdir(exist_ok=True)
        if (folder / name).exists():
            (folder / name).unlink()
        (folder / name).symlink_to(target)
    return edit


def _halve(path):
    """The image file at ``path`` rewritten at half its width and height."""
    import cv2
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(path), cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2)))


def _drop(name, key):
    return _yaml(name, lambda d: d.pop(key))


S = "SESSION"
RESECT = ["resect", S]
# (case id, edit of the session folder, command, words the message must hold)
SESSION_CASES = [
    # rig.yaml
    ("rig-typo-top", _meta_rig := _yaml("rig.yaml", lambda d: d.__setitem__("serail", "X")), RESECT,
     ["rig.yaml", "serail", "serial"]),
    ("rig-typo-camera", _yaml("rig.yaml", lambda d: d["cameras"][0].__setitem__("distorsion",
                                                                                 d["cameras"][0].pop("distortion"))),
     RESECT, ["rig.yaml", "cameras[0].distorsion"]),
    ("rig-typo-intrinsics", _yaml("rig.yaml", lambda d: d["cameras"][2]["intrinsics"].__setitem__(
        "cxx", d["cameras"][2]["intrinsics"].pop("cx"))), RESECT, ["rig.yaml", "cxx"]),
    ("rig-no-cameras", _drop("rig.yaml", "cameras"), RESECT, ["rig.yaml", "cameras"]),
    ("rig-cameras-empty", _yaml("rig.yaml", lambda d: d.__setitem__("cameras", [])), RESECT, ["rig.yaml", "cameras"]),
    ("rig-cameras-text", _yaml("rig.yaml", lambda d: d.__setitem__("cameras", "cam0")), RESECT, ["rig.yaml", "cameras"]),
    ("rig-camera-not-mapping", _yaml("rig.yaml", lambda d: d["cameras"].__setitem__(1, "cam1")), RESECT,
     ["rig.yaml", "cameras[1]"]),
    ("rig-format", _meta_rig2 := _yaml("rig.yaml", lambda d: d.__setitem__("format", "kalibr")), RESECT,
     ["rig.yaml", "format"]),
    ("rig-version-99", _yaml("rig.yaml", lambda d: d.__setitem__("format_version", 99)), RESECT,
     ["rig.yaml", "format_version"]),
    ("rig-version-true", _yaml("rig.yaml", lambda d: d.__setitem__("format_version", True)), RESECT,
     ["rig.yaml", "format_version"]),
    ("rig-no-name", _yaml("rig.yaml", lambda d: d["cameras"][0].pop("name")), RESECT, ["rig.yaml", "cameras[0].name"]),
    ("rig-dup-name", _yaml("rig.yaml", lambda d: d["cameras"][1].__setitem__("name", "cam0")), RESECT,
     ["rig.yaml", "name"]),
    ("rig-image-size-text", _cam(0, "image_size", "big"), RESECT, ["rig.yaml", "cameras[0].image_size"]),
    ("rig-image-size-3", _cam(0, "image_size", [1, 2, 3]), RESECT, ["rig.yaml", "cameras[0].image_size"]),
    ("rig-image-size-neg", _cam(0, "image_size", [-2448, 2048]), RESECT, ["rig.yaml", "cameras[0].image_size"]),
    ("rig-image-size-zero", _cam(0, "image_size", [0, 0]), RESECT, ["rig.yaml", "cameras[0].image_size"]),
    ("rig-intrinsics-list", _cam(0, "intrinsics", [1, 2, 3, 4]), RESECT, ["rig.yaml", "cameras[0].intrinsics"]),
    ("rig-fx-missing", _yaml("rig.yaml", lambda d: d["cameras"][0]["intrinsics"].pop("fx")), RESECT,
     ["rig.yaml", "intrinsics.fx"]),
    ("rig-fx-negative", _intr(0, "fx", -2000.0), RESECT, ["rig.yaml", "cameras[0].intrinsics.fx"]),
    ("rig-fx-zero", _intr(0, "fx", 0.0), RESECT, ["rig.yaml", "cameras[0].intrinsics.fx"]),
    ("rig-fx-text", _intr(0, "fx", "abc"), RESECT, ["rig.yaml", "cameras[0].intrinsics.fx"]),
    ("rig-fx-inf", _intr(0, "fx", float("inf")), RESECT, ["rig.yaml", "cameras[0].intrinsics.fx"]),
    ("rig-cx-nan", _intr(1, "cx", float("nan")), RESECT, ["rig.yaml", "cameras[1].intrinsics.cx"]),
    ("rig-distortion-mapping", _cam(0, "distortion", {"k1": -0.08}), RESECT, ["rig.yaml", "cameras[0].distortion"]),
    ("rig-distortion-3", _cam(0, "distortion", [0.1, 0.2, 0.3]), RESECT, ["rig.yaml", "cameras[0].distortion"]),
    ("rig-distortion-12", _cam(0, "distortion", [0.0] * 12), RESECT, ["rig.yaml", "cameras[0].distortion"]),
    ("rig-distortion-text", _cam(0, "distortion", ["a", "b", "c", "d"]), RESECT, ["rig.yaml", "cameras[0].distortion"]),
    ("rig-distortion-nan", _cam(0, "distortion", [float("nan"), 0, 0, 0]), RESECT,
     ["rig.yaml", "cameras[0].distortion"]),
    ("rig-T-missing", _yaml("rig.yaml", lambda d: d["cameras"][3].pop("T_rig_cam")), RESECT,
     ["rig.yaml", "cameras[3].T_rig_cam"]),
    ("rig-T-3x3", _cam(0, "T_rig_cam", [[1, 0, 0], [0, 1, 0], [0, 0, 1]]), RESECT, ["rig.yaml", "cameras[0].T_rig_cam"]),
    ("rig-T-scaled", _cam(0, "T_rig_cam", [[2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]]), RESECT,
     ["rig.yaml", "cameras[0].T_rig_cam"]),
    ("rig-T-mirror", _cam(0, "T_rig_cam", [[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]), RESECT,
     ["rig.yaml", "cameras[0].T_rig_cam"]),
    ("rig-T-text", _cam(0, "T_rig_cam", "identity"), RESECT, ["rig.yaml", "cameras[0].T_rig_cam"]),
    ("rig-opencv-missing", _cam(0, "opencv_file", "nope.yml"), RESECT, ["nope.yml"]),
    ("rig-opencv-passwd", _cam(0, "opencv_file", "/etc/passwd"), RESECT, ["passwd"]),
    ("rig-opencv-number", _cam(0, "opencv_file", 123), RESECT, ["rig.yaml", "cameras[0].opencv_file"]),
    ("rig-not-yaml", _text("rig.yaml", "cameras:", "cameras: [: :"), RESECT, ["rig.yaml"]),
    ("rig-list", lambda f: (f / "rig.yaml").write_text("- 1\n- 2\n"), RESECT, ["rig.yaml"]),
    ("rig-empty", lambda f: (f / "rig.yaml").write_text(""), RESECT, ["rig.yaml"]),
    ("rig-binary", lambda f: (f / "rig.yaml").write_bytes(b"\xff\xfe\x00\x81garbage"), RESECT, ["rig.yaml"]),
    ("rig-missing", lambda f: (f / "rig.yaml").unlink(), RESECT, ["rig.yaml"]),
    # session.yaml
    ("session-typo", _meta("opertor", "J"), RESECT, ["session.yaml", "opertor", "operator"]),
    ("session-format", _meta("format", "other"), RESECT, ["session.yaml", "format"]),
    ("session-version-2", _meta("format_version", 2), RESECT, ["session.yaml", "format_version"]),
    ("session-version-true", _meta("format_version", True), RESECT, ["session.yaml", "format_version"]),
    ("session-files-typo", _meta("files", {"detection": "detections.csv"}), RESECT, ["session.yaml", "files.detection"]),
    ("session-files-number", _meta("files", {"rig": 123}), RESECT, ["session.yaml", "files.rig"]),
    ("session-files-outside", _meta("files", {"rig": "../../etc/passwd"}), RESECT, ["session.yaml", "files.rig"]),
    ("session-files-absolute", _meta("files", {"detections": "/etc/passwd"}), RESECT,
     ["session.yaml", "files.detections"]),
    ("session-files-text", _meta("files", "all"), RESECT, ["session.yaml", "files"]),
    ("session-outside-flag-text", _meta("allow_files_outside", "yes"), RESECT, ["session.yaml", "allow_files_outside"]),
    ("session-instruments-text", _meta("instruments", "a tracker"), RESECT, ["session.yaml", "instruments"]),
    ("session-instrument-typo", _meta("instruments", [{"role": "laser tracker", "serail": "1"}]), RESECT,
     ["session.yaml", "instruments[0].serail"]),
    ("session-prior-typo", _meta("prior_pose", {"x_mm": 0, "y_mm": 0, "z_mm": 0, "qx": 0, "qy": 0, "qz": 0, "qw": 1,
                                                "tol_deg": 3}), RESECT, ["session.yaml", "prior_pose.tol_deg"]),
    ("session-prior-text", _meta("prior_pose", "near the door"), RESECT, ["session.yaml", "prior_pose"]),
    ("session-nest-typo", _meta("smr_nest", {"lever_arm_mm": [0, 0, 0], "u_mm": 0.01}), RESECT,
     ["session.yaml", "smr_nest.lever_arm_mm"]),
    ("session-stations-typo", _meta("stations", [{"station": "A1", "first": 0, "last_frame": 4}]), RESECT,
     ["session.yaml", "stations[0].first"]),
    ("session-dup-key", _text("session.yaml", "operator: simulator\n", "operator: simulator\noperator: J. Doe\n"),
     RESECT, ["session.yaml", "'operator' is given twice", "line 7"]),
    ("session-date-invalid", _meta("date", "2026-13-45"), RESECT, ["session.yaml", "field 'date'", "not a date"]),
    ("session-due-date-invalid", _meta("instruments", [{"role": "laser tracker", "due_date": "2026-02-30"}]), RESECT,
     ["session.yaml", "instruments[0].due_date", "not a date"]),
    ("session-rig-serial-other", _meta("rig_serial", "LAB-RIG-0099"), RESECT,
     ["session.yaml", "rig_serial", "LAB-RIG-0099", "SIM-RIG-0001"]),
    ("session-station-no-last", _meta("stations", [{"station": "A1", "first_frame": 0}]), RESECT,
     ["session.yaml", "stations[0].last_frame", "missing"]),
    ("session-station-reversed", _meta("stations", [{"station": "A1", "first_frame": 5, "last_frame": 2}]), RESECT,
     ["session.yaml", "stations[0].last_frame", "before first_frame"]),
    ("session-station-frame-text", _meta("stations", [{"station": "A1", "first_frame": "zero", "last_frame": 2}]),
     RESECT, ["session.yaml", "stations[0].first_frame", "whole number"]),
    ("session-prior-tolerance-wide", _meta("prior_pose", {"x_mm": 0, "y_mm": 0, "z_mm": 0, "qx": 0, "qy": 0,
                                                          "qz": 0.7071068, "qw": 0.7071068, "tolerance_deg": 180,
                                                          "tolerance_mm": 5000}),
     ["track", S], ["session.yaml", "prior_pose.tolerance_deg", "<= 30 (deg)", "leave prior_pose out"]),
    ("session-long-key", _meta("k" * 1_000_000, 1), RESECT, ["session.yaml", "(1000000 characters)"]),
    ("ref-symlink-outside", _outside("reference/laser_tracker.csv", "copy-field"), RESECT,
     ["session.yaml", "reference/laser_tracker.csv", "outside the session folder"]),
    ("det-symlink-outside", _outside("detections.csv", "detections"), RESECT,
     ["session.yaml", "files.detections", "outside the session folder"]),
    ("rig-dup-key", _text("rig.yaml", "serial: SIM-RIG-0001\n", "serial: SIM-RIG-0001\nserial: SIM-RIG-0002\n"),
     RESECT, ["rig.yaml", "'serial' is given twice"]),
    ("rig-T-rounded-2-decimals", _yaml("rig.yaml", lambda d: d["cameras"][0].__setitem__(
        "T_rig_cam", [[round(x, 2) for x in row] for row in d["cameras"][0]["T_rig_cam"]])), RESECT,
     ["rig.yaml", "cameras[0].T_rig_cam", "orthonormal within 0.0001"]),
    ("rig-opencv-fx-negative", _opencv_camera(-2000.0), RESECT, ["cam0.yml", "camera_matrix", "fx"]),
    ("det-sigma-negative", _with_spot_sigma(3, "-0.1"), RESECT, ["detections.csv", "line 5", "sigma_u_px", "> 0"]),
    ("det-sigma-zero", _with_spot_sigma(3, "0"), RESECT, ["detections.csv", "line 5", "sigma_u_px", "> 0"]),
    ("det-sigma-blank", _with_spot_sigma(3, ""), RESECT, ["detections.csv", "line 5", "sigma_u_px"]),
    ("session-not-yaml", _text("session.yaml", "format_version", "format_version: [: "), RESECT, ["session.yaml"]),
    ("session-missing", lambda f: (f / "session.yaml").unlink(), RESECT, ["session.yaml"]),
    # control_field.csv
    ("field-missing", lambda f: (f / "control_field.csv").unlink(), RESECT, ["control_field.csv"]),
    ("field-x-text", _cell("control_field.csv", 3, "x_mm", "abc"), RESECT, ["control_field.csv", "line 5", "x_mm"]),
    ("field-x-huge", _cell("control_field.csv", 3, "x_mm", "1e300"), RESECT, ["control_field.csv", "line 5", "x_mm"]),
    ("field-x-nan", _cell("control_field.csv", 3, "x_mm", "nan"), RESECT, ["control_field.csv", "line 5", "x_mm"]),
    ("field-x-empty", _cell("control_field.csv", 3, "x_mm", ""), RESECT, ["control_field.csv", "line 5", "x_mm"]),
    ("field-sigma-negative", _cell("control_field.csv", 2, "sigma_x_mm", "-0.02"), RESECT,
     ["control_field.csv", "line 4", "sigma_x_mm"]),
    ("field-dup-id", _cell("control_field.csv", 2, "led_id", "L000"), RESECT, ["control_field.csv", "led_id"]),
    ("field-empty-id", _cell("control_field.csv", 2, "led_id", ""), RESECT, ["control_field.csv", "line 4", "led_id"]),
    ("field-no-column", _csv("control_field.csv", lambda df: df.drop(columns=["z_mm"])), RESECT,
     ["control_field.csv", "z_mm"]),
    ("field-in-metres", _csv("control_field.csv", lambda df: df.assign(
        **{c: (df[c].astype(float) / 1000).map(str) for c in ("x_mm", "y_mm", "z_mm")})), RESECT,
     ["control_field.csv", "span only", "metres"]),
    ("field-header-only", _csv("control_field.csv", lambda df: df.iloc[:0]), RESECT, ["control_field.csv"]),
    ("field-empty-file", lambda f: (f / "control_field.csv").write_text(""), RESECT, ["control_field.csv"]),
    ("field-binary", lambda f: (f / "control_field.csv").write_bytes(b"\xff\xfe\x00\x81\x00"), RESECT,
     ["control_field.csv"]),
    # detections.csv
    ("det-u-text", _cell("detections.csv", 3, "u_px", "abc"), RESECT, ["detections.csv", "line 5", "u_px"]),
    ("det-u-negative", _cell("detections.csv", 3, "u_px", "-500"), RESECT, ["detections.csv", "line 5", "u_px"]),
    ("det-u-huge", _cell("detections.csv", 3, "u_px", "1e12"), RESECT, ["detections.csv", "line 5", "u_px"]),
    ("det-v-beyond", _cell("detections.csv", 3, "v_px", "2048"), RESECT, ["detections.csv", "line 5", "v_px"]),
    ("det-u-nan", _cell("detections.csv", 3, "u_px", "nan"), RESECT, ["detections.csv", "line 5", "u_px"]),
    ("det-u-inf", _cell("detections.csv", 3, "u_px", "inf"), RESECT, ["detections.csv", "line 5", "u_px"]),
    ("det-u-empty", _cell("detections.csv", 3, "u_px", ""), RESECT, ["detections.csv", "line 5", "u_px"]),
    ("det-frame-text", _cell("detections.csv", 3, "frame", "x"), RESECT, ["detections.csv", "line 5", "frame"]),
    ("det-frame-float", _cell("detections.csv", 3, "frame", "0.5"), RESECT, ["detections.csv", "line 5", "frame"]),
    ("det-frame-negative", _cell("detections.csv", 0, "frame", "-1"), RESECT, ["detections.csv", "line 2", "frame"]),
    ("det-frame-1e20", _cell("detections.csv", 3, "frame", "100000000000000000000"), RESECT,
     ["detections.csv", "frame"]),
    ("det-frame-order", _csv("detections.csv", lambda df: df.iloc[::-1]), RESECT, ["detections.csv", "frame"]),
    ("det-time-text", _cell("detections.csv", 3, "time_s", "noon"), RESECT, ["detections.csv", "line 5", "time_s"]),
    ("det-two-times", _cell("detections.csv", 3, "time_s", "0.5"), RESECT, ["detections.csv", "line 5", "time_s"]),
    ("det-time-ms", _csv("detections.csv", lambda df: df.assign(time_s=df["time_s"].astype(float) * 1000)), RESECT,
     ["detections.csv", "time_s", "milliseconds"]),
    ("frames-time-ms", lambda f: (f / "frames.csv").write_text("frame,time_s\n0,0\n1,33.3\n2,66.7\n"), RESECT,
     ["frames.csv", "time_s", "milliseconds"]),
    ("frames-dup-row", lambda f: (f / "frames.csv").write_text("frame,time_s\n0,0\n0,0\n"), RESECT,
     ["frames.csv", "line 3", "twice"]),
    ("det-camera-unknown", _cell("detections.csv", 3, "camera", "cam9"), RESECT, ["detections.csv", "line 5", "camera"]),
    ("det-camera-empty", _cell("detections.csv", 3, "camera", ""), RESECT, ["detections.csv", "line 5", "camera"]),
    ("det-led-unknown", _cell("detections.csv", 3, "led_id", "L999"), RESECT, ["detections.csv", "line 5", "led_id"]),
    ("det-dup-row", _csv("detections.csv", lambda df: pd.concat([df.iloc[:4], df.iloc[3:]], ignore_index=True)), RESECT,
     ["detections.csv", "line 6"]),
    ("det-no-column", _csv("detections.csv", lambda df: df.drop(columns=["v_px"])), RESECT, ["detections.csv", "v_px"]),
    ("det-empty-file", lambda f: (f / "detections.csv").write_text(""), RESECT, ["detections.csv"]),
    ("det-binary", lambda f: (f / "detections.csv").write_bytes(b"\xff\xfe\x00\x81\x00"), RESECT, ["detections.csv"]),
    ("det-ragged", _text("detections.csv", "0,0.0000,cam0,2039.9564,1732.4616,L049",
                         "0,0.0000,cam0,2039.9564,1732.4616,L049,extra,more"), RESECT, ["detections.csv"]),
    ("det-header-only", _csv("detections.csv", lambda df: df.iloc[:0]), RESECT, ["detections.csv", "no rows"]),
    ("det-header-only-track", _csv("detections.csv", lambda df: df.iloc[:0]), ["track", S],
     ["detections.csv", "no rows"]),
    ("det-empty-file-track", lambda f: (f / "detections.csv").write_text(""), ["track", S], ["detections.csv"]),
    ("det-symlink-loop", lambda f: ((f / "detections.csv").unlink(), (f / "detections.csv").symlink_to(
        f / "detections.csv")), RESECT, ["detections.csv", "symbolic link"]),
    ("image-half-size", lambda f: _halve(f / "images" / "cam0" / "000000.png"), ["resect", S, "--source", "images"],
     ["000000.png", "1224 x 1024 px", "2448 x 2048 px", "image_size"]),
    ("no-detections-no-images", lambda f: ((f / "detections.csv").unlink(), shutil.rmtree(f / "images")), RESECT,
     ["neither a detections file nor images"]),
]


def _hashes(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _run(args, cwd):
    """What ``python -m rigval ARGS`` would print and return, run in this process from ``cwd``."""
    return run_cli(*args, cwd=cwd)


def _check_refused(r, words, before, after, out_dir):
    assert r.returncode == 2, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    assert len(r.stderr) < 5000, f"{len(r.stderr)} characters on stderr"      # no input echoed whole
    for w in words:
        assert w in r.stderr, (w, r.stderr)
    assert before == after, "an input file was changed"
    assert not any(out_dir.iterdir()), f"something was written: {list(out_dir.iterdir())}"


@pytest.mark.slow
@pytest.mark.parametrize("case,edit,command,words", SESSION_CASES, ids=[c[0] for c in SESSION_CASES])
def test_bad_session_input_is_refused_by_name(tmp_path, case, edit, command, words):
    folder = tmp_path / "session"
    shutil.copytree(sample_session_dir(), folder)
    edit(folder)
    before = _hashes(folder)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    args = [str(folder) if a == S else a for a in command] + ["--out", out_dir / "poses.csv"]
    r = _run(args, out_dir)
    _check_refused(r, words, before, _hashes(folder), out_dir)


def _shipped(name, change, out_name):
    """A copy of a shipped protocol or plan file, edited."""
    def make(tmp):
        d = yaml.safe_load((protocol_dir() / f"{name}.yaml").read_text())
        change(d)
        p = tmp / out_name
        p.write_text(yaml.safe_dump(d, sort_keys=False))
        return p
    return make


def _proto(name, change):
    return _shipped(name, change, f"edited_{name}.yaml")


def _set(section, key, value):
    def change(d):
        if section is None:
            d[key] = value
        else:
            d.setdefault(section, {})[key] = value
    return change


def _pop(section, key):
    return lambda d: d[section].pop(key)


def _scen(part, key, value):
    return lambda d: d.setdefault("scenario", {}).setdefault(part, {}).__setitem__(key, value)


def _write(path, text):
    path.write_text(text)
    return path


FILE_CASES = [
    ("proto-unknown-key", _proto("distance", _set(None, "limitz", {})), ["limitz"]),
    ("proto-param-typo", _proto("distance", _set("parameters", "fit_evry", 2)), ["parameters.fit_evry"]),
    ("proto-param-type", _proto("distance", _set("parameters", "n_lengths", "nine")), ["parameters.n_lengths"]),
    ("proto-param-bool", _proto("distance", _set("parameters", "n_lengths", True)), ["parameters.n_lengths"]),
    ("proto-fit-every-0", _proto("distance", _set("parameters", "fit_every", 0)), ["parameters.fit_every", ">= 1"]),
    ("proto-confidence-2", _proto("distance", _set("parameters", "confidence", 2.0)), ["parameters.confidence"]),
    ("proto-frames-1", _proto("distance", _set("parameters", "frames_per_station", 1)),
     ["parameters.frames_per_station"]),
    ("proto-sigma-negative", _proto("static_repeatability", _set("parameters", "sigma_px", -1.0)),
     ["parameters.sigma_px"]),
    ("proto-limit-negative", _proto("distance", _set("limits", "mpe_a_mm", -0.1)), ["limits.mpe_a_mm"]),
    ("proto-mpe-k-0", _proto("distance", _set("limits", "mpe_k", 0)), ["limits.mpe_k"]),
    ("proto-limit-text", _proto("distance", _set("limits", "scale_ppm", "abc")), ["limits.scale_ppm"]),
    ("proto-limit-missing", _proto("distance", _pop("limits", "scale_ppm")), ["limits.scale_ppm"]),
    ("proto-limit-unknown", _proto("distance", _set("limits", "mpe_c", 1.0)), ["limits.mpe_c"]),
    ("proto-std-limit-0", _proto("static_repeatability", _set("limits", "rig_std_x_mm", 0.0)),
     ["limits.rig_std_x_mm"]),
    ("proto-version-true", _proto("distance", _set(None, "format_version", True)), ["format_version"]),
    ("proto-version-2", _proto("distance", _set(None, "format_version", 2)), ["format_version"]),
    ("proto-rule", _proto("distance", _set(None, "decision_rule", "lenient")), ["decision_rule"]),
    ("proto-name", _proto("distance", _set(None, "protocol", "distanse")), ["protocol"]),
    ("proto-no-version", _proto("distance", lambda d: d.pop("version")), ["version"]),
    ("proto-scenario-key", _proto("distance", _set("scenario", "scnee", {})), ["scenario.scnee"]),
    ("proto-capture-key", _proto("distance", _scen("capture", "pixel_sigma", 0.3)), ["scenario.capture", "pixel_sigma"]),
    ("proto-scene-key", _proto("static_repeatability", _scen("scene", "n_camera", 4)), ["scenario.scene", "n_camera"]),
    ("proto-capture-text", _proto("distance", lambda d: d["scenario"].__setitem__("capture", "noisy")),
     ["scenario.capture"]),
    ("proto-motion-model", _proto("dynamic", _set("parameters", "motion_model", "fast")), ["parameters.motion_model"]),
    ("proto-reference", _proto("dynamic", _set("parameters", "reference", "gps")), ["parameters.reference"]),
    ("proto-ratio-2", _proto("operating_speed", _set("parameters", "ratio", 2.0)), ["parameters.ratio"]),
    ("proto-speeds-empty", _proto("operating_speed", _set("parameters", "angular_velocities_deg_s", [])),
     ["parameters.angular_velocities_deg_s"]),
    ("proto-speeds-negative", _proto("operating_speed", _set("parameters", "angular_velocities_deg_s", [-5.0])),
     ["parameters.angular_velocities_deg_s"]),
    ("proto-trials-1", _proto("error_simulation", _set("parameters", "trials", 1)), ["parameters.trials"]),
    ("proto-parameters-text", _proto("distance", lambda d: d.__setitem__("parameters", "fast")), ["parameters"]),
    ("proto-scenario-list", _proto("distance", lambda d: d.__setitem__("scenario", [1])), ["scenario"]),
    ("proto-limits-list", _proto("distance", lambda d: d.__setitem__("limits", [0.1])), ["limits"]),
    ("proto-n-frames-text", _proto("static_repeatability", _scen("capture", "n_frames", "abc")),
     ["scenario.capture.n_frames", "whole number"]),
    ("proto-n-cameras-0", _proto("static_repeatability", _scen("scene", "n_cameras", 0)),
     ["scenario.scene.n_cameras", ">= 1"]),
    ("proto-limit-1e300", _proto("static_repeatability", _set("limits", "rig_std_x_mm", 1e300)),
     ["limits.rig_std_x_mm", "plausible"]),
    ("proto-srp-sigma-negative", _proto("static_relative_pose", _set("parameters", "sigma_px", -1.0)),
     ["parameters.sigma_px", "> 0"]),
    ("proto-param-did-you-mean", _proto("distance", _set("parameters", "fit_evry", 2)), ["Did you mean 'fit_every'"]),
    ("proto-rule-did-you-mean", _proto("distance", _set(None, "decision_rule", "guardded")),
     ["decision_rule", "Did you mean 'guarded'"]),
    ("proto-n-frames-1", _proto("static_repeatability", _scen("capture", "n_frames", 1)),
     ["1 of 1 frames", "at least 2"]),
    ("proto-sigma-too-small", _proto("static_repeatability", _set("parameters", "sigma_px", 1e-4)),
     ["parameters.sigma_px", "inconsistent"]),
    ("proto-alias-bomb", lambda tmp: _write(tmp / "bomb.yaml", (protocol_dir() / "distance.yaml").read_text().replace(
        "description: >", "a: &a [x, x, x, x, x, x, x, x, x, x]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a, *a]\n"
        "c: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b, *b]\nd: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c, *c]\n"
        "e: &e [*d, *d, *d, *d, *d, *d, *d, *d, *d, *d]\nf: &f [*e, *e, *e, *e, *e, *e, *e, *e, *e, *e]\n"
        "g: &g [*f, *f, *f, *f, *f, *f, *f, *f, *f, *f]\ndescription: >", 1)), ["aliases expand"]),
    ("proto-not-yaml", lambda tmp: _write(tmp / "bad.yaml", "protocol: [: :\n"), ["bad.yaml"]),
    ("proto-list", lambda tmp: _write(tmp / "list.yaml", "- a\n"), ["list.yaml"]),
]


def _refused_file(tmp_path, make, command, words):
    """Make a bad file in ``src/``, run ``command(path, out_dir)``, and check the refusal."""
    src = tmp_path / "src"
    src.mkdir()
    path = make(src)
    before = _hashes(src)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    r = _run(command(path, out_dir), out_dir)
    _check_refused(r, [path.name, *words], before, _hashes(src), out_dir)


@pytest.mark.slow
@pytest.mark.parametrize("case,make,words", FILE_CASES, ids=[c[0] for c in FILE_CASES])
def test_bad_protocol_file_is_refused_by_name(tmp_path, case, make, words):
    _refused_file(tmp_path, make, lambda path, out: ["run", path, "--out", out / "result"], words)


def _plan(change):
    return _shipped("acceptance_plan", change, "plan.yaml")


PLAN_CASES = [
    ("plan-twice", _plan(lambda d: d.__setitem__("protocols", ["distance", "static_repeatability", "distance"])),
     ["protocols[2]", "twice"]),
    ("plan-version-2", _plan(lambda d: d.__setitem__("format_version", 2)), ["format_version"]),
    ("plan-version-true", _plan(lambda d: d.__setitem__("format_version", True)), ["format_version"]),
    ("plan-unknown-protocol", _plan(lambda d: d["protocols"].append("speed")), ["protocols[5]"]),
    ("plan-unknown-key", _plan(lambda d: d.__setitem__("labratory", {})), ["labratory"]),
    ("plan-protocols-text", _plan(lambda d: d.__setitem__("protocols", "all")), ["protocols"]),
    ("plan-lab-text", _plan(lambda d: d.__setitem__("laboratory", "ACME")), ["laboratory"]),
]


@pytest.mark.slow
@pytest.mark.parametrize("case,make,words", PLAN_CASES, ids=[c[0] for c in PLAN_CASES])
def test_bad_plan_is_refused_before_any_work(tmp_path, case, make, words):
    _refused_file(tmp_path, make, lambda path, out: ["acceptance", "--plan", path, "--out", out / "acc",
                                                     "--history", out / "h.sqlite"], words)


ARG_CASES = [
    ("simulate-rate-0", ["simulate", "OUT/s", "--rate", "0"], ["--rate"]),
    ("simulate-rate-negative", ["simulate", "OUT/s", "--rate", "-30"], ["--rate"]),
    ("simulate-frames-0", ["simulate", "OUT/s", "--frames", "0"], ["--frames"]),
    ("simulate-spurious-negative", ["simulate", "OUT/s", "--spurious", "-1"], ["--spurious"]),
    ("simulate-render-negative", ["simulate", "OUT/s", "--render", "-1"], ["--render"]),
    ("resect-sigma-negative", ["resect", S, "--sigma-px", "-1"], ["--sigma-px"]),
    ("resect-sigma-zero", ["resect", S, "--sigma-px", "0"], ["--sigma-px"]),
    ("resect-camera-unknown", ["resect", S, "--camera", "cam9"], ["--camera", "cam9"]),
    ("track-ratio-negative", ["track", S, "--ratio", "-1"], ["--ratio"]),
    ("track-ratio-2", ["track", S, "--ratio", "2"], ["--ratio"]),
    ("track-sigma-nan", ["track", S, "--sigma-px", "nan"], ["--sigma-px"]),
    ("session-missing", ["resect", "OUT/none"], ["none"]),
    ("session-is-file", ["resect", "OUT/file.txt"], ["file.txt"]),
    ("run-unknown-protocol", ["run", "speed_test"], ["speed_test"]),
    ("run-session-missing", ["run", "static_repeatability", "--session", "OUT/none"], ["none"]),
    ("report-not-acceptance", ["report", "OUT"], ["acceptance.json"]),
]


@pytest.mark.slow
@pytest.mark.parametrize("case,command,words", ARG_CASES, ids=[c[0] for c in ARG_CASES])
def test_bad_arguments_are_refused_by_name(tmp_path, case, command, words):
    folder = tmp_path / "session"
    shutil.copytree(sample_session_dir(), folder)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "file.txt").write_text("x")
    before = _hashes(folder)
    args = [str(folder) if a == S else a.replace("OUT", str(out_dir)) for a in command]
    r = _run(args, out_dir)
    assert r.returncode == 2, (r.returncode, r.stdout[-1500:], r.stderr[-2500:])
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    for w in words:
        assert w in r.stderr, (w, r.stderr)
    assert _hashes(folder) == before
    assert sorted(p.name for p in out_dir.iterdir()) == ["file.txt"], list(out_dir.iterdir())


OUTPUT_CASES = [
    ("out-under-a-file", ["resect", S, "--out", "OUT/file.txt/poses.csv"], ["file.txt"]),
    ("out-name-too-long", ["resect", S, "--out", "OUT/" + "p" * 300 + ".csv"], ["cannot write"]),
    ("run-out-under-a-file", ["run", "static_repeatability", "--session", S, "--out", "OUT/file.txt/r"], ["file.txt"]),
    ("simulate-out-exists", ["simulate", "OUT/file.txt"], ["file.txt", "--force"]),
]


@pytest.mark.slow
@pytest.mark.parametrize("case,command,words", OUTPUT_CASES, ids=[c[0] for c in OUTPUT_CASES])
def test_an_output_that_cannot_be_written_is_an_input_error(tmp_path, case, command, words):
    test_bad_arguments_are_refused_by_name(tmp_path, case, command, words)


VALID_CASES = [
    ("det-two-trailing-blank-lines", lambda f: (f / "detections.csv").write_text(
        (f / "detections.csv").read_text() + "\n\n"), RESECT),
    ("rig-T-4-decimals", _yaml("rig.yaml", lambda d: d["cameras"][0].__setitem__(
        "T_rig_cam", [[round(x, 4) for x in row] for row in d["cameras"][0]["T_rig_cam"]])), RESECT),
    ("out-name-249-characters", lambda f: None, ["resect", S, "--out", "OUT/" + "p" * 245 + ".csv"]),
]


@pytest.mark.parametrize("case,edit,command", VALID_CASES, ids=[c[0] for c in VALID_CASES])
def test_valid_input_that_looks_odd_is_read(tmp_path, case, edit, command):
    """What people write and editors leave is read, not refused: trailing blank lines, a rotation written with
    4 decimals (re-orthonormalised, and recorded), an output name of 249 characters."""
    folder = tmp_path / "session"
    shutil.copytree(sample_session_dir(), folder)
    edit(folder)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    args = [str(folder) if a == S else a.replace("OUT", str(out_dir)) for a in command]
    if "--out" not in args:
        args += ["--out", str(out_dir / "poses.csv")]
    r = _run(args, out_dir)
    assert r.returncode == 0, (r.returncode, r.stderr[-2000:])
    assert len(list(out_dir.iterdir())) == 1


def test_a_rotation_written_with_4_decimals_is_made_orthonormal_and_recorded(tmp_path):
    """docs/formats.md's own T_rig_cam example (4 decimals, |R'R - I| about 3e-5) is read: the nearest rotation
    (SVD), within 1e-9 of orthonormal, off the written matrix by no more than the rounding, and the rig's
    metadata records how far it was; 1e-3 off is refused."""
    import numpy as np
    from rigval.io.errors import InputError
    from rigval.io.rig_file import read_rig
    folder = tmp_path / "s"
    shutil.copytree(sample_session_dir(), folder)
    written = [[0.0, -0.4226, 0.9063, 120.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.9063, 0.4226, 0.0], [0.0, 0.0, 0.0, 1.0]]
    _yaml("rig.yaml", lambda d: d["cameras"][0].__setitem__("T_rig_cam", written))(folder)
    rig = read_rig(folder / "rig.yaml")
    R = rig.T_rig_cam[0][:3, :3]
    assert np.abs(R.T @ R - np.eye(3)).max() < 1e-9 and np.abs(R - np.array(written)[:3, :3]).max() < 1e-4
    off = rig.metadata["orthonormalised"]["cameras[0].T_rig_cam"]
    W = np.array(written)[:3, :3]
    assert off == pytest.approx(np.abs(W.T @ W - np.eye(3)).max()) and 1e-5 < off < 1e-4
    written[0][1] = -0.4236
    _yaml("rig.yaml", lambda d: d["cameras"][0].__setitem__("T_rig_cam", written))(folder)
    with pytest.raises(InputError, match="orthonormal within"):
        read_rig(folder / "rig.yaml")


def test_an_input_error_raised_in_a_worker_process_reaches_the_user_whole():
    """Image work runs in worker processes: an InputError raised there crosses back by pickling, with every
    field (it once broke the process pool: exit 4 and a traceback for a user's half-size image)."""
    import pickle
    from concurrent.futures import ProcessPoolExecutor
    from rigval.io.errors import InputError
    with ProcessPoolExecutor(max_workers=1) as pool:
        err = pool.submit(_raise_input_error).exception()
    assert isinstance(err, InputError)
    assert (err.path, err.problem, err.line, err.field, err.expected, err.hint) == \
        ("images/cam0/000000.png", "image is 1224 x 1024 px", 3, "size", "2448 x 2048 px", "halved?")
    assert str(pickle.loads(pickle.dumps(err))) == str(err)


def _raise_input_error():
    from rigval.io.errors import InputError
    raise InputError("images/cam0/000000.png", "image is 1224 x 1024 px", line=3, field="size",
                     expected="2448 x 2048 px", hint="halved?")
