"""Nearest-neighbour queries on a fixed point set: Open3D's k-d tree search, on every core.

``NearestIndex(points).query(p, k, distance_upper_bound)`` answers as
``scipy.spatial.cKDTree.query`` does (the same neighbours and distances; inf and index
``len(points)`` where none lies within the bound), but Open3D spreads the queries over the
machine's cores. On the 2-core cell PC that halves the time of the ICP's queries (3000 model
points against 7000 scene points: 1.1 ms instead of 2.6 ms), about a fifth of an alignment's
time. Units are whatever the points are in (metres everywhere in ``weldcorr``).
"""

from __future__ import annotations

import numpy as np
import open3d as o3d


class NearestIndex:
    """The k nearest of a fixed set of points (N, 3) to each query point."""

    def __init__(self, points: np.ndarray) -> None:
        self.data = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        if not np.isfinite(self.data).all():
            raise ValueError("NearestIndex: the points must be finite (drop NaN/inf first)")
        self._nns = None
        if len(self.data):
            self._nns = o3d.core.nns.NearestNeighborSearch(o3d.core.Tensor(self.data))
            if not self._nns.knn_index():
                raise RuntimeError("Open3D could not build its nearest-neighbour index")

    def __len__(self) -> int:
        return len(self.data)

    def query(self, points: np.ndarray, k: int = 1,
              distance_upper_bound: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
        """Distances and indices of the ``k`` nearest points to each of ``points`` (M, 3),
        nearest first: shapes (M,) for ``k == 1``, else (M, k). Neighbours at
        ``distance_upper_bound`` or farther, and those missing when the set holds fewer than
        ``k`` points, read distance inf and index ``len(self)``; so do all k of a query point
        that is not finite.
        """
        if k < 1:
            raise ValueError(f"NearestIndex.query: k must be at least 1, got {k}")
        q = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        m, n, have = len(q), len(self.data), min(k, len(self.data))
        if have == k and m and np.isfinite(q).all():
            # the common case (the ICP's): every query finite, k neighbours to be had; the
            # answers need no padding, only the ones at the bound or beyond marked missing
            # ``from_numpy`` shares q's memory (no copy; q is not changed while Open3D reads it)
            found, d2 = self._nns.knn_search(o3d.core.Tensor.from_numpy(q), k)
            d = np.sqrt(d2.numpy().reshape(m, k)).astype(np.float64, copy=False)
            idx = found.numpy().reshape(m, k).astype(np.intp, copy=False)
            far = ~(d < distance_upper_bound)
            if far.any():
                d[far], idx[far] = np.inf, n
            return (d[:, 0], idx[:, 0]) if k == 1 else (d, idx)
        d = np.full((m, k), np.inf)
        idx = np.full((m, k), n, dtype=np.intp)
        ok = np.isfinite(q).all(axis=1)
        if have and ok.any():
            rows = slice(None) if ok.all() else ok
            qs = np.ascontiguousarray(q[rows])
            found, d2 = self._nns.knn_search(o3d.core.Tensor(qs), have)
            d[rows, :have] = np.sqrt(d2.numpy().reshape(len(qs), have))
            idx[rows, :have] = found.numpy().reshape(len(qs), have)
            far = ~(d < distance_upper_bound)
            d[far], idx[far] = np.inf, n
        if k == 1:
            return d[:, 0], idx[:, 0]
        return d, idx
