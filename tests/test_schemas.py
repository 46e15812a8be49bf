"""Generated from the declarations themselves: every key of every shipped protocol file removed (where it is
required), given a value of the wrong type, or one out of its range. Each mutation is refused with an
InputError naming the file and the key (never a traceback, never accepted); each unmutated file loads."""

import copy
import math

import pytest

from rigval.io.errors import InputError
from rigval.io.rig_file import load_yaml
from rigval.io.schema import MAX_MAGNITUDE, Field
from rigval.protocols import find_protocol_file, registry
from rigval.protocols.spec import FILE_FIELDS, validate_spec

NOT_A_NUMBER = ("abc", True, [1.0], float("nan"), float("inf"))


def _wrong_values(f: Field) -> list:
    """Values of the wrong type, and out of range, for the field ``f``."""
    if f.kind == "any":
        return []
    if f.kind == "name":
        out = [[1], {"a": 1}, True, "  "]
    elif f.kind in ("int", "float"):
        out = list(NOT_A_NUMBER) + ([0.5] if f.kind == "int" else []) + [10 * MAX_MAGNITUDE]
        if f.lo is not None:
            out.append(f.lo if f.lo_open else f.lo - (1 if f.kind == "int" else 1e-3 * max(1.0, abs(f.lo))))
        if f.hi is not None:
            out.append(f.hi + (1 if f.kind == "int" else 1e-3 * max(1.0, abs(f.hi))))
        if f.choices:
            out.append(max(f.choices) + 1)
    elif f.kind == "list_of_float":
        out = ["abc", [], ["a"], [float("nan")]]
        if f.length:
            out.append([1.0] * (f.length + 1))
        if f.lo is not None:
            out.append([f.lo - 1.0] * max(1, f.length))
    elif f.kind == "str":
        out = [7, ["a"]] + (["no-such-choice"] if f.choices else [])
    elif f.kind == "bool":
        out = ["yes", 1]
    elif f.kind == "mapping":
        out = ["text", [1, 2]]
    else:
        out = [7]
    return out + ([] if f.nullable else [None])


def _cases():
    out = []
    for name, proto in sorted(registry().items()):
        path = proto.protocol_file or find_protocol_file(name)
        schema = proto.schema
        sections = [("", FILE_FIELDS), ("parameters.", schema.parameter_fields()), ("limits.", schema.limit_fields())]
        from rigval.simulate.capture import CaptureConfig
        from rigval.simulate.render import RenderConfig
        from rigval.simulate.scene import SceneConfig
        for part, cls in (("scene", SceneConfig), ("capture", CaptureConfig), ("render", RenderConfig)):
            if part in schema.scenario_keys:
                sections.append((f"scenario.{part}.", cls.schema()))
        for where, fields in sections:
            for key, f in fields.items():
                if f.required:
                    out.append((name, path, where, key, "removed"))
                for i, value in enumerate(_wrong_values(f)):
                    out.append((name, path, where, key, value))
    return out


CASES = _cases()


def _set(data: dict, where: str, key: str, value):
    d = data
    for part in [p for p in where.split(".") if p]:
        if not isinstance(d.get(part), dict):
            d[part] = {}
        d = d[part]
    if isinstance(value, str) and value == "removed":
        d.pop(key, None)
    else:
        d[key] = value


def test_every_shipped_protocol_file_loads_as_it_is():
    for name, proto in registry().items():
        path = proto.protocol_file or find_protocol_file(name)
        validate_spec(load_yaml(path), proto.schema, path)


def test_the_generated_cases_cover_every_protocol_and_section():
    protocols = {c[0] for c in CASES}
    assert protocols == set(registry()), protocols
    assert {c[2] for c in CASES} >= {"", "parameters.", "limits.", "scenario.capture."}
    assert len(CASES) > 500, len(CASES)


@pytest.mark.parametrize("name, path, where, key, value", CASES,
                         ids=[f"{c[0]}-{c[2]}{c[3]}-{c[4]!r}"[:90] for c in CASES])
def test_a_wrong_value_of_any_declared_key_is_refused_by_name(name, path, where, key, value):
    data = copy.deepcopy(load_yaml(path))
    _set(data, where, key, value)
    with pytest.raises(InputError) as exc:
        validate_spec(data, registry()[name].schema, path)
    assert exc.value.path == str(path)
    assert exc.value.field is not None and exc.value.field.startswith(f"{where}{key}".rstrip(".")), \
        (exc.value.field, str(exc.value))
    assert len(str(exc.value)) < 2000
    if isinstance(value, float) and not math.isfinite(value):
        assert "finite" in str(exc.value) or "whole number" in str(exc.value), str(exc.value)


# the rig file: every declared key of the file, of a camera, its intrinsics and its sensor, through read_rig
def _field_cases(sections) -> list:
    """``(where, key, value)`` for every declared key of ``sections`` (``(where, fields)`` pairs): removed where
    it is required, and each wrong value of its declaration."""
    out = []
    for where, fields in sections:
        for key, f in fields.items():
            if f.required:
                out.append((where, key, "removed"))
            out += [(where, key, value) for value in _wrong_values(f)]
    return out


