"""Voxel down-sampling: one mean point per occupied voxel."""

from __future__ import annotations

import numpy as np

from weldcorr.filters.voxel import voxel_downsample


def test_points_in_one_voxel_become_their_mean():
    rng = np.random.default_rng(0)
    a = rng.uniform(0.0001, 0.0019, (20, 3))
    b = rng.uniform(0.0101, 0.0119, (10, 3))
    out = voxel_downsample(np.vstack([a, b]), 0.002)
    assert len(out) <= 4 and len(out) >= 2
    assert np.min(np.linalg.norm(out - a.mean(axis=0), axis=1)) < 0.001
    dense = rng.uniform(0, 0.1, (20000, 3))
    thin = voxel_downsample(dense, 0.01)
    assert 900 <= len(thin) <= 1000


def test_zero_voxel_is_identity():
    pts = np.arange(12.0).reshape(4, 3)
    np.testing.assert_array_equal(voxel_downsample(pts, 0.0), pts)
