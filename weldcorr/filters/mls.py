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
from scipy.spatial import cKDTree

# Relative ridge on the normal equations, for neighbourhoods that are nearly degenerate.
_RIDGE = 1e-9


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
    workers: int = 1,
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
    dist, idx = cKDTree(S).query(P, k=k, distance_upper_bound=radius_m, workers=workers)
    dist, idx = dist.reshape(N, k), idx.reshape(N, k)
    found = np.isfinite(dist)
    padded = np.vstack([S, np.zeros((1, 3))])  # missing neighbours index len(S)
    Q = padded[idx]  # (N, k, 3)
    w = np.where(found, np.exp(-(np.where(found, dist, 0.0) / radius_m) ** 2), 0.0)
    count = found.sum(axis=1)

    wsum = np.maximum(w.sum(axis=1), 1e-300)
    c = (w[:, None, :] @ Q)[:, 0, :] / wsum[:, None]
    D = Q - c[:, None, :]
    cov = (D * w[..., None]).transpose(0, 2, 1) @ D
    _, vecs = np.linalg.eigh(cov)
    n = vecs[:, :, 0]
    u, v = _frames(n)
    o = P - np.einsum("ni,ni->n", P - c, n)[:, None] * n  # foot of the point on the plane

    R = Q - o[:, None, :]
    local = R @ np.stack([u / radius_m, v / radius_m, n], axis=2)  # (N, k, 3): x, y scaled
    x, y, z = local[..., 0], local[..., 1], local[..., 2]
    quad = (order == 2) & (count >= max(min_neighbors, 6))
    B = np.empty((N, k, 6))
    B[..., 0] = 1.0
    B[..., 1] = x
    B[..., 2] = y
    q = quad[:, None]
    B[..., 3] = np.where(q, x * x, 0.0)  # the quadratic columns are zero for plane fits
    B[..., 4] = np.where(q, x * y, 0.0)
    B[..., 5] = np.where(q, y * y, 0.0)
    Bw = (B * w[..., None]).transpose(0, 2, 1)  # (N, 6, k)
    A = Bw @ B
    scale = np.maximum(np.trace(A, axis1=1, axis2=2), 1e-300)
    A += (_RIDGE * scale)[:, None, None] * np.eye(6)
    A[~quad, 3:, 3:] += np.eye(3)  # pin the unused quadratic coefficients at zero
    rhs = Bw @ z[..., None]
    coef = np.linalg.solve(A, rhs)[..., 0]

    out = o + coef[:, 0:1] * n
    nrm = n.copy()  # the weighted plane's normal: steadier under noise than f's gradient
    bad = (count < 3) | ~np.isfinite(out).all(axis=1)
    bad |= np.linalg.norm(out - P, axis=1) > radius_m  # never move a point beyond its kernel
    out[bad] = P[bad]
    nrm[bad] = np.nan
    return out, nrm
