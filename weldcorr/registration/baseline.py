"""Plain point-to-point ICP (Open3D), the baseline the benchmark compares against."""

from __future__ import annotations

import numpy as np

from weldcorr.registration.backends import _o3d_cloud
from weldcorr.registration.native import LocalFit


def register_point_to_point(
    model_pts: np.ndarray,
    scene_pts: np.ndarray,
    T_init: np.ndarray,
    max_correspondence_m: float = 0.05,
    max_iterations: int = 50,
) -> LocalFit:
    """Classic ICP (nearest neighbours, SVD step, one correspondence distance) of model onto scene.

    This is what the published system and PCL's ``IterativeClosestPoint`` do; it is kept only to
    measure the improvement (``bench/pose_bench.py``) and as a regression anchor (bun0/bun4).
    """
    import open3d as o3d

    reg = o3d.pipelines.registration
    res = reg.registration_icp(
        _o3d_cloud(model_pts), _o3d_cloud(scene_pts), max_correspondence_m,
        np.asarray(T_init, dtype=float), reg.TransformationEstimationPointToPoint(),
        reg.ICPConvergenceCriteria(max_iteration=max_iterations),
    )
    return LocalFit(np.asarray(res.transformation).copy(), max_iterations, True)
