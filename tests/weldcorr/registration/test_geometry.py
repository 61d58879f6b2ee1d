"""The small rigid-motion helpers agree with numpy's general versions."""

import numpy as np

from weldcorr.registration.geometry import cross_rows, row_norms, skew


def test_cross_rows_matches_numpy() -> None:
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    np.testing.assert_allclose(cross_rows(a, b), np.cross(a, b), rtol=0, atol=1e-15)
    np.testing.assert_allclose(cross_rows(a, b[:1]), np.cross(a, b[:1]), rtol=0, atol=1e-15)


def test_row_norms_match_numpy() -> None:
    v = np.random.default_rng(4).normal(size=(40, 3))
    np.testing.assert_allclose(row_norms(v), np.linalg.norm(v, axis=1), rtol=1e-15)


def test_skew_of_one_vector_and_of_many_agree() -> None:
    v = np.random.default_rng(5).normal(size=(6, 3))
    many = skew(v)
    for k in range(len(v)):
        np.testing.assert_array_equal(skew(v[k]), many[k])
        np.testing.assert_allclose(skew(v[k]) @ v[(k + 1) % 6], np.cross(v[k], v[(k + 1) % 6]),
                                   atol=1e-15)
