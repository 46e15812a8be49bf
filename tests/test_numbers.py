"""How results and uncertainties are printed (GUM 7.2.6), checked over random values by a property test."""

import math
from decimal import Decimal

from hypothesis import given, settings
from hypothesis import strategies as st

from rigval.report.numbers import with_uncertainty

finite = dict(allow_nan=False, allow_infinity=False)


def _places(text: str) -> int:
    return -Decimal(text).as_tuple().exponent


def _significant(text: str) -> int:
    return len(Decimal(text).normalize().as_tuple().digits) if Decimal(text) != 0 else 0


@settings(max_examples=400, deadline=None)
@given(st.floats(-1e4, 1e4, **finite), st.floats(1e-7, 1e3, **finite))
def test_uncertainty_has_two_significant_digits_rounded_up_and_the_result_its_decimal_place(value, U):
    v_text, U_text, _ = with_uncertainty(value, U)
    U_printed = float(U_text)
    assert _significant(U_text) <= 2, U_text
    # the last place U is stated to (tens for 120, thousandths for 0.0012)
    step = 10.0 ** (math.floor(math.log10(U_printed)) - 1)
    # rounded up: never less doubt than computed, and by less than one unit of that place
    assert U_printed >= U * (1 - 1e-12) and U_printed - U < step * (1 + 1e-9), (U, U_text)
    # the result at the same decimal place (whole numbers when U is 10 or more), rounded to it
    assert _places(v_text) == max(_places(U_text), 0), (v_text, U_text)
    assert abs(float(v_text) - value) <= 0.5 * step * (1 + 1e-9) + 1e-12, (value, v_text)


@settings(max_examples=200, deadline=None)
@given(st.floats(-10, 10, **finite), st.floats(1e-5, 10, **finite), st.floats(1e-5, 10, **finite))
def test_an_asymmetric_interval_is_printed_at_one_decimal_place_with_both_sides_rounded_up(value, U, U_low):
    v_text, U_text, low_text = with_uncertainty(value, U, U_low)
    assert _places(U_text) == _places(low_text) == _places(v_text) or _places(U_text) <= 0
    assert float(U_text) >= U * (1 - 1e-12) and float(low_text) >= U_low * (1 - 1e-12)
    assert max(_significant(U_text), _significant(low_text)) <= 2


def test_examples_from_the_report():
    assert with_uncertainty(0.04973, 0.0006925)[:2] == ("0.04973", "0.00070")
    assert with_uncertainty(1.23456, 0.0995)[:2] == ("1.23", "0.10")      # the carry to 0.10, not 0.100
    assert with_uncertainty(123.456, 12.34)[:2] == ("123", "13")
