"""Voxel-grid down-sampling: the mean point per occupied voxel (metres).

The grid is anchored at the origin of the frame (not at the cloud's corner), so the same
surface gives the same voxels whatever else is in the cloud.
"""

from __future__ import annotations

import numpy as np


def voxel_downsample(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """Mean of the points in each occupied cube of side ``voxel_m``; ``voxel_m <= 0`` is a no-op.

    Returns (M, 3) float64, ordered by voxel.
    """
    pts = np.asarray(points, dtype=np.float64)
    if voxel_m <= 0 or len(pts) == 0:
        return pts
    keys = np.floor(pts / voxel_m).astype(np.int64)
    keys -= keys.min(axis=0)
    dims = keys.max(axis=0) + 1
    if float(np.prod(dims.astype(np.float64))) < 2.0**62:
        flat = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
        _, group, counts = np.unique(flat, return_inverse=True, return_counts=True)
    else:  # a huge extent: unique rows (slower, no overflow)
        _, group, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    group = group.ravel()
    out = np.empty((len(counts), 3))
    for k in range(3):
        out[:, k] = np.bincount(group, weights=pts[:, k], minlength=len(counts)) / counts
    return out
