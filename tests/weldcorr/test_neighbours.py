"""NearestIndex answers as scipy's cKDTree does: the same neighbours, distances and misses."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from weldcorr.neighbours import NearestIndex


@pytest.fixture
def clouds():
    rng = np.random.default_rng(7)
    data = rng.uniform(0.0, 0.1, (2000, 3))
    queries = rng.uniform(-0.02, 0.12, (500, 3))  # some far outside the data
    return data, queries


@pytest.mark.parametrize("k", [1, 4, 30])
@pytest.mark.parametrize("bound", [np.inf, 0.006])
def test_same_answers_as_ckdtree(clouds, k, bound):
    data, queries = clouds
    d_ref, i_ref = cKDTree(data).query(queries, k=k, distance_upper_bound=bound)
    d, i = NearestIndex(data).query(queries, k=k, distance_upper_bound=bound)
    assert d.shape == d_ref.shape and i.shape == i_ref.shape
    np.testing.assert_array_equal(i, i_ref)
    np.testing.assert_allclose(d, d_ref, rtol=0, atol=1e-15)
    if np.isfinite(bound):  # the bound left some out: they read inf and len(data)
        missing = ~np.isfinite(d)
        assert missing.any() and (i[missing] == len(data)).all()


def test_fewer_points_than_k_pads_like_ckdtree(clouds):
    data, queries = clouds
    d_ref, i_ref = cKDTree(data[:3]).query(queries, k=5)
    d, i = NearestIndex(data[:3]).query(queries, k=5)
    np.testing.assert_array_equal(i, i_ref)
    np.testing.assert_array_equal(np.isfinite(d), np.isfinite(d_ref))
    assert (i[:, 3:] == 3).all() and not np.isfinite(d[:, 3:]).any()


def test_empty_sets(clouds):
    data, queries = clouds
    d, i = NearestIndex(np.zeros((0, 3))).query(queries[:4])
    assert not np.isfinite(d).any() and (i == 0).all()
    d, i = NearestIndex(data).query(np.zeros((0, 3)), k=3)
    assert d.shape == (0, 3) and i.shape == (0, 3)
    with pytest.raises(ValueError, match="k must be at least 1"):
        NearestIndex(data).query(queries, k=0)


def test_non_finite_queries_have_no_neighbour_and_non_finite_data_is_refused(clouds):
    data, queries = clouds
    q = queries[:5].copy()
    q[1, 0], q[3, 2] = np.nan, np.inf
    d, i = NearestIndex(data).query(q, k=2)
    d_ref, i_ref = cKDTree(data).query(queries[[0, 2, 4]], k=2)
    np.testing.assert_array_equal(i[[0, 2, 4]], i_ref)
    np.testing.assert_allclose(d[[0, 2, 4]], d_ref, rtol=0, atol=1e-15)
    assert not np.isfinite(d[[1, 3]]).any() and (i[[1, 3]] == len(data)).all()
    bad = data.copy()
    bad[7, 1] = np.nan
    with pytest.raises(ValueError, match="must be finite"):
        NearestIndex(bad)


@pytest.mark.parametrize("k", [1, 4])
@pytest.mark.parametrize("bound", [np.inf, 0.006])
def test_all_finite_queries_get_the_same_bits_as_the_padded_path(clouds, k, bound):
    """Every query finite (the fast path) answers bit for bit as the rows of a query that
    also holds a NaN point (the general, padded path)."""
    data, queries = clouds
    index = NearestIndex(data)
    d, i = index.query(queries, k=k, distance_upper_bound=bound)
    mixed = np.vstack([queries, [[np.nan, 0.0, 0.0]]])
    d_ref, i_ref = index.query(mixed, k=k, distance_upper_bound=bound)
    assert d.dtype == d_ref.dtype and i.dtype == i_ref.dtype
    np.testing.assert_array_equal(d, d_ref[:-1])
    np.testing.assert_array_equal(i, i_ref[:-1])
    assert d.tobytes() == d_ref[:-1].tobytes()
