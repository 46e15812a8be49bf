"""Generated from the column declarations (rigval.io.tables.Column): every required column of every CSV
format removed, and every column's cell on one row given a value its declaration refuses (text, nan, inf, a
blank where a value is required, zero or negative where it must be positive, a fraction where it counts).
Each is refused by the format's own reader with an InputError naming the file, the column and the line."""

import shutil

import pandas as pd
import pytest

from rigval.io.errors import InputError
from rigval.io.point_files import (CONTROL_FIELD_COLUMNS, DETECTION_COLUMNS, POSE_COLUMNS, read_control_field,
                                   read_detections, read_poses)
from rigval.io.reference_files import ENCODER_COLUMNS, REFERENCE_POINT_COLUMNS, read_encoder, read_reference_points
from rigval.io.session import FRAME_COLUMNS, read_session
from rigval.resources import sample_session_dir


def _bases(folder):
    """Each format: (its columns, a valid file of it with every column, its reader)."""
    from rigval.io.rig_file import read_rig
    shutil.copytree(sample_session_dir(), folder)
    det = pd.read_csv(folder / "detections.csv", dtype=str, keep_default_na=False)
    det = det.assign(intensity="1500.0", area_px="12.0", sigma_u_px="0.1", sigma_v_px="0.1", flags="0")
    det.to_csv(folder / "detections.csv", index=False)
    field = read_control_field(folder / "control_field.csv")
    rig = read_rig(folder / "rig.yaml")
    cf = pd.read_csv(folder / "control_field.csv", dtype=str, keep_default_na=False).assign(sigma_mm="0.02")
    cf.to_csv(folder / "control_field.csv", index=False)
    pd.DataFrame({"frame": [0, 1, 2], "time_s": [0.0, 0.0333, 0.0667]}).to_csv(folder / "frames.csv", index=False)
    ref = folder / "reference"
    ref.mkdir()
    pd.DataFrame({"station": ["A1", "B1", "A2"], "time_s": [1.0, 2.0, 3.0], "x_mm": [1.0, 900.0, 5.0],
                  "y_mm": [2.0, 3.0, 800.0], "z_mm": [0.5, 0.7, 0.9]}).to_csv(ref / "laser_tracker.csv", index=False)
    pd.DataFrame({"time_s": [0.0, 0.01, 0.02], "angle_deg": [0.0, 0.1, 0.2]}).to_csv(ref / "rotary_encoder.csv",
                                                                                    index=False)
    return {"control_field.csv": (CONTROL_FIELD_COLUMNS, folder / "control_field.csv", read_control_field),
            "detections.csv": (DETECTION_COLUMNS, folder / "detections.csv",
                               lambda p: read_detections(p, rig, field)),
            "frames.csv": (FRAME_COLUMNS, folder / "frames.csv", lambda p: read_session(p.parent)),
            "poses.csv": (POSE_COLUMNS, folder / "ground_truth" / "poses.csv", read_poses),
            "laser_tracker.csv": (REFERENCE_POINT_COLUMNS, ref / "laser_tracker.csv", read_reference_points),
            "rotary_encoder.csv": (ENCODER_COLUMNS, ref / "rotary_encoder.csv", read_encoder)}


def _wrong_cells(c) -> list:
    """Cell values the column declaration ``c`` refuses."""
    if c.kind == "str":
        return [""] if c.required else []
    out = ["abc", "nan", "inf", "1e400"] + ([""] if c.required or c.complete else [])
    out += ["0", "-1"] if c.positive else []
    out += ["0.5"] if c.kind == "int" else []
    return out


FORMATS = {"control_field.csv": CONTROL_FIELD_COLUMNS, "detections.csv": DETECTION_COLUMNS,
           "frames.csv": FRAME_COLUMNS, "poses.csv": POSE_COLUMNS, "laser_tracker.csv": REFERENCE_POINT_COLUMNS,
           "rotary_encoder.csv": ENCODER_COLUMNS}
CASES = [(name, c.name, "removed") for name, cols in FORMATS.items() for c in cols if c.required] + \
    [(name, c.name, v) for name, cols in FORMATS.items() for c in cols for v in _wrong_cells(c)]


def test_every_format_reads_its_valid_file_and_the_cases_cover_every_column(tmp_path):
    bases = _bases(tmp_path / "s")
    for name, (_, path, reader) in bases.items():
        reader(path)
    covered = {(n, col) for n, col, _ in CASES}
    assert covered == {(n, c.name) for n, cols in FORMATS.items() for c in cols
                       if c.required or _wrong_cells(c)}, covered
    assert len(CASES) > 100, len(CASES)


@pytest.mark.parametrize("name, column, value", CASES, ids=[f"{n}-{c}-{v!r}" for n, c, v in CASES])
def test_a_wrong_cell_or_a_missing_column_is_refused_by_file_column_and_line(tmp_path, name, column, value):
    columns, path, reader = _bases(tmp_path / "s")[name]
    df = pd.read_csv(path, dtype=str, keep_default_na=False)
    if value == "removed":
        df = df.drop(columns=[column])
    else:
        df.loc[1, column] = value
    df.to_csv(path, index=False)
    with pytest.raises(InputError) as exc:
        reader(path)
    assert exc.value.path == str(path), (exc.value.path, str(exc.value))
    assert exc.value.field is not None and column in exc.value.field, (exc.value.field, str(exc.value))
    assert exc.value.line == (1 if value == "removed" else 3), (exc.value.line, str(exc.value))
    assert len(str(exc.value)) < 2000


def test_a_column_streamed_in_chunks_follows_the_rows_asked_for(tmp_path):
    """ColumnStream (ground truth streamed beside the detections): any run of increasing rows across chunk
    boundaries gives the file's own values; a row handed out before, or past the end, is refused."""
    import numpy as np
    import pandas as pd
    from rigval.io.tables import ColumnStream
    values = np.array([f"L{i:03d}" if i % 7 else "" for i in range(103)], object)
    pd.DataFrame({"frame": np.arange(103) // 4, "true_led_id": values}).to_csv(tmp_path / "gt.csv", index=False)
    stream = ColumnStream(tmp_path / "gt.csv", "true_led_id", chunksize=10)
    start = 0
    for n in (3, 10, 1, 25, 0, 17, 40, 7):
        index = np.arange(start, start + n)
        assert list(stream.rows(index)) == list(values[index])
        start += n
    with pytest.raises(ValueError):
        stream.rows([start - 8])            # before the last call's first row (7 rows asked last)
    with pytest.raises(InputError) as exc:
        stream.rows([103])
    assert exc.value.path == str(tmp_path / "gt.csv")
