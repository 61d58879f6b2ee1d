"""weldcorr.unit_hint: a model read in the wrong unit, told from the scene (synthetic boxes)."""

from __future__ import annotations

import numpy as np

from weldcorr.unit_hint import model_unit_hint

RNG = np.random.default_rng(3)


def _box_surface(lo, hi, n: int) -> np.ndarray:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return lo + RNG.uniform(0, 1, (n, 3)) * (hi - lo)


def _scene(part_lo, part_hi) -> np.ndarray:
    """A table 0.4-1.6 m x -0.6-0.6 m at z = 0 with the part on it (base frame, metres)."""
    table = np.c_[RNG.uniform(0.4, 1.6, 40000), RNG.uniform(-0.6, 0.6, 40000),
                  RNG.normal(0, 5e-4, 40000)]
    return np.vstack([table, _box_surface(part_lo, part_hi, 20000)])


def _hint(vertices_m, given, scene):
    return model_unit_hint(vertices_m, given, scene, margin_m=0.15, min_points=100)


def test_a_large_part_in_metres_read_as_millimetres():
    part = _box_surface((0.5, -0.4, 0.0), (1.5, 0.4, 0.3), 500)  # a 1 m frame, metres
    hint = _hint(part * 1e-3, "mm", _scene((0.5, -0.4, 0.0), (1.5, 0.4, 0.3)))
    assert hint is not None and (hint.given, hint.likely) == ("mm", "m")
    assert hint.points_likely > 10 * max(hint.points_given, 1)
    assert "may be in metres, not millimetres" in hint.message()
    assert hint.message().endswith("check --model-units")


def test_a_small_part_in_millimetres_read_as_metres():
    part = _box_surface((0.79, -0.01, 0.0), (0.81, 0.01, 0.02), 500)  # a 20 mm block
    hint = _hint(part * 1e3, "m", _scene((0.79, -0.01, 0.0), (0.81, 0.01, 0.02)))
    assert hint is not None and (hint.given, hint.likely) == ("m", "mm")


def test_centimetres_read_as_millimetres():
    part = _box_surface((0.7, -0.1, 0.0), (0.9, 0.1, 0.1), 500)
    hint = _hint(part * 0.1, "mm", _scene((0.7, -0.1, 0.0), (0.9, 0.1, 0.1)))
    assert hint is not None and hint.likely == "cm"


def test_no_hint_for_the_right_unit_even_when_the_part_is_missing():
    part = _box_surface((0.7, -0.1, 0.0), (0.9, 0.1, 0.1), 500)
    assert _hint(part, "mm", _scene((0.7, -0.1, 0.0), (0.9, 0.1, 0.1))) is None
    table_only = _scene((0.7, -0.1, 0.0), (0.7, -0.1, 0.0))[:40000]
    assert _hint(part, "mm", table_only) is None


def test_no_hint_where_no_other_unit_fits_either():
    part = _box_surface((5.0, 5.0, 0.0), (5.2, 5.2, 0.1), 500)  # somewhere else entirely
    assert _hint(part, "mm", _scene((0.7, -0.1, 0.0), (0.9, 0.1, 0.1))) is None
