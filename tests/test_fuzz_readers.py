"""Property-based fuzzing of the CSV and YAML readers: whatever a file holds, reading it either gives the
data or an InputError naming the file; never another exception, never a value read as something else."""

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rigval.io import InputError
from rigval.io.point_files import read_control_field, read_detections
from rigval.io.rig_file import read_rig
from rigval.io.session import read_session
from rigval.resources import sample_session_dir

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz") / "session"
    shutil.copytree(sample_session_dir(), d)
    return d


def _only_input_errors(read, path):
    try:
        return read(path)
    except InputError as exc:
        assert str(path.name) in str(exc) or str(path) in str(exc)
        return None


@SETTINGS
@given(st.binary(max_size=400))
def test_any_bytes_as_a_csv_or_yaml_file(tmp_path_factory, data):
    d = tmp_path_factory.mktemp("bytes")
    for name, read in (("control_field.csv", read_control_field), ("detections.csv", read_detections),
                       ("rig.yaml", read_rig)):
        p = d / name
        p.write_bytes(data)
        _only_input_errors(read, p)


CELL = st.one_of(st.text(max_size=12), st.floats(allow_nan=True, allow_infinity=True).map(repr),
                 st.integers(min_value=-10**25, max_value=10**25).map(str))


@SETTINGS
@given(row=st.integers(0, 60), column=st.sampled_from(["frame", "time_s", "camera", "u_px", "v_px", "led_id"]),
       text=CELL)
@pytest.mark.slow
def test_one_changed_detection_cell_is_read_as_written_or_refused(sample, tmp_path_factory, row, column, text):
    d = tmp_path_factory.mktemp("cell") / "session"
    shutil.copytree(sample, d)
    df = pd.read_csv(d / "detections.csv", dtype=str, keep_default_na=False)
    df.loc[row, column] = text
    df.to_csv(d / "detections.csv", index=False)
    s = _only_input_errors(lambda p: read_session(p.parent, load_images=False), d / "detections.csv")
    if s is None:
        return
    got = s.detections.iloc[row][column]
    stripped = text.strip()
    if column in ("u_px", "v_px", "time_s"):
        assert float(got) == float(stripped)                       # a number, read as that number
    elif column == "frame":
        assert int(got) == int(stripped)
    elif column == "camera":
        assert got == stripped
    elif stripped:
        assert got == stripped
    else:
        assert pd.isna(got)                                        # an empty label: an unlabelled spot


KEYS = st.text(st.characters(min_codepoint=48, max_codepoint=122), min_size=1, max_size=10)
VALUES = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(), st.text(max_size=8)),
                      lambda kids: st.lists(kids, max_size=4) | st.dictionaries(KEYS, kids, max_size=3), max_leaves=8)


@SETTINGS
@given(target=st.sampled_from(["rig.yaml", "session.yaml"]), key=KEYS, value=VALUES,
       camera=st.integers(0, 3), where=st.sampled_from(["top", "camera"]))
@pytest.mark.slow
def test_an_added_or_changed_yaml_entry_is_used_as_written_or_refused(sample, tmp_path_factory, target, key, value,
                                                                      camera, where):
    d = tmp_path_factory.mktemp("yaml") / "session"
    shutil.copytree(sample, d)
    p = d / target
    data = yaml.safe_load(p.read_text())
    if where == "camera" and target == "rig.yaml":
        data["cameras"][camera][key] = value
    else:
        data[key] = value
    p.write_text(yaml.safe_dump(data))
    s = _only_input_errors(lambda q: read_session(q.parent, load_images=False), p)
    if s is None:
        return
    reference = read_session(sample, load_images=False)
    if target == "rig.yaml":                                       # an accepted rig file changed no camera silently
        for a, b in zip(s.rig.cameras, reference.rig.cameras):
            if where == "camera" and a.name == reference.rig.cameras[camera].name and key in (
                    "name", "image_size", "intrinsics", "distortion", "T_rig_cam"):
                continue
            assert np.array_equal(a.K, b.K) and np.array_equal(a.distortion, b.distortion)


CALIBRATIONS = sorted(p for p in (Path(__file__).resolve().parent / "data" / "calibrations").rglob("*")
                      if p.suffix in (".yaml", ".yml"))
VALUE = st.one_of(st.none(), st.booleans(), st.text(max_size=8), st.floats(allow_nan=True, allow_infinity=True),
                  st.integers(-10**20, 10**20), st.lists(st.floats(-1e3, 1e3), max_size=17), st.just({}))


def _leaves(node, path=()):
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _leaves(v, path + (k,))
    elif isinstance(node, list) and node and isinstance(node[0], (list, dict)):
        for i, v in enumerate(node):
            yield from _leaves(v, path + (i,))
    else:
        yield path


@SETTINGS
@given(which=st.integers(0, len(CALIBRATIONS) - 1), where=st.integers(0, 10**6), value=VALUE, data=st.binary(max_size=200))
@pytest.mark.slow
def test_other_tools_calibrations_with_one_value_changed_are_read_or_refused(tmp_path_factory, which, where, value,
                                                                            data):
    """Each real calibration sample with one value replaced (any type), or as arbitrary bytes: rigval's reader
    gives a rig or an InputError naming the file; never a cv2.error, ValueError or KeyError."""
    from rigval.io.calibrations import read_calibration, rig_from_calibrations
    src = CALIBRATIONS[which]
    text = src.read_text()
    doc = yaml.safe_load((text.split("\n", 1)[1] if text.startswith("%YAML:1.0") else text)
                         .replace("!!opencv-matrix", ""))
    leaves = list(_leaves(doc))
    node = doc
    path = leaves[where % len(leaves)]
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    d = tmp_path_factory.mktemp("calib")
    for name, content in (("changed.yaml", yaml.safe_dump(doc).encode()), ("bytes.yml", data)):
        p = d / name
        p.write_bytes(content)
        _only_input_errors(lambda q: rig_from_calibrations([read_calibration(q)]), p)