def _set_path(data, where: str, key: str, value):
    d = data
    for part in [p for p in where.split(".") if p]:
        d = d[int(part)] if isinstance(d, list) else d[part]
    if isinstance(value, str) and value == "removed":
        d.pop(key, None)
    else:
        d[key] = value


def _full_rig(tmp_path):
    """The sample session's rig file, its first camera given a sensor: (file to write, data, reader)."""
    from rigval.io.rig_file import read_rig
    from rigval.resources import sample_session_dir
    data = load_yaml(sample_session_dir() / "rig.yaml")
    data["cameras"][0]["sensor"] = {"gain_e_per_dn": 0.5, "read_noise_dn": 2.0, "bit_depth": 12, "black_level_dn": 64,
                                    "saturation_dn": 4000}
    return tmp_path / "rig.yaml", data, read_rig


def _full_session(tmp_path):
    """The sample session (detections only), its session.yaml given every structured entry."""
    import shutil
    from rigval.io.session import read_session
    from rigval.resources import sample_session_dir
    folder = tmp_path / "session"
    shutil.copytree(sample_session_dir(), folder, ignore=shutil.ignore_patterns("images", "frames.csv"))
    data = load_yaml(folder / "session.yaml")
    data.update({
        "date": "2026-12-01", "environment": {"temperature_C": 20.1},
        "files": {"rig": "rig.yaml", "detections": "detections.csv"},
        "prior_pose": {"x_mm": 0.0, "y_mm": 0.0, "z_mm": 1500.0, "qx": 0.0, "qy": 0.0, "qz": 0.0, "qw": 1.0,
                       "tolerance_deg": 10.0, "tolerance_mm": 200.0},
        "smr_nest": {"lever_arm_rig_mm": [60.0, -35.0, 140.0], "u_mm": 0.01, "method": "CMM"},
        "probe_mount": {"T_rig_probe": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], "method": "fixture",
                        "u_rotation_deg": 0.001, "u_position_mm": 0.01},
        "instruments": [{"role": "laser tracker", "maker": "Example", "model": "LT-1", "serial": "LT-9",
                         "certificate": "C-1", "due_date": "2027-06-30", "calibration_date": "2026-06-30",
                         "calibrated_by": "Example Lab", "calibration_accreditation": "DAkkS D-K-0000",
                         "traceability": "SI metre", "uncertainty": "see certificate", "file": "reference/x.csv",
                         "ranging_mpe_um": [10.0, 0.3], "transverse_mpe_um": [15.0, 6.0], "certificate_u_mm": 0.005,
                         "u_position_mm": 0.01, "u_rotation_deg": 0.001, "mpe_deg": 0.001}],
        "stations": [{"station": "A1", "first_frame": 0, "last_frame": 0,
                      "prior_pose": {"tolerance_deg": 5.0, "tolerance_mm": 100.0}}],
        "angular_velocity_deg_s": 10.0,
        # an export named with every key a reference may have (those its format does not use are not read)
        "references": {"*": {"file": "tracker.txt", "format": "points", "body": "Probe", "rate_hz": 100.0,
                             "times": "times.txt", "euler": "xyz", "unit": "mm", "columns": ["name", "x", "y", "z"],
                             "delimiter": ";", "header": False, "mapping": {"station": "name"}}}})
    (folder / "tracker.txt").write_text("A1;1000.0;2000.0;1500.0\nA2;1900.0;2000.0;1500.0\n")
    data["images"] = {"bag": "capture", "topics": {"cam0": "/cam0/image_raw"}, "tolerance_s": 0.002}
    _one_image_bag(folder / "capture", "/cam0/image_raw")
    return folder / "session.yaml", data, lambda path: read_session(path.parent, load_images=False)


def _one_image_bag(path, topic, width=4, height=4):
    """A ROS 2 bag of one black mono8 image on ``topic``, written by rosbags (its stamps are read, not its
    pixels: the session is read with its images left in the bag)."""
    import numpy as np
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_HUMBLE)
    T = store.types
    msg = T["sensor_msgs/msg/Image"](header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
        sec=1, nanosec=0), frame_id="cam0"), height=height, width=width, encoding="mono8", is_bigendian=0,
        step=width, data=np.zeros(width * height, np.uint8))
    with Writer(path, version=9) as writer:
        conn = writer.add_connection(topic, "sensor_msgs/msg/Image", typestore=store)
        writer.write(conn, 1_000_000_000, store.serialize_cdr(msg, "sensor_msgs/msg/Image"))


def _full_plan(tmp_path):
    """The shipped acceptance plan with every section filled."""
    from rigval.protocols.acceptance import load_plan
    from rigval.resources import protocol_dir
    data = load_yaml(protocol_dir() / "acceptance_plan.yaml")
    data.update({"laboratory": {"name": "Lab", "address": "1 Road", "accreditation": "none",
                                "expired_instruments": "refuse"},
                 "customer": {"name": "C", "address": "2 Road"}, "sampling": "not applicable",
                 "item": {"description": "rig", "maker": "M", "model": "X", "serial": "S", "received": "2026-12-01",
                          "condition": "new"},
                 "report": {"performed_by": "A", "checked_by": {"name": "B", "function": "reviewer"},
                            "authorised_by": {"name": "C"}}})
    return tmp_path / "plan.yaml", data, lambda path: load_plan(str(path))


