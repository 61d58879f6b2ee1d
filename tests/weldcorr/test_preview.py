"""weldcorr.preview.render_preview: a real PNG of scene and model before/after correction."""

from __future__ import annotations

import io

import numpy as np
import pytest
from matplotlib.image import imread

from weldcorr.preview import render_preview


def _clouds(shift_m: float = 0.02):
    rng = np.random.default_rng(0)
    model = np.c_[rng.uniform(0.7, 0.9, 2000), rng.uniform(-0.05, 0.05, 2000),
                  rng.uniform(0.0, 0.05, 2000)]
    table = np.c_[rng.uniform(0.4, 1.2, 20000), rng.uniform(-0.4, 0.4, 20000),
                  rng.normal(0, 0.001, 20000)]
    true = model + [shift_m, 0.0, 0.0]
    scene = np.vstack([table, true])
    return scene, model, true


def _png(data: bytes) -> np.ndarray:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return imread(io.BytesIO(data), format="png")


def test_png_with_two_views_and_text(tmp_path):
    scene, nominal, corrected = _clouds()
    path = tmp_path / "p.png"
    data = render_preview(scene, nominal, corrected, ["x 20.0 mm", "accepted"], path=path)
    assert path.read_bytes() == data
    img = _png(data)
    assert img.shape[0] > 400 and img.shape[1] > 600
    # red (before) appears in the left column, green (after) in the right one
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    red = r - np.maximum(g, b) > 0.2
    green = g - np.maximum(r, b) > 0.15
    half = img.shape[1] // 2
    assert red[:, :half].sum() > 100 and red[:, half:].sum() < 0.1 * red[:, :half].sum()
    assert green[:, half:].sum() > 100 and green[:, :half].sum() < 0.1 * green[:, half:].sum()


def test_lines_and_correction_change_the_picture():
    scene, nominal, corrected = _clouds()
    a = _png(render_preview(scene, nominal, corrected, ["fitness 0.99"]))
    b = _png(render_preview(scene, nominal, corrected, ["fitness 0.10 REJECTED"]))
    c = _png(render_preview(scene, nominal, nominal + [0.05, 0, 0], ["fitness 0.99"]))
    assert not np.array_equal(a, b) and not np.array_equal(a, c)


def test_tolerates_nan_and_empty_clouds():
    scene, nominal, corrected = _clouds()
    scene[::7] = np.nan
    assert _png(render_preview(scene, nominal, corrected, [])).size
    assert _png(render_preview(np.empty((0, 3)), nominal, corrected, ["no scene"])).size
    assert _png(render_preview(scene, np.empty((0, 3)), np.empty((0, 3)), ["no model"])).size


def test_rejects_bad_shapes():
    scene, nominal, corrected = _clouds()
    with pytest.raises(ValueError, match="model_nominal_pts"):
        render_preview(scene, nominal[:, :2], corrected, [])


def test_a_table_that_is_not_level_is_drawn_as_a_level_one():
    """The same clouds in a base frame turned 90 degrees (a robot on a wall): told the table's
    normal, the preview draws the picture of the level case; without it, another one."""
    from weldcorr.registration.geometry import rotation_from_vector

    scene, nominal, corrected = _clouds()
    level = _png(render_preview(scene, nominal, corrected, ["x 20.0 mm"]))
    W = rotation_from_vector(np.radians(90.0) * np.array([1.0, 0.0, 0.0]))
    turned = [c @ W.T for c in (scene, nominal, corrected)]
    told = _png(render_preview(*turned, ["x 20.0 mm"], up=W[:, 2]))
    blind = _png(render_preview(*turned, ["x 20.0 mm"]))
    def rows_apart(a: np.ndarray, b: np.ndarray) -> int:
        return int((~np.isclose(a, b, atol=1e-3).all(axis=-1)).any(axis=1).sum())

    # only the two lines of axis names under the panels differ ("table x" for "x": 9 px each)
    assert rows_apart(level, told) <= 20, rows_apart(level, told)
    assert rows_apart(level, blind) > 100
