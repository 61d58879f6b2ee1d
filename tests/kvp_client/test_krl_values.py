"""KRL value text: what we write and what we parse from the controller."""

from __future__ import annotations

import locale
import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kvp_client import values as kv
from kvp_client.errors import ValueFormatError


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (0.0, "0.0"),
        (1.5, "1.5"),
        (-0.75, "-0.75"),
        (12.0, "12.0"),
        (1e-7, "0.0000001"),
        (1e16, "10000000000000000.0"),
        (0.1, "0.1"),
        (-123.456, "-123.456"),
        (3, "3.0"),
    ],
)
def test_format_real_is_plain_decimal(value: float, text: str) -> None:
    assert kv.format_real(value) == text


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e39, True, "1.0"])
def test_format_real_refuses_what_krl_cannot_hold(bad: object) -> None:
    with pytest.raises(ValueFormatError):
        kv.format_real(bad)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("284.994965", 284.994965),
        ("0.0", 0.0),
        ("244.000", 244.0),
        ("2.22039314E-12", 2.22039314e-12),
        ("-90.0000", -90.0),
        (" 5 ", 5.0),
        ("1.5e3", 1500.0),
        (".5", 0.5),
    ],
)
def test_parse_real_accepts_controller_text(text: str, value: float) -> None:
    assert kv.parse_real(text) == value


@pytest.mark.parametrize("bad", ["", "nan", "inf", "1,5", "1.5.2", "E5", "TRUE", "0x10"])
def test_parse_real_refuses_garbage(bad: str) -> None:
    with pytest.raises(ValueFormatError, match="REAL"):
        kv.parse_real(bad)


@pytest.mark.parametrize("bad", ["1E999", "-1e400", "9" * 400])
def test_parse_real_refuses_text_beyond_any_float(bad: str) -> None:
    # float() turns these into +-inf without complaint; KRL has no Inf (regression)
    with pytest.raises(ValueFormatError, match="out of range"):
        kv.parse_real(bad)


@given(st.floats(allow_nan=False, allow_infinity=False, min_value=-3e38, max_value=3e38))
@settings(max_examples=200, deadline=None)
def test_format_real_round_trips_exactly_without_exponent(x: float) -> None:
    text = kv.format_real(x)
    assert "e" not in text.lower() and "." in text
    assert kv.parse_real(text) == x


@given(st.floats(width=32, allow_nan=False, allow_infinity=False))
@settings(max_examples=100, deadline=None)
def test_float32_values_survive_format_and_parse(x: float) -> None:
    back = kv.parse_real(kv.format_real(x))
    assert struct.pack("<f", back) == struct.pack("<f", x)


def test_format_real_ignores_the_locale() -> None:
    for name in ("de_DE.UTF-8", "de_DE.utf8", "fr_FR.UTF-8"):
        try:
            old = locale.setlocale(locale.LC_NUMERIC, name)
        except locale.Error:
            continue
        try:
            assert kv.format_real(1.5) == "1.5"
            assert kv.parse_real("1.5") == 1.5
        finally:
            locale.setlocale(locale.LC_NUMERIC, "C")
        del old
        return
    pytest.skip("no comma-decimal locale installed")


def test_int_and_bool() -> None:
    assert kv.format_int(-42) == "-42"
    assert kv.parse_int(" 100 ") == 100
    with pytest.raises(ValueFormatError):
        kv.format_int(2**31)
    with pytest.raises(ValueFormatError):
        kv.format_int(True)
    with pytest.raises(ValueFormatError):
        kv.parse_int("1.0")
    assert kv.format_bool(True) == "TRUE" and kv.format_bool(False) == "FALSE"
    assert kv.parse_bool("true") is True and kv.parse_bool("FALSE") is False
    with pytest.raises(ValueFormatError):
        kv.parse_bool("1")


def test_strings_and_enums() -> None:
    assert kv.format_string("KR16") == '"KR16"'
    assert kv.parse_string('"KR16"') == "KR16"
    with pytest.raises(ValueFormatError):
        kv.format_string('say "hi"')
    with pytest.raises(ValueFormatError):
        kv.parse_string("KR16")
    assert kv.KrlEnum.parse("#charge_ok") == kv.KrlEnum("CHARGE_OK")
    assert kv.KrlEnum("T1").to_krl() == "#T1"
    with pytest.raises(ValueFormatError):
        kv.KrlEnum.parse("T1")


def test_frame_read_form_from_the_note() -> None:
    f = kv.Frame.parse("{FRAME: X 0.0, Y 0.0, Z 244.000, A -90.0000, B 0.0, C 180.000}")
    assert f == kv.Frame(0.0, 0.0, 244.0, -90.0, 0.0, 180.0)
    assert f.to_krl() == "{X 0.0, Y 0.0, Z 244.0, A -90.0, B 0.0, C 180.0}"
    assert kv.Frame.parse(f.to_krl()) == f
    assert kv.Frame.parse(f.to_read_form()) == f


def test_frame_write_form_has_all_six_components() -> None:
    text = kv.Frame(1.5, -2.0, 0.25).to_krl()
    assert text == "{X 1.5, Y -2.0, Z 0.25, A 0.0, B 0.0, C 0.0}"


@pytest.mark.parametrize(
    "bad",
    [
        "{POS: X 1, Y 2, Z 3, A 0, B 0, C 0}",
        "{X 1, Y 2}",
        "X 1, Y 2",
        "{X 1, Y 2, Z 3, A 0, B 0, C 0, Q 1}",
        "{X a, Y 2, Z 3, A 0, B 0, C 0}",
        "{X 1, X 1, Y 2, Z 3, A 0, B 0, C 0}",
    ],
)
def test_frame_parse_refuses_wrong_type_missing_or_unknown_components(bad: str) -> None:
    with pytest.raises(ValueFormatError):
        kv.Frame.parse(bad)


def test_e6pos_pos_and_e6axis() -> None:
    text = (
        "{E6POS: X 284.994965, Y 0.0, Z 1050.00, A 0.0, B 90.0000, C 0.0, S 2, T 10, "
        "E1 0.0, E2 0.0, E3 0.0, E4 0.0, E5 0.0, E6 0.0}"
    )
    p = kv.E6Pos.parse(text)
    assert (p.x, p.z, p.b, p.s, p.t, p.e6) == (284.994965, 1050.0, 90.0, 2, 10, 0.0)
    assert kv.E6Pos.parse(p.to_read_form()) == p
    pos = kv.Pos.parse("{POS: X 1, Y 2, Z 3, A 4, B 5, C 6}")
    assert pos.s is None and pos.to_krl() == "{X 1.0, Y 2.0, Z 3.0, A 4.0, B 5.0, C 6.0}"
    ax = kv.E6Axis.parse("{E6AXIS: A1 0.0, A2 -90.0, A3 90.0, A4 0.0, A5 0.0, A6 0.0}")
    assert ax.a2 == -90.0 and ax.e1 is None
    with pytest.raises(ValueFormatError):
        kv.Frame(math.nan)


def test_parse_struct_splits_components() -> None:
    assert kv.parse_struct("{FRAME: X 1.0, y 2}") == ("FRAME", {"X": "1.0", "Y": "2"})
    assert kv.parse_struct("{}") == (None, {})
