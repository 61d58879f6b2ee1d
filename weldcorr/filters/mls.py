"""Moving-least-squares smoothing: project each point onto a local polynomial surface.

Open3D has no MLS, so this is a vectorized version of the classic projection (as PCL's
``MovingLeastSquares`` with the simple projection): for each point, a Gaussian-weighted plane
through its neighbours within ``radius_m`` gives a local frame (u, v, n); a weighted
least-squares polynomial z = f(x, y) of order 1 or 2 is fitted in that frame, and the point is
moved to f(0, 0) along n at its foot on the plane. A quadratic reproduces planes, spheres and
cylinders to second order, so the surface is smoothed without a systematic offset. Metres.
"""

from __future__ import annotations

import numpy as np

from weldcorr.neighbours import NearestIndex

# Relative ridge on the normal equations, for neighbourhoods that are nearly degenerate.
_RIDGE = 1e-9


def _weighted_gram(w: np.ndarray, cols: list[np.ndarray | None]) -> np.ndarray:
    """(N, m, m) matrices sum_k w[n, k] cols[i][n, k] cols[j][n, k], by elementwise products.

    A column given as None is all ones: a product with it is the other factor itself (x * 1
    is x, bit for bit), so it is not formed. Faster than batched matmul or eigen-solvers on
    many tiny matrices.
    """
    m = len(cols)
    G = np.empty((w.shape[0], m, m))
    wc = [w if col is None else w * col for col in cols]
    buf = np.empty_like(w)  # the products, one after another (no new array each)
    for i in range(m):
        for j in range(i, m):
            if cols[j] is None:
                prod = wc[i]
            elif cols[i] is None:
                prod = wc[j]
            else:
                prod = np.multiply(wc[i], cols[j], out=buf)
            np.add.reduce(prod, axis=1, out=G[:, i, j])  # = prod.sum(axis=1)
            if i != j:
                G[:, j, i] = G[:, i, j]
    return G


def smallest_eigenvectors(A: np.ndarray) -> np.ndarray:
    """Unit eigenvectors (N, 3) of the smallest eigenvalue of symmetric 3x3 matrices (N, 3, 3).

    Closed form (trigonometric eigenvalues, then the largest cross product of two rows of
    A - lambda I); about 20x faster than ``np.linalg.eigh`` on many small matrices.
    """
    a00, a11, a22 = A[:, 0, 0], A[:, 1, 1], A[:, 2, 2]
    a01, a02, a12 = A[:, 0, 1], A[:, 0, 2], A[:, 1, 2]
    q = (a00 + a11 + a22) / 3.0
    p1 = a01**2 + a02**2 + a12**2
    p2 = (a00 - q) ** 2 + (a11 - q) ** 2 + (a22 - q) ** 2 + 2.0 * p1
    p = np.sqrt(np.maximum(p2, 0.0) / 6.0)
    safe = np.where(p > 0, p, 1.0)
    b00, b11, b22 = (a00 - q) / safe, (a11 - q) / safe, (a22 - q) / safe
    b01, b02, b12 = a01 / safe, a02 / safe, a12 / safe
    det = (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
           + b02 * (b01 * b12 - b11 * b02))
    phi = np.arccos(np.clip(det / 2.0, -1.0, 1.0)) / 3.0
    lam = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)  # the smallest eigenvalue
    M = A - lam[:, None, None] * np.eye(3)
    r0, r1, r2 = M[:, 0], M[:, 1], M[:, 2]
    cands = np.stack([np.cross(r0, r1), np.cross(r0, r2), np.cross(r1, r2)], axis=1)
    norms = np.linalg.norm(cands, axis=2)
    best = np.argmax(norms, axis=1)
    idx = np.arange(len(A))
    vec = cands[idx, best]
    length = norms[idx, best]
    good = length > 1e-12 * np.maximum(p * p, 1e-300)
    vec[~good] = (0.0, 0.0, 1.0)  # isotropic or degenerate: any direction
    return vec / np.where(good, length, 1.0)[:, None]