def _full_result(tmp_path):
    """A protocol result saved by the suite: a table with a text column, a conforming verdict and a test's."""
    import json
    import pandas as pd
    from rigval.metrology.decision import decide
    from rigval.protocols.result import ProtocolResult
    verdicts = [decide(0.2, 0.05, upper=0.5, criterion="length error", unit="mm"),
                decide(0.01, 0.002, lower=-0.05, upper=0.05, criterion="offset", unit="deg", rule="simple")]
    result = ProtocolResult("distance", "2.0", "Distance", {"name": "distance", "version": "2.0"},
                            {"lengths": pd.DataFrame({"station": ["007", "A1"], "error_mm": [0.1, 0.2]})}, verdicts,
                            {"max_error_mm": 0.2}, {"session": {"session_id": "S"}}, ["a note"])
    folder = result.save(tmp_path / "result")
    return folder / "result.json", json.loads((folder / "result.json").read_text()), \
        lambda path: ProtocolResult.load(path.parent)


def _sections(fmt: str):
    """The declared sections of a file format, as ``(where, fields)`` with list entries at index 0."""
    from rigval.io.rig_file import CAMERA_FIELDS, INTRINSICS_FIELDS, RIG_FIELDS, SENSOR_FIELDS
    from rigval.io.session import SESSION_SECTIONS
    from rigval.protocols.acceptance import PLAN_SECTIONS
    from rigval.protocols.result import RESULT_FIELDS, VERDICT_FIELDS
    if fmt == "result":
        return (("", RESULT_FIELDS), ("verdicts.0.", VERDICT_FIELDS))
    if fmt == "rig":
        return (("", RIG_FIELDS), ("cameras.0.", CAMERA_FIELDS), ("cameras.0.intrinsics.", INTRINSICS_FIELDS),
                ("cameras.0.sensor.", SENSOR_FIELDS))
    return tuple((where.replace("[].", ".0."), fields)
                 for fields, where in {"session": SESSION_SECTIONS, "plan": PLAN_SECTIONS}[fmt])


FILE_FORMATS = {"rig": _full_rig, "session": _full_session, "plan": _full_plan, "result": _full_result}
FORMAT_CASES = [(fmt, *case) for fmt in FILE_FORMATS for case in _field_cases(_sections(fmt))]


def _write(path, data):
    import json
    import yaml
    path.write_text(json.dumps(data) if path.suffix == ".json" else yaml.safe_dump(data, sort_keys=False))


@pytest.mark.parametrize("fmt", FILE_FORMATS)
def test_a_file_with_every_declared_key_loads_and_every_key_has_cases(tmp_path, fmt):
    path, data, reader = FILE_FORMATS[fmt](tmp_path)
    _write(path, data)
    reader(path)
    covered = {(where, key) for f, where, key, _ in FORMAT_CASES if f == fmt}
    declared = {(where, key) for where, fields in _sections(fmt) for key, fld in fields.items()
                if fld.required or _wrong_values(fld)}
    assert covered == declared and len(covered) > 5, declared - covered


@pytest.mark.parametrize("fmt, where, key, value", FORMAT_CASES,
                         ids=[f"{c[0]}-{c[1]}{c[2]}-{c[3]!r}"[:90] for c in FORMAT_CASES])
def test_a_wrong_value_of_any_declared_key_of_a_rig_session_plan_or_result_file_is_refused_by_name(tmp_path, fmt, where,
                                                                                            key, value):
    path, data, reader = FILE_FORMATS[fmt](tmp_path)
    _set_path(data, where, key, value)
    _write(path, data)
    with pytest.raises(InputError) as exc:
        reader(path)
    named = f"{where}{key}".replace(".0.", "[0].")
    assert exc.value.path == str(path) and exc.value.field is not None
    assert exc.value.field.startswith(named) or exc.value.field == "format", (exc.value.field, named, str(exc.value))
    assert len(str(exc.value)) < 2000


def test_a_result_whose_outcome_its_verdicts_contradict_or_whose_table_is_gone_is_refused(tmp_path):
    path, data, reader = _full_result(tmp_path)
    assert reader(path).outcome == data["outcome"] == "conforms"
    data["verdicts"][1]["outcome"] = "does not conform"          # a verdict edited, the overall left
    _write(path, data)
    with pytest.raises(InputError) as exc:
        reader(path)
    assert exc.value.field == "outcome" and "'does not conform'" in str(exc.value)
    data["outcome"] = "does not conform"
    _write(path, data)
    assert reader(path).outcome == "does not conform"
    (path.parent / "lengths.csv").unlink()
    with pytest.raises(InputError) as exc:
        reader(path)
    assert exc.value.path == str(path.parent / "lengths.csv") and "'lengths'" in str(exc.value)
