"""Statistical outlier removal: drop points whose mean neighbour distance is unusually large."""

from __future__ import annotations

import numpy as np


def remove_statistical_outliers(
    points: np.ndarray, nb_neighbors: int = 20, std_ratio: float = 2.0
) -> np.ndarray:
    """Keep points whose mean distance to their ``nb_neighbors`` nearest neighbours is at most
    the cloud's mean plus ``std_ratio`` standard deviations (Open3D; metres)."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) <= nb_neighbors:
        return pts
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    _, kept = cloud.remove_statistical_outlier(nb_neighbors=nb_neighbors, std_ratio=std_ratio)
    return pts[np.asarray(kept, dtype=np.int64)]