def _frames(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangent vectors (N, 3) orthogonal to each unit normal."""
    helper = np.zeros_like(normals)
    helper[np.arange(len(normals)), np.argmin(np.abs(normals), axis=1)] = 1.0
    u = np.cross(normals, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u, np.cross(normals, u)


def mls_smooth(
    points: np.ndarray,
    radius_m: float = 0.006,
    order: int = 2,
    max_neighbors: int = 30,
    min_neighbors: int = 8,
    support: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed points and unit normals (N, 3, unoriented) for ``points`` (N, 3), metres.

    Neighbours come from ``support`` (default: the points themselves), at most ``max_neighbors``
    within ``radius_m``, weighted by exp(-d²/radius²). Points with fewer than ``min_neighbors``
    fall back to the local plane (order 1); with fewer than 3 they are left unchanged (their
    normal is then NaN). ``order`` is 1 (plane) or 2 (quadratic).
    """
    if order not in (1, 2):
        raise ValueError(f"MLS order must be 1 or 2, got {order}")
    P = np.asarray(points, dtype=np.float64)
    S = P if support is None else np.asarray(support, dtype=np.float64)
    N = len(P)
    if N == 0 or len(S) < 3:
        return P.copy(), np.full_like(P, np.nan)
    k = int(min(max_neighbors, len(S)))
    dist, idx = NearestIndex(S).query(P, k=k, distance_upper_bound=radius_m)
    dist, idx = dist.reshape(N, k), idx.reshape(N, k)
    found = np.isfinite(dist)
    padded = np.vstack([S, np.zeros((1, 3))])  # missing neighbours index len(S)
    Q = padded.take(idx, axis=0)  # (N, k, 3)
    w = np.where(found, np.exp(-(np.where(found, dist, 0.0) / radius_m) ** 2), 0.0)
    count = found.sum(axis=1)

    wsum = np.maximum(w.sum(axis=1), 1e-300)
    c = np.einsum("nk,nki->ni", w, Q) / wsum[:, None]
    D = Q - c[:, None, :]
    n = smallest_eigenvectors(_weighted_gram(w, [D[..., 0], D[..., 1], D[..., 2]]))
    u, v = _frames(n)
    o = P - np.einsum("ni,ni->n", P - c, n)[:, None] * n  # foot of the point on the plane

    R = Q - o[:, None, :]
    x = np.einsum("nki,ni->nk", R, u / radius_m)  # tangent coordinates, scaled for conditioning
    y = np.einsum("nki,ni->nk", R, v / radius_m)
    z = np.einsum("nki,ni->nk", R, n)
    quad = (order == 2) & (count >= max(min_neighbors, 6))
    q = quad[:, None]
    zero = np.zeros_like(x)
    # None: the column of ones; the quadratic columns are zero for plane fits
    basis = [None, x, y, np.where(q, x * x, zero), np.where(q, x * y, zero),
             np.where(q, y * y, zero)]
    A = _weighted_gram(w, basis)
    scale = np.maximum(np.trace(A, axis1=1, axis2=2), 1e-300)
    A += (_RIDGE * scale)[:, None, None] * np.eye(6)
    A[~quad, 3:, 3:] += np.eye(3)  # pin the unused quadratic coefficients at zero
    wz = w * z
    rhs = np.stack([(wz if col is None else wz * col).sum(axis=1) for col in basis], axis=1)
    coef = np.linalg.solve(A, rhs[..., None])[..., 0]

    out = o + coef[:, 0:1] * n
    nrm = n.copy()  # the weighted plane's normal: steadier under noise than f's gradient
    bad = (count < 3) | ~np.isfinite(out).all(axis=1)
    bad |= np.linalg.norm(out - P, axis=1) > radius_m  # never move a point beyond its kernel
    out[bad] = P[bad]
    nrm[bad] = np.nan
    return out, nrm
