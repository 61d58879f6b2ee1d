"""Euclidean clustering: keep the clusters that touch the part's nominal placement.

Clutter next to the part (clamps, other parts, the operator's hand) is removed as whole
clusters, which ROI cropping alone cannot do. Open3D DBSCAN; base frame, metres.
"""

from __future__ import annotations

import numpy as np


def keep_touching_clusters(
    points: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    eps_m: float = 0.006,
    min_points: int = 10,
    min_cluster_points: int = 30,
) -> np.ndarray:
    """The points of clusters (DBSCAN, ``eps_m``) with at least ``min_cluster_points`` points and
    at least one point inside the box ``lo``..``hi`` (the part's nominal box, a little grown)."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) == 0:
        return pts
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    labels = np.asarray(cloud.cluster_dbscan(eps=eps_m, min_points=min_points))
    inside = np.all((pts >= lo) & (pts <= hi), axis=1)
    good = labels >= 0
    if not np.any(good):
        return pts[:0]
    sizes = np.bincount(labels[good])
    touching = np.bincount(labels[good & inside], minlength=len(sizes)) > 0
    keep_label = touching & (sizes >= min_cluster_points)
    return pts[good & keep_label[np.where(good, labels, 0)]]
