"""The small rigid-motion helpers agree with numpy's general versions."""

import numpy as np

from weldcorr.registration.geometry import cross_rows, rotation_onto_z, row_norms, skew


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


def test_rotation_onto_z_turns_any_direction_onto_z() -> None:
    rng = np.random.default_rng(5)
    ups = [*rng.normal(size=(20, 3)), (0, 0, 2.0), (0, 0, -1.0), (1e-14, 0, -1.0), (0, 1, 0)]
    for up in ups:
        R = rotation_onto_z(up)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) > 0.999999
        np.testing.assert_allclose(R @ (np.asarray(up) / np.linalg.norm(up)), [0, 0, 1],
                                   atol=1e-12)
    assert np.array_equal(rotation_onto_z((0, 0, 0.5)), np.eye(3))  # z: exactly none
