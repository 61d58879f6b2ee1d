"""The MLS's faster code gives the same bits as the plain formulas it replaces: the column of
ones left out of the weighted products, the neighbours gathered with ``take``."""

from __future__ import annotations

import numpy as np
import pytest

from weldcorr.filters import mls
from weldcorr.neighbours import NearestIndex


def _gram_reference(w, cols):
    m = len(cols)
    G = np.empty((w.shape[0], m, m))
    wc = [w * col for col in cols]
    for i in range(m):
        for j in range(i, m):
            G[:, i, j] = G[:, j, i] = (wc[i] * cols[j]).sum(axis=1)
    return G


def _mls_reference(points, radius_m, order, max_neighbors, min_neighbors):
    """``mls_smooth`` as first written (every column formed, the neighbours by fancy indexing)."""
    P = np.asarray(points, dtype=np.float64)
    S, N = P, len(P)
    k = int(min(max_neighbors, len(S)))
    dist, idx = NearestIndex(S).query(P, k=k, distance_upper_bound=radius_m)
    found = np.isfinite(dist)
    Q = np.vstack([S, np.zeros((1, 3))])[idx]
    w = np.where(found, np.exp(-(np.where(found, dist, 0.0) / radius_m) ** 2), 0.0)
    count = found.sum(axis=1)
    wsum = np.maximum(w.sum(axis=1), 1e-300)
    c = np.einsum("nk,nki->ni", w, Q) / wsum[:, None]
    D = Q - c[:, None, :]
    n = mls.smallest_eigenvectors(_gram_reference(w, [D[..., 0], D[..., 1], D[..., 2]]))
    u, v = mls._frames(n)
    o = P - np.einsum("ni,ni->n", P - c, n)[:, None] * n
    R = Q - o[:, None, :]
    x = np.einsum("nki,ni->nk", R, u / radius_m)
    y = np.einsum("nki,ni->nk", R, v / radius_m)
    z = np.einsum("nki,ni->nk", R, n)
    quad = (order == 2) & (count >= max(min_neighbors, 6))
    q = quad[:, None]
    zero = np.zeros_like(x)
    basis = [np.ones_like(x), x, y, np.where(q, x * x, zero), np.where(q, x * y, zero),
             np.where(q, y * y, zero)]
    A = _gram_reference(w, basis)
    scale = np.maximum(np.trace(A, axis1=1, axis2=2), 1e-300)
    A += (mls._RIDGE * scale)[:, None, None] * np.eye(6)
    A[~quad, 3:, 3:] += np.eye(3)
    wz = w * z
    rhs = np.stack([(wz * col).sum(axis=1) for col in basis], axis=1)
    coef = np.linalg.solve(A, rhs[..., None])[..., 0]
    out = o + coef[:, 0:1] * n
    nrm = n.copy()
    bad = (count < 3) | ~np.isfinite(out).all(axis=1)
    bad |= np.linalg.norm(out - P, axis=1) > radius_m
    out[bad] = P[bad]
    nrm[bad] = np.nan
    return out, nrm, N


def test_gram_with_a_column_of_ones_given_as_none():
    rng = np.random.default_rng(5)
    w = rng.random((400, 20))
    w[:, -3:] = 0.0  # missing neighbours
    cols = [rng.normal(size=(400, 20)) for _ in range(5)]
    ref = _gram_reference(w, [np.ones_like(w), *cols])
    got = mls._weighted_gram(w, [None, *cols])
    assert got.tobytes() == ref.tobytes()


@pytest.mark.parametrize("order", [1, 2])
def test_mls_smooth_matches_the_reference(order):
    rng = np.random.default_rng(6)
    g = np.stack(np.meshgrid(np.arange(70), np.arange(50)), -1).reshape(-1, 2) * 0.0015
    z = 0.02 * np.sin(g[:, 0] * 40.0) + rng.normal(scale=8e-4, size=len(g))
    pts = np.column_stack([g, z])
    pts = pts[rng.random(len(pts)) > 0.05]  # holes: some neighbourhoods fall back to planes
    out, nrm = mls.mls_smooth(pts, radius_m=0.005, order=order, max_neighbors=20)
    ref_out, ref_nrm, _ = _mls_reference(pts, 0.005, order, 20, 8)
    assert out.tobytes() == ref_out.tobytes()
    assert nrm.tobytes() == ref_nrm.tobytes()
