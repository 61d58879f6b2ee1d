"""Point z-buffer: samples hidden behind nearer surfaces, or facing away, are dropped."""

from __future__ import annotations

import numpy as np

from weldcorr.registration.visibility import facing_mask, visible_mask


def _plate(z: float, half: float, n: int, rng) -> np.ndarray:
    return np.column_stack([rng.uniform(-half, half, (n, 2)), np.full(n, z)])


def test_lower_plate_under_upper_plate_is_hidden():
    rng = np.random.default_rng(0)
    upper = _plate(0.10, 0.05, 3000, rng)
    lower = _plate(0.0, 0.15, 6000, rng)
    pts = np.vstack([upper, lower])
    normals = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    mask = visible_mask(pts, normals, np.array([0.0, 0.0, 1.0]))
    assert mask[: len(upper)].all()
    low = mask[len(upper):]
    under = np.all(np.abs(lower[:, :2]) < 0.04, axis=1)  # well inside the upper plate's shadow
    outside = np.any(np.abs(lower[:, :2]) > 0.07, axis=1)
    assert not low[under].any()
    assert low[outside].mean() > 0.99


def test_points_facing_away_are_not_visible():
    pts = np.zeros((4, 3))
    normals = np.array([[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0], [0.0, 0.6, 0.8]])
    mask = facing_mask(pts, normals, np.array([0.0, 0.0, 1.0]), max_incidence_deg=75.0)
    assert mask.tolist() == [True, False, False, True]
