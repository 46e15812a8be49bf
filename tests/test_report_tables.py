"""Result tables as printed: readable headers, the GUM's rounding per row, one notation per column, and
tables split to fit the page. Checked over random tables by property tests."""

import math
import re
from decimal import Decimal

import numpy as np
import pandas as pd
from hypothesis import given, settings
from hypothesis import strategies as st

from rigval.report.tables import PAGE_CHARACTERS, column_label, presented, readable_text

finite = dict(allow_nan=False, allow_infinity=False)


def _places(text: str) -> int:
    return max(-Decimal(text).as_tuple().exponent, 0)


def _significant(text: str) -> int:
    return len(Decimal(text).normalize().as_tuple().digits)


def _cells(part, label):
    j = part["columns"].index(label)
    return [r[j]["text"] for r in part["rows"]]


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.floats(-2e3, 2e3, **finite), st.floats(-5, 5, **finite), st.floats(1e-4, 50, **finite)),
                min_size=1, max_size=12))
def test_each_row_is_printed_at_the_decimal_place_of_its_uncertainty(rows):
    """U (mm) to at most two significant digits, rounded up; the row's lengths and error (mm) at that place, so
    that error = L_rig - L_ref can be recomputed from the printed numbers to within the rounding."""
    df = pd.DataFrame([{"length": i + 1, "L_rig_mm": L + e, "L_ref_mm": L, "error_mm": e, "U_mm": U}
                       for i, (L, e, U) in enumerate(rows)])
    [part] = presented(df, "lengths")
    U_text, rig, ref, err = (_cells(part, c) for c in ("U (mm)", "L rig (mm)", "L ref (mm)", "error (mm)"))
    for k, (L, e, U) in enumerate(rows):
        assert "e" not in U_text[k] and _significant(U_text[k]) <= 2, U_text[k]
        printed = float(U_text[k])
        step = 10.0 ** -_places(U_text[k])
        assert printed >= U * (1 - 1e-12) and printed - U < step * (1 + 1e-9), (U, U_text[k])
        for text, true in ((rig[k], L + e), (ref[k], L), (err[k], e)):
            assert _places(text) == _places(U_text[k]), (text, U_text[k])
            assert abs(float(text) - true) <= 0.5 * step * (1 + 1e-9), (text, true)
        assert abs(float(rig[k]) - float(ref[k]) - float(err[k])) <= 1.5 * step


@settings(max_examples=150, deadline=None)
@given(st.lists(st.floats(-1e9, 1e9, **finite).filter(lambda v: v == 0 or abs(v) > 1e-12), min_size=1, max_size=15))
def test_a_column_without_uncertainty_has_one_notation(values):
    [part] = presented(pd.DataFrame({"name": [f"r{i}" for i in range(len(values))], "value_mm": values}), "t")
    texts = _cells(part, "value (mm)")
    sci = ["e" in t for t in texts]
    assert all(sci) or not any(sci), texts
    if not any(sci):
        assert len({_places(t) for t in texts}) == 1, texts
        nonzero = [abs(v) for v in values if v != 0]
        if nonzero:        # the typical value keeps three significant digits
            typical = float(np.median(nonzero))
            assert 10.0 ** -_places(texts[0]) <= typical / 99.9, (typical, texts)


def test_headers_are_words_with_units_and_wide_tables_split_repeating_their_key_column():
    assert column_label("angular_velocity_deg_s") == "angular velocity (°/s)"
    assert column_label("max_rms_px") == "max RMS (px)" and column_label("u_c_mm") == "u_c (mm)"
    assert readable_text("rig repeatability, std of rx_deg: 0.006 deg, 10 um") == \
        "rig repeatability, std of rx: 0.006 °, 10 µm"
    df = pd.DataFrame({"speed_deg_s": [5.0, 10.0], **{f"quantity_number_{i}_mm": [1.23456, 2.5] for i in range(14)},
                       "std_mm": [0.1, 0.2], "std_low_mm": [0.08, 0.15], "std_high_mm": [0.13, 0.26]})
    parts = presented(df, "wide")
    assert len(parts) >= 2 and all(p["caption"].startswith("wide (part") for p in parts)
    assert all(p["columns"][0] == "speed (°/s)" for p in parts)
    shown = [c for p in parts for c in p["columns"][1:]]
    assert len(shown) == len(set(shown)) == 15 and "std (mm) [95 % interval]" in shown
    for p in parts:
        width = sum(max(len(w) for w in c.split()) + 2 for c in p["columns"])
        assert width <= PAGE_CHARACTERS, p["columns"]
    row = dict(zip(parts[-1]["columns"], (c["text"] for c in parts[-1]["rows"][0])))
    assert re.fullmatch(r"0\.10 \[0\.08, 0\.13\]|0\.100 \[0\.080, 0\.130\]", row["std (mm) [95 % interval]"]), row
    assert math.isclose(float(row["std (mm) [95 % interval]"].split()[0]), 0.1)
