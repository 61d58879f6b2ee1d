"""Statistical outlier removal drops isolated points and keeps the surface."""

from __future__ import annotations

import numpy as np

from weldcorr.filters.outliers import remove_statistical_outliers


def test_isolated_points_are_removed():
    rng = np.random.default_rng(0)
    g = np.stack(np.meshgrid(np.arange(40), np.arange(40)), -1).reshape(-1, 2) * 0.002
    plane = np.column_stack([g, rng.normal(scale=2e-4, size=len(g))])
    far = np.array([[0.04, 0.04, 0.05], [0.0, 0.08, -0.04], [0.1, 0.1, 0.1]])
    out = remove_statistical_outliers(np.vstack([plane, far]), nb_neighbors=16, std_ratio=2.0)
    assert not any(np.any(np.all(np.isclose(out, f), axis=1)) for f in far)
    assert len(out) >= 0.97 * len(plane)


def test_tiny_cloud_passes_unchanged():
    pts = np.eye(3)
    np.testing.assert_array_equal(remove_statistical_outliers(pts, 5), pts)
