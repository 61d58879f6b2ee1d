"""MLS smoothing: less noise, no bias on planes, spheres and cylinders; edges stay put."""

from __future__ import annotations

import numpy as np
import pytest

from weldcorr.filters.mls import mls_smooth


def _sphere_cap(rng, radius=0.05, n=12000, noise=0.0015):
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = d[d[:, 2] > 0.2]
    return radius * d + rng.normal(scale=noise, size=d.shape), d


@pytest.mark.parametrize("order", [1, 2])
def test_plane_noise_drops_without_bias(order):
    rng = np.random.default_rng(0)
    g = np.stack(np.meshgrid(np.arange(60), np.arange(60)), -1).reshape(-1, 2) * 0.002
    pts = np.column_stack([g, 0.01 + rng.normal(scale=1e-3, size=len(g))])
    out, nrm = mls_smooth(pts, radius_m=0.006, order=order)
    inner = np.all((g > 0.01) & (g < 0.108), axis=1)
    z = out[inner, 2] - 0.01
    assert abs(z.mean()) < 5e-5
    assert z.std() < 0.45e-3
    assert np.median(np.abs(nrm[inner, 2])) > np.cos(np.radians(10))
    # points move mostly along the normal
    shift = np.linalg.norm(out[inner, :2] - pts[inner, :2], axis=1)
    assert np.median(shift) < 1.5e-4 and shift.max() < 1e-3


def test_sphere_quadratic_has_no_radial_bias():
    rng = np.random.default_rng(1)
    pts, d = _sphere_cap(rng)
    out, nrm = mls_smooth(pts, radius_m=0.008, order=2, max_neighbors=30)
    inner = d[:, 2] > 0.4
    r_before = np.linalg.norm(pts[inner], axis=1) - 0.05
    r_after = np.linalg.norm(out[inner], axis=1) - 0.05
    assert abs(r_after.mean()) < 1e-4  # bias well under the 0.3 mm accuracy target
    assert r_after.std() < 0.5 * r_before.std()
    cos = np.abs(np.einsum("ij,ij->i", nrm[inner], d[inner]))
    assert np.median(cos) > np.cos(np.radians(10))


def test_cylinder_quadratic_has_no_radial_bias():
    rng = np.random.default_rng(2)
    n = 9000
    th = rng.uniform(-1.2, 1.2, n)
    x = rng.uniform(-0.05, 0.05, n)
    r = 0.03
    pts = np.column_stack([x, r * np.sin(th), r * np.cos(th)])
    pts += rng.normal(scale=8e-4, size=pts.shape)
    out, _ = mls_smooth(pts, radius_m=0.007, order=2, max_neighbors=30)
    inner = (np.abs(th) < 1.0) & (np.abs(x) < 0.04)
    rad = np.linalg.norm(out[inner, 1:], axis=1) - r
    assert abs(rad.mean()) < 1e-4
    # a plane fit instead of the quadratic would pull the surface inward measurably
    flat, _ = mls_smooth(pts, radius_m=0.007, order=1, max_neighbors=30)
    assert np.linalg.norm(flat[inner, 1:], axis=1).mean() - r < rad.mean()


def test_isolated_points_are_left_alone():
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    out, nrm = mls_smooth(pts, radius_m=0.01)
    np.testing.assert_array_equal(out, pts)
    assert np.isnan(nrm).all()


def test_order_is_checked():
    with pytest.raises(ValueError):
        mls_smooth(np.zeros((5, 3)), order=3)


def test_closed_form_normals_match_eigh():
    from weldcorr.filters.mls import smallest_eigenvectors

    rng = np.random.default_rng(4)
    X = rng.normal(size=(2000, 12, 3)) * [1.0, 2.0, 0.1]
    A = np.einsum("nki,nkj->nij", X, X)
    _, vecs = np.linalg.eigh(A)
    got = smallest_eigenvectors(A)
    cos = np.abs(np.einsum("ni,ni->n", got, vecs[:, :, 0]))
    assert cos.min() > 1 - 1e-9
    flat = np.zeros((3, 3, 3))
    flat[:, 0, 0] = flat[:, 1, 1] = 1.0  # a perfect plane: normal along z
    np.testing.assert_allclose(np.abs(smallest_eigenvectors(flat)[:, 2]), 1.0)
